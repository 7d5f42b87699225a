"""``uav-plot``: the paper's figures from our env, logs and evaluation results (PNG).

    uav-plot lidar --scenario d --instance 0 --seed 3 --step 90 --out docs/figures/lidar.png
    uav-plot trajectories --scenario d --instance 0 --seed 3 \\
        --methods proposed,goal-shield,apf,rrt-dwa --out docs/figures/trajectories-d.png
    uav-plot training --logs runs/proposed/logs/progress.csv --out docs/figures/training.png
    uav-plot bars --summary docs/results/summary.json --out docs/figures/success.png
    uav-plot robustness --summary clean/summary.json --summary noise-0.05/summary.json \
        --summary delay-100/summary.json --out docs/figures/robustness.png

``lidar`` is paper Fig. 1 (the two stacked pooled frames as heatmaps, layers × sectors);
``trajectories`` Fig. 11 (top view of one episode flown by each method, static cylinders
filled, moving ones drawn along their paths, collisions marked with a cross); ``training``
Figs. 5–8 (success, collision and timeout rates, shield activations and correction,
episode length and return against env steps, from the ``progress.csv`` that ``uav-train``
writes beside its TensorBoard files); ``bars`` the success rate per method and scenario
with the std over instances, from ``uav-eval --out``'s ``summary.json``; ``robustness``
success against LiDAR noise, lost returns and control delay (one ``uav-eval`` run per level,
a panel per perturbation) and the same numbers as a markdown table.
Needs matplotlib (``tools/install.sh plot``; ``tools/install.sh test`` has it too).
"""

from __future__ import annotations

import csv
import json
import math
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from companion.core.errors import CompanionError


def _pyplot():
    try:
        import matplotlib

        matplotlib.use("Agg")
        import matplotlib.pyplot as plt
    except ImportError as exc:  # pragma: no cover - depends on the install
        raise CompanionError('needs matplotlib: run tools/install.sh plot (or tools/install.sh test)') from exc
    return plt


@dataclass
class Trace:
    """One flown episode: vehicle path, obstacle centres per step, outcome."""

    method: str
    outcome: str
    positions_enu_m: np.ndarray             # (T+1, 3)
    obstacle_centres_m: np.ndarray          # (T+1, N, 2)
    radii_m: np.ndarray                     # (N,)
    dynamic: np.ndarray                     # (N,) bool
    start_enu_m: np.ndarray
    goal_enu_m: np.ndarray
    observations: list[dict[str, np.ndarray]] = field(default_factory=list)
    fence_half_m: float = 5.0


def fly_traced(method: str, scenario: str, instance: int, seed: int, *, split: str = "test",
               weights: str | None = None, keep_observations: bool = False) -> Trace:
    """Fly one fixed episode in-process with ``method``, recording what the figures need."""
    from policies.evaluation.methods import make_policy
    from policies.evaluation.rollout import run_episode
    from policies.runtime.runner import trained_shield
    from simulator.world.env import UAVNavEnv

    policy = make_policy(method, weights)
    # a network flies the shield it was trained with, as in uav-eval (docs/design.md §7)
    env = UAVNavEnv(scenario=scenario, split=split, frame_stack=policy.frames == 2,
                    **trained_shield(getattr(policy, "metadata", None)))
    pos: list[np.ndarray] = []
    cen: list[np.ndarray] = []
    kept: list[dict[str, np.ndarray]] = []

    def record(obs: dict[str, np.ndarray]) -> None:
        pos.append(env.position_enu_m)
        cen.append(env.world.obstacles.centres_m.copy())
        if keep_observations:
            kept.append(obs)

    try:
        result = run_episode(env, policy, instance, seed, on_step=record)
        ep = env.episode
        return Trace(method, result.outcome, np.array(pos), np.array(cen),
                     ep.obstacles.radii_m.copy(), ep.obstacles.dynamic.copy(),
                     np.asarray(ep.start_enu_m), np.asarray(ep.goal_enu_m), kept,
                     float(env.world.arena.fence_half_m))
    finally:
        env.close()


def plot_lidar(obs: dict[str, np.ndarray], out: Path, title: str = "") -> Path:
    """Paper Fig. 1: L_t and L_{t-1} (layers × sectors, range / max range)."""
    from companion.core.spec import LIDAR

    plt = _pyplot()
    lidar = np.asarray(obs["lidar"])
    fig, axes = plt.subplots(len(lidar), 1, figsize=(9, 1.6 + 1.5 * len(lidar)), squeeze=False,
                             constrained_layout=True)
    names = ["current frame $L_t$", "previous frame $L_{t-1}$"]
    im = None
    for k, ax in enumerate(axes[:, 0]):
        im = ax.imshow(lidar[k], aspect="auto", cmap="viridis_r", vmin=0.0, vmax=1.0,
                       extent=(0.0, 360.0, LIDAR.n_layers - 0.5, -0.5))
        ax.set_yticks(range(LIDAR.n_layers), [f"{p:+.1f}°" for p in LIDAR.layer_pitch_deg])
        ax.set_ylabel("layer pitch")
        ax.set_title(names[k] if k < len(names) else f"frame {k}", fontsize=9)
    axes[-1, 0].set_xlabel("sector azimuth (deg, CCW from forward)")
    fig.colorbar(im, ax=axes[:, 0].tolist(), label="range / 5 m")
    if title:
        fig.suptitle(title, fontsize=10)
    return _save(fig, out)


def detour_grid(trace: Trace):
    """The detour field of ``trace``'s episode (its static cylinders and goal, the env's
    ``detour_progress`` parameters): a :class:`companion.core.geodesic.DetourField`."""
    from companion.core.geodesic import DetourField

    return DetourField.around_static(trace.obstacle_centres_m[0], trace.radii_m, trace.dynamic,
                                     trace.goal_enu_m[:2], trace.fence_half_m)


def plot_trajectories(traces: Sequence[Trace], out: Path, title: str = "", detour: bool = False) -> Path:
    """Paper Fig. 11: top view, one line per method, collisions marked; with ``detour``, the
    episode's detour around its static cylinders shaded under them (:func:`detour_grid`)."""
    plt = _pyplot()
    fig, ax = plt.subplots(figsize=(8.6, 6.4))
    t0 = traces[0]
    if detour:
        field = detour_grid(t0)
        half = field.cell_m / 2.0
        lo, hi = field.origin_m - half, field.origin_m + (field.n - 1) * field.cell_m + half
        im = ax.imshow(field.grid_m.T, origin="lower", extent=(lo, hi, lo, hi), cmap="magma_r",
                       vmin=0.0, vmax=4.0, alpha=0.55, interpolation="bilinear")
        fig.colorbar(im, ax=ax, orientation="horizontal", shrink=0.6, pad=0.1, label="detour to the goal (m), to 4 m")
    for i, r in enumerate(t0.radii_m):
        if t0.dynamic[i]:
            path = t0.obstacle_centres_m[:, i, :]
            ax.plot(path[:, 0], path[:, 1], color="0.6", lw=0.8, ls=":")
            ax.add_patch(plt.Circle(tuple(path[0]), r, fill=False, ec="0.4", ls="--"))
        else:
            ax.add_patch(plt.Circle(tuple(t0.obstacle_centres_m[0, i]), r, color="0.55"))
    for tr in traces:
        (line,) = ax.plot(tr.positions_enu_m[:, 0], tr.positions_enu_m[:, 1], lw=1.6,
                          label=f"{tr.method} ({tr.outcome})")
        if tr.outcome == "collision":
            end = tr.positions_enu_m[-1]
            ax.plot(end[0], end[1], marker="x", ms=11, mew=2.5, color=line.get_color())
    ax.plot(*t0.start_enu_m[:2], marker="o", color="k", ms=7, label="start")
    ax.plot(*t0.goal_enu_m[:2], marker="*", color="gold", mec="k", ms=14, label="goal")
    # what the obstacle marks mean (proxies: the patches themselves carry no legend entry)
    from matplotlib.lines import Line2D
    from matplotlib.patches import Patch

    handles, _ = ax.get_legend_handles_labels()
    handles += [Patch(color="0.55", label="static obstacle"),
                Patch(fill=False, ec="0.4", ls="--", label="moving obstacle, at the start"),
                Line2D([], [], color="0.6", lw=0.8, ls=":", label="moving obstacle's path"),
                Line2D([], [], color="0.3", marker="x", ms=9, mew=2, ls="none", label="collision")]
    ax.set_xlim(-5, 5)
    ax.set_ylim(-5, 5)
    ax.set_aspect("equal")
    ax.set_xlabel("east (m)")
    ax.set_ylabel("north (m)")
    ax.grid(alpha=0.3)
    ax.legend(handles=handles, fontsize=7, loc="upper left", bbox_to_anchor=(1.01, 1.0))
    if title:
        ax.set_title(title, fontsize=10)
    return _save(fig, out)


def read_progress(path: Path) -> dict[str, np.ndarray]:
    """SB3's ``progress.csv`` as columns (blank cells → NaN)."""
    try:
        with open(path, newline="") as f:
            rows = list(csv.DictReader(f))
    except (OSError, UnicodeDecodeError, csv.Error) as exc:
        raise CompanionError(f"cannot read {path}: {exc}") from exc
    if not rows:
        raise CompanionError(f"{path} holds no rows")

    def num(v: str | None) -> float:
        try:
            return float(v) if v not in (None, "") else math.nan
        except ValueError:
            return math.nan

    return {k: np.array([num(r.get(k)) for r in rows]) for k in rows[0]}


#: uav-plot training's panels: name (``--panel``), title, the progress.csv columns drawn
TRAINING_PANELS: tuple[tuple[str, str, tuple[str, ...]], ...] = (
    ("outcomes", "episode outcomes (rolling)", ("episodes/success_rate", "episodes/collision_rate",
                                                "episodes/altitude_exit_rate", "episodes/timeout_rate")),
    ("validation", "validation (deterministic)", ("eval/success_rate", "eval/collision_rate",
                                                  "eval/altitude_exit_rate", "eval/timeout_rate")),
    ("shield-activations", "shield activations per episode", ("episodes/shield_activations",)),
    ("shield-correction", "shield correction per episode (m/s)", ("episodes/shield_correction",)),
    ("length", "episode length (steps)", ("episodes/episode_length",)),
    ("return", "episode return", ("rollout/ep_rew_mean",)),
)


_KEY_STYLES = ("-", "--", ":", "-.")  # a panel's curves, in TRAINING_PANELS' order


def evaluations_beside(log: Path) -> Path | None:
    """The ``evaluations.json`` of the run a ``progress.csv`` belongs to: ``<run>/evaluations.json``
    beside ``<run>/logs/progress.csv``, or ``<name>-evaluations.json`` beside a kept
    ``<name>-progress.csv`` (as in docs/training/)."""
    log = Path(log)
    found = [log.parent.parent / "evaluations.json"] if log.name == "progress.csv" else []
    if log.name.endswith("-progress.csv"):
        found.append(log.with_name(log.name[: -len("progress.csv")] + "evaluations.json"))
    return next((f for f in found if f.is_file()), None)


def validation_columns(log: Path, cols: dict[str, np.ndarray]) -> tuple[np.ndarray, dict[str, np.ndarray]]:
    """x and the ``eval/*`` columns of the validation panel, each validation at the step it was
    made: from the run's evaluations.json where there is one; otherwise progress.csv's columns,
    each value moved back to the row before it (validation runs after an update, and SB3 writes
    its figures into the next rollout's row, one update later). A resumed run's evaluations.json
    carries the validations of the run it resumed; those before its own log's first update (the
    resume point) are left out, so the curve covers the steps this run trained."""
    path = evaluations_beside(log)
    if path is not None:
        try:
            evals = json.loads(path.read_text())
        except (OSError, ValueError) as exc:
            raise CompanionError(f"{path}: {exc}") from exc
        keys = next(p[2] for p in TRAINING_PANELS if p[0] == "validation")
        x = cols.get("time/total_timesteps")
        start = -math.inf
        if x is not None and len(x) and np.isfinite(x[0]):
            start = float(x[0]) - (float(x[1] - x[0]) if len(x) > 1 and np.isfinite(x[1]) else 0.0)
        try:
            evals = [e for e in evals if float(e["steps"]) >= start]
            return (np.array([float(e["steps"]) for e in evals]),
                    {k: np.array([float(e.get(k.split("/", 1)[1], math.nan)) for e in evals]) for k in keys})
        except (KeyError, TypeError, ValueError) as exc:
            raise CompanionError(f"{path}: not a run's validations ({exc})") from exc
    x = cols["time/total_timesteps"]
    return x[:-1], {k: v[1:] for k, v in cols.items() if k.startswith("eval/")}


def training_figure(logs: Sequence[Path], labels: Sequence[str] | None = None,
                    panels: Sequence[str] | None = None):
    """The figure :func:`plot_training` writes: the ``panels`` named (:data:`TRAINING_PANELS`'
    names; default all six), two to a row. One run: a colour per curve, each panel its own
    legend. Several runs (Fig. 5's comparison): a colour per run and a line style per curve
    (success solid, collision dashed, altitude exit dotted, timeout dash-dot), in one legend
    below the panels, so no legend covers a curve."""
    known = [p[0] for p in TRAINING_PANELS]
    chosen = list(panels) if panels else known
    unknown = [p for p in chosen if p not in known]
    if unknown or not chosen:
        raise CompanionError(f"--panel {', '.join(unknown)}: not a panel; known: {', '.join(known)}")
    table = [next(p for p in TRAINING_PANELS if p[0] == name) for name in chosen]
    plt = _pyplot()
    ncols = min(len(table), 2)
    nrows = -(-len(table) // ncols)
    fig, axes = plt.subplots(nrows, ncols, figsize=(5.5 * ncols, 3 * nrows + 0.5), sharex=True, squeeze=False)
    for ax in axes.flat[len(table):]:
        ax.set_visible(False)
    several = len(logs) > 1
    tags = list(labels) if labels else [Path(p).parent.parent.name for p in logs]
    styles: dict[str, str] = {}
    for n, (path, tag) in enumerate(zip(logs, tags, strict=True)):
        cols = read_progress(Path(path))
        x = cols.get("time/total_timesteps")
        if x is None:
            raise CompanionError(f"{path} has no time/total_timesteps column")
        vx, vcols = validation_columns(Path(path), cols)
        for ax, (panel, title, keys) in zip(axes.flat, table, strict=False):
            px, pcols = (vx, vcols) if panel == "validation" else (x, cols)
            for i, key in enumerate(keys):
                y = pcols.get(key)
                if y is None:
                    continue
                ok = np.isfinite(y) & np.isfinite(px)
                if not ok.any():
                    continue
                name = key.split("/")[1]
                style = dict(color=f"C{n}", ls=_KEY_STYLES[i % len(_KEY_STYLES)]) if several else {}
                if several and len(keys) > 1:
                    styles.setdefault(name, style["ls"])
                ax.plot(px[ok], y[ok], lw=1.2, marker="." if ok.sum() < 40 else None,
                        label=tag if several else f"{tag}: {name}", **style)
            ax.set_title(title, fontsize=9)
            ax.grid(alpha=0.3)
    if several:
        from matplotlib.lines import Line2D

        runs = [Line2D([], [], color=f"C{n}", lw=2, label=tag) for n, tag in enumerate(tags)]
        curves = [Line2D([], [], color="0.3", ls=ls, lw=1.2, label=name) for name, ls in styles.items()]
        fig.tight_layout(rect=(0, 0.07, 1, 1))
        fig.legend(handles=runs + curves, loc="lower center", ncol=min(len(runs) + len(curves), 7), fontsize=8,
                   frameon=False)
    else:
        for ax in axes.flat:
            if ax.lines:
                ax.legend(fontsize=7)
    for ax in axes.flat[max(len(table) - ncols, 0):len(table)]:
        ax.set_xlabel("env steps")
        ax.xaxis.set_tick_params(labelbottom=True)
    return fig


def plot_training(logs: Sequence[Path], out: Path, labels: Sequence[str] | None = None,
                  panels: Sequence[str] | None = None) -> Path:
    """Figs. 5–8 from one or more runs' ``progress.csv`` (x: env steps): :func:`training_figure`."""
    return _save(training_figure(logs, labels, panels), out)


def plot_checkpoints(results: Sequence[Any], out: Path, title: str = "") -> Path:
    """Figs. 6–8: success, shield activations and shield-correction reward per checkpoint."""
    plt = _pyplot()
    fig, axes = plt.subplots(1, 3, figsize=(13, 3.8))
    labels = [f"{r.steps / 1e3:.0f}k" for r in results]
    x = np.arange(len(results))
    panels = (("test success rate (%)", [100 * r.success_rate for r in results]),
              ("shield activations per episode", [r.shield_activations_mean for r in results]),
              ("shield-correction reward per episode", [r.shield_correction_reward_mean for r in results]))
    for ax, (name, values) in zip(axes, panels, strict=True):
        ax.bar(x, values, color="#4c72b0")
        ax.set_xticks(x, labels, fontsize=8)
        ax.set_xlabel("checkpoint (env steps)")
        ax.set_title(name, fontsize=10)
        ax.grid(axis="y", alpha=0.3)
    n = results[0].episodes if results else 0
    fig.suptitle(title or f"saved checkpoints on {n} test episodes each", fontsize=11)
    return _save(fig, out)


def plot_bars(summary: Sequence[dict[str, Any]], out: Path, title: str = "") -> Path:
    """Success rate per (method, scenario) of the in-process rows; error bars: the std over
    instances (drawn where there are two or more); each group's episode count under its label."""
    plt = _pyplot()
    rows = [s for s in summary if s.get("transport", "inprocess") == "inprocess"] or list(summary)
    methods = list(dict.fromkeys(s["method"] for s in rows))
    scenarios = sorted({s["scenario"] for s in rows})
    width = 0.8 / max(len(methods), 1)
    fig, ax = plt.subplots(figsize=(3.2 + 1.6 * len(scenarios), 4.4))
    # one distinct colour per method: the default cycle repeats after 10
    cmap = plt.get_cmap("tab10" if len(methods) <= 10 else "tab20")
    for k, m in enumerate(methods):
        by = {s["scenario"]: s for s in rows if s["method"] == m}
        xs = np.arange(len(scenarios)) + (k - (len(methods) - 1) / 2) * width
        ys = [100 * by[s]["success_rate"] if s in by else np.nan for s in scenarios]
        es = [100 * by[s].get("success_std", 0.0) if s in by and by[s].get("instances", 1) > 1 else 0.0
              for s in scenarios]
        ax.bar(xs, ys, width, label=m, color=cmap(k % cmap.N))
        if any(es):
            ax.errorbar(xs, ys, yerr=es, fmt="none", ecolor="black", elinewidth=1.0, capsize=3)
    counts = []
    for sc in scenarios:
        ns = {s["episodes"] for s in rows if s["scenario"] == sc and "episodes" in s}
        counts.append(f"{sc}\n({'/'.join(str(n) for n in sorted(ns))} episodes)" if ns else sc)
    ax.set_xticks(range(len(scenarios)), counts, fontsize=9)
    ax.set_xlabel("scenario (test episodes per method)")
    ax.set_ylabel("success rate (%)")
    ax.set_ylim(0, 105)
    ax.grid(axis="y", alpha=0.3)
    ax.legend(fontsize=8, loc="upper left", bbox_to_anchor=(1.01, 1.0))  # beside the bars, not over them
    inst = sorted({s.get("instances", 1) for s in rows})
    spread = "error bars: std over instances" if max(inst) > 1 else "one instance: no spread to show"
    ax.set_title(title or f"success rate per scenario ({spread})", fontsize=10)
    return _save(fig, out)


ROBUSTNESS_AXES = {"lidar_noise_m": "LiDAR range noise σ (m)", "lidar_dropout": "lost returns (fraction)",
                   "lidar_invalid": "rays flagged invalid (fraction)", "control_delay_ms": "control delay (ms)",
                   "response_spread": "autopilot response spread S (0 nominal, 1 full ranges)"}


@dataclass(frozen=True)
class RobustnessPoint:
    """One method under one perturbation level: success averaged over the run's scenarios."""

    method: str
    condition: tuple[float, ...]  # one value per ROBUSTNESS_AXES key, in its order
    success: float
    std: float  # mean over the scenarios of the std over instances
    episodes: int


def robustness_points(summaries: Sequence[Sequence[dict[str, Any]]]) -> list[RobustnessPoint]:
    """Flatten ``uav-eval`` summary rows (one run per perturbation level) into points."""
    points = []
    for rows in summaries:
        by: dict[tuple[str, tuple[float, ...]], list[dict[str, Any]]] = {}
        for r in rows:
            cond = tuple(float(r.get(a, 0.0)) for a in ROBUSTNESS_AXES)
            by.setdefault((r["method"], cond), []).append(r)  # type: ignore[arg-type]
        for (method, cond), rs in by.items():
            points.append(RobustnessPoint(
                method, cond, float(np.mean([r["success_rate"] for r in rs])),  # type: ignore[arg-type]
                float(np.mean([r.get("success_std", 0.0) for r in rs])),
                int(sum(r.get("instances", 1) * r.get("episodes", 0) for r in rs))))
    return points


def _perturbed(cond: tuple[float, ...]) -> list[str]:
    """The axes a condition perturbs (none for the clean run)."""
    return [a for a, v in zip(ROBUSTNESS_AXES, cond, strict=True) if v != 0.0]


def _axis_of(cond: tuple[float, ...]) -> str | None:
    """The one perturbed axis of a condition (None for the clean run); two at once is refused."""
    hot = _perturbed(cond)
    if len(hot) > 1:
        raise CompanionError(f"robustness: a run perturbs {' and '.join(hot)} at once; "
                             "give one perturbation per run (or a single --axis)")
    return hot[0] if hot else None


def plot_robustness(points: Sequence[RobustnessPoint], out: Path, axis: str = "all") -> Path:
    """Success rate against each perturbation, a line per method (mean over the run's scenarios,
    error bars the std over instances), from :func:`robustness_points`. ``axis="all"``: one
    panel per perturbed axis, each run placed by the one perturbation it applies, the clean run
    at 0 in every panel."""
    plt = _pyplot()
    if axis != "all" and axis not in ROBUSTNESS_AXES:
        raise CompanionError(f"robustness: --axis must be 'all' or one of {', '.join(ROBUSTNESS_AXES)}")
    if not points:
        raise CompanionError("robustness: the summaries hold no rows")
    k = list(ROBUSTNESS_AXES)
    if axis == "all":
        axes = [a for a in k if any(_axis_of(p.condition) == a for p in points)] or k[:1]
        panels = {a: [p for p in points if _axis_of(p.condition) in (a, None)] for a in axes}
    else:
        panels = {axis: points}
    fig, subplots = plt.subplots(1, len(panels), figsize=(5.0 * len(panels), 3.8), squeeze=False)
    for ax, (name, pts) in zip(subplots[0], panels.items(), strict=True):
        series: dict[str, list[tuple[float, float, float]]] = {}
        for p in pts:
            series.setdefault(p.method, []).append((p.condition[k.index(name)], p.success, p.std))
        for method, ser in series.items():
            ser.sort()
            xs, ys, es = zip(*ser, strict=True)
            ax.errorbar(xs, [100 * y for y in ys], yerr=[100 * e for e in es], marker="o", capsize=3, label=method)
        ax.set_xlabel(ROBUSTNESS_AXES[name])
        ax.set_ylabel("success rate (%)")
        ax.set_ylim(0, 105)
        ax.grid(alpha=0.3)
        ax.legend(fontsize=8)
    fig.tight_layout()
    return _save(fig, out)


def robustness_table(points: Sequence[RobustnessPoint]) -> str:
    """Markdown from :func:`robustness_points`: a row per condition (clean first, then by axis
    and level), a column per method, success % ± std over instances."""
    methods = list(dict.fromkeys(p.method for p in points))
    names = list(ROBUSTNESS_AXES)
    label = {"lidar_noise_m": "range noise σ = {:g} m", "lidar_dropout": "{:.0%} of returns lost",
             "lidar_invalid": "{:.0%} of rays flagged invalid", "control_delay_ms": "{:g} ms control delay",
             "response_spread": "response spread S = {:g}"}
    by = {(p.condition, p.method): p for p in points}

    def order(c: tuple[float, ...]) -> tuple[int, list[int], tuple[float, ...]]:
        hot = _perturbed(c)
        return len(hot), [names.index(a) for a in hot], c

    lines = ["| condition | " + " | ".join(methods) + " |", "|---" * (len(methods) + 1) + "|"]
    for c in sorted({p.condition for p in points}, key=order):
        name = ", ".join(label[a].format(c[names.index(a)]) for a in _perturbed(c)) or "clean"
        cells = []
        for m in methods:
            p = by.get((c, m))
            cells.append("—" if p is None else f"{100 * p.success:.1f} ± {100 * p.std:.1f}")
        lines.append(f"| {name} | " + " | ".join(cells) + " |")
    return "\n".join(lines) + "\n"


def read_summary(path: Path) -> list[dict[str, Any]]:
    """The summary rows of a ``uav-eval --out`` ``summary.json`` (or a bare list of rows)."""
    try:
        data = json.loads(Path(path).read_text())
    except (OSError, UnicodeDecodeError, json.JSONDecodeError) as exc:
        raise CompanionError(f"cannot read {path}: {exc}") from exc
    rows = data.get("summary") if isinstance(data, dict) else data
    if not isinstance(rows, list) or not all(isinstance(r, dict) for r in rows):
        raise CompanionError(f"{path} is not a uav-eval summary.json (no list of summary rows)")
    return rows


def _save(fig: Any, out: Path) -> Path:
    out = Path(out)
    out.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(out, dpi=120, bbox_inches="tight")
    _pyplot().close(fig)
    return out
