"""UAVNav-v0 with ``controller="dsl-pid"``: the gymnasium contract, an episode, the config field."""

from __future__ import annotations

import warnings

import numpy as np
import pytest

from companion.core.errors import ConfigError
from policies.baselines.goal_shield import GoalShieldPolicy
from simulator.world.env import UAVNavEnv


def test_dsl_pid_env_passes_env_checker() -> None:
    from gymnasium.utils.env_checker import check_env

    env = UAVNavEnv(scenario="a", controller="dsl-pid")
    assert env.world.controller == "dsl-pid"
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # the unbounded state Box is intended
        check_env(env)
    env.close()


def test_dsl_pid_episode_runs_to_an_outcome() -> None:
    env = UAVNavEnv(scenario="a", controller="dsl-pid", split="test", max_steps=400)
    pilot = GoalShieldPolicy()
    obs, _ = env.reset(seed=0, options={"instance": 0, "episode_seed": 3})
    info: dict = {}
    for _ in range(400):
        obs, reward, term, trunc, info = env.step(pilot.act(obs))
        assert np.isfinite(reward) and np.all(np.isfinite(obs["state"]))
        if term or trunc:
            break
    assert info.get("outcome") in ("goal", "collision", "timeout")
    env.close()


def test_default_controller_is_cascaded_and_bad_names_are_refused() -> None:
    env = UAVNavEnv(scenario="empty")
    assert env.world.controller == "cascaded"
    env.close()
    with pytest.raises(ConfigError, match=r"env\.controller"):
        UAVNavEnv(scenario="empty", controller="pid")


def test_building_a_world_prints_nothing_on_stderr() -> None:
    import subprocess
    import sys

    proc = subprocess.run([sys.executable, "-c", "from simulator.world.env import UAVNavEnv; UAVNavEnv(scenario='a').close()"],
                          capture_output=True, text=True, check=True)
    assert "pybullet build time" not in proc.stderr + proc.stdout
