"""The shield's extensions (docs/design.md §7) reach every place a shield flies: the env, the
training and validation envs, uav-eval in-process and over MAVLink (as companion flags), and the
companion's own decision core."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from companion.core.spec import SHIELD
from policies.commands import uav_eval
from policies.evaluation import runs
from policies.training.config import TrainConfig
from policies.training.train import env_kwargs
from simulator.world.env import UAVNavEnv


def test_the_env_builds_its_shield_from_its_config() -> None:
    env = UAVNavEnv(scenario="d", split="test", shield_closing_horizon_s=0.5, shield_repulsion=0.25,
                    decision_hz=30)
    p = env.core.shield.params
    assert (p.closing_horizon_s, p.repulsion, p.decision_period_s) == (0.5, 0.25, 1.0 / 30.0)
    assert (p.base_distance_m, p.speed_gain_s, p.projection_gain) == (
        SHIELD.base_distance_m, SHIELD.speed_gain_s, SHIELD.projection_gain)
    assert UAVNavEnv(scenario="d", split="test").core.shield.params == SHIELD
    env.close()


def test_the_env_refuses_extensions_without_a_shield() -> None:
    with pytest.raises(ValueError, match="shield_repulsion"):
        UAVNavEnv(scenario="d", shield=False, shield_repulsion=0.5)


def test_training_envs_get_the_extensions_only_when_they_are_on() -> None:
    assert not {"shield_closing_horizon_s", "shield_repulsion"} & set(env_kwargs(TrainConfig()))
    cfg = TrainConfig(shield_closing_horizon_s=0.5)
    assert cfg.shield_kwargs() == {"shield_closing_horizon_s": 0.5}
    assert env_kwargs(cfg)["shield_closing_horizon_s"] == 0.5


def _flown(tmp_path: Path, name: str, *flags: str) -> tuple[dict, list[str]]:
    out = tmp_path / name
    rc = uav_eval.main(["--methods", "goal-shield", "--scenarios", "d", "--instances", "1", "--episodes", "2",
                        "--workers", "1", "--no-progress", "--out", str(out), *flags])
    assert rc == 0
    return json.loads((out / "summary.json").read_text()), (out / "episodes.csv").read_text().splitlines()


def test_uav_eval_flies_the_extended_shield_in_process_and_records_it(tmp_path: Path) -> None:
    plain, plain_rows = _flown(tmp_path, "plain")
    ext, ext_rows = _flown(tmp_path, "ext", "--shield-closing-horizon", "0.5", "--shield-repulsion", "0.5")
    assert all(r["shield_closing_horizon_s"] == 0.5 and r["shield_repulsion"] == 0.5 for r in ext["summary"])
    assert all(r["shield_closing_horizon_s"] == 0.0 for r in plain["summary"])
    # the same two episodes, flown by the same rule: the shield's corrections differ
    assert plain_rows[1:] != ext_rows[1:]


def test_over_mavlink_the_extensions_become_companion_flags(monkeypatch: pytest.MonkeyPatch) -> None:
    seen: dict[str, list[str]] = {}

    from types import SimpleNamespace

    def fake_fly(*args, extra_companion=None, extra_sim=None, **kwargs):
        seen["companion"] = list(extra_companion or [])
        return SimpleNamespace(sim={"outcome": "goal", "path_length_m": 1.0, "decisions": 3})

    import simulator.flight

    monkeypatch.setattr(simulator.flight, "fly", fake_fly)
    runs._mavlink_chunk("goal-shield", "d", 0, [0], None, {"shield_closing_horizon_s": 0.5})
    assert seen["companion"][-4:] == ["--shield-closing-horizon", "0.5", "--shield-repulsion", "0.0"]
    runs._mavlink_chunk("goal-shield", "d", 0, [0], None, {})  # the paper's shield, said so
    assert seen["companion"][-4:] == ["--shield-closing-horizon", "0.0", "--shield-repulsion", "0.0"]


def test_a_shield_other_than_the_trained_one_is_named() -> None:
    from policies.runtime.runner import shield_mismatch, trained_shield

    run_meta = {"config": {"shield_closing_horizon_s": 0.5, "shield_repulsion": 0.0}}
    shipped_meta = {"training": {"ppo_config": {"shield_closing_horizon_s": 0.5}}}
    assert trained_shield(run_meta) == trained_shield(shipped_meta) == {"shield_closing_horizon_s": 0.5}
    assert trained_shield({}) == trained_shield({"config": {"shield_repulsion": True}}) == {}
    assert shield_mismatch(run_meta, {"shield_closing_horizon_s": 0.5, "shield_repulsion": 0.0}) is None
    why = shield_mismatch(run_meta, {"shield_closing_horizon_s": 0.0})
    assert why == ("the actor was trained with shield_closing_horizon_s = 0.5 and flies with the paper's shield")
    assert shield_mismatch({}, {}) is None


def test_uav_eval_warns_when_a_network_flies_a_shield_it_was_not_trained_with(
        tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    rc = uav_eval.main(["--methods", "proposed", "--scenarios", "a", "--instances", "1", "--episodes", "1",
                        "--workers", "1", "--no-progress", "--out", str(tmp_path / "o"),
                        "--shield-closing-horizon", "0.25"])
    assert rc == 0
    err = capsys.readouterr().err
    assert ("--methods proposed: the actor was trained with the paper's shield and flies with "
            "shield_closing_horizon_s = 0.25") in err


def _trained_with_extensions(tmp_path: Path) -> Path:
    """The shipped actor with its metadata saying its run trained with τ = 0.25 s, r = 1."""
    import shutil

    from policies.runtime.runner import WEIGHTS_DIR

    w = tmp_path / "extended.safetensors"
    shutil.copy(WEIGHTS_DIR / "proposed.safetensors", w)
    meta = json.loads((WEIGHTS_DIR / "proposed.json").read_text())
    meta["config"] = {"shield_closing_horizon_s": 0.25, "shield_repulsion": 1.0}
    meta.pop("training", None)
    (tmp_path / "extended.json").write_text(json.dumps(meta))
    return w


def test_a_network_flies_the_shield_it_was_trained_with_unless_told(
        tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    w = _trained_with_extensions(tmp_path)
    base = ["--methods", "proposed,goal-shield", "--weights", str(w), "--scenarios", "d", "--instances", "1",
            "--episodes", "1", "--workers", "1", "--no-progress"]
    assert uav_eval.main([*base, "--out", str(tmp_path / "own")]) == 0
    assert "warning" not in capsys.readouterr().err
    rows = {r["method"]: r for r in json.loads((tmp_path / "own" / "summary.json").read_text())["summary"]}
    assert (rows["proposed"]["shield_closing_horizon_s"], rows["proposed"]["shield_repulsion"]) == (0.25, 1.0)
    assert (rows["goal-shield"]["shield_closing_horizon_s"], rows["goal-shield"]["shield_repulsion"]) == (0.0, 0.0)
    assert uav_eval.main([*base, "--shield-closing-horizon", "0", "--out", str(tmp_path / "paper")]) == 0
    assert "trained with shield_closing_horizon_s = 0.25, shield_repulsion = 1 and flies with the paper's" in \
        capsys.readouterr().err
    rows = {r["method"]: r for r in json.loads((tmp_path / "paper" / "summary.json").read_text())["summary"]}
    assert (rows["proposed"]["shield_closing_horizon_s"], rows["proposed"]["shield_repulsion"]) == (0.0, 0.0)


def test_the_figures_and_uav_episode_fly_a_network_with_its_trained_shield(
        tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    import simulator.world.env as env_mod
    from policies.commands import uav_episode
    from policies.evaluation.plots import fly_traced

    seen: list[dict] = []
    real = env_mod.UAVNavEnv

    def spy(*args, **kwargs):
        seen.append(kwargs)
        return real(*args, **kwargs)

    monkeypatch.setattr(env_mod, "UAVNavEnv", spy)
    monkeypatch.setattr(uav_episode, "UAVNavEnv", spy)
    w = str(_trained_with_extensions(tmp_path))
    fly_traced("proposed", "a", 0, 0, weights=w)
    assert uav_episode.main(["--policy", "proposed", "--weights", w, "--scenario", "a", "--episode-seed", "0"]) == 0
    assert len(seen) == 2
    assert all((k["shield_closing_horizon_s"], k["shield_repulsion"]) == (0.25, 1.0) for k in seen)
