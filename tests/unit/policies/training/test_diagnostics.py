"""uav-train --diagnose-gradients: the actor/critic split of the update's gradient."""

from __future__ import annotations

import pytest

from policies.training.config import load_config
from policies.training.diagnostics import gradient_report

TINY = ["rollout_steps=128", "n_envs=2", "batch_size=64", "max_episode_steps=60"]


@pytest.mark.slow
def test_critic_share_scales_with_the_reward_scale() -> None:
    raw = gradient_report(load_config(overrides=[*TINY, "reward_scale=1.0"]), minibatches=2)
    scaled = gradient_report(load_config(overrides=[*TINY, "reward_scale=0.01"]), minibatches=2)
    for r in (raw, scaled):
        m = r["median"]
        assert r["minibatches"] == 2 and m["encoder_actor_grad"] > 0 and m["encoder_critic_grad"] > 0
        assert 0 < m["clip_factor"] <= 1
    # the actor's half does not depend on the reward scale (advantages are normalised) ...
    assert scaled["median"]["encoder_actor_grad"] == pytest.approx(raw["median"]["encoder_actor_grad"], rel=0.5)
    # ... while the critic's gradient, linear in the returns at a fresh critic, shrinks ~100x
    ratio = raw["median"]["encoder_critic_grad"] / scaled["median"]["encoder_critic_grad"]
    assert 20 < ratio < 500
    assert raw["median"]["clip_factor"] <= scaled["median"]["clip_factor"]


@pytest.mark.slow
def test_guidance_alone_carries_stage_one_only_at_low_beta() -> None:
    from policies.training.diagnostics import guided_flight

    cfg = load_config(overrides=["max_episode_steps=1000"])
    (zero, high) = guided_flight(cfg, [0.0, 0.3], episodes=2)
    # k_g * v_max = 0.27 m/s toward the goal: ~7.4 m in 800-960 steps at beta 0, never at 0.3
    assert zero["success_rate"] == 1.0 and max(zero["steps"]) < 1000
    assert high["success_rate"] == 0.0 and high["outcomes"] == ["timeout", "timeout"]


def test_guided_flight_uses_the_configs_initial_spread_and_reports_reward_terms() -> None:
    from policies.training.diagnostics import guided_flight

    wide = guided_flight(load_config(overrides=["max_episode_steps=60"]), [1.0], episodes=1)[0]
    narrow = guided_flight(load_config(overrides=["max_episode_steps=60", "init_log_std=-1"]),
                           [1.0], episodes=1)[0]
    assert wide["sigma"] == 1.0 and narrow["sigma"] == pytest.approx(0.3679, abs=1e-4)
    assert wide["sigma_vertical"] == 1.0 and narrow["sigma_vertical"] == narrow["sigma"]
    assert set(wide["reward_per_step"]) == {"progress", "obstacle", "stability", "shield", "action",
                                            "time", "terminal", "altitude", "vertical_progress"}
    assert wide["reward_per_step"]["altitude"] == 0.0  # not in the paper's reward: off by default
    assert wide["reward_per_step"]["vertical_progress"] == 0.0
    flat = guided_flight(load_config(overrides=["max_episode_steps=60", "init_log_std_vertical=-2"]),
                         [1.0], episodes=1)[0]
    assert flat["sigma"] == 1.0 and flat["sigma_vertical"] == pytest.approx(0.1353, abs=1e-4)
    # the same noise scaled down: smaller action jumps, a smaller smoothness penalty
    assert narrow["reward_per_step"]["action"] > wide["reward_per_step"]["action"]
    vertical = guided_flight(load_config(overrides=["max_episode_steps=60", "vertical_progress_gain=400"]),
                             [1.0], episodes=1)[0]
    assert vertical["reward_per_step"]["vertical_progress"] != 0.0  # the config's reward, not the paper's
    assert vertical["reward_per_step"]["progress"] == wide["reward_per_step"]["progress"]  # the same flight


def test_diagnose_flags_refuse_bad_values(capsys: pytest.CaptureFixture[str]) -> None:
    from policies.commands.uav_train import main

    assert main(["--diagnose-guidance", "0.1,x"]) == 2
    assert "--diagnose-guidance" in capsys.readouterr().err
    assert main(["--diagnose-guidance", "1.5"]) == 2
    assert "--diagnose-guidance" in capsys.readouterr().err
    assert main(["--diagnose-gradients", "0"]) == 2
    assert "--diagnose-gradients" in capsys.readouterr().err


def test_diagnose_gradients_reports_progress_on_stderr_only(capsys: pytest.CaptureFixture[str]) -> None:
    """The rollout takes minutes at the defaults: a progress line says so on stderr, and stdout
    stays the report's alone."""
    gradient_report(load_config(overrides=TINY), minibatches=1)
    captured = capsys.readouterr()
    assert captured.out == ""
    lines = captured.err.splitlines()
    assert lines[0] == "uav-train --diagnose-gradients: collecting one rollout: 0/128 steps (0 %)"
    assert lines[-1].startswith("uav-train --diagnose-gradients: collecting one rollout: 128/128 steps (100 %) - now")
