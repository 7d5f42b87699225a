"""tools/revalidate.py: a run's kept actors flown on a larger validation set."""

from __future__ import annotations

import json
from pathlib import Path

import pytest
import torch

from policies.net.model import actor_from_policy, build_policy, variant_spec
from policies.training.config import load_config
from policies.training.export import export_actor

from .tool_module import load_tool


def _run(tmp_path: Path) -> Path:
    cfg = load_config(None, ["evaluation.keep_actors=true"])
    tmp_path.mkdir(parents=True, exist_ok=True)
    (tmp_path / "config.json").write_text(cfg.model_dump_json())
    spec = variant_spec("proposed")
    for steps in (19200, 38400):
        torch.manual_seed(steps)
        export_actor(actor_from_policy(build_policy(spec), spec),
                     tmp_path / "actors" / f"actor_{steps:09d}.safetensors", training_steps=steps)
    export_actor(actor_from_policy(build_policy(spec), spec), tmp_path / "best.safetensors", training_steps=38400)
    (tmp_path / "evaluations.json").write_text(json.dumps([
        {"steps": 19200, "success_rate": 0.25}, {"steps": 38400, "success_rate": 0.5}]))
    return tmp_path


def test_every_kept_actor_is_flown_on_the_named_episodes(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    run = _run(tmp_path)
    out = tmp_path / "rows.json"
    assert load_tool("revalidate").main([str(run), "--scenarios", "empty", "--instances", "0", "--seeds", "0-1",
                                         "--from-steps", "20000", "--workers", "1", "--json", str(out)]) == 0
    lines = capsys.readouterr().out.splitlines()
    assert len(lines) == 3 and "(24 episodes)" in lines[0] and "2 validation episodes" in lines[0]
    assert lines[2].startswith("| 38,400 (the run's best) **(best here)** | 50.0 | ")
    rows = json.loads(out.read_text())
    assert rows["episodes"] == 2 and [r["steps"] for r in rows["rows"]] == [38400]
    assert rows["rows"][0]["n_episodes"] == 2


def test_ranges_and_missing_runs_are_clear_errors(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    tool = load_tool("revalidate")
    assert tool.int_range("0-2,5") == [0, 1, 2, 5]
    with pytest.raises(SystemExit):
        tool.main([str(tmp_path), "--seeds", "3-1"])
    assert "--seeds" in capsys.readouterr().err
    assert tool.main([str(tmp_path)]) == 2
    assert "config.json" in capsys.readouterr().err
    run = _run(tmp_path / "r")
    assert tool.main([str(run), "--from-steps", "99999999"]) == 2
    assert "no kept actors" in capsys.readouterr().err


def test_a_run_with_the_extended_shield_is_revalidated_with_it(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    """The kept actors fly the shield their run's validation flew, extensions included."""
    run = _run(tmp_path)
    cfg = load_config(None, ["evaluation.keep_actors=true", "shield_closing_horizon_s=0.25", "shield_repulsion=1"])
    (run / "config.json").write_text(cfg.model_dump_json())
    tool = load_tool("revalidate")
    seen: list[dict] = []
    real = tool.evaluate

    def spy(actor, episodes, **opts):  # the real evaluate, recording its options
        seen.append(opts)
        return real(actor, episodes, **opts)

    monkeypatch.setattr(tool, "evaluate", spy)
    assert tool.main([str(run), "--scenarios", "empty", "--instances", "0", "--seeds", "0",
                      "--from-steps", "20000", "--workers", "1"]) == 0
    assert seen and seen[0]["shield_kwargs"] == {"shield_closing_horizon_s": 0.25, "shield_repulsion": 1.0}
