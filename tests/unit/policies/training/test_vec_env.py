"""``GroupedVecEnv``: the rollout's envs in worker processes, each step what DummyVecEnv gives."""

from __future__ import annotations

import gymnasium as gym
import numpy as np
import pytest
from stable_baselines3.common.monitor import Monitor
from stable_baselines3.common.vec_env import DummyVecEnv

import simulator  # noqa: F401
from policies.training.config import load_config
from policies.training.train import _EnvFactory, env_kwargs, make_vec_env
from policies.training.vec_env import EnvWorkerError, GroupedVecEnv, split_groups


def test_split_groups_are_consecutive_and_balanced() -> None:
    assert split_groups(16, 2) == [range(0, 8), range(8, 16)]
    assert split_groups(5, 2) == [range(0, 3), range(3, 5)]
    assert split_groups(2, 4) == [range(0, 1), range(1, 2)]
    with pytest.raises(ValueError, match="groups"):
        split_groups(4, 0)


def _fns(n: int) -> list[_EnvFactory]:
    cfg = load_config(None, [f"n_envs={n}", "max_episode_steps=40"])
    return [_EnvFactory(env_kwargs(cfg)) for _ in range(n)]


def test_every_step_is_what_dummy_vec_env_gives() -> None:
    """Same constructors and seeds: the same observations, rewards, dones, infos and resets
    (episodes of 40 steps, so several end and restart inside the 100 steps)."""
    n = 5
    dummy, grouped = DummyVecEnv(_fns(n)), GroupedVecEnv(_fns(n), groups=2)
    try:
        assert grouped.num_envs == n and grouped.observation_space == dummy.observation_space
        for venv in (dummy, grouped):
            venv.seed(11)
        a, b = dummy.reset(), grouped.reset()
        for k in a:
            np.testing.assert_array_equal(a[k], b[k])
        assert dummy.reset_infos == grouped.reset_infos
        rng = np.random.default_rng(0)
        dones = 0
        for _ in range(100):
            act = rng.uniform(-1, 1, (n, 3)).astype(np.float32)
            (oa, ra, da, ia), (ob, rb, db, ib) = dummy.step(act), grouped.step(act)
            for k in oa:
                np.testing.assert_array_equal(oa[k], ob[k])
            np.testing.assert_array_equal(ra, rb)
            np.testing.assert_array_equal(da, db)
            assert [sorted(i) for i in ia] == [sorted(i) for i in ib]
            for x, y in zip(ia, ib, strict=True):
                if "terminal_observation" in x:
                    np.testing.assert_array_equal(x["terminal_observation"]["lidar"], y["terminal_observation"]["lidar"])
                if "episode" in x:
                    assert x["episode"]["r"] == y["episode"]["r"] and x["episode"]["l"] == y["episode"]["l"]
            dones += int(da.sum())
        assert dones >= n  # every env finished at least one episode
    finally:
        dummy.close()
        grouped.close()


def test_attributes_and_methods_reach_the_envs_they_name() -> None:
    venv = GroupedVecEnv(_fns(4), groups=2)
    try:
        before = venv.get_attr("guidance_beta")
        assert before[0] != 0.25
        venv.env_method("set_guidance_beta", 0.25, indices=[1, 2])  # across the two workers
        assert venv.get_attr("guidance_beta") == [before[0], 0.25, 0.25, before[3]]
        venv.set_attr("tag", "x", indices=3)
        assert venv.get_attr("tag", [3]) == ["x"]
        assert venv.env_is_wrapped(Monitor) == [True] * 4
        with pytest.raises(EnvWorkerError, match="no_such_method"):
            venv.env_method("no_such_method")
        venv.reset()  # a worker that raised keeps serving
    finally:
        venv.close()
    venv.close()  # closing twice is harmless


def _broken() -> gym.Env:
    raise OSError("no such scenario file")


def test_a_worker_that_cannot_build_its_env_is_a_clear_error() -> None:
    with pytest.raises(EnvWorkerError, match="no such scenario file"):
        GroupedVecEnv([_broken, _broken], groups=2)


def test_the_train_config_selects_it() -> None:
    cfg = load_config(None, ["n_envs=3", 'vec_env="grouped"', "env_processes=2", "reward_scale=1.0"])
    venv = make_vec_env(cfg)
    try:
        assert isinstance(venv, GroupedVecEnv) and [len(b) for b in venv.blocks] == [2, 1]
    finally:
        venv.close()


def test_training_on_grouped_workers_learns_what_dummy_learns(tmp_path) -> None:
    """One update of uav-train with the envs in two workers gives the weights the in-process
    envs give: the same episodes, the same samples, the same gradient steps."""
    from safetensors.numpy import load_file

    from policies.commands.uav_train import main

    def run(vec_env: str) -> dict[str, np.ndarray]:
        out = tmp_path / vec_env
        sets = ["total_timesteps=512", "n_envs=4", "rollout_steps=512", "batch_size=128", "n_epochs=1",
                "seed=3", "max_episode_steps=60", "torch_threads=1", f'vec_env="{vec_env}"',
                'curriculum.stage1_scenario="empty"', "curriculum.stage2_scenarios=[]",
                "curriculum.stage_ends=[1.0]", 'evaluation.scenarios=["empty"]', "evaluation.instances=[0]",
                "evaluation.episode_seeds=[0]", "evaluation.max_steps=20", "evaluation.every_updates=100",
                f"export_path=\"{out / 'actor.safetensors'}\""]
        assert main(["--out", str(out / "run"), "--no-progress", "--log-level", "WARNING"]
                    + [a for s in sets for a in ("--set", s)]) == 0
        return load_file(out / "actor.safetensors")

    dummy, grouped = run("dummy"), run("grouped")
    assert dummy.keys() == grouped.keys()
    for k in dummy:
        np.testing.assert_array_equal(dummy[k], grouped[k], err_msg=k)
