"""The env flying a mission (simulator/world/mission_env.py)."""

from __future__ import annotations

import math

import numpy as np
import pytest

from companion.core import frames
from companion.core.errors import ConfigError
from companion.core.leg_goal import LEG_GOAL
from simulator.world.large_world import leg_time_budget_s
from simulator.world.mission_env import MissionEnv


class _Pilot:
    """Flies straight at the goal the env gives it (heading frame), no obstacles in its way."""

    def act(self, obs: dict[str, np.ndarray]) -> np.ndarray:
        g = obs["state"][:3] * 5.0
        n = float(np.linalg.norm(g[:2]))
        a = np.zeros(3, dtype=np.float32)
        if n > 1e-9:
            a[:2] = g[:2] / n * min(1.0, n / 0.6)
        return a


@pytest.fixture(scope="module")
def env() -> MissionEnv:
    # an empty world (density of configuration "empty") keeps the flight deterministic and obstacle-free
    from simulator.world.large_world import LargeWorldConfig

    e = MissionEnv(scenario=LargeWorldConfig(name="large-empty", density_of="empty"), split="test")
    yield e
    e.close()


def test_the_policy_is_given_the_leg_goal_and_the_legs_follow_each_other(env: MissionEnv) -> None:
    obs, info = env.reset(options={"mission_seed": 3})
    m = env.mission
    assert info["leg"] == 0 and env.leg == 0
    # the first goal: lookahead_m along the first leg from the start (within 7 m of the vehicle)
    leg0 = m.items_enu_m[0] - m.start_enu_m
    expect = m.start_enu_m + leg0 / np.linalg.norm(leg0) * LEG_GOAL.lookahead_m
    np.testing.assert_allclose(env.goal_enu_m, expect, atol=1e-9)
    assert np.linalg.norm(env.goal_enu_m - env.position_enu_m) <= LEG_GOAL.max_goal_distance_m + 1e-9
    pilot, seen, far = _Pilot(), [0], 0.0
    while True:
        obs, _r, term, trunc, info = env.step(pilot.act(obs))
        far = max(far, float(np.linalg.norm(env.goal_enu_m - env.position_enu_m)))
        if info["leg"] != seen[-1]:
            seen.append(info["leg"])
        if term or trunc:
            break
    assert info["outcome"] == "goal" and info["is_success"]
    assert seen == [0, 1, 2, 3]
    assert far <= LEG_GOAL.max_goal_distance_m + 1e-6
    assert info["legs_completed"] == 3 and [r["outcome"] for r in info["legs"]] == ["goal"] * 3
    np.testing.assert_allclose([r["length_m"] for r in info["legs"]], m.leg_lengths_m)
    assert info["straight_line_m"] == pytest.approx(m.straight_line_m)
    assert info["path_length_m"] >= m.straight_line_m - 3 * 2 * 0.3  # each item accepted 0.3 m early, corners cut
    assert info["path_length_m"] == pytest.approx(sum(r["path_length_m"] for r in info["legs"]))
    for r in info["legs"]:
        assert r["time_s"] <= leg_time_budget_s(r["length_m"])
    # the vehicle ends within the acceptance radius of the last item
    last = m.items_enu_m[-1]
    assert math.hypot(*(env.position_enu_m[:2] - last[:2])) < 0.3
    with pytest.raises(RuntimeError):
        env.step(np.zeros(3))


def test_a_leg_past_its_time_limit_times_out_and_the_vehicle_faces_its_goal(env: MissionEnv) -> None:
    _obs, _ = env.reset(options={"mission_seed": 1})
    budget = leg_time_budget_s(float(env.mission.leg_lengths_m[0]))
    steps = 0
    while True:  # hover: the leg never progresses
        _obs, _r, term, trunc, info = env.step(np.zeros(3, dtype=np.float32))
        steps += 1
        if term or trunc:
            break
    assert trunc and not term and info["outcome"] == "timeout"
    assert info["legs"] == [pytest.approx(info["legs"][0])] and info["legs"][0]["outcome"] == "timeout"
    assert info["legs_completed"] == 0
    assert info["legs"][0]["time_s"] == pytest.approx(budget, abs=0.05)
    assert steps == pytest.approx(budget * 30, abs=2)
    # yaw_mode "goal": the held yaw is the bearing to the goal (PX4's MIS_YAWMODE 0)
    g = env.goal_enu_m - env.position_enu_m
    assert env.world.yaw_ref_enu_rad == pytest.approx(math.atan2(g[1], g[0]), abs=1e-6)


def test_leaving_the_geofence_ends_the_mission(env: MissionEnv) -> None:
    env.reset(options={"mission_seed": 2})
    env.world.reset_vehicle(np.array([40.0, 20.0, 2.0]), 0.0)  # 44.7 m from home: inside
    _, _, term, _, info = env.step(np.zeros(3, dtype=np.float32))
    assert not term
    env.world.reset_vehicle(np.array([40.0, 22.0, 2.0]), 0.0)  # 45.65 m from home: outside
    _, _, term, _, info = env.step(np.zeros(3, dtype=np.float32))
    assert term and info["outcome"] == "geofence" and info["legs"][0]["outcome"] == "geofence"


def test_planners_get_the_item_itself_and_each_leg_as_an_episode() -> None:
    e = MissionEnv(scenario="large-a", split="test", leg_goal=False, yaw_mode="hold")
    try:
        obs, _ = e.reset(options={"mission_seed": 0})
        m = e.mission
        np.testing.assert_allclose(e.goal_enu_m, m.items_enu_m[0])
        ep = e.episode
        np.testing.assert_allclose(ep.goal_enu_m, m.items_enu_m[0])
        assert ep.obstacles is m.obstacles and len(ep.obstacles) == 338 + 1012
        rel = frames.enu_to_heading(m.items_enu_m[0] - e.position_enu_m, e.world.snapshot().yaw_enu_rad)
        np.testing.assert_allclose(obs["state"][:2] * 5.0, rel[:2], atol=1e-4)
    finally:
        e.close()


def test_bad_arguments_fail_at_construction() -> None:
    with pytest.raises(ConfigError, match="yaw_mode"):
        MissionEnv(scenario="large-a", yaw_mode="spin")
    with pytest.raises(ConfigError, match="instance"):
        MissionEnv(scenario="large-a", instance=None)
    with pytest.raises(ConfigError, match="lidar_invalid"):
        MissionEnv(scenario="large-a", lidar_invalid=0.1)
    with pytest.raises(ConfigError, match="acceptance_radius_m"):
        MissionEnv(scenario="large-a", acceptance_radius_m=0.0)
