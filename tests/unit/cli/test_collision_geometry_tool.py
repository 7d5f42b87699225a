"""tools/collision_geometry.py: who moved into whom at a collision."""

from __future__ import annotations

from pathlib import Path

import pytest

from .tool_module import ROOT, load_tool

ROWS = ROOT / "docs" / "results" / "2026-12-17-response" / "table3-s1" / "episodes.csv"


def _tool():
    return load_tool("collision_geometry")


def test_a_missing_file_is_exit_2_naming_it(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    assert _tool().main([str(tmp_path / "nope.csv")]) == 2
    assert "nope.csv" in capsys.readouterr().err


def test_bad_flags_are_exit_2_naming_them(capsys: pytest.CaptureFixture[str]) -> None:
    for flag, bad in (("--still", "-1"), ("--shield-closing-horizon", "nan"), ("--response-spread", "2")):
        with pytest.raises(SystemExit) as exc:
            _tool().main([str(ROWS), flag, bad])
        assert exc.value.code == 2 and flag in capsys.readouterr().err


def test_a_cylinder_moving_into_a_vehicle_that_backs_away_is_the_cylinders(
        tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    # two of the shipped policy's scenario-d collisions at response spread 1 (its committed rows):
    # instance 2 seed 61 (the vehicle backing off, the cylinder closing at ~0.23 m/s) and seed 25
    # (both closing)
    lines = ROWS.read_text().splitlines()
    keep = [ln for ln in lines[1:] if ln.split(",")[2:5] in (["d", "2", "61"], ["d", "2", "25"])]
    assert len(keep) == 2
    csv_path = tmp_path / "episodes.csv"
    csv_path.write_text("\n".join([lines[0], *keep]) + "\n")
    assert _tool().main([str(csv_path), "--scenario", "d", "--response-spread", "1"]) == 0
    out = capsys.readouterr().out
    assert "2 of 2 collisions flown again hit a cylinder (0 did not); 2 of them a moving one" in out
    assert "the cylinder alone (vehicle at most 0.1 m/s) in 1" in out
    rows = {ln.split("|")[3].strip(): ln for ln in out.splitlines() if ln.startswith("| d |")}
    vehicle_61, cylinder_61 = (float(x) for x in rows["61"].split("|")[6:8])
    assert vehicle_61 < 0.0 < 0.1 < cylinder_61
