"""UAVNav-v0: the gymnasium contract, outcomes, determinism and config errors."""

from __future__ import annotations

import warnings

import gymnasium as gym
import numpy as np
import pytest

import simulator
from companion.core.errors import ConfigError
from simulator.world.env import UAVNavEnv
from simulator.world.obstacles import ObstacleField


def test_registered_and_passes_env_checker() -> None:
    from gymnasium.utils.env_checker import check_env

    env = gym.make(simulator.ENV_ID, scenario="a")
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # the unbounded state Box is intended
        check_env(env.unwrapped)
    assert env.observation_space["lidar"].shape == (2, 5, 72)
    assert env.observation_space["state"].shape == (15,)
    assert env.action_space.shape == (3,)
    env.close()


def test_frame_stack_off_feeds_one_frame() -> None:
    env = UAVNavEnv(scenario="empty", frame_stack=False)
    obs, _ = env.reset(seed=0)
    assert obs["lidar"].shape == (1, 5, 72)
    assert env.observation_space["lidar"].shape == (1, 5, 72)
    env.close()


def _fly(env: UAVNavEnv, policy, max_steps: int = 1000):
    obs = env._observe()
    for _ in range(max_steps):
        obs, r, term, trunc, info = env.step(policy(obs))
        if term or trunc:
            return info, r
    raise AssertionError("episode did not end")


def _toward_goal(obs):
    from policies.baselines.goal_shield import GoalShieldPolicy

    return GoalShieldPolicy().act(obs)


def test_reaching_the_goal_ends_in_goal() -> None:
    env = UAVNavEnv(scenario="empty")
    env.reset(seed=3)
    info, r = _fly(env, _toward_goal)
    assert info["outcome"] == "goal" and info["is_success"]
    start, goal = env.episode.start_enu_m, env.episode.goal_enu_m
    gap = float(np.linalg.norm(goal - start)) - 0.3  # ≥ 6.7 m to cover at ≤ 0.6 m/s (+5 % PID)
    assert info["steps"] >= gap / (0.6 * 1.05) * 30
    assert info["path_length_m"] == pytest.approx(gap, abs=0.25)
    assert r > 150  # terminal +200 dominates
    env.close()


def test_flying_into_a_cylinder_ends_in_collision() -> None:
    env = UAVNavEnv(scenario="empty", shield=False)
    env.reset(seed=3)
    ep = env.episode
    mid = (ep.start_enu_m[:2] + ep.goal_enu_m[:2]) / 2
    env.world.set_obstacles(ObstacleField(mid[None], np.zeros((1, 2)), np.array([0.3]), np.array([False])))
    info, r = _fly(env, _toward_goal)
    assert info["outcome"] == "collision" and info["collision_kind"] == "obstacle"
    assert r < -100
    env.close()


def test_shield_prevents_that_collision() -> None:
    env = UAVNavEnv(scenario="empty", shield=True)
    env.reset(seed=3)
    ep = env.episode
    mid = (ep.start_enu_m[:2] + ep.goal_enu_m[:2]) / 2
    env.world.set_obstacles(ObstacleField(mid[None], np.zeros((1, 2)), np.array([0.3]), np.array([False])))
    env._observe()
    info, _ = _fly(env, _toward_goal)
    assert info["outcome"] != "collision", info
    assert info["shield_activations"] > 0 and info["shield_correction_total"] > 0
    env.close()


def test_climbing_out_of_the_band_is_a_collision() -> None:
    env = UAVNavEnv(scenario="empty")
    env.reset(seed=1)
    info, _ = _fly(env, lambda o: np.array([0.0, 0.0, 1.0]))
    assert info["outcome"] == "collision" and info["collision_kind"] == "altitude"
    env.close()


def test_collision_reward_is_what_leaving_the_band_pays() -> None:
    terminals = {}
    for penalty in (None, -500.0):
        env = UAVNavEnv(scenario="empty", reward_terms_in_info=True,
                        **({} if penalty is None else {"collision_reward": penalty}))
        env.reset(seed=1)
        info, _ = _fly(env, lambda o: np.array([0.0, 0.0, 1.0]))
        assert info["collision_kind"] == "altitude"
        terminals[penalty] = info["reward_terms"]["terminal"]
        env.close()
    assert terminals == {None: -150.0, -500.0: -500.0}


def test_vertical_progress_pays_the_fall_of_the_height_error_each_decision() -> None:
    env = UAVNavEnv(scenario="empty", reward_terms_in_info=True, vertical_progress_gain=400.0)
    env.reset(seed=1)
    prev = float(env.unwrapped.core.last.goal_rel_m[2])
    paid = 0.0
    for _ in range(40):
        _, _, term, trunc, info = env.step(np.array([0.0, 0.0, 1.0]))  # climb: away from 2.0 m, or toward it
        cur = float(env.unwrapped.core.last.goal_rel_m[2])
        assert info["reward_terms"]["vertical_progress"] == pytest.approx(400.0 * (abs(prev) - abs(cur)))
        paid += info["reward_terms"]["vertical_progress"]
        prev = cur
        assert not (term or trunc)
    assert prev < -0.05 and paid < 0.0  # 40 decisions of climbing end above the goal's height
    env.close()
    plain = UAVNavEnv(scenario="empty", reward_terms_in_info=True)
    plain.reset(seed=1)
    _, _, _, _, info = plain.step(np.array([0.0, 0.0, 1.0]))
    assert info["reward_terms"]["vertical_progress"] == 0.0  # off by default: the paper's reward
    plain.close()


def test_timeout_is_truncation_not_termination() -> None:
    env = UAVNavEnv(scenario="empty", max_steps=20)
    env.reset(seed=0)
    for i in range(20):
        _, _, term, trunc, info = env.step(np.zeros(3))
        if i < 19:
            assert not (term or trunc)
    assert trunc and not term and info["outcome"] == "timeout"
    with pytest.raises(RuntimeError, match="ended"):
        env.step(np.zeros(3))
    env.close()


def test_same_seeds_give_identical_episodes() -> None:
    def run(seed: int):
        env = UAVNavEnv(scenario="c")
        obs, _ = env.reset(seed=seed)
        rng = np.random.default_rng(5)
        trace = [obs["lidar"].copy()]
        rewards = []
        for _ in range(60):
            obs, r, term, trunc, _ = env.step(rng.uniform(-1, 1, 3))
            trace.append(obs["lidar"].copy())
            rewards.append(r)
            if term or trunc:
                break
        env.close()
        return np.array(trace), np.array(rewards)

    t1, r1 = run(11)
    t2, r2 = run(11)
    t3, _ = run(12)
    np.testing.assert_array_equal(t1, t2)
    np.testing.assert_array_equal(r1, r2)
    assert not np.array_equal(t1[:5], t3[:5])


def test_episode_seed_option_fixes_the_episode() -> None:
    env = UAVNavEnv(scenario="a", split="test")
    env.reset(seed=1, options={"instance": 2, "episode_seed": 7})
    s1 = env.episode.start_enu_m.copy()
    env.reset(seed=999, options={"instance": 2, "episode_seed": 7})
    np.testing.assert_array_equal(s1, env.episode.start_enu_m)
    env.close()


def test_guidance_beta_blends_toward_goal() -> None:
    env = UAVNavEnv(scenario="empty", guidance_beta=0.0)
    env.reset(seed=3)
    for _ in range(60):
        env.step(np.zeros(3))  # the policy asks for nothing; guidance alone moves it
    start = env.episode.start_enu_m
    moved = env.world.snapshot().position_enu_m - start
    to_goal = env.episode.goal_enu_m - start
    assert float(moved @ to_goal) / np.linalg.norm(to_goal) > 0.3  # 0.27 m/s for 2 s, minus spin-up
    env.close()


@pytest.mark.parametrize(
    ("kwargs", "field"),
    [({"scenario": "nope"}, "scenario"), ({"instance": -1}, "env.instance"),
     ({"guidance_beta": 1.5}, "env.guidance_beta"), ({"colour": "red"}, "env.colour"),
     ({"collision_reward": 10.0}, "env.collision_reward"),
     ({"collision_reward": float("nan")}, "env.collision_reward"),
     ({"vertical_progress_gain": -1.0}, "env.vertical_progress_gain"),
     ({"vertical_progress_gain": float("inf")}, "env.vertical_progress_gain"),
     ({"detour_progress": "maybe"}, "env.detour_progress"),
     ({"detour_clearance_m": -0.1}, "env.detour_clearance_m"),
     ({"detour_clearance_m": float("nan")}, "env.detour_clearance_m")],
)
def test_bad_config_fails_at_construction_naming_the_field(kwargs: dict, field: str) -> None:
    with pytest.raises(ConfigError, match=field):
        UAVNavEnv(**kwargs)
