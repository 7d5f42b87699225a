"""``uav-plot``: every figure is written from real episodes and logs; bad input is refused."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from policies.plots import fly_traced, main

PNG = b"\x89PNG\r\n\x1a\n"


def _is_png(path: Path) -> bool:
    return path.is_file() and path.read_bytes()[:8] == PNG and path.stat().st_size > 5000


def test_traced_episode_records_path_and_moving_obstacles() -> None:
    tr = fly_traced("goal-shield", "b", 0, 1)
    assert tr.outcome in ("goal", "collision", "timeout")
    assert tr.positions_enu_m.shape[1] == 3
    assert tr.obstacle_centres_m.shape[0] == tr.positions_enu_m.shape[0]
    moved = np.abs(tr.obstacle_centres_m[-1] - tr.obstacle_centres_m[0]).max(axis=1)
    assert np.all(moved[~tr.dynamic] == 0.0) and np.any(moved[tr.dynamic] > 0.0)
    np.testing.assert_allclose(tr.positions_enu_m[0, :2], tr.start_enu_m[:2], atol=0.02)


def test_every_figure_is_written(tmp_path: Path) -> None:
    assert main(["trajectories", "--scenario", "empty", "--methods", "goal-shield,apf",
                 "--out", str(tmp_path / "t.png")]) == 0
    assert main(["lidar", "--method", "goal-shield", "--scenario", "a", "--step", "30",
                 "--out", str(tmp_path / "l.png")]) == 0
    csv = tmp_path / "progress.csv"
    csv.write_text("time/total_timesteps,episodes/success_rate,eval/success_rate,episodes/shield_activations\n"
                   "19200,0.1,,30\n38400,0.2,0.25,25\n57600,0.4,,20\n")
    assert main(["training", "--logs", str(csv), "--out", str(tmp_path / "c.png")]) == 0
    summary = tmp_path / "summary.json"
    summary.write_text(json.dumps({"summary": [
        {"method": m, "transport": "inprocess", "scenario": s, "success_rate": r, "success_std": 0.02}
        for m, r in (("proposed", 0.9), ("apf", 0.5)) for s in "abcd"]}))
    assert main(["bars", "--summary", str(summary), "--out", str(tmp_path / "b.png")]) == 0
    for name in ("t", "l", "c", "b"):
        assert _is_png(tmp_path / f"{name}.png"), name


@pytest.mark.parametrize("content", ["", "{not json"])
def test_unreadable_inputs_exit_2_with_a_message(tmp_path: Path, content: str,
                                                 capsys: pytest.CaptureFixture[str]) -> None:
    bad = tmp_path / "bad"
    bad.write_text(content)
    cmd = ["training", "--logs"] if not content else ["bars", "--summary"]
    assert main([*cmd, str(bad), "--out", str(tmp_path / "x.png")]) == 2
    assert "uav-plot:" in capsys.readouterr().err


def test_uav_eval_figures_writes_bars_and_trajectories(tmp_path: Path) -> None:
    import io

    from policies.eval_cli import main as eval_main

    assert eval_main(["--methods", "goal-shield", "--scenarios", "empty", "--instances", "1", "--episodes", "1",
                      "--workers", "1", "--no-progress", "--figures", str(tmp_path)], out=io.StringIO()) == 0
    assert _is_png(tmp_path / "success.png") and _is_png(tmp_path / "trajectories-empty.png")
