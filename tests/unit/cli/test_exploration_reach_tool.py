"""tools/exploration_reach.py: how far exploration alone moves the vehicle."""

from __future__ import annotations

from pathlib import Path

import pytest

from .tool_module import ROOT, load_tool


def _tool():
    return load_tool("exploration_reach")


@pytest.mark.parametrize(("argv", "flag"), [(["--hold", "1", "--sigma", "nan"], "--sigma"),
                                            (["--hold", "1", "--episodes", "0"], "--episodes"),
                                            ([], "--hold or --config")])
def test_bad_values_are_exit_2_naming_the_flag(argv: list[str], flag: str,
                                               capsys: pytest.CaptureFixture[str]) -> None:
    assert _tool().main(argv) == 2
    assert flag in capsys.readouterr().err


@pytest.mark.parametrize("hold", ["0", "x", "1,-5"])
def test_a_bad_hold_is_argparse_exit_2_naming_it(hold: str, capsys: pytest.CaptureFixture[str]) -> None:
    with pytest.raises(SystemExit) as exc:
        _tool().main(["--hold", hold])
    assert exc.value.code == 2 and "--hold" in capsys.readouterr().err


def test_a_missing_config_is_exit_2_naming_it(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    assert _tool().main(["--config", str(tmp_path / "nope.toml")]) == 2
    assert "--config: no such file" in capsys.readouterr().err


def test_held_noise_reaches_farther_than_noise_drawn_every_decision() -> None:
    tool = _tool()
    white = tool.held_noise(1, 1.0, episodes=3, decisions=60)
    held = tool.held_noise(30, 1.0, episodes=3, decisions=60)
    assert 0.0 < white["median_m"] < held["median_m"]


def test_a_fresh_sde_model_explores_at_about_sigma_one() -> None:
    r = _tool().fresh_model(ROOT / "policies" / "configs" / "scratch-sde.toml", episodes=2, decisions=40)
    assert 0.7 < r["sigma"] < 1.4 and r["median_m"] > 0.0
