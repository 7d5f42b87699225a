"""tools/vertical_drift.py: what a policy does with its vertical action."""

from __future__ import annotations

from pathlib import Path

import pytest

from .tool_module import ROOT, load_tool


def _tool():
    return load_tool("vertical_drift")


def test_a_missing_weights_file_is_exit_2_naming_it(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    assert _tool().main([str(tmp_path / "nope.safetensors")]) == 2
    assert "weights: no such file" in capsys.readouterr().err


def test_bad_noise_is_exit_2_naming_the_flag(capsys: pytest.CaptureFixture[str]) -> None:
    weights = str(ROOT / "policies" / "weights" / "proposed.safetensors")
    for bad in ("nan", "-0.1", "inf"):
        assert _tool().main([weights, "--noise", bad]) == 2
        assert "--noise" in capsys.readouterr().err


def test_the_shipped_policy_holds_its_altitude_under_action_noise() -> None:
    r = _tool().drift(ROOT / "policies" / "weights" / "proposed.safetensors", [("a", 0, 0)], noise=0.3)
    assert r["episodes"] == 1 and r["goal"] == 1.0
    assert r["left_above"] == r["left_below"] == 0.0
    assert 1.8 < r["height_end_mean"] < 2.2 and 0.0 <= r["hover_escaped"] <= 1.0
    assert r["flown_a_z"] != r["mean_a_z"]  # the noise is on what is flown, not on what the policy says
    assert 0.0 <= r["shielded"] <= 1.0 and r["toward_first_100"] > 0.5  # it sets off at the goal


def test_main_flies_with_the_noise_it_was_given(monkeypatch: pytest.MonkeyPatch,
                                                capsys: pytest.CaptureFixture[str]) -> None:
    tool = _tool()
    seen: list[float] = []
    row = {"episodes": 24, "goal": 0.5, "collision": 0.25, "left_above": 0.0, "left_below": 0.125,
           "mean_a_z": -0.1, "height_end_mean": 1.8, "hover_escaped": 0.01, "flown_a_z": -0.06,
           "shielded": 0.3, "toward_first_100": 0.9, "toward": 0.5}

    def fake(weights, episodes, noise=0.0):
        seen.append(noise)
        return row

    monkeypatch.setattr(tool, "drift", fake)
    weights = str(ROOT / "policies" / "weights" / "proposed.safetensors")
    assert tool.main([weights, "--noise", "0.5"]) == 0
    assert tool.main([weights]) == 0
    out = capsys.readouterr().out
    assert seen == [0.5, 0.0]
    assert "noise sigma 0.5 on every action" in out and "| -0.060 | 30.0 | +0.90 / +0.50 |" in out
