"""``uav-eval``: every method on the same fixed test episodes, in-process or over MAVLink.

    uav-eval --methods proposed,goal-shield --scenarios a,b,c,d --instances 3 --episodes 100
    uav-eval --methods goal-shield --scenarios a --episodes 50 --transport inprocess,mavlink

Each episode is fixed by (scenario, instance, episode seed) on the ``test`` split, so every
method and transport sees the same starts, goals and obstacle motion. ``mavlink`` runs each
episode as two processes (``uav-sim --lockstep`` + ``companion``), as a HIL rig would; with
two transports the per-episode outcomes are compared (agreement %).
"""

from __future__ import annotations

import argparse
import csv
import json
import os
import sys
from pathlib import Path
from typing import TextIO

from companion.core import cli_args
from companion.core.cli_args import stop_on_sigterm
from policies.evaluation.report import (
    agreement,
    markdown_table,
    mcnemar_line,
    mcnemar_rows,
    print_table,
    read_rows,
    summarize,
    write_figures,
    write_rows,
)
from policies.evaluation.runs import Row, load_methods, plan_calls, pool_map, ray_map
from policies.runtime.backends import BACKENDS, DEFAULT_BACKEND


def check_scenarios(scenarios: list[str]) -> None:
    """Every name a known scenario, or a CompanionError naming ``--scenarios``."""
    from companion.core.errors import CompanionError
    from simulator.world.scenarios import scenario_names

    known = scenario_names()
    bad = [s for s in scenarios if s not in known]
    if bad or not scenarios:
        raise CompanionError(f"--scenarios: unknown scenario {', '.join(map(repr, bad)) or '(none given)'}; "
                             f"known: {', '.join(known)}")


def check_outputs(args: argparse.Namespace) -> cli_args.DirectoryHold | None:
    """--out, --json and --figures writable, --from-csv readable, before anything is flown; returns
    the hold on --out (a second uav-eval on the same --out is refused while this one runs)."""
    hold = None
    if args.out is not None:
        hold = cli_args.DirectoryHold(cli_args.output_dir(args.out, "--out"), "--out")
    if args.json not in (None, "-"):
        cli_args.output_file(args.json, "--json")
    if args.figures is not None:
        cli_args.output_dir(args.figures, "--figures")
    for path in args.from_csv or []:
        cli_args.input_file(path, "--from-csv")
    return hold


def main(argv: list[str] | None = None, out: TextIO | None = None) -> int:
    out = out if out is not None else sys.stdout  # looked up per call, not bound at import
    ap = cli_args.ArgumentParser(prog="uav-eval", description=__doc__)
    ap.add_argument("--methods", default="proposed",
                    help="comma list: proposed, ppo (feedforward baseline), the ablations no-stack, no-lstm, "
                         "no-shield (each from policies/weights/<name>.safetensors, as is any other actor shipped "
                         "there, e.g. proposed-scratch), apf, rrt-dwa, ego-planner, goal-shield, cost-to-go "
                         "(privileged: sees the true obstacle field; the DAgger teacher)")
    from simulator.world.scenarios import MIXTURES, scenario_names

    ap.add_argument("--scenarios", default="a,b,c,d",
                    help=f"comma list of scenarios: {', '.join(scenario_names())} (mixtures, one "
                         f"scenario drawn per episode: {', '.join(sorted(MIXTURES))})")
    ap.add_argument("--instances", type=cli_args.positive_int, default=3, help="static layouts per scenario (instances 0..N-1)")
    ap.add_argument("--episodes", type=cli_args.positive_int, default=100, help="episodes per instance (seeds 0..N-1)")
    ap.add_argument("--workers", type=cli_args.positive_int, default=min(2, os.cpu_count() or 1), help="worker processes")
    ap.add_argument("--transport", default="inprocess", help="inprocess, mavlink, or both comma-separated")
    ap.add_argument("--weights", default=None, help="weights for the learned method (default: its shipped file)")
    ap.add_argument("--backend", choices=list(BACKENDS), default=DEFAULT_BACKEND,
                    help="what runs the learned methods' actor step (policies.runtime.runner; the companion's "
                         "--backend); the rows keep the method's name, so compare backends with --out "
                         "runs of their own")
    ap.add_argument("--json", metavar="PATH", help="summary rows as JSON ('-' = stdout) (default: not written)")
    ap.add_argument("--out", type=Path, help="directory for episodes.csv, summary.json and summary.md, held while this run lasts (a second uav-eval on it is refused; default: none, the table goes to the terminal only)")
    g = ap.add_argument_group("robustness (the LiDAR faults also over MAVLink: uav-sim applies them)")
    g.add_argument("--lidar-noise", type=cli_args.non_negative_float, default=0.0, metavar="SIGMA_M",
                   help="Gaussian range noise on every return, sigma in metres")
    g.add_argument("--lidar-dropout", type=cli_args.fraction, default=0.0, metavar="FRACTION",
                   help="fraction of rays whose return is lost (reads as no return)")
    g.add_argument("--lidar-invalid", type=cli_args.fraction, default=0.0, metavar="FRACTION",
                   help="fraction of rays the sensor flags invalid (NaN); conditioned as the companion does "
                        "(held from the last scan; a scan over 20%% invalid is hovered through, not flown by "
                        "the policy)")
    g.add_argument("--control-delay-ms", type=cli_args.non_negative_float, default=0.0, metavar="MS",
                   help="setpoint transport delay (physics-tick resolution, 4.2 ms; in-process only)")
    g.add_argument("--response-spread", type=cli_args.fraction, default=0.0, metavar="S",
                   help="the autopilot's response drawn per episode from its seeds within S x the ranges of "
                        "simulator.world.perturb.RESPONSE_RANGES (velocity-loop gains, command delay; 0 = the "
                        "nominal vehicle, 1 = the full ranges; docs/vehicle.md); cascaded controller, "
                        "in-process only")
    g = ap.add_argument_group("the shield's extensions (not the paper's; docs/design.md §7), for every method "
                              "the env's shield flies, in-process and through the companion")
    g.add_argument("--shield-closing-horizon", type=cli_args.horizon_s, default=None, metavar="S",
                   help="meet each sector's range as it will be S seconds on at the rate it closed since the "
                        "last decision (at most 2; 0 off) (default, with --shield-repulsion unset too: each "
                        "network flies the shield it was trained with, every other method the paper's)")
    g.add_argument("--shield-repulsion", type=cli_args.fraction, default=None, metavar="R",
                   help="inside the safety distance push out at R x the shield's gain (0 off: the approach is "
                        "only stopped) (default: as --shield-closing-horizon's)")
    ap.add_argument("--sampled", action="store_true",
                    help="fly each network's stochastic policy, as its training rollouts did (its Gaussian, "
                         "the noise held as it was trained), not its mean; seeded per episode; in-process "
                         "only; rows are labelled METHOD~sampled")
    ap.add_argument("--controller", choices=["cascaded", "dsl-pid"], default="cascaded",
                    help="the vehicle's velocity controller (docs/vehicle.md), in-process and in uav-sim; "
                         "rows under dsl-pid are labelled METHOD@dsl-pid")
    ap.add_argument("--ray", metavar="ADDRESS", default=None,
                    help="fan out over a Ray cluster: its address, 'auto' (the running cluster) or "
                         "'local' (start one on this machine with --workers CPUs); default: a local "
                         "process pool")
    ap.add_argument("--figures", type=Path, metavar="DIR",
                    help="also write success bars and one trajectory comparison per scenario (PNG) (default: no figures)")
    ap.add_argument("--from-csv", type=Path, action="append", metavar="CSV",
                    help="summarise (and McNemar-compare) episodes.csv files of earlier runs instead of flying; "
                         "repeatable; --out then gets summary.json (naming the inputs) and summary.md, not a "
                         "copy of the episodes (default: fly the episodes)")
    ap.add_argument("--no-progress", action="store_true", help="no progress bar on stderr")
    args = ap.parse_args(argv)
    methods = [m.strip() for m in args.methods.split(",") if m.strip()]
    scenarios = [s.strip() for s in args.scenarios.split(",") if s.strip()]
    transports = [t.strip() for t in args.transport.split(",") if t.strip()]
    for t in transports:
        if t not in ("inprocess", "mavlink"):
            print(f"uav-eval: --transport: unknown transport {t!r}", file=sys.stderr)
            return 2
    from companion.core.errors import CompanionError

    built: dict = {}
    try:  # every input and output is checked here, before any worker starts
        args.out_hold = check_outputs(args)  # held while args lives: to the end of main
        if not args.from_csv:
            check_scenarios(scenarios)
            built = load_methods(methods, args.weights, args.backend)  # a bad name or weights file fails here
    except CompanionError as exc:
        print(f"uav-eval: {exc}", file=sys.stderr)
        return 2
    if "mavlink" in transports and not args.from_csv:
        from policies.evaluation.methods import network_methods

        flyable = ("goal-shield", *network_methods())  # the companion runs goal-shield and any learned network
        unsupported = [m for m in methods if m not in flyable]
        if unsupported:
            print(f"uav-eval: --transport mavlink flies {', '.join(flyable)}; not {', '.join(unsupported)} "
                  "(the planners run in-process only)", file=sys.stderr)
            return 2
    perturb = {k: v for k, v in (("lidar_noise_m", args.lidar_noise), ("lidar_dropout", args.lidar_dropout),
                                 ("lidar_invalid", args.lidar_invalid), ("control_delay_ms", args.control_delay_ms),
                                 ("response_spread", args.response_spread))
               if v}
    if args.controller != "cascaded":
        perturb["controller"] = args.controller
    if "control_delay_ms" in perturb and "mavlink" in transports:
        print("uav-eval: --control-delay-ms applies to --transport inprocess only (over MAVLink the link's own "
              "delay applies); the LiDAR faults apply to both", file=sys.stderr)
        return 2
    if args.sampled and not args.from_csv:
        from policies.evaluation.methods import SampledPolicy

        if "mavlink" in transports:
            print("uav-eval: --sampled applies to --transport inprocess only (the companion flies the mean)",
                  file=sys.stderr)
            return 2
        for m in methods:
            try:
                SampledPolicy(built[m])
            except CompanionError as exc:
                print(f"uav-eval: --sampled: --methods {m}: {exc}", file=sys.stderr)
                return 2
    if "response_spread" in perturb and ("mavlink" in transports or args.controller != "cascaded"):
        print("uav-eval: --response-spread applies to --transport inprocess and --controller cascaded only "
              "(it sets the cascaded controller's velocity-loop gains in the env)", file=sys.stderr)
        return 2
    from policies.runtime.runner import SHIELD_EXTENSIONS, shield_mismatch, trained_shield

    given = (args.shield_closing_horizon, args.shield_repulsion)
    if any(given) and "no-shield" in methods:
        print("uav-eval: --shield-closing-horizon, --shield-repulsion: the no-shield method flies without the "
              "shield; evaluate it in a run of its own", file=sys.stderr)
        return 2
    shields: dict[str, dict[str, float]] = {}  # per method, the extensions it flies (those on)
    for m in methods:
        meta = getattr(built.get(m), "metadata", None)
        if given == (None, None):
            shields[m] = trained_shield(meta)
            continue
        shields[m] = {k: float(v) for k, v in zip(SHIELD_EXTENSIONS, given, strict=True) if v}
        if meta is not None and (why := shield_mismatch(meta, shields[m])):
            print(f"uav-eval: warning: --methods {m}: {why} (--shield-closing-horizon, --shield-repulsion)",
                  file=sys.stderr)
    try:
        from simulator.world.env import EnvConfig

        EnvConfig(**perturb)
    except Exception as exc:  # pydantic names the bad value
        print(f"uav-eval: bad perturbation: {exc}", file=sys.stderr)
        return 2
    if args.sampled:
        perturb["sampled"] = True  # the policy's, not the env's: the chunks take it out
    rows: list[Row] = []
    calls: list[tuple] = []
    if not args.from_csv:
        calls = plan_calls(transports, methods, scenarios, args.instances, args.episodes, args.workers,
                           args.weights, perturb, args.backend, shields)
    else:
        try:
            rows = read_rows(args.from_csv)
        except (OSError, KeyError, ValueError, UnicodeDecodeError, csv.Error) as exc:
            print(f"uav-eval: --from-csv: {exc}", file=sys.stderr)
            return 2
        methods = sorted({r.method for r in rows})
        scenarios = sorted({r.scenario for r in rows})
    from tqdm import tqdm

    try:  # a cluster that cannot be joined is reported before the progress bar starts
        parts = ray_map(calls, args.ray, args.workers) if args.ray and calls else pool_map(calls, args.workers)
    except RuntimeError as exc:
        print(f"uav-eval: {exc}", file=sys.stderr)
        return 2
    bar = tqdm(total=sum(len(c[4]) for c in calls), unit="ep", disable=args.no_progress, file=sys.stderr)
    try:
        with stop_on_sigterm():
            for part in parts:
                rows += part
                bar.update(len(part))
    except RuntimeError as exc:
        bar.close()
        print(f"uav-eval: {exc}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        bar.close()
        return _interrupted(rows, bar.total, args.out)
    finally:
        parts.close()  # stops the workers (or Ray) now, not when the generator is collected
    bar.close()
    rows.sort(key=lambda r: (r.transport, r.method, r.scenario, r.instance, r.seed))
    summary = summarize(rows)
    condition = {"lidar_noise_m": args.lidar_noise, "lidar_dropout": args.lidar_dropout,
                 "lidar_invalid": args.lidar_invalid, "control_delay_ms": args.control_delay_ms,
                 "response_spread": args.response_spread, "controller": args.controller,
                 **{k: float(v or 0.0) for k, v in zip(SHIELD_EXTENSIONS, given, strict=True)}}
    for srow in summary:
        srow.update(condition)
        flown = shields.get(str(srow.get("method", "")).split("@")[0])
        if flown is not None:  # the shield this method flew (its trained one unless the flags set it)
            srow.update({k: flown.get(k, 0.0) for k in SHIELD_EXTENSIONS})
    report = sys.stderr if args.json == "-" else out  # stdout then carries the JSON document alone
    print_table(summary, report)
    agree = agreement(rows) if len({r.transport for r in rows}) > 1 else []
    for a in agree:
        print(f"agreement {a['method']} {a['scenario']}: the same outcome in both transports in "
              f"{100 * a['agreement']:.1f}% of {a['episodes']} episodes", file=report)
    tests = mcnemar_rows(rows)
    for t in tests:
        print(mcnemar_line(t), file=report)
    if args.out:
        args.out.mkdir(parents=True, exist_ok=True)
        if not args.from_csv:  # a merge's episodes are its input files: summarise, do not copy them
            write_rows(args.out / "episodes.csv", rows)
        (args.out / "summary.md").write_text(markdown_table(summary))
        sources = {"from_csv": [str(p) for p in args.from_csv]} if args.from_csv else {}
        (args.out / "summary.json").write_text(json.dumps({"summary": summary, "agreement": agree,
                                                                "mcnemar": tests, "condition": condition,
                                                                **sources}, indent=2))
    if args.figures:
        write_figures(args.figures, summary, methods, scenarios, args.weights, report)
    if args.json:
        # the bare summary rows (the documented --json shape); agreement / McNemar go to --out
        payload = json.dumps(summary if not agree else {"summary": summary, "agreement": agree}, indent=2)
        if args.json == "-":
            print(payload, file=out)
        else:
            Path(args.json).write_text(payload)
    return 0


def _interrupted(rows: list[Row], total: int, out_dir: Path | None) -> int:
    """Ctrl-C or SIGTERM while flying: the workers are stopped; the finished episodes are kept."""
    kept = ""
    if out_dir is not None and rows:
        out_dir.mkdir(parents=True, exist_ok=True)
        path = out_dir / "episodes.partial.csv"
        write_rows(path, sorted(rows, key=lambda r: (r.transport, r.method, r.scenario, r.instance, r.seed)))
        kept = f"; the finished episodes are in {path} (summarise them with --from-csv {path})"
    elif rows:
        kept = "; nothing written (no --out)"
    print(f"uav-eval: interrupted after {len(rows)} of {total} episodes, workers stopped{kept}",
          file=sys.stderr)
    return 130


if __name__ == "__main__":
    raise SystemExit(main())
