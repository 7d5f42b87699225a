"""tools/run_table.py: a uav-train run's validations as a table."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from .tool_module import load_tool


def _tool():
    return load_tool("run_table")


def _run(tmp_path: Path, exits: bool) -> Path:
    (tmp_path / "logs").mkdir(parents=True)
    cols = ["time/total_timesteps", "curriculum/stage", "curriculum/beta", "episodes/success_rate",
            "episodes/collision_rate", "episodes/timeout_rate", "rollout/ep_rew_mean"]
    rows = [[19200, 0, 0.3, 0.0, 0.0, 1.0, -240.0], [38400, 1, 0.55, 0.25, 0.05, 0.7, -120.4]]
    (tmp_path / "logs" / "progress.csv").write_text(
        ",".join(cols) + "\n" + "".join(",".join(str(v) for v in r) + "\n" for r in rows))
    evals = [{"steps": 38400, "success_rate": 0.125, "collision_rate": 0.5, "timeout_rate": 0.375}]
    if exits:
        evals[0]["altitude_exit_rate"] = 0.25
    (tmp_path / "evaluations.json").write_text(json.dumps(evals))
    return tmp_path


@pytest.mark.parametrize("exits", [False, True])
def test_each_validation_is_a_row_beside_the_training_episodes_of_its_step(
        tmp_path: Path, exits: bool, capsys: pytest.CaptureFixture[str]) -> None:
    assert _tool().main([str(_run(tmp_path, exits))]) == 0
    lines = capsys.readouterr().out.splitlines()
    assert len(lines) == 3 and lines[0].endswith("left the altitude band % |") == exits
    assert lines[2] == "| 38,400 | 2a | 0.55 | 25 / 5 / 70 | -120 | 12.5 / 50.0 / 37.5 |" + (" 25.0 |" if exits else "")


def test_a_directory_without_a_run_is_exit_2_naming_the_file(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    assert _tool().main([str(tmp_path)]) == 2
    err = capsys.readouterr().err
    assert "run: no such file" in err and "evaluations.json" in err


def test_validations_from_before_a_resume_have_no_training_columns(tmp_path: Path,
                                                                   capsys: pytest.CaptureFixture[str]) -> None:
    run = _run(tmp_path, exits=False)
    evals = json.loads((run / "evaluations.json").read_text())
    (run / "evaluations.json").write_text(json.dumps(  # the resumed run carries the earlier validations
        [{"steps": -19200, "success_rate": 0.75, "collision_rate": 0.0, "timeout_rate": 0.25}, *evals]))
    assert _tool().main([str(run)]) == 0
    lines = capsys.readouterr().out.splitlines()
    assert lines[2] == "| -19,200 | — | — | — | — | 75.0 / 0.0 / 25.0 |"
    assert lines[3] == "| 38,400 | 2a | 0.55 | 25 / 5 / 70 | -120 | 12.5 / 50.0 / 37.5 |"


def test_several_runs_are_compared_at_every_validation_step(tmp_path: Path,
                                                            capsys: pytest.CaptureFixture[str]) -> None:
    first = _run(tmp_path / "full", exits=False)
    other = _run(tmp_path / "no-guidance", exits=False)
    (other / "evaluations.json").write_text(json.dumps(
        [{"steps": 19200, "success_rate": 0.5, "collision_rate": 0.0, "timeout_rate": 0.5},
         {"steps": 38400, "success_rate": 0.625, "collision_rate": 0.0, "timeout_rate": 0.375}]))
    assert _tool().main([str(first), str(other)]) == 0
    lines = capsys.readouterr().out.splitlines()
    assert lines[0] == "| steps | full: training / validation goal % | no-guidance: training / validation goal % |"
    assert lines[2:] == ["| 19,200 |  | 0 / 50.0 |", "| 38,400 | 25 / 12.5 | 25 / 62.5 |"]
    assert _tool().main([str(first), str(tmp_path / "missing")]) == 2
    assert "missing" in capsys.readouterr().err
