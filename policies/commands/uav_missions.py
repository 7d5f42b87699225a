"""``uav-missions``: every method on the same seeded 3-leg missions of the large worlds.

    uav-missions --methods proposed,rrt-dwa,goal-shield --scenarios large-a,large-d --missions 20
    uav-missions --missions 5 --json -
    uav-missions --methods proposed --scenarios large-a --missions 5 --transport inprocess,mavlink

Each mission is fixed by (large scenario, instance, mission seed) on the ``test`` split
(instances 0..I-1, seeds 0, 1, ... until N missions), so every method sees the same legs and
obstacle motion (policies/evaluation/missions.py). Printed: success per mission and per leg,
collisions, geofence exits, timeouts, path length over the straight-line length. With
``--transport inprocess,mavlink`` every mission is flown both in the env and by the real
processes (``uav-sim --lockstep`` and ``companion --goal mission``), and the share of missions
that end the same way with the same legs reached is printed (HIL agreement, as uav-eval's),
with each transport's success on those missions and the exact McNemar test between them.
"""

from __future__ import annotations

import csv
import json
import os
import sys
from pathlib import Path
from typing import TextIO

from companion.core import cli_args
from companion.core.errors import CompanionError
from policies.runtime.backends import BACKENDS, DEFAULT_BACKEND


def main(argv: list[str] | None = None, out: TextIO | None = None) -> int:
    out = out if out is not None else sys.stdout
    ap = cli_args.ArgumentParser(prog="uav-missions", description=__doc__)
    ap.add_argument("--methods", default="proposed,rrt-dwa,goal-shield",
                    help="comma list of uav-eval's methods (learned variants, goal-shield, apf, rrt-dwa, ...)")
    ap.add_argument("--scenarios", default="large-a,large-d", help="comma list of large scenarios")
    ap.add_argument("--missions", type=cli_args.positive_int, default=20, help="missions per scenario")
    ap.add_argument("--instances", type=cli_args.positive_int, default=2,
                    help="static layouts per scenario (instances 0..N-1), the missions spread over them")
    ap.add_argument("--workers", type=cli_args.positive_int, default=min(2, os.cpu_count() or 1),
                    help="worker processes")
    ap.add_argument("--weights", default=None, help="weights for the learned method (default: its shipped file)")
    ap.add_argument("--backend", choices=list(BACKENDS), default=DEFAULT_BACKEND,
                    help="what runs the learned methods' actor step (the companion's --backend)")
    ap.add_argument("--yaw-mode", choices=["goal", "leg", "hold"], default=None,
                    help="what the vehicle faces: the goal it is given (PX4's MIS_YAWMODE 0), each leg's item "
                         "from the leg's start, or its start yaw all mission; default: goal, planners hold")
    ap.add_argument("--transport", default="inprocess",
                    help="inprocess, mavlink (uav-sim + companion --goal mission, one flight per mission), or "
                         "both comma-separated (then the transport agreement is printed)")
    ap.add_argument("--json", metavar="PATH", help="summary rows as JSON ('-' = stdout; with two transports "
                                                   "{summary, agreement}) (default: not written)")
    ap.add_argument("--out", type=Path, help="directory for missions.csv, summary.json and summary.md (default: "
                                             "only the table is printed)")
    ap.add_argument("--no-progress", action="store_true", help="no progress bar on stderr")
    args = ap.parse_args(argv)
    methods = [m.strip() for m in args.methods.split(",") if m.strip()]
    scenarios = [s.strip() for s in args.scenarios.split(",") if s.strip()]
    transports = [t.strip() for t in args.transport.split(",") if t.strip()]
    try:
        bad = [t for t in transports if t not in ("inprocess", "mavlink")]
        if bad or not transports:
            raise CompanionError(f"--transport: unknown transport {', '.join(map(repr, bad)) or '(none given)'}; "
                                 "inprocess, mavlink or both")
        if args.out is not None:
            cli_args.output_dir(args.out, "--out")
        if args.json not in (None, "-"):
            cli_args.output_file(args.json, "--json")
        from simulator.world.large_world import LARGE_PRESETS

        bad = [s for s in scenarios if s not in LARGE_PRESETS]
        if bad or not scenarios:
            raise CompanionError(f"--scenarios: unknown large scenario {', '.join(map(repr, bad)) or '(none given)'}; "
                                 f"known: {', '.join(LARGE_PRESETS)}")
        if not methods:
            raise CompanionError("--methods: no method given")
        if args.weights is not None:
            cli_args.input_file(args.weights, "--weights")
        from policies.evaluation.methods import make_policy

        for m in methods:  # a bad name or weights file fails here, before any mission
            try:
                make_policy(m, args.weights, args.backend)
            except CompanionError as exc:
                raise CompanionError(f"--methods: {str(exc).removeprefix('--policy: ')}") from exc
        if "mavlink" in transports:
            from policies.net.netspec import VARIANTS

            flyable = ("goal-shield", *VARIANTS)  # what the companion runs: goal-shield, any learned variant
            unsupported = [m for m in methods if m not in flyable]
            if unsupported:
                raise CompanionError(f"--transport mavlink flies {', '.join(flyable)}; not {', '.join(unsupported)} "
                                     "(the planners run in-process only)")
            if args.yaw_mode not in (None, "goal"):
                raise CompanionError(f"--yaw-mode {args.yaw_mode}: over MAVLink (--transport mavlink) the companion "
                                     "faces its goal; only goal")
    except CompanionError as exc:
        print(f"uav-missions: {exc}", file=sys.stderr)
        return 2
    from tqdm import tqdm

    from policies.evaluation.missions import agreement, plan, run_all, summarize, table

    calls = plan(methods, scenarios, args.instances, args.missions, args.workers, args.weights, args.backend,
                 args.yaw_mode, transports)
    bar = tqdm(total=sum(len(c[3]) for c in calls), unit="mission", disable=args.no_progress, file=sys.stderr)
    rows = run_all(calls, args.workers, bar.update)
    bar.close()
    summary = summarize(rows)
    agree = agreement(rows) if len(transports) > 1 else []
    report = sys.stderr if args.json == "-" else out  # stdout then carries the JSON document alone
    print(table(summary), file=report, end="")
    for a in agree:
        print(f"agreement {a['method']} {a['scenario']}: the same outcome and legs reached in both transports in "
              f"{100 * a['agreement']:.1f}% of {a['missions']} missions", file=report)
        rates = ", ".join(f"{t} {100 * v:.1f}%" for t, v in a["success"].items())
        only = ", ".join(f"{t} {n}" for t, n in a["only"].items())
        print(f"success {a['method']} {a['scenario']}: {rates}; completed by one transport only: {only}; "
              f"exact McNemar p = {a['mcnemar_p']:.3g}", file=report)
    if args.out:
        args.out.mkdir(parents=True, exist_ok=True)
        with open(args.out / "missions.csv", "w", newline="") as f:
            w = csv.DictWriter(f, fieldnames=list(rows[0].as_dict()))
            w.writeheader()
            for r in rows:
                w.writerow(r.as_dict())
        (args.out / "summary.md").write_text(table(summary))
        (args.out / "summary.json").write_text(json.dumps({"summary": summary, "agreement": agree}, indent=2))
    if args.json:
        payload = json.dumps(summary if not agree else {"summary": summary, "agreement": agree}, indent=2)
        if args.json == "-":
            print(payload, file=out)
        else:
            Path(args.json).write_text(payload)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
