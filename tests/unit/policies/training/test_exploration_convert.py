"""A run trained with the per-decision Gaussian continues with held noise of the same spread:
the resume reshapes the log-std and its Adam moments, and the policy it loads is the same."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
import torch
from sb3_contrib.common.recurrent.type_aliases import RNNStates

from companion.core.errors import ConfigError
from policies.training.config import TrainConfig
from policies.training.train import make_vec_env, train
from policies.training.train_state import load_train_state, read_train_state_meta

from .tiny_config import tiny_cfg

HELD = ('exploration="held"', "sde_sample_freq=8")
SPREAD = "init_log_std=-1.2"


def _cfg(*extra: str) -> TrainConfig:
    return tiny_cfg(SPREAD, *extra)


def test_a_gaussian_run_resumes_with_held_noise_of_its_own_spread(tmp_path: Path) -> None:
    run = tmp_path / "run"
    train(_cfg("total_timesteps=64"), run, progress=False)
    gaussian, _, _ = load_train_state(run / "resume", make_vec_env(_cfg()), cfg=_cfg())
    held, _, cfg = load_train_state(run / "resume", make_vec_env(_cfg(*HELD)), cfg=_cfg(*HELD))
    assert cfg.exploration == "held" and held.use_sde and held.sde_sample_freq == 8
    assert gaussian.policy.log_std.shape == (3,) and held.policy.log_std.shape == (1, 3)
    assert torch.equal(held.policy.log_std[0], gaussian.policy.log_std)  # the trained spread, kept
    opt_g = gaussian.policy.optimizer.state_dict()["state"]
    opt_h = held.policy.optimizer.state_dict()["state"]
    for i, entry in opt_g.items():  # every Adam moment carried over, log-std's reshaped
        for k, v in entry.items():
            assert torch.equal(opt_h[i][k].reshape(v.shape), v), (i, k)
    # the same policy: identical mean actions and, at each decision, the same Gaussian likelihood
    env = make_vec_env(_cfg())
    obs = env.reset()
    starts = np.ones(2, dtype=bool)
    mean_g, _ = gaussian.predict(obs, episode_start=starts, deterministic=True)
    mean_h, _ = held.predict(obs, episode_start=starts, deterministic=True)
    np.testing.assert_array_equal(mean_g, mean_h)
    obs_t, _ = gaussian.policy.obs_to_tensor(obs)
    act = torch.as_tensor(mean_g) + 0.1
    zeros = (torch.zeros(1, 2, 256), torch.zeros(1, 2, 256))
    lstm = RNNStates(zeros, zeros)
    with torch.no_grad():
        _, lp_g, ent_g = gaussian.policy.evaluate_actions(obs_t, act, lstm, torch.ones(2))
        _, lp_h, ent_h = held.policy.evaluate_actions(obs_t, act, lstm, torch.ones(2))
    # (gSDE's distribution adds 1e-6 to the variance, SB3's StateDependentNoiseDistribution.epsilon)
    torch.testing.assert_close(lp_h, lp_g, rtol=0.0, atol=1e-4)
    torch.testing.assert_close(ent_h, ent_g, rtol=0.0, atol=1e-4)
    env.close()
    # and it trains on, saving held noise's shapes from then on
    train(_cfg("total_timesteps=128", *HELD), run, resume=run / "resume", progress=False)
    meta = read_train_state_meta(run / "resume")
    assert meta["num_timesteps"] == 128 and meta["config"]["exploration"] == "held"


def test_only_gaussian_to_held_converts(tmp_path: Path) -> None:
    run = tmp_path / "run"
    train(_cfg("total_timesteps=64", *HELD), run, progress=False)
    for cfg in (_cfg(), _cfg('exploration="sde"', "sde_sample_freq=8")):  # back, or to gSDE's matrix
        with pytest.raises(ConfigError, match=r"train\.exploration: .* requested .* 'held'"):
            load_train_state(run / "resume", make_vec_env(cfg), cfg=cfg)
