"""A ceiling on the exploration spread: std_cap_at's schedule, the config's checks, the
callback clipping the log-std and redrawing held noise at the clipped spread, and a run that
logs the ceiling it flew under."""

from __future__ import annotations

import csv
import math
from pathlib import Path

import pytest
import torch
from stable_baselines3.common.logger import configure

from companion.core.errors import ConfigError
from policies.net.model import build_model, variant_spec
from policies.training.callbacks import StdCapCallback
from policies.training.config import ppo_kwargs, std_cap_at
from policies.training.train import init_log_std, make_vec_env, train
from policies.training.train_state import load_train_state

from .tiny_config import tiny_cfg

HELD = ('exploration="held"', "sde_sample_freq=8")
CAP = ("total_timesteps=192", "std_cap_start=0.5", "std_cap_final=0.25", "std_cap_from=64")


def test_the_ceiling_falls_linearly_from_its_first_step_and_holds_after_the_budget() -> None:
    cfg = tiny_cfg(*CAP)
    assert std_cap_at(cfg, 0) is None and std_cap_at(cfg, 63) is None  # before std_cap_from
    assert std_cap_at(cfg, 64) == pytest.approx(0.5)
    assert std_cap_at(cfg, 128) == pytest.approx(0.375)  # half way from 64 to 192
    assert std_cap_at(cfg, 10_000) == pytest.approx(0.25)
    assert std_cap_at(tiny_cfg("total_timesteps=192", "std_cap_start=0.4"), 100) == pytest.approx(0.4)
    assert std_cap_at(tiny_cfg("total_timesteps=192"), 100) is None


@pytest.mark.parametrize(("extra", "field"), [
    (("std_cap_final=0.3",), "std_cap_final"),  # a final value without a start
    (("std_cap_start=0",), "std_cap_start"),
    (("std_cap_start=nan",), "std_cap_start"),
    (("std_cap_start=0.5", "std_cap_from=-1"), "std_cap_from"),
    (("total_timesteps=192", "std_cap_start=0.5", "std_cap_from=192"), "std_cap_from"),
    (("std_cap_start=0.5", 'exploration="sde"', "sde_sample_freq=8"), "std_cap_start"),
])
def test_a_bad_ceiling_is_refused_naming_its_field(extra: tuple[str, ...], field: str) -> None:
    with pytest.raises(ConfigError, match=field):
        tiny_cfg(*extra)


def test_the_callback_clips_the_log_std_and_redraws_held_noise_at_the_ceiling() -> None:
    cfg = tiny_cfg(*HELD, "init_log_std=2.0", "std_cap_start=0.1")  # sigma 7.4 under a ceiling of 0.1
    torch.manual_seed(0)
    model = build_model(variant_spec(cfg.variant, cfg.exploration), make_vec_env(cfg), seed=0, **ppo_kwargs(cfg))
    init_log_std(model, cfg)
    model.set_logger(configure(None, []))
    model.policy.reset_noise(cfg.n_envs)
    assert model.policy.action_dist.exploration_mat.abs().max() > 1.0  # drawn at sigma 7.4
    cb = StdCapCallback(cfg)
    cb.init_callback(model)
    cb.on_rollout_start()
    assert torch.allclose(model.policy.log_std, torch.full_like(model.policy.log_std, math.log(0.1)))
    # redrawn at sigma 0.1: 6 sigma bounds every one of the few draws
    assert model.policy.action_dist.exploration_mat.abs().max() < 0.6
    # a spread already below the ceiling is left as it is
    with torch.no_grad():
        model.policy.log_std.fill_(math.log(0.05))
    cb.on_rollout_start()
    assert torch.allclose(model.policy.log_std, torch.full_like(model.policy.log_std, math.log(0.05)))


@pytest.mark.parametrize("exploration", [(), HELD], ids=["gaussian", "held"])
def test_a_run_flies_each_rollout_under_the_ceiling_and_logs_it(tmp_path: Path,
                                                               exploration: tuple[str, ...]) -> None:
    cfg = tiny_cfg(*exploration, *CAP, "init_log_std=0.0")
    run = tmp_path / "run"
    train(cfg, run, progress=False)  # three rollouts: at 0 (no ceiling), 64 (0.5) and 128 (0.375)
    with (run / "logs" / "progress.csv").open() as f:
        caps = [(int(float(r["time/total_timesteps"])), r["train/std_cap"]) for r in csv.DictReader(f)]
    assert [c for _, c in caps[:3]] == ["", "0.5", "0.375"]
    model, _, _ = load_train_state(run / "resume", make_vec_env(cfg), cfg=cfg)
    # the last update (4 Adam steps at 1e-3) moved the log-std from the ceiling by at most ~4e-3
    assert model.policy.log_std.max().item() < math.log(0.375) + 0.01
