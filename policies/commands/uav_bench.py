"""``uav-bench``: timing runs that report p50/p99, never pass/fail.

    uav-bench env --scenario c --json -        env steps/s with a random policy, one core
    uav-bench latency --json -                 per-decision companion pipeline, one thread
    uav-bench latency --backend auto --json -  the same with the fastest agreeing actor backend
    uav-bench scaling --workers 2 --json -     uav-eval throughput, 1 worker against N, alternated
    uav-bench startup --rounds 5               a fresh process's policy load and env build
    uav-bench train --updates 4 --json -       uav-train's env steps/s beside stock sb3-contrib
    uav-bench response --json -                the vehicle's velocity response, each controller
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path
from typing import TextIO

from companion.core import cli_args
from policies.evaluation.bench import (
    bench_env,
    bench_latency,
    bench_scaling,
    bench_startup,
    emit,
    pin_one_core,
    scaling_table,
    startup_table,
)
from policies.runtime.backends import BACKENDS, DEFAULT_BACKEND


def _train(args: argparse.Namespace, out: TextIO) -> int:
    from policies.commands.cli_guard import require_training

    missing = require_training("uav-bench train")
    if missing is not None:
        return missing
    from companion.core.errors import ConfigError
    from policies.training.bench import bench_train, train_table

    if args.config is not None and not args.config.is_file():
        print(f"uav-bench train: --config: no such file: {args.config}", file=sys.stderr)
        return 2
    try:
        with cli_args.stop_on_sigterm():
            result = bench_train(args.config, args.overrides, args.updates, stock=not args.no_stock)
    except (ConfigError, ValueError) as exc:
        print(f"uav-bench train: {exc}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print("uav-bench train: interrupted; nothing written (the comparison needs both runs whole: try "
              "fewer --updates, or --no-stock)", file=sys.stderr)
        return 130
    emit(result, args.json, out, train_table)
    return 0


def _response(args: argparse.Namespace, out: TextIO) -> int:
    from simulator.world.response import format_table, response_table
    from simulator.world.world import CONTROLLERS

    names = [c.strip() for c in args.controller.split(",") if c.strip()]
    bad = [c for c in names if c not in CONTROLLERS]
    if not names or bad:
        print(f"uav-bench response: --controller: unknown {', '.join(bad) or 'empty list'}; known: "
              f"{', '.join(CONTROLLERS)}", file=sys.stderr)
        return 2
    result = response_table(names)
    if args.json == "-":
        print(format_table(result), file=sys.stderr)
        print(json.dumps(result, indent=2), file=out)
        return 0
    emit(result, args.json, out, lambda r, o: print(format_table(r), file=o))
    return 0


def main(argv: list[str] | None = None, out: TextIO | None = None) -> int:
    out = out if out is not None else sys.stdout  # looked up per call, not bound at import
    ap = cli_args.ArgumentParser(prog="uav-bench", description=__doc__)
    sub = ap.add_subparsers(dest="what", required=True)
    e = sub.add_parser("env", help="env steps per second, random policy, one core")
    e.add_argument("--scenario", default="c", help="scenario to step")
    e.add_argument("--steps", type=cli_args.positive_int, default=5000, help="timed steps")
    e.add_argument("--seed", type=cli_args.non_negative_int, default=0, help="episode seed")
    e.add_argument("--no-pin", action="store_true", help="do not pin to one CPU")
    e.add_argument("--json", metavar="PATH", help="write JSON ('-' = stdout instead of the table) (default: the table only)")
    lat = sub.add_parser("latency", help="per-decision companion pipeline latency, one thread")
    lat.add_argument("--weights", default=None, help="default: the shipped policy; 'untrained' = random init")
    lat.add_argument("--backend", choices=list(BACKENDS), default=DEFAULT_BACKEND,
                     help="what runs the actor step (policies.runtime.runner): torch fp32, onnxruntime fp32, "
                          "onnxruntime with the int8 5,775→256 layer, sparse (exact fp32 skipping zero "
                          "activations), sparse-int16 (the same with int16 dense layers; the companion's "
                          "default), sparse-int8 (int8 dense layers, a wider error budget), or auto "
                          "(the first that agrees)")
    lat.add_argument("--decisions", type=cli_args.positive_int, default=2000, help="timed decisions")
    lat.add_argument("--seed", type=cli_args.non_negative_int, default=0, help="episode seed of the recording")
    lat.add_argument("--no-pin", action="store_true")
    lat.add_argument("--json", metavar="PATH", help="write JSON ('-' = stdout instead of the table) (default: the table only)")
    sc = sub.add_parser("scaling", help="uav-eval throughput with 1 worker against N, alternated rounds",
                        description="uav-eval's in-process episodes on a fresh pool of 1 worker and of N, alternated:\n"
                                    "2 x --rounds runs of --instances x --episodes episodes per method and scenario\n"
                                    "(the defaults: 1,200 episodes, many minutes on 2 cores; a progress line on stderr)")
    sc.add_argument("--methods", default="proposed", help="comma-separated uav-eval methods")
    sc.add_argument("--scenarios", default="a", help="comma-separated scenarios")
    sc.add_argument("--instances", type=cli_args.positive_int, default=1, help="instances per scenario")
    sc.add_argument("--episodes", type=cli_args.positive_int, default=150, help="episodes per instance")
    sc.add_argument("--workers", type=cli_args.positive_int, default=2, help="workers of the N-worker runs (>= 2)")
    sc.add_argument("--rounds", type=cli_args.positive_int, default=4, help="1-worker / N-worker pairs, order alternated")
    sc.add_argument("--weights", default=None, help="weights of a learned method (default: the shipped ones)")
    sc.add_argument("--backend", choices=list(BACKENDS), default=DEFAULT_BACKEND, help="inference engine")
    sc.add_argument("--json", metavar="PATH", help="write JSON ('-' = stdout instead of the table) (default: the table only)")
    st = sub.add_parser("startup", help="a fresh process's policy load and env build, repeated")
    st.add_argument("--method", default="proposed", help="uav-eval method to load")
    st.add_argument("--weights", default=None, help="weights to load (default: the shipped policy)")
    st.add_argument("--backend", choices=list(BACKENDS), default=DEFAULT_BACKEND, help="inference engine")
    st.add_argument("--rounds", type=cli_args.positive_int, default=5, help="fresh processes timed")
    st.add_argument("--json", metavar="PATH", help="write JSON ('-' = stdout instead of the table) (default: the table only)")
    tr = sub.add_parser("train", help="uav-train's env steps/s and update FLOP/s beside stock sb3-contrib")
    tr.add_argument("--config", type=Path, help="uav-train TOML (default: uav-train's defaults)")
    tr.add_argument("--set", dest="overrides", action="append", default=[], metavar="KEY=VALUE",
                    help="override a uav-train config field, as uav-train --set")
    tr.add_argument("--updates", type=cli_args.positive_int, default=4,
                    help="PPO updates per run (default 4: one validation at the default "
                         "evaluation.every_updates)")
    tr.add_argument("--no-stock", action="store_true", help="skip the stock RecurrentPPO run")
    tr.add_argument("--json", metavar="PATH", help="write JSON ('-' = stdout instead of the table) (default: the table only)")
    rs = sub.add_parser("response", help="velocity step, reversal and climb response per controller "
                                         "(simulator.world.response; docs/vehicle.md)")
    rs.add_argument("--controller", default="cascaded,dsl-pid",
                    help="comma-separated controllers: cascaded, dsl-pid")
    rs.add_argument("--json", metavar="PATH", help="write JSON ('-' = stdout, the table to stderr) (default: the table only)")
    args = ap.parse_args(argv)
    from companion.core.errors import CompanionError

    try:  # inputs and outputs checked before any timing starts
        if getattr(args, "json", None) not in (None, "-"):
            cli_args.output_file(args.json, "--json")
        if args.what == "env":
            from simulator.world.large_world import LARGE_PRESETS
            from simulator.world.scenarios import scenario_names

            if args.scenario not in (*scenario_names(), *LARGE_PRESETS):
                raise CompanionError(f"--scenario: unknown scenario {args.scenario!r}; known: "
                                     f"{', '.join([*scenario_names(), *LARGE_PRESETS])}")
        if args.what in ("latency", "startup", "scaling") and args.weights not in (None, "untrained"):
            cli_args.input_file(args.weights, "--weights")
    except CompanionError as exc:
        print(f"uav-bench: {exc}", file=sys.stderr)
        return 2
    if args.what == "train":
        return _train(args, out)
    if args.what == "response":
        return _response(args, out)
    if args.what == "startup":
        if args.rounds < 1:
            print("uav-bench startup: --rounds must be >= 1", file=sys.stderr)
            return 2
        try:
            result = bench_startup(args.method, args.weights, args.backend, args.rounds)
        except RuntimeError as exc:
            print(f"uav-bench startup: {exc}", file=sys.stderr)
            return 2
        emit(result, args.json, out, startup_table)
        return 0
    if args.what == "scaling":
        if args.workers < 2 or args.rounds < 1 or args.episodes < 1 or args.instances < 1:
            print("uav-bench scaling: --workers must be >= 2; --rounds, --episodes, --instances >= 1",
                  file=sys.stderr)
            return 2
        from companion.core.errors import CompanionError

        try:
            with cli_args.stop_on_sigterm():
                result = bench_scaling([m.strip() for m in args.methods.split(",") if m.strip()],
                                       [s.strip() for s in args.scenarios.split(",") if s.strip()], args.instances,
                                       args.episodes, args.workers, args.rounds, args.weights, args.backend)
        except CompanionError as exc:
            print(f"uav-bench scaling: {exc}", file=sys.stderr)
            return 2
        except KeyboardInterrupt:
            print("uav-bench scaling: interrupted, workers stopped; nothing written (a speed-up needs whole "
                  "rounds: try fewer --rounds or --episodes)", file=sys.stderr)
            return 130
        emit(result, args.json, out, scaling_table)
        return 0
    if args.what == "latency":
        cpu = None if args.no_pin else pin_one_core()
        result = bench_latency(args.weights, args.backend, args.decisions, args.seed)
        result["cpu"] = cpu
        emit(result, args.json, out)
    if args.what == "env":
        cpu = None if args.no_pin else pin_one_core()
        result = bench_env(args.scenario, args.steps, args.seed)
        result["cpu"] = cpu
        emit(result, args.json, out)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
