"""The scored mission (simulator/world/mission_episode.py): the outcome rule MissionEnv and uav-sim
share, and uav-sim's MissionTracker scoring a mission leg by leg."""

from __future__ import annotations

import math

import numpy as np
import pytest

from simulator.world.large_world import LargeWorldConfig, leg_time_budget_s, sample_mission
from simulator.world.mission_episode import MissionTracker, mission_outcome

EMPTY = LargeWorldConfig(name="large-empty", density_of="empty")


def test_the_outcome_rule_orders_collision_goal_geofence_timeout() -> None:
    assert mission_outcome(None, False, 10.0, 45.0, 5.0, 70.0) is None
    assert mission_outcome("obstacle", True, 50.0, 45.0, 99.0, 70.0) == "collision"
    assert mission_outcome(None, True, 50.0, 45.0, 99.0, 70.0) == "goal"
    assert mission_outcome(None, False, 45.1, 45.0, 99.0, 70.0) == "geofence"
    assert mission_outcome(None, False, 45.0, 45.0, 70.1, 70.0) == "timeout"
    assert mission_outcome(None, False, 45.0, 45.0, 70.0, 70.0) is None  # at the limits, not past them


def _tracker(seed: int = 2) -> MissionTracker:
    m = sample_mission(EMPTY, 0, seed, "test")
    t = MissionTracker(m, EMPTY.arena, decision_hz=30)
    t.begin(m.start_enu_m, 10.0)
    return t


def _fly(t: MissionTracker, a: np.ndarray, b: np.ndarray, now: float) -> tuple[str | None, np.ndarray, float]:
    """Straight from ``a`` toward ``b``, 300 decisions of 1/30 s, until the leg changes or the
    mission ends: (outcome, the last position, the time)."""
    leg = t.leg
    for k in range(1, 301):
        now += 1 / 30
        pos = a + (b - a) * k / 300
        out = t.after_decision(pos, None, now)
        if out is not None or t.leg != leg:
            return out, pos, now
    raise AssertionError("the item was never reached")


def test_a_mission_flown_item_to_item_is_a_goal_with_one_row_per_leg() -> None:
    t = _tracker()
    m = t.mission
    pos, now = m.start_enu_m, 10.0
    for k, item in enumerate(m.items_enu_m):
        out, pos, now = _fly(t, pos, item, now)
        assert t.leg == k + 1 and np.linalg.norm(pos - item) < 0.3
    assert out == "goal" and t.outcome == "goal" and t.state == "ended" and t.legs_completed == 3
    s = t.summary(pos)
    assert [r["outcome"] for r in s["legs"]] == ["goal"] * 3 and s["legs_total"] == 3
    np.testing.assert_allclose([r["length_m"] for r in s["legs"]], m.leg_lengths_m)
    assert s["path_length_m"] == pytest.approx(sum(r["path_length_m"] for r in s["legs"]))
    assert s["straight_line_m"] == pytest.approx(m.straight_line_m) and s["mission_seed"] == m.seed
    assert t.announcement().startswith("Episode goal: 3/3 legs") and len(t.announcement()) <= 50


def test_a_leg_past_its_time_limit_times_out_and_leaving_the_fence_ends_it() -> None:
    t = _tracker()
    m = t.mission
    budget = leg_time_budget_s(float(m.leg_lengths_m[0]))
    out, k = None, 0
    while out is None:  # hover at the start
        k += 1
        out = t.after_decision(m.start_enu_m, None, 10.0 + k / 30)
    assert out == "timeout" and 10.0 + k / 30 > 10.0 + budget >= 10.0 + (k - 1) / 30
    assert len(t.legs) == 1 and t.legs[0]["outcome"] == "timeout"
    g = _tracker()
    out = g.after_decision(np.array([0.0, 45.5, 2.0]), None, 10.1)
    assert out == "geofence" and g.collision_kind is None and g.announcement().startswith("Episode geofence")
    c = _tracker()
    assert c.after_decision(c.mission.start_enu_m, "obstacle", 10.1) == "collision"
    assert c.collision_kind == "obstacle" and c.announcement().startswith("Episode collision (obstacle)")


def test_the_fence_given_to_the_tracker_replaces_the_missions_and_infinity_is_none() -> None:
    """uav-sim scores a mission against GF_MAX_HOR_DIST (0 there: no fence, math.inf here)."""
    m = sample_mission(EMPTY, 0, 2, "test")
    far = np.array([0.0, 45.5, 2.0])
    for fence, expect in ((60.0, None), (math.inf, None), (10.0, "geofence")):
        t = MissionTracker(m, EMPTY.arena, decision_hz=30, geofence_m=fence)
        t.begin(m.start_enu_m, 10.0)
        assert t.after_decision(far, None, 10.1) == expect, fence
        assert t.summary(far)["geofence_m"] == (None if fence == math.inf else fence)
