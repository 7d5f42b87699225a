"""A uav-train run as a markdown table: at each validation, the training episodes' outcomes
(rolling, stochastic actions, beta as scheduled) beside the validation's (deterministic, beta 1),
and the validation episodes that left the altitude band where the run recorded them.

    .venv/bin/python tools/run_table.py runs/scratch-s1

With several runs, one row per validation step and, per run, its training episodes' and its
validation's goal % there (Fig. 5's comparison as numbers):

    .venv/bin/python tools/run_table.py runs/scratch-held runs/abl-noguid runs/abl-nocurr
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

import numpy as np

from policies.evaluation.plots import read_progress


def training_row(steps: np.ndarray, step: int) -> int | None:
    """The progress.csv row logged at validation ``step``, or None where the log has no row within
    one update of it (a resumed run's validations from before the resume)."""
    gap = float(np.median(np.diff(steps))) if len(steps) > 1 else float("inf")
    k = int(abs(steps - step).argmin())
    return k if abs(float(steps[k]) - step) <= gap else None


def table(run: Path) -> str:
    evals = json.loads((run / "evaluations.json").read_text())
    cols = read_progress(run / "logs" / "progress.csv")
    steps = cols["time/total_timesteps"]
    exits = all("altitude_exit_rate" in e for e in evals)
    lines = ["| steps | stage | β | training: goal / collision / timeout % | return | "
             "validation: goal / collision / timeout % |" + (" validation: left the altitude band % |" if exits else ""),
             "|---|---|---|---|---|---|" + ("---|" if exits else "")]
    for e in evals:
        k = training_row(steps, e["steps"])
        if k is None:
            lines.append(f"| {e['steps']:,} | — | — | — | — | {100 * e['success_rate']:.1f} / "
                         f"{100 * e['collision_rate']:.1f} / {100 * e['timeout_rate']:.1f} |"
                         + (f" {100 * e['altitude_exit_rate']:.1f} |" if exits else ""))
            continue
        stage = int(cols["curriculum/stage"][k])
        label = ["1", "2a", "2b", "2c", "3"][stage] if 0 <= stage <= 4 else str(stage)
        lines.append(
            f"| {e['steps']:,} | {label} | {cols['curriculum/beta'][k]:.2f} | "
            f"{100 * cols['episodes/success_rate'][k]:.0f} / {100 * cols['episodes/collision_rate'][k]:.0f} / "
            f"{100 * cols['episodes/timeout_rate'][k]:.0f} | {cols['rollout/ep_rew_mean'][k]:.0f} | "
            f"{100 * e['success_rate']:.1f} / {100 * e['collision_rate']:.1f} / {100 * e['timeout_rate']:.1f} |"
            + (f" {100 * e['altitude_exit_rate']:.1f} |" if exits else ""))
    return "\n".join(lines) + "\n"


def comparison(runs: list[Path]) -> str:
    """Goal % of the training episodes and of the validation, per run, at every validation step."""
    per_run = []
    for run in runs:
        cols = read_progress(run / "logs" / "progress.csv")
        steps = cols["time/total_timesteps"]
        at = {}
        for e in json.loads((run / "evaluations.json").read_text()):
            k = training_row(steps, e["steps"])
            train = "—" if k is None else f"{100 * cols['episodes/success_rate'][k]:.0f}"
            at[int(e["steps"])] = f"{train} / {100 * e['success_rate']:.1f}"
        per_run.append(at)
    lines = ["| steps | " + " | ".join(f"{r.name}: training / validation goal %" for r in runs) + " |",
             "|---|" + "---|" * len(runs)]
    for step in sorted(set().union(*per_run)):
        lines.append(f"| {step:,} | " + " | ".join(at.get(step, "") for at in per_run) + " |")
    return "\n".join(lines) + "\n"


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("run", type=Path, nargs="+", help="a uav-train run directory; several: the comparison")
    runs = ap.parse_args(argv).run
    for run in runs:
        for need in (run / "evaluations.json", run / "logs" / "progress.csv"):
            if not need.is_file():
                print(f"run: no such file: {need}", file=sys.stderr)
                return 2
    print(table(runs[0]) if len(runs) == 1 else comparison(runs), end="")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
