"""``uav-plot``: every figure is written from real episodes and logs; bad input is refused."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from companion.core.errors import CompanionError
from policies.commands.uav_plot import main
from policies.evaluation.plots import fly_traced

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


def test_a_trace_is_named_by_the_method_flown_not_by_its_network() -> None:
    # proposed-scratch and proposed-response are proposed networks: the figure's legend must tell them apart
    assert fly_traced("proposed-scratch", "empty", 0, 0).method == "proposed-scratch"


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


def test_trajectories_shade_the_episodes_detour(tmp_path: Path) -> None:
    from policies.evaluation.plots import detour_grid

    tr = fly_traced("goal-shield", "b", 1, 3)
    field = detour_grid(tr)
    assert field.detour_m(tr.goal_enu_m[:2]) == pytest.approx(0.0, abs=1e-9)
    assert field.detour_m(tr.start_enu_m[:2]) > 0.5  # b's instance 1: the way round its cluster
    assert main(["trajectories", "--scenario", "b", "--instance", "1", "--seed", "3", "--methods", "goal-shield",
                 "--detour", "--out", str(tmp_path / "d.png")]) == 0
    assert _is_png(tmp_path / "d.png")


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

    from policies.commands.uav_eval import main as eval_main

    assert eval_main(["--methods", "goal-shield", "--scenarios", "empty", "--instances", "1", "--episodes", "1",
                      "--workers", "1", "--no-progress", "--figures", str(tmp_path)], out=io.StringIO()) == 0
    assert _is_png(tmp_path / "success.png") and _is_png(tmp_path / "trajectories-empty.png")


def _robust_run(path: Path, noise: float = 0.0, dropout: float = 0.0, delay: float = 0.0,
                invalid: float = 0.0) -> Path:
    cond = {"lidar_noise_m": noise, "lidar_dropout": dropout, "lidar_invalid": invalid, "control_delay_ms": delay}
    rows = [{"method": m, "transport": "inprocess", "scenario": s, "instances": 3, "episodes": 25,
             "success_rate": base - noise - dropout / 4 - invalid / 2 - delay / 1000 + (0.02 if s == "a" else 0.0),
             "success_std": 0.01, **cond}
            for m, base in (("proposed", 0.9), ("rrt-dwa", 0.8)) for s in "ad"]
    path.write_text(json.dumps({"summary": rows, "condition": cond}))
    return path


def test_robustness_figure_has_a_panel_per_perturbation_and_a_table(
        tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    from policies.evaluation.plots import robustness_points

    runs = [_robust_run(tmp_path / "clean.json"), _robust_run(tmp_path / "n.json", noise=0.1),
            _robust_run(tmp_path / "x.json", dropout=0.4), _robust_run(tmp_path / "d.json", delay=100.0),
            _robust_run(tmp_path / "i.json", invalid=0.2)]
    args = [a for r in runs for a in ("--summary", str(r))]
    assert main(["robustness", *args, "--out", str(tmp_path / "r.png"), "--table", str(tmp_path / "r.md")]) == 0
    assert _is_png(tmp_path / "r.png")
    table = (tmp_path / "r.md").read_text()
    assert capsys.readouterr().out.startswith(table)
    lines = table.splitlines()
    assert lines[0] == "| condition | proposed | rrt-dwa |"
    # clean first, then one row per level in axis order; success averaged over a and d (base + 0.01)
    assert lines[2] == "| clean | 91.0 ± 1.0 | 81.0 ± 1.0 |"
    assert lines[3].startswith("| range noise σ = 0.1 m | 81.0 ± 1.0 |")
    assert lines[4].startswith("| 40% of returns lost | 81.0 ± 1.0 |")
    assert lines[5].startswith("| 20% of rays flagged invalid | 81.0 ± 1.0 |")
    assert lines[6].startswith("| 100 ms control delay | 81.0 ± 1.0 |")
    pts = robustness_points([json.loads(r.read_text())["summary"] for r in runs])
    assert {p.episodes for p in pts} == {150}  # 2 scenarios x 3 instances x 25
    # one axis only: the old single-panel form still works
    assert main(["robustness", *args[:4], "--axis", "lidar_noise_m", "--out", str(tmp_path / "n.png")]) == 0


def test_robustness_refuses_a_run_with_two_perturbations(tmp_path: Path,
                                                         capsys: pytest.CaptureFixture[str]) -> None:
    both = _robust_run(tmp_path / "both.json", noise=0.05, delay=50.0)
    assert main(["robustness", "--summary", str(both), "--out", str(tmp_path / "r.png")]) == 2
    assert "lidar_noise_m and control_delay_ms at once" in capsys.readouterr().err
    # as the message says, one --axis takes it (the table names both perturbations)
    assert main(["robustness", "--summary", str(both), "--axis", "lidar_noise_m", "--out", str(tmp_path / "r.png")]) == 0
    assert "| range noise σ = 0.05 m, 50 ms control delay | " in capsys.readouterr().out


def test_several_training_runs_share_one_legend_that_covers_no_panel(tmp_path: Path) -> None:
    """Fig. 5 compares runs: a colour per run, a line style per outcome, one legend below the panels."""
    from policies.evaluation.plots import training_figure

    logs = []
    for n, name in enumerate(("full", "no-guidance", "no-curriculum")):
        run = tmp_path / name / "logs"
        run.mkdir(parents=True)
        rows = [f"{19200 * k},{0.1 * k + 0.05 * n},{0.02 * k},0.0,{0.9 - 0.1 * k},{k / 2},{30 - k}"
                for k in range(1, 8)]
        (run / "progress.csv").write_text(
            "time/total_timesteps,episodes/success_rate,episodes/collision_rate,episodes/altitude_exit_rate,"
            "episodes/timeout_rate,eval/success_rate,episodes/shield_activations\n" + "\n".join(rows) + "\n")
        logs.append(run / "progress.csv")
    fig = training_figure(logs)
    try:
        assert all(ax.get_legend() is None for ax in fig.axes)
        (legend,) = fig.legends
        assert [t.get_text() for t in legend.get_texts()] == [
            "full", "no-guidance", "no-curriculum", "success_rate", "collision_rate", "altitude_exit_rate",
            "timeout_rate"]
        outcomes = fig.axes[0].lines
        assert [ln.get_color() for ln in outcomes[::4]] == ["C0", "C1", "C2"]  # a colour per run
        assert [ln.get_linestyle() for ln in outcomes[:4]] == ["-", "--", ":", "-."]  # a style per outcome
        fig.canvas.draw()
        box = legend.get_window_extent()
        assert not any(box.overlaps(ax.get_window_extent()) for ax in fig.axes)
    finally:
        import matplotlib.pyplot as plt

        plt.close(fig)
    assert main(["training", *[a for p in logs for a in ("--logs", str(p))], "--out", str(tmp_path / "f5.png")]) == 0
    assert _is_png(tmp_path / "f5.png")


def test_training_draws_the_panels_named_and_refuses_others(tmp_path: Path,
                                                            capsys: pytest.CaptureFixture[str]) -> None:
    """Fig. 5 is two panels (outcomes, validation); an unknown --panel exits 2 naming it."""
    from policies.evaluation.plots import training_figure

    csv = tmp_path / "run" / "logs" / "progress.csv"
    csv.parent.mkdir(parents=True)
    csv.write_text("time/total_timesteps,episodes/success_rate,eval/success_rate,rollout/ep_rew_mean\n"
                   "19200,0.1,,-5\n38400,0.2,0.25,-3\n57600,0.4,,-1\n")
    fig = training_figure([csv], panels=["outcomes", "validation"])
    try:
        shown = [ax for ax in fig.axes if ax.get_visible()]
        assert [ax.get_title() for ax in shown] == ["episode outcomes (rolling)", "validation (deterministic)"]
        assert [ln.get_label() for ax in shown for ln in ax.lines] == ["run: success_rate", "run: success_rate"]
        assert all(ax.get_xlabel() == "env steps" for ax in shown)
    finally:
        import matplotlib.pyplot as plt

        plt.close(fig)
    assert main(["training", "--logs", str(csv), "--panel", "return", "--out", str(tmp_path / "r.png")]) == 0
    assert _is_png(tmp_path / "r.png")
    assert main(["training", "--logs", str(csv), "--panel", "succes", "--out", str(tmp_path / "x.png")]) == 2
    err = capsys.readouterr().err
    assert "--panel succes" in err and "outcomes" in err and not (tmp_path / "x.png").exists()


def test_validation_points_sit_at_the_step_they_were_made(tmp_path: Path) -> None:
    """SB3 writes a validation into the next rollout's progress.csv row; the panel puts it back at
    its own step: from the run's evaluations.json where there is one, else one row earlier."""
    from policies.evaluation.plots import training_figure

    run = tmp_path / "run"
    (run / "logs").mkdir(parents=True)
    csv = run / "logs" / "progress.csv"
    csv.write_text("time/total_timesteps,episodes/success_rate,eval/success_rate\n"
                   "19200,0.1,\n38400,0.2,\n57600,0.4,0.25\n76800,0.5,\n")

    def validation_xy() -> list[tuple[float, float]]:
        fig = training_figure([csv], panels=["validation"])
        try:
            (line,) = fig.axes[0].lines
            return list(zip(line.get_xdata().tolist(), line.get_ydata().tolist(), strict=True))
        finally:
            import matplotlib.pyplot as plt

            plt.close(fig)

    assert validation_xy() == [(38400.0, 0.25)]  # no evaluations.json: the row before
    (run / "evaluations.json").write_text(json.dumps([
        {"steps": 0, "success_rate": 0.125, "per_scenario_success": {"a": 0.5}},
        {"steps": 38400, "success_rate": 0.25}]))
    assert validation_xy() == [(0.0, 0.125), (38400.0, 0.25)]  # the warm start's too
    kept = tmp_path / "scratch-progress.csv"  # a run's files kept side by side, as in docs/training/
    kept.write_text(csv.read_text())
    (tmp_path / "scratch-evaluations.json").write_text(json.dumps([{"steps": 38400, "success_rate": 0.5}]))
    fig = training_figure([kept], panels=["validation"])
    try:
        assert fig.axes[0].lines[0].get_xdata().tolist() == [38400.0]
    finally:
        import matplotlib.pyplot as plt

        plt.close(fig)
    resumed = tmp_path / "resumed-progress.csv"  # continued from 38,400 steps: its log starts one update on
    resumed.write_text("time/total_timesteps,episodes/success_rate\n57600,0.5\n76800,0.6\n")
    (tmp_path / "resumed-evaluations.json").write_text(json.dumps([
        {"steps": 19200, "success_rate": 0.1}, {"steps": 38400, "success_rate": 0.25},
        {"steps": 76800, "success_rate": 0.75}]))
    fig = training_figure([resumed], panels=["validation"])
    try:  # the history it resumed is left out; the resume point stays, where the curve starts
        assert fig.axes[0].lines[0].get_xdata().tolist() == [38400.0, 76800.0]
    finally:
        import matplotlib.pyplot as plt

        plt.close(fig)
    (tmp_path / "scratch-evaluations.json").write_text("[{\"success_rate\": 0.5}]")
    with pytest.raises(CompanionError, match="not a run's validations"):
        training_figure([kept], panels=["validation"])
