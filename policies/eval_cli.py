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
import logging
import os
import sys
import tempfile
from collections import defaultdict
from concurrent.futures import ProcessPoolExecutor, as_completed
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Any, TextIO

import numpy as np

from companion.core import cli_args
from policies.backends import BACKENDS, DEFAULT_BACKEND

log = logging.getLogger(__name__)


@dataclass(frozen=True)
class Row:
    method: str
    transport: str
    scenario: str
    instance: int
    seed: int
    outcome: str
    path_length_m: float
    steps: int
    shield_activations: int
    decision_ms: float
    #: the episode's summed shield correction M_sh (m/s); NaN over MAVLink and in older CSVs
    shield_correction_m_s: float = float("nan")


#: guided self-scheduling: each chunk takes 1/(CHUNK_SHARE × workers) of the episodes still
#: unplanned, so chunks start large and shrink to single episodes at the end, where a long last
#: chunk would leave the other worker idle (episodes differ in length); with the cache below a
#: chunk costs no set-up
CHUNK_SHARE = 4
#: and at most this many episodes, so the progress bar and its ETA move every few seconds
MAX_CHUNK = 50

#: per worker process: policies by (method, weights) and envs by their arguments, built once
#: and reused by every chunk the worker runs (each episode resets both from its seeds, so a
#: reused one gives the same rows as a fresh one; building them is what made 2 workers
#: scale worse than 2x)
_WORKER_CACHE: dict[tuple, Any] = {}


def _cached(key: tuple, build):
    if key not in _WORKER_CACHE:
        _WORKER_CACHE[key] = build()
    return _WORKER_CACHE[key]


def _inprocess_chunk(method: str, scenario: str, instance: int, seeds: list[int],
                     weights: str | None, perturb: dict | None = None,
                     backend: str = DEFAULT_BACKEND) -> list[Row]:
    os.environ.setdefault("OMP_NUM_THREADS", "1")
    from policies.episode import make_policy
    from policies.rollout import run_episode
    from policies.runner import limit_torch_threads
    from simulator.env import UAVNavEnv

    policy = _cached(("policy", method, weights, backend), lambda: make_policy(method, weights, backend))
    limit_torch_threads(1)  # only the torch backend imports torch
    frame_stack = getattr(policy, "frames", 2) == 2
    spec = getattr(policy, "spec", None)
    shield = spec is None or spec.variant != "no-shield"  # the ablation flies (and trained) without it
    extra = perturb or {}
    env = _cached(("env", scenario, frame_stack, shield, tuple(sorted(extra.items()))),
                  lambda: UAVNavEnv(scenario=scenario, split="test", frame_stack=frame_stack, shield=shield,
                                    **extra))
    label = row_label(method, extra)
    rows = []
    for seed in seeds:
        r = run_episode(env, policy, instance, seed)
        rows.append(Row(label, "inprocess", scenario, instance, seed, r.outcome, r.path_length_m, r.steps,
                        r.shield_activations, r.decision_ms_mean, r.shield_correction_total))
    return rows


def row_label(method: str, perturb: dict | None) -> str:
    """The method's name in the rows: ``method@controller`` when the vehicle's controller is not
    the default one, so runs under two controllers merge (``--from-csv``) as two methods and
    McNemar compares them episode by episode."""
    ctrl = (perturb or {}).get("controller")
    return f"{method}@{ctrl}" if ctrl else method


def _companion_args(method: str, weights: str | None) -> tuple[str, str | None, list[str]]:
    """``companion`` options for ``method``: a learned variant flies as ``--policy proposed``
    with its own weights file (the runner builds whatever network the file describes), and
    ``no-shield`` with ``--no-shield``, as in-process."""
    if method in ("goal-shield", "proposed"):
        return method, weights, []
    from policies.config import WEIGHTS_DIR

    path = weights or str(WEIGHTS_DIR / f"{method}.safetensors")
    return "proposed", path, ["--no-shield"] if method == "no-shield" else []


#: uav-eval's LiDAR perturbations as uav-sim flags (the same faults, simulator.perturb)
_SIM_FAULT_FLAGS = {"lidar_noise_m": "--lidar-noise", "lidar_dropout": "--lidar-dropout",
                    "lidar_invalid": "--lidar-invalid"}


def _mavlink_chunk(method: str, scenario: str, instance: int, seeds: list[int], weights: str | None,
                   perturb: dict | None = None, backend: str = DEFAULT_BACKEND) -> list[Row]:
    from simulator.fly import fly

    rows = []
    policy, weights, extra = _companion_args(method, weights)
    if policy == "proposed":
        extra = [*extra, "--backend", backend]
    sim_flags = [a for key, flag in _SIM_FAULT_FLAGS.items() if (perturb or {}).get(key)
                 for a in (flag, repr(float(perturb[key])))]
    if (perturb or {}).get("controller"):
        sim_flags += ["--controller", str(perturb["controller"])]
    label = row_label(method, perturb)
    for seed in seeds:
        with tempfile.TemporaryDirectory(prefix="uav-eval-") as tmp:
            out = fly(scenario, instance, seed, policy=policy, weights=weights, log_dir=Path(tmp),
                      extra_sim=sim_flags, extra_companion=extra)
            lat = []
            dec = Path(tmp) / "decisions.jsonl"
            if dec.exists():
                logged = map(json.loads, dec.read_text().splitlines())
                lat = [r["latency_ms"] for r in logged if r["watchdog"] == "ok"]  # policy decisions only
        sim = out.sim
        rows.append(Row(label, "mavlink", scenario, instance, seed, str(sim.get("outcome")),
                        float(sim.get("path_length_m", float("nan"))), int(sim.get("decisions", 0)),
                        -1, float(np.median(lat)) if lat else float("nan")))
    return rows


def load_methods(methods: list[str], weights: str | None, backend: str = DEFAULT_BACKEND) -> None:
    """Build every method's policy once, before any worker starts: a bad name or weights file
    fails here as a CompanionError naming the method (``--methods NAME: ...``), and workers
    forked afterwards inherit the imports."""
    from companion.core.errors import CompanionError
    from policies.episode import make_policy

    for m in methods:
        try:
            make_policy(m, weights, backend)
        except CompanionError as exc:
            raise CompanionError(f"--methods {m}: {exc}") from exc


def plan_calls(transports: list[str], methods: list[str], scenarios: list[str], instances: int, episodes: int,
               workers: int, weights: str | None = None, perturb: dict | None = None,
               backend: str = DEFAULT_BACKEND) -> list[tuple]:
    """The chunk calls of one evaluation, in order: ``(fn, method, scenario, instance, seeds,
    weights, perturb, backend)`` covering seeds 0..episodes-1 of every transport × method ×
    scenario × instance, sized by guided self-scheduling (``CHUNK_SHARE``, ``MAX_CHUNK``); a chunk never spans
    two of those groups. Which worker runs a chunk does not change its rows."""
    groups = [(t, m, sc, i) for t in transports for m in methods for sc in scenarios for i in range(instances)]
    remaining = len(groups) * episodes
    calls = []
    for t, m, sc, i in groups:
        seed = 0
        while seed < episodes:
            size = min(episodes - seed, MAX_CHUNK, max(1, -(-remaining // (CHUNK_SHARE * max(1, workers)))))
            calls.append((_inprocess_chunk if t == "inprocess" else _mavlink_chunk, m, sc, i,
                          list(range(seed, seed + size)), weights, perturb or {}, backend))
            seed += size
            remaining -= size
    return calls


def fly_episodes(method: str, scenarios: list[str], instances: int, episodes: int, workers: int,
                 weights: str | None = None, backend: str = DEFAULT_BACKEND) -> list[Row]:
    """In-process episodes of one method (``uav-eval``'s test episodes), sorted as uav-eval writes them."""
    calls = plan_calls(["inprocess"], [method], scenarios, instances, episodes, workers, weights, None, backend)
    rows = [r for part in _pool_map(calls, workers) for r in part]
    return sorted(rows, key=lambda r: (r.scenario, r.instance, r.seed))


def _pool_map(calls: list[tuple], workers: int):
    """Run chunk calls on a local process pool; yields each chunk's rows as it finishes."""
    with ProcessPoolExecutor(max_workers=max(1, workers)) as pool:
        futs = [pool.submit(fn, *a) for fn, *a in calls]
        for f in as_completed(futs):
            yield f.result()


def _ray_map(calls: list[tuple], address: str, workers: int):
    """Run chunk calls as Ray tasks (one CPU each); yields each chunk's rows as it finishes.

    Every chunk is fixed by its seeds, so the rows are the same as from the process pool."""
    try:
        import ray
    except ImportError as exc:
        raise RuntimeError('--ray needs Ray: pip install -e ".[ray]"') from exc
    kw = {"num_cpus": max(1, workers)} if address == "local" else {"address": address}
    host, sep, port = address.rpartition(":")
    if sep and port.isdigit() and address not in ("local", "auto"):
        # ray.init keeps retrying an unreachable GCS for minutes; fail fast with a clear error
        import socket

        try:
            with socket.create_connection((host.removeprefix("ray://") or "127.0.0.1", int(port)), timeout=3.0):
                pass
        except OSError as exc:
            raise RuntimeError(f"--ray {address}: cannot reach the cluster: {exc}") from exc
    try:
        ray.init(ignore_reinit_error=True, include_dashboard=False, log_to_driver=False, **kw)
    except (ConnectionError, ValueError, RuntimeError) as exc:
        raise RuntimeError(f"--ray {address}: cannot reach the cluster: {exc}") from exc
    try:
        task = ray.remote(num_cpus=1)(_call)
        pending = [task.remote(fn, *a) for fn, *a in calls]
        while pending:
            done, pending = ray.wait(pending, num_returns=1)
            yield ray.get(done[0])
    finally:
        ray.shutdown()


def _call(fn, *args):
    return fn(*args)


def check_scenarios(scenarios: list[str]) -> None:
    """Every name a known scenario, or a CompanionError naming ``--scenarios``."""
    from companion.core.errors import CompanionError
    from simulator.scenarios import scenario_names

    known = scenario_names()
    bad = [s for s in scenarios if s not in known]
    if bad or not scenarios:
        raise CompanionError(f"--scenarios: unknown scenario {', '.join(map(repr, bad)) or '(none given)'}; "
                             f"known: {', '.join(known)}")


def check_outputs(args: argparse.Namespace) -> None:
    """--out, --json and --figures writable, --from-csv readable, before anything is flown."""
    if args.out is not None:
        cli_args.output_dir(args.out, "--out")
    if args.json not in (None, "-"):
        cli_args.output_file(args.json, "--json")
    if args.figures is not None:
        cli_args.output_dir(args.figures, "--figures")
    for path in args.from_csv or []:
        cli_args.input_file(path, "--from-csv")


def read_rows(paths: list[Path]) -> list[Row]:
    """Rows of earlier runs' episodes.csv files (the columns ``Row`` writes); a file with no
    episodes or without those columns is a ValueError naming it."""
    rows: list[Row] = []
    for path in paths:
        before = len(rows)
        with open(path, newline="") as f:
            reader = csv.DictReader(f)
            missing = {"method", "transport", "scenario", "instance", "seed", "outcome"} - set(reader.fieldnames or [])
            if missing:
                raise ValueError(f"{path} is not a uav-eval episodes.csv (missing columns {', '.join(sorted(missing))})")
            for d in reader:
                rows.append(Row(d["method"], d["transport"], d["scenario"], int(d["instance"]), int(d["seed"]),
                                d["outcome"], float(d["path_length_m"]), int(d["steps"]),
                                int(d["shield_activations"]), float(d["decision_ms"]),
                                float(d.get("shield_correction_m_s") or "nan")))
        if len(rows) == before:
            raise ValueError(f"{path} holds no episodes")
    return rows


def summarize(rows: list[Row]) -> list[dict]:
    """Mean ± std over instances per (method, transport, scenario)."""
    groups: dict[tuple, dict[int, list[Row]]] = defaultdict(lambda: defaultdict(list))
    for r in rows:
        groups[(r.method, r.transport, r.scenario)][r.instance].append(r)
    out = []
    for (method, transport, scenario), by_inst in sorted(groups.items()):
        rates = {k: [] for k in ("goal", "collision", "timeout")}
        paths, ms = [], []
        for inst_rows in by_inst.values():
            n = len(inst_rows)
            for k in rates:
                rates[k].append(sum(r.outcome == k for r in inst_rows) / n)
            paths += [r.path_length_m for r in inst_rows if r.outcome == "goal"]
            ms += [r.decision_ms for r in inst_rows if np.isfinite(r.decision_ms)]
        out.append({
            "method": method, "transport": transport, "scenario": scenario,
            "instances": len(by_inst), "episodes": sum(len(v) for v in by_inst.values()),
            "success_rate": float(np.mean(rates["goal"])), "success_std": float(np.std(rates["goal"])),
            "collision_rate": float(np.mean(rates["collision"])),
            "collision_std": float(np.std(rates["collision"])),
            "timeout_rate": float(np.mean(rates["timeout"])), "timeout_std": float(np.std(rates["timeout"])),
            "path_length_m": float(np.mean(paths)) if paths else float("nan"),
            "decision_ms_p50": float(np.median(ms)) if ms else float("nan"),
        })
    return out


def agreement(rows: list[Row]) -> list[dict]:
    """Per (method, scenario): fraction of matched episodes whose outcomes agree across transports."""
    by_key: dict[tuple, dict[str, str]] = defaultdict(dict)
    for r in rows:
        by_key[(r.method, r.scenario, r.instance, r.seed)][r.transport] = r.outcome
    acc: dict[tuple, list[bool]] = defaultdict(list)
    for (method, scenario, _i, _s), outs in by_key.items():
        if len(outs) >= 2:
            acc[(method, scenario)].append(len(set(outs.values())) == 1)
    return [{"method": m, "scenario": s, "episodes": len(v), "agreement": float(np.mean(v))}
            for (m, s), v in sorted(acc.items())]


def mcnemar_rows(rows: list[Row]) -> list[dict]:
    """Two-sided exact McNemar on success between every two methods, per transport, over all
    matched episodes and per scenario."""
    from policies.stats import pairwise

    out: list[dict] = []
    for transport in sorted({r.transport for r in rows}):
        outcomes: dict[str, dict[tuple, bool]] = defaultdict(dict)
        for r in rows:
            if r.transport == transport:
                outcomes[r.method][(r.scenario, r.instance, r.seed)] = r.outcome == "goal"
        scenarios = sorted({r.scenario for r in rows})
        out += [{"transport": transport, **m.as_dict()}
                for m in pairwise(outcomes, scenarios if len(scenarios) > 1 else None)]
    return out


def _figures(folder: Path, summary: list[dict], methods: list[str], scenarios: list[str],
             weights: str | None, out: TextIO) -> None:
    """Success bars, and each scenario's first test episode (instance 0, seed 0) flown by
    every in-process method, as PNGs in ``folder``."""
    from policies.plots import fly_traced, plot_bars, plot_trajectories

    print(f"figure {plot_bars(summary, folder / 'success.png')}", file=out)
    for sc in scenarios:
        traces = [fly_traced(m, sc, 0, 0, weights=weights) for m in methods]
        path = plot_trajectories(traces, folder / f"trajectories-{sc}.png", f"scenario {sc}, instance 0, seed 0")
        print(f"figure {path}", file=out)


def _pm(rate: float, std: float, instances: int) -> str:
    """``rate ± std`` in %, the ± only where there is a spread to show (two or more instances)."""
    return f"{100 * rate:.2f} ± {100 * std:.2f}" if instances > 1 else f"{100 * rate:.2f}"


def _mean(values: list[float]) -> float:
    finite = [v for v in values if np.isfinite(v)]
    return float(np.mean(finite)) if finite else float("nan")


def markdown_table(summary: list[dict]) -> str:
    """The summary as a markdown table (mean ± std over instances, the ± shown from two
    instances on), one average per method and transport; the shape of docs/results.md."""
    lines = ["| scenario | method | transport | episodes | success % | collision % | timeout % | path m | ms p50 |",
             "|---|---|---|---|---|---|---|---|---|"]
    for s in sorted(summary, key=lambda r: (r["scenario"], r["transport"], -r["success_rate"])):
        n = s["instances"]
        lines.append(f"| {s['scenario']} | {s['method']} | {s['transport']} | {s['episodes']} "
                     f"| {_pm(s['success_rate'], s['success_std'], n)} "
                     f"| {_pm(s['collision_rate'], s['collision_std'], n)} "
                     f"| {_pm(s['timeout_rate'], s['timeout_std'], n)} "
                     f"| {s['path_length_m']:.2f} | {s['decision_ms_p50']:.3f} |")
    for m, t in sorted({(s["method"], s["transport"]) for s in summary}):
        rows = [s for s in summary if s["method"] == m and s["transport"] == t]
        lines.append(f"| **average** | {m} | {t} | {sum(r['episodes'] for r in rows)} "
                     f"| **{100 * _mean([r['success_rate'] for r in rows]):.2f}** "
                     f"| {100 * _mean([r['collision_rate'] for r in rows]):.2f} "
                     f"| {100 * _mean([r['timeout_rate'] for r in rows]):.2f} "
                     f"| {_mean([r['path_length_m'] for r in rows]):.2f} | |")
    return "\n".join(lines) + "\n"


def mcnemar_line(t: dict) -> str:
    """One McNemar comparison in words: who alone reached the goal in how many matched episodes."""
    return (f"mcnemar {t['first']} vs {t['second']} ({t['transport']}, {t['scope']}): of {t['matched']} "
            f"matched episodes only {t['first']} reached the goal in {t['only_first']}, only {t['second']} "
            f"in {t['only_second']}; exact two-sided p = {t['p_value']:.4g}")


def _table(summary: list[dict], out: TextIO) -> None:
    print(f"{'method':20s} {'transport':9s} {'scen':5s} {'n':>5s} {'success %':>13s} {'collision %':>13s} "
          f"{'timeout %':>12s} {'path m':>7s} {'ms p50':>7s}", file=out)
    for s in summary:
        n = s["instances"]
        print(f"{s['method']:20s} {s['transport']:9s} {s['scenario']:5s} {s['episodes']:5d} "
              f"{_pm(s['success_rate'], s['success_std'], n):>13s} "
              f"{_pm(s['collision_rate'], s['collision_std'], n):>13s} "
              f"{_pm(s['timeout_rate'], s['timeout_std'], n):>12s} "
              f"{s['path_length_m']:7.2f} {s['decision_ms_p50']:7.3f}", file=out)


def main(argv: list[str] | None = None, out: TextIO | None = None) -> int:
    out = out if out is not None else sys.stdout  # looked up per call, not bound at import
    ap = cli_args.ArgumentParser(prog="uav-eval", description=__doc__)
    ap.add_argument("--methods", default="proposed",
                    help="comma list: proposed, ppo (feedforward baseline), the ablations no-stack, no-lstm, "
                         "no-shield (each from policies/weights/<name>.safetensors), apf, rrt-dwa, ego-planner, "
                         "goal-shield, cost-to-go (privileged: sees the true obstacle field; the DAgger teacher)")
    ap.add_argument("--scenarios", default="a,b,c,d", help="comma list of scenarios (uav-fly --help lists them)")
    ap.add_argument("--instances", type=cli_args.positive_int, default=3, help="static layouts per scenario (instances 0..N-1)")
    ap.add_argument("--episodes", type=cli_args.positive_int, default=100, help="episodes per instance (seeds 0..N-1)")
    ap.add_argument("--workers", type=cli_args.positive_int, default=min(2, os.cpu_count() or 1), help="worker processes")
    ap.add_argument("--transport", default="inprocess", help="inprocess, mavlink, or both comma-separated")
    ap.add_argument("--weights", default=None, help="weights for the learned method (default: its shipped file)")
    ap.add_argument("--backend", choices=list(BACKENDS), default=DEFAULT_BACKEND,
                    help="what runs the learned methods' actor step (policies.runner; the companion's "
                         "--backend); the rows keep the method's name, so compare backends with --out "
                         "runs of their own")
    ap.add_argument("--json", metavar="PATH", help="summary rows as JSON ('-' = stdout)")
    ap.add_argument("--out", type=Path, help="directory for episodes.csv, summary.json and summary.md")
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
                        "simulator.perturb.RESPONSE_RANGES (velocity-loop gains, command delay; 0 = the "
                        "nominal vehicle, 1 = the full ranges; docs/vehicle.md); cascaded controller, "
                        "in-process only")
    ap.add_argument("--controller", choices=["cascaded", "dsl-pid"], default="cascaded",
                    help="the vehicle's velocity controller (docs/vehicle.md), in-process and in uav-sim; "
                         "rows under dsl-pid are labelled METHOD@dsl-pid")
    ap.add_argument("--ray", metavar="ADDRESS", default=None,
                    help="fan out over a Ray cluster: its address, 'auto' (the running cluster) or "
                         "'local' (start one on this machine with --workers CPUs); default: a local "
                         "process pool")
    ap.add_argument("--figures", type=Path, metavar="DIR",
                    help="also write success bars and one trajectory comparison per scenario (PNG)")
    ap.add_argument("--from-csv", type=Path, action="append", metavar="CSV",
                    help="summarise (and McNemar-compare) episodes.csv files of earlier runs instead of flying; "
                         "repeatable; --out then gets summary.json (naming the inputs) and summary.md, not a "
                         "copy of the episodes")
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

    try:  # every input and output is checked here, before any worker starts
        check_outputs(args)
        if not args.from_csv:
            check_scenarios(scenarios)
            load_methods(methods, args.weights, args.backend)  # a bad name or weights file fails here
    except CompanionError as exc:
        print(f"uav-eval: {exc}", file=sys.stderr)
        return 2
    if "mavlink" in transports and not args.from_csv:
        from policies.netspec import VARIANTS

        flyable = ("goal-shield", *VARIANTS)  # the companion runs goal-shield and any learned variant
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
    if "response_spread" in perturb and ("mavlink" in transports or args.controller != "cascaded"):
        print("uav-eval: --response-spread applies to --transport inprocess and --controller cascaded only "
              "(it sets the cascaded controller's velocity-loop gains in the env)", file=sys.stderr)
        return 2
    try:
        from simulator.env import EnvConfig

        EnvConfig(**perturb)
    except Exception as exc:  # pydantic names the bad value
        print(f"uav-eval: bad perturbation: {exc}", file=sys.stderr)
        return 2
    rows: list[Row] = []
    calls: list[tuple] = []
    if not args.from_csv:
        calls = plan_calls(transports, methods, scenarios, args.instances, args.episodes, args.workers,
                           args.weights, perturb, args.backend)
    else:
        try:
            rows = read_rows(args.from_csv)
        except (OSError, KeyError, ValueError, UnicodeDecodeError, csv.Error) as exc:
            print(f"uav-eval: --from-csv: {exc}", file=sys.stderr)
            return 2
        methods = sorted({r.method for r in rows})
        scenarios = sorted({r.scenario for r in rows})
    from tqdm import tqdm

    bar = tqdm(total=sum(len(c[4]) for c in calls), unit="ep", disable=args.no_progress, file=sys.stderr)
    try:
        for part in (_ray_map(calls, args.ray, args.workers) if args.ray else _pool_map(calls, args.workers)):
            rows += part
            bar.update(len(part))
    except RuntimeError as exc:
        bar.close()
        print(f"uav-eval: {exc}", file=sys.stderr)
        return 2
    bar.close()
    rows.sort(key=lambda r: (r.transport, r.method, r.scenario, r.instance, r.seed))
    summary = summarize(rows)
    condition = {"lidar_noise_m": args.lidar_noise, "lidar_dropout": args.lidar_dropout,
                 "lidar_invalid": args.lidar_invalid, "control_delay_ms": args.control_delay_ms,
                 "response_spread": args.response_spread, "controller": args.controller}
    for srow in summary:
        srow.update(condition)
    report = sys.stderr if args.json == "-" else out  # stdout then carries the JSON document alone
    _table(summary, report)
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
            with open(args.out / "episodes.csv", "w", newline="") as f:
                w = csv.DictWriter(f, fieldnames=list(asdict(rows[0]).keys()) if rows else ["method"])
                w.writeheader()
                for r in rows:
                    w.writerow(asdict(r))
        (args.out / "summary.md").write_text(markdown_table(summary))
        sources = {"from_csv": [str(p) for p in args.from_csv]} if args.from_csv else {}
        (args.out / "summary.json").write_text(json.dumps({"summary": summary, "agreement": agree,
                                                                "mcnemar": tests, "condition": condition,
                                                                **sources}, indent=2))
    if args.figures:
        _figures(args.figures, summary, methods, scenarios, args.weights, report)
    if args.json:
        # the bare summary rows (the documented --json shape); agreement / McNemar go to --out
        payload = json.dumps(summary if not agree else {"summary": summary, "agreement": agree}, indent=2)
        if args.json == "-":
            print(payload, file=out)
        else:
            Path(args.json).write_text(payload)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
