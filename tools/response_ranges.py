#!/usr/bin/env python3
"""The response randomisation's vehicles measured: the corners of S x the ranges, and references.

    .venv/bin/python tools/response_ranges.py
    .venv/bin/python tools/response_ranges.py --breakdown EPISODES_CSV --spread S

Rows (``simulator.world.response``, decision timing, docs/vehicle.md): the two controllers; the
cascaded controller with PX4's default velocity-loop gains (MPC_XY_VEL_P_ACC 1.8,
MPC_XY_VEL_I_ACC 0.4, MPC_Z_VEL_P_ACC 4, MPC_Z_VEL_I_ACC 2, no delay); and at each spread S the
slowest corner (lowest gains, longest delay) and the most aggressive (highest gains, no delay) of
:class:`simulator.world.perturb.ResponsePerturbation`. Prints a markdown table.

``--breakdown`` reads a ``uav-eval --response-spread S`` run's episodes.csv, redraws each
episode's parameters from its (seed, instance) as the env did, and prints each method's success
in the low, middle and high third of each parameter's interval (log scale for the gains).
"""

from __future__ import annotations

import argparse
import csv
import math
from pathlib import Path

from simulator.world.perturb import ResponseDraw, ResponsePerturbation
from simulator.world.response import measure, measure_response

COLS = [("step_t50_s", "{:.3f}"), ("step_t90_s", "{:.3f}"), ("step_overshoot_pct", "{:.1f} %"),
        ("reversal_forward_m", "{:.3f} m"), ("reversal_min_velocity_m_s", "{:.2f} m/s"),
        ("reversal_max_tilt_deg", "{:.1f}°"), ("vertical_t90_s", "{:.3f} s")]


def _gains(d: ResponseDraw) -> str:
    return f"P/I xy {d.vel_p_xy:.2f}/{d.vel_i_xy:.2f}, z {d.vel_p_z:.2f}/{d.vel_i_z:.2f}, delay {d.delay_ms:.1f} ms"


def breakdown(path: Path, spread: float) -> None:
    pert = ResponsePerturbation(spread)
    bounds = pert.bounds()
    with open(path, newline="") as f:
        rows = list(csv.DictReader(f))
    print("| method | parameter | interval | low third | middle third | high third |")
    print("|---|---|---|---|---|---|")
    for method in sorted({r["method"] for r in rows}):
        mine = [r for r in rows if r["method"] == method]
        draws = [pert.draw(ResponsePerturbation.rng(int(r["seed"]), int(r["instance"]))).as_dict() for r in mine]
        for k, (lo, hi) in bounds.items():
            cells = []
            for third in range(3):
                goal = n = 0
                for r, d in zip(mine, draws, strict=True):
                    v = d[k]
                    x = (math.log(v / lo) / math.log(hi / lo)) if k != "delay_ms" else (v - lo) / (hi - lo)
                    if min(int(x * 3), 2) == third:
                        n += 1
                        goal += r["outcome"] == "goal"
                cells.append(f"{100 * goal / n:.1f} % of {n}" if n else "—")
            print(f"| {method} | {k} | {lo:.3g}–{hi:.3g} | " + " | ".join(cells) + " |")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--breakdown", type=Path, metavar="EPISODES_CSV")
    ap.add_argument("--spread", type=float, default=1.0, metavar="S")
    args = ap.parse_args()
    if args.breakdown is not None:
        breakdown(args.breakdown, args.spread)
        return
    rows: list[tuple[str, str, dict[str, float]]] = [
        ("cascaded", "P/I xy 5/0.5, z 5/0.5", measure("cascaded", "decision")),
        ("dsl-pid", "DSLPIDControl", measure("dsl-pid", "decision")),
    ]
    px4 = ResponseDraw(1.8, 0.4, 4.0, 2.0, 0.0)
    rows.append(("PX4 defaults", _gains(px4), measure_response(px4)))
    for s in (0.25, 0.5, 0.75, 1.0):
        slow, fast = ResponsePerturbation(s).corners()
        rows.append((f"S = {s:g}, slowest", _gains(slow), measure_response(slow)))
        rows.append((f"S = {s:g}, most aggressive", _gains(fast), measure_response(fast)))
    print("| vehicle | velocity loop | step t50 / t90 | overshoot | reversal forward | most negative v "
          "| max tilt | climb t90 |")
    print("|---|---|---|---|---|---|---|---|")
    for name, gains, f in rows:
        cells = [f"{f['step_t50_s']:.3f} / {f['step_t90_s']:.3f} s"]
        cells += [fmt.format(f[k]) for k, fmt in COLS[2:]]
        print(f"| {name} | {gains} | " + " | ".join(cells) + " |")


if __name__ == "__main__":
    main()
