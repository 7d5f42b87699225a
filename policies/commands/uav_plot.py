"""``uav-plot``: the paper's figures (PNG); the subcommands are :mod:`policies.evaluation.plots`'s
figures, its module doc is the command's ``--help``."""

from __future__ import annotations

import json
import sys
from pathlib import Path

from companion.core import cli_args
from companion.core.errors import CompanionError
from policies.evaluation import plots
from policies.evaluation.plots import (
    ROBUSTNESS_AXES,
    TRAINING_PANELS,
    fly_traced,
    plot_bars,
    plot_checkpoints,
    plot_lidar,
    plot_robustness,
    plot_training,
    plot_trajectories,
    read_summary,
    robustness_points,
    robustness_table,
)


def _flown(flag: str, method: str, *args, **kwargs):
    """:func:`fly_traced`, a method that does not load named with its flag (``--methods nope: ...``)."""
    try:
        return fly_traced(method, *args, **kwargs)
    except CompanionError as exc:
        raise CompanionError(f"{flag} {method}: {exc}") from exc


def main(argv: list[str] | None = None) -> int:
    ap = cli_args.ArgumentParser(prog="uav-plot", description=plots.__doc__)
    sub = ap.add_subparsers(dest="cmd", required=True)
    for name in ("lidar", "trajectories"):
        sp = sub.add_parser(name)
        sp.add_argument("--scenario", default="d", help="scenario flown (a-d, empty, a curriculum stage, ...)")
        sp.add_argument("--instance", type=int, default=0, help="static layout seed")
        sp.add_argument("--seed", type=int, default=0, help="episode seed: start, goal and moving obstacles")
        sp.add_argument("--split", default="test", choices=["train", "validation", "test"], help="seed stream")
        sp.add_argument("--weights", default=None, help="weights for 'proposed' (default: the shipped ones)")
        sp.add_argument("--out", type=Path, required=True)
    sub.choices["lidar"].add_argument("--method", default="proposed", help="uav-eval method flown")
    sub.choices["lidar"].add_argument("--step", type=int, default=60, help="decision step to show")
    sub.choices["trajectories"].add_argument("--methods", default="proposed,goal-shield,apf,rrt-dwa",
                                             help="comma-separated uav-eval methods, one path each")
    sub.choices["trajectories"].add_argument(
        "--detour", action="store_true",
        help="shade the episode's detour around its static cylinders (the training-only detour_progress "
             "term, companion/core/geodesic.py) under the paths")
    tp = sub.add_parser("training")
    tp.add_argument("--logs", type=Path, action="append", required=True, help="progress.csv (repeatable)")
    tp.add_argument("--label", action="append", help="legend label per --logs (default: each run's folder name)")
    tp.add_argument("--panel", action="append", metavar="NAME",
                    help=f"a panel to draw, repeatable: {', '.join(p[0] for p in TRAINING_PANELS)} "
                         "(default: all; Fig. 5 is outcomes and validation)")
    tp.add_argument("--out", type=Path, required=True)
    rp = sub.add_parser("robustness")
    rp.add_argument("--summary", type=Path, action="append", required=True,
                    help="summary.json of one uav-eval run per perturbation level (repeatable)")
    rp.add_argument("--axis", default="all", choices=["all", *ROBUSTNESS_AXES],
                    help="one perturbation, or 'all' (default): a panel per perturbed axis")
    rp.add_argument("--out", type=Path, required=True)
    rp.add_argument("--table", type=Path, help="also write the success table (markdown) here; it is printed anyway (default: printed only)")
    cp = sub.add_parser("checkpoints", help="a run's saved actors on the test episodes (Figs. 6-8)")
    cp.add_argument("--actors", type=Path, required=True,
                    help="a run's actors/ directory (uav-train with evaluation.keep_actors = true)")
    cp.add_argument("--count", type=int, default=7, help="checkpoints, evenly spread (default 7)")
    cp.add_argument("--scenarios", default="a,b,c,d", help="comma-separated test scenarios")
    cp.add_argument("--instances", type=int, default=3, help="static layouts per scenario")
    cp.add_argument("--episodes", type=int, default=25, help="test episodes per instance (default 25)")
    cp.add_argument("--workers", type=int, default=2, help="evaluation processes")
    cp.add_argument("--json", type=Path, help="also write the per-checkpoint results here (default: the figure only)")
    cp.add_argument("--out", type=Path, required=True)
    bp = sub.add_parser("bars")
    bp.add_argument("--summary", type=Path, required=True, help="uav-eval --out's summary.json")
    bp.add_argument("--out", type=Path, required=True)
    args = ap.parse_args(argv)
    try:
        cli_args.output_file(args.out, "--out")
        if args.cmd in ("lidar", "trajectories"):
            from simulator.world.scenarios import scenario_names

            if args.scenario not in scenario_names():
                raise CompanionError(f"--scenario: unknown scenario {args.scenario!r}; "
                                     f"known: {', '.join(scenario_names())}")
        if args.cmd == "lidar":
            tr = _flown("--method", args.method, args.scenario, args.instance, args.seed, split=args.split,
                        weights=args.weights, keep_observations=True)
            k = min(max(args.step, 0), len(tr.observations) - 1)
            path = plot_lidar(tr.observations[k], args.out,
                              f"{args.scenario} instance {args.instance} seed {args.seed}, step {k} ({tr.method})")
        elif args.cmd == "trajectories":
            methods = [m.strip() for m in args.methods.split(",") if m.strip()]
            traces = [_flown("--methods", m, args.scenario, args.instance, args.seed, split=args.split,
                             weights=args.weights) for m in methods]
            path = plot_trajectories(traces, args.out,
                                     f"scenario {args.scenario}, instance {args.instance}, seed {args.seed}",
                                     detour=args.detour)
            for tr in traces:
                print(f"{tr.method}: {tr.outcome}, {len(tr.positions_enu_m) - 1} steps")
        elif args.cmd == "training":
            if args.label and len(args.label) != len(args.logs):
                raise CompanionError("training: give one --label per --logs")
            path = plot_training(args.logs, args.out, args.label, args.panel)
        elif args.cmd == "checkpoints":
            from policies.evaluation.checkpoints import evaluate_checkpoints, saved_actors, select

            if args.instances < 1 or args.episodes < 1 or args.workers < 1:
                raise CompanionError("--instances, --episodes and --workers must be >= 1")
            chosen = select(saved_actors(args.actors), args.count)
            results = evaluate_checkpoints(chosen, [s.strip() for s in args.scenarios.split(",") if s.strip()],
                                           args.instances, args.episodes, args.workers)
            print(f"{'steps':>9} {'success':>8} {'collision':>9} {'of which altitude':>17} {'activations':>11} "
                  f"{'correction':>10}")
            for r in results:
                print(f"{r.steps:>9} {r.success_rate:>8.3f} {r.collision_rate:>9.3f} {r.altitude_exit_rate:>17.3f} "
                      f"{r.shield_activations_mean:>11.1f} {r.shield_correction_reward_mean:>10.2f}")
            if args.json:
                args.json.write_text(json.dumps([r.as_dict() for r in results], indent=1) + "\n")
            path = plot_checkpoints(results, args.out)
        elif args.cmd == "robustness":
            points = robustness_points([read_summary(f) for f in args.summary])
            path = plot_robustness(points, args.out, args.axis)
            table = robustness_table(points)
            print(table, end="")
            if args.table:
                args.table.parent.mkdir(parents=True, exist_ok=True)
                args.table.write_text(table)
        else:
            path = plot_bars(read_summary(args.summary), args.out)
    except CompanionError as exc:
        print(f"uav-plot: {exc}", file=sys.stderr)
        return 2
    print(f"wrote {path}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
