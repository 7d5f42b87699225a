"""A short ``uav-train`` run on the empty arena beats the untrained policy; resume continues."""

from __future__ import annotations

import json
from pathlib import Path

import pytest
import torch

from policies.commands.uav_train import main
from policies.net.model import actor_from_policy, build_policy, variant_spec
from policies.runtime.runner import PolicyRunner
from policies.training.validation import evaluate

EPISODES = [("empty", 0, 0), ("empty", 0, 1), ("empty", 0, 2)]
MAX_STEPS = 100


def _args(out: Path, total: int) -> list[str]:
    sets = [
        f"total_timesteps={total}", "n_envs=4", "rollout_steps=1024", "batch_size=128",
        "n_epochs=4", "learning_rate=0.001", "seed=0", f"max_episode_steps={MAX_STEPS}",
        "torch_threads=1", "keep_checkpoints=10",
        'curriculum.stage1_scenario="empty"', "curriculum.stage2_scenarios=[]",
        "curriculum.stage_ends=[1.0]", "curriculum.beta_start=1.0",
        'evaluation.scenarios=["empty"]', "evaluation.instances=[0]",
        "evaluation.episode_seeds=[0]", f"evaluation.max_steps={MAX_STEPS}",
        "evaluation.every_updates=100", "evaluation.keep_actors=true", f"export_path=\"{out / 'w' / 'proposed.safetensors'}\"",
    ]
    return ["--out", str(out / "run"), "--no-progress", "--log-level", "WARNING"] + [
        a for s in sets for a in ("--set", s)]


@pytest.mark.slow
def test_short_training_improves_on_the_untrained_policy(tmp_path: Path) -> None:
    assert main(_args(tmp_path, 4096)) == 0
    runner = PolicyRunner.load(tmp_path / "w" / "proposed.safetensors", expected_variant="proposed")
    assert runner.metadata["training_steps"] == 4096
    trained = evaluate(runner.actor, EPISODES, max_steps=MAX_STEPS)

    torch.manual_seed(0)
    spec = variant_spec("proposed")
    untrained = evaluate(actor_from_policy(build_policy(spec), spec), EPISODES, max_steps=MAX_STEPS)
    assert trained.mean_return > untrained.mean_return + 20.0

    # the run directory holds what resuming needs, and a resume continues from its step count
    run = tmp_path / "run"
    assert json.loads((run / "config.json").read_text())["total_timesteps"] == 4096
    ckpt = run / "checkpoints" / "ckpt_000002048.zip"
    assert ckpt.is_file() and (run / "checkpoints" / "ckpt_000002048.state.json").is_file()
    assert (run / "logs").is_dir() and any((run / "logs").glob("events.out.tfevents.*"))
    kept = PolicyRunner.load(run / "actors" / "actor_000004096.safetensors", expected_variant="proposed")
    assert kept.metadata["training_steps"] == 4096
    assert main(["--resume", str(ckpt), "--no-progress", "--log-level", "WARNING",
                 "--set", "total_timesteps=3072"]) == 0
    assert (run / "checkpoints" / "ckpt_000003072.zip").is_file()


def test_validation_can_fly_the_randomised_response_and_repeats() -> None:
    """evaluation.response_spread: the same episodes on a vehicle drawn per episode from its seeds;
    the same draw at every validation, and a different vehicle from the nominal one."""
    from policies.training.config import EvalConfig

    assert EvalConfig().response_spread == 0.0  # the best actor is the best on the nominal vehicle
    torch.manual_seed(0)
    spec = variant_spec("proposed")
    actor = actor_from_policy(build_policy(spec), spec)
    episodes = [("a", 0, 0)]
    nominal = evaluate(actor, episodes, max_steps=40)
    drawn = [evaluate(actor, episodes, max_steps=40, response_spread=1.0) for _ in range(2)]
    assert drawn[0].as_dict() == drawn[1].as_dict()
    assert drawn[0].as_dict()["mean_return"] != nominal.as_dict()["mean_return"]


def test_training_and_validation_count_altitude_band_exits() -> None:
    from policies.training.callbacks import EpisodeStatsCallback
    from policies.training.validation import EpisodeResult, summarise

    def result(outcome: str, kind: str = "") -> EpisodeResult:
        return EpisodeResult("a", 0, 0, outcome, -10.0, 100, 1.0, 0, 0.0, kind)

    s = summarise([result("collision", "altitude"), result("collision", "obstacle"), result("timeout"),
                   result("goal")])
    assert (s.collision_rate, s.altitude_exit_rate) == (0.5, 0.25)
    stats = EpisodeStatsCallback()
    for outcome, kind in [("collision", "altitude"), ("collision", "fence"), ("goal", None), ("timeout", None)]:
        stats.episodes.append({"outcome": outcome, "collision_kind": kind, "steps": 10,
                               "shield_activations": 0, "shield_correction_total": 0.0})
    rates = stats.rates()
    assert (rates["collision_rate"], rates["altitude_exit_rate"]) == (0.5, 0.25)
