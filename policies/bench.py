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
import gc
import json
import os
import subprocess
import sys
import time
from pathlib import Path
from types import SimpleNamespace
from typing import TextIO

import numpy as np

from companion.core import cli_args
from policies.backends import BACKENDS, DEFAULT_BACKEND


def _pin_one_core() -> int | None:
    """Pin this process to one CPU so the number means 'one core'; returns the CPU."""
    if not hasattr(os, "sched_setaffinity"):
        return None
    cpu = min(os.sched_getaffinity(0))
    os.sched_setaffinity(0, {cpu})
    return cpu


def bench_env(scenario: str, steps: int, seed: int, warmup: int = 200) -> dict:
    """Step ``UAVNav-v0`` with uniform random actions; time every step."""
    from simulator.env import UAVNavEnv

    env = UAVNavEnv(scenario=scenario, timing=True)
    rng = np.random.default_rng(seed)
    actions = rng.uniform(-1.0, 1.0, size=(steps + warmup, 3)).astype(np.float32)
    env.reset(seed=seed)
    for a in actions[:warmup]:
        _, _, term, trunc, _ = env.step(a)
        if term or trunc:
            env.reset()
    for k in env.timings:
        env.timings[k] = 0.0
    per_step = np.empty(steps)
    resets = 0
    t_start = time.perf_counter()
    for i, a in enumerate(actions[warmup:]):
        t0 = time.perf_counter()
        _, _, term, trunc, _ = env.step(a)
        per_step[i] = time.perf_counter() - t0
        if term or trunc:
            env.reset()
            resets += 1
    wall = time.perf_counter() - t_start
    breakdown = {f"{k}_us": 1e6 * v / steps for k, v in env.timings.items()}
    env.close()
    return {
        "scenario": scenario,
        "steps": steps,
        "episodes_ended": resets,
        "steps_per_s": steps / wall,
        "step_ms_p50": 1e3 * float(np.percentile(per_step, 50)),
        "step_ms_p99": 1e3 * float(np.percentile(per_step, 99)),
        "breakdown": breakdown,
    }


def _record_frames(scenario: str, n: int, seed: int) -> list[tuple[bytes, object]]:
    """Fly the goal-shield baseline in-process and keep (LiDAR datagram, vehicle state)."""
    from companion.core import wire
    from policies.baselines.goal_shield import GoalShieldPolicy
    from simulator.env import UAVNavEnv

    env = UAVNavEnv(scenario=scenario, split="test")
    pilot = GoalShieldPolicy()
    out: list[tuple[bytes, object]] = []
    obs, _ = env.reset(seed=seed)
    seq = 0
    while len(out) < n:
        snap = env.world.snapshot()
        state = snap.to_vehicle_state(env.world.time_s)
        out.append((wire.encode(env.last_ranges_m, seq, int(env.world.time_s * 1e6), state.yaw_ned_rad), state))
        seq += 1
        obs, _, term, trunc, _ = env.step(pilot.act(obs))
        if term or trunc:
            obs, _ = env.reset()
    env.close()
    return out


def bench_latency(weights: str | None, backend: str, n: int, seed: int, scenario: str = "a") -> dict:
    """Time each stage of one decision as the companion runs it, on recorded frames."""
    from companion.core import wire
    from companion.core.lidar import fill_invalid
    from companion.core.pipeline import DecisionCore
    from companion.mavlink import mavlink2
    from companion.setpoint_wire import SetpointPacker
    from policies.runner import PolicyRunner, limit_torch_threads

    if weights == "untrained":  # torch's initialisation (the sparse engine's speed depends on the zeros)
        from policies.network import ActorNet, NetworkSpec

        runner = PolicyRunner(ActorNet(NetworkSpec()), backend=backend)
    else:
        runner = PolicyRunner.load(weights, backend=backend) if weights else PolicyRunner.load(backend=backend)
    limit_torch_threads(1)
    recorded = _record_frames(scenario, n + 50, seed)
    core = DecisionCore(frame_stack=runner.frames == 2)
    gc.collect()  # as the companion does once loaded (companion.cli)
    gc.freeze()
    packer = SetpointPacker(SimpleNamespace(mav=mavlink2.MAVLink(None, srcSystem=1, srcComponent=191)))
    goal = recorded[-1][1].position_ned_m + 3.0
    stages = {k: np.empty(n) for k in ("decode", "observation", "policy", "shield", "encode", "total")}
    prev = None
    pc = time.perf_counter
    for i, (datagram, state) in enumerate(recorded):
        t0 = pc()
        frame = wire.decode(datagram)
        ranges, _bad = fill_invalid(frame.ranges_m, prev)
        t1 = pc()
        obs = core.observe(ranges, state, goal)
        t2 = pc()
        action = runner.act(obs.as_dict())
        t3 = pc()
        _a, cmd = core.command(action)
        v = cmd.velocity_ned_m_s(frame.yaw_ned_rad)
        t4 = pc()
        vn, ve, vd = v.tolist()  # as MavlinkLink.send_velocity packs it
        packer.pack((frame.stamp_us // 1000) & 0xFFFFFFFF, 1, 1, vn, ve, vd, frame.yaw_ned_rad)
        t5 = pc()
        prev = ranges
        j = i - 50
        if j >= 0:
            for k, dt in zip(stages, (t1 - t0, t2 - t1, t3 - t2, t4 - t3, t5 - t4, t5 - t0), strict=True):
                stages[k][j] = dt
    ms = {k: 1e3 * v for k, v in stages.items()}
    return {
        "backend": runner.backend,
        "backend_requested": backend,
        "agreement_max_abs": runner.agreement_max_abs,
        "p50_ms": float(np.percentile(ms["policy"], 50)),
        "p99_ms": float(np.percentile(ms["policy"], 99)),
        "pipeline_p50_ms": float(np.percentile(ms["total"], 50)),
        "pipeline_p99_ms": float(np.percentile(ms["total"], 99)),
        "stages_p50_ms": {k: float(np.percentile(v, 50)) for k, v in ms.items() if k != "total"},
        "decisions": n,
        "threads": runner.threads,
    }


def _timed_chunk(fn, *args) -> tuple[int, float, float, list]:
    """Run one evaluation chunk in a pool worker: (pid, start, end, rows), wall-clock times."""
    t0 = time.time()
    rows = fn(*args)
    return os.getpid(), t0, time.time(), rows


def _one_pool_run(calls: list[tuple], workers: int) -> tuple[dict, list]:
    from policies.eval_cli import _pool_map

    t0 = time.time()
    chunks = list(_pool_map([(_timed_chunk, *c) for c in calls], workers))
    wall = time.time() - t0
    by_pid: dict[int, list[tuple[float, float]]] = {}
    rows = []
    for pid, start, end, part in chunks:
        by_pid.setdefault(pid, []).append((start, end))
        rows += part
    busy = sum(end - start for spans in by_pid.values() for start, end in spans)
    return {
        "workers": workers,
        "wall_s": wall,
        "episodes_per_s": len(rows) / wall,
        # the pool's own cost: forking, each worker's first policy/env build is inside its first chunk
        "first_chunk_start_s": min(s for spans in by_pid.values() for s, _ in spans) - t0,
        "last_worker_idle_s": max(e for spans in by_pid.values() for _, e in spans)
        - min(max(e for _, e in spans) for spans in by_pid.values()),
        "busy_s_per_episode": busy / len(rows),
        "processes": len(by_pid),
    }, rows


def bench_scaling(methods: list[str], scenarios: list[str], instances: int, episodes: int, workers: int,
                  rounds: int, weights: str | None = None, backend: str = DEFAULT_BACKEND) -> dict:
    """``uav-eval``'s in-process episodes on a fresh process pool of 1 worker and of ``workers``,
    alternated (1, N, N, 1, 1, N, ...: this VM's speed drifts by minutes, so each pair is
    measured side by side); the speed-up of a round is its 1-worker wall over its N-worker wall.
    The episodes of every run must be identical apart from their timing column."""
    from policies.eval_cli import load_methods, plan_calls

    load_methods(methods, weights, backend)  # as uav-eval: a bad name fails now, workers inherit imports
    plan = {w: plan_calls(["inprocess"], methods, scenarios, instances, episodes, w, weights, None, backend)
            for w in (1, workers)}
    runs, speedups, reference = [], [], None
    identical = True
    for r in range(rounds):
        order = (1, workers) if r % 2 == 0 else (workers, 1)
        walls = {}
        for w in order:
            run, rows = _one_pool_run(plan[w], w)
            run["round"] = r
            runs.append(run)
            walls[w] = run["wall_s"]
            key = sorted((x.method, x.scenario, x.instance, x.seed, x.outcome, round(x.path_length_m, 9), x.steps,
                          x.shield_activations) for x in rows)
            reference = reference or key
            identical &= key == reference
        speedups.append(walls[1] / walls[workers])
    one = [x for x in runs if x["workers"] == 1]
    many = [x for x in runs if x["workers"] == workers]
    return {
        "workers": workers,
        "episodes": len(reference or []),
        "rounds": rounds,
        "speedup_median": float(np.median(speedups)),
        "speedups": speedups,
        # the same ratio from the time the workers spent inside chunks: what the hardware gave,
        # without the pool's start-up and the last chunk's wait
        "compute_speedup": workers * float(np.median([x["busy_s_per_episode"] for x in one]))
        / float(np.median([x["busy_s_per_episode"] for x in many])),
        "identical_episodes": bool(identical),
        "runs": runs,
        "cpus": len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else os.cpu_count(),
    }


#: run in a fresh interpreter by bench_startup: what a companion or an uav-eval worker does first
_STARTUP_CODE = """
import json, sys, time
t0 = time.perf_counter()
from policies.episode import make_policy
t1 = time.perf_counter()
policy = make_policy(sys.argv[1], None if sys.argv[2] == "-" else sys.argv[2], sys.argv[3])
t2 = time.perf_counter()
from simulator.env import UAVNavEnv
env = UAVNavEnv(scenario="a", split="test", frame_stack=getattr(policy, "frames", 2) == 2)
env.reset(seed=0)
t3 = time.perf_counter()
from policies.cli_guard import TRAINING_PACKAGES
heavy = TRAINING_PACKAGES | {"ml_dtypes"}  # (ml_dtypes: what made importing onnx slow)
print(json.dumps({"import_s": t1 - t0, "policy_s": t2 - t1, "env_s": t3 - t2, "total_s": t3 - t0,
                  "backend": getattr(policy, "backend", None),
                  "imported": sorted(m for m in heavy if m in sys.modules)}))
"""


def bench_startup(method: str, weights: str | None, backend: str, rounds: int) -> dict:
    """A fresh interpreter's start-up, ``rounds`` times: importing the policy code, loading
    ``method`` (building and self-checking the backend), and building and resetting the env.
    This is the serial part of every ``uav-eval`` and what a companion spends before its first
    decision; ``imported`` lists the heavy packages it pulled in."""
    runs = []
    for _ in range(rounds):
        proc = subprocess.run([sys.executable, "-c", _STARTUP_CODE, method, weights or "-", backend],
                              capture_output=True, text=True, timeout=300, check=False)
        if proc.returncode != 0:
            raise RuntimeError(f"start-up run failed: {(proc.stderr.strip().splitlines() or ['no output'])[-1]}")
        runs.append(json.loads(proc.stdout.strip().splitlines()[-1]))
    stages = ("import_s", "policy_s", "env_s", "total_s")
    return {
        "method": method,
        "backend": runs[0]["backend"],
        "rounds": rounds,
        **{f"{k[:-2]}_p50_s": float(np.median([r[k] for r in runs])) for k in stages},
        "total_max_s": float(max(r["total_s"] for r in runs)),
        "imported": runs[0]["imported"],
        "runs": runs,
    }


def _startup_table(result: dict, out: TextIO) -> None:
    print(f"{'round':>5s} {'import s':>8s} {'policy s':>8s} {'env s':>6s} {'total s':>7s}", file=out)
    for i, r in enumerate(result["runs"]):
        print(f"{i:5d} {r['import_s']:8.3f} {r['policy_s']:8.3f} {r['env_s']:6.3f} {r['total_s']:7.3f}", file=out)
    print(f"{result['method']} on {result['backend']}: median {result['total_p50_s']:.3f} s (import "
          f"{result['import_p50_s']:.3f}, policy {result['policy_p50_s']:.3f}, env {result['env_p50_s']:.3f}); "
          f"heavy imports: {', '.join(result['imported']) or 'none'}", file=out)


def _emit(result: dict, json_path: str | None, out: TextIO, table=None) -> None:
    """The result as JSON on stdout (``json_path`` "-"), else as a table (``table(result, out)``,
    default: one line per key) and, with a path, also as a JSON file."""
    if json_path == "-":
        print(json.dumps(result, indent=2), file=out)
        return
    (table or _key_table)(result, out)
    if json_path:
        with open(json_path, "w") as f:
            json.dump(result, f, indent=2)


def _key_table(result: dict, out: TextIO) -> None:
    for k, v in result.items():
        if isinstance(v, dict):
            for kk, vv in v.items():
                print(f"  {kk:24s} {vv:10.2f}", file=out)
        elif isinstance(v, float):
            print(f"{k:26s} {v:10.3f}", file=out)
        else:
            print(f"{k:26s} {v!s:>10s}", file=out)


def _scaling_table(result: dict, out: TextIO) -> None:
    print(f"{'round':>5s} {'workers':>7s} {'wall s':>8s} {'ep/s':>7s} {'busy ms/ep':>10s} {'start s':>7s} "
          f"{'tail s':>6s}", file=out)
    for r in result["runs"]:
        print(f"{r['round']:5d} {r['workers']:7d} {r['wall_s']:8.2f} {r['episodes_per_s']:7.2f} "
              f"{1e3 * r['busy_s_per_episode']:10.1f} {r['first_chunk_start_s']:7.2f} {r['last_worker_idle_s']:6.2f}",
              file=out)
    print(f"speed-up, {result['workers']} workers over 1: median {result['speedup_median']:.3f} "
          f"(rounds {', '.join(f'{x:.3f}' for x in result['speedups'])}); compute {result['compute_speedup']:.3f}; "
          f"{result['episodes']} episodes, identical: {result['identical_episodes']}", file=out)


def _train(args: argparse.Namespace, out: TextIO) -> int:
    from policies.cli_guard import require_training

    missing = require_training("uav-bench train")
    if missing is not None:
        return missing
    from companion.core.errors import ConfigError
    from policies.bench_train import bench_train, train_table

    if args.config is not None and not args.config.is_file():
        print(f"uav-bench train: --config: no such file: {args.config}", file=sys.stderr)
        return 2
    try:
        result = bench_train(args.config, args.overrides, args.updates, stock=not args.no_stock)
    except (ConfigError, ValueError) as exc:
        print(f"uav-bench train: {exc}", file=sys.stderr)
        return 2
    _emit(result, args.json, out, train_table)
    return 0


def _response(args: argparse.Namespace, out: TextIO) -> int:
    from simulator.response import format_table, response_table
    from simulator.world import CONTROLLERS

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
    _emit(result, args.json, out, lambda r, o: print(format_table(r), file=o))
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
    e.add_argument("--json", metavar="PATH", help="write JSON ('-' = stdout instead of the table)")
    lat = sub.add_parser("latency", help="per-decision companion pipeline latency, one thread")
    lat.add_argument("--weights", default=None, help="default: the shipped policy; 'untrained' = random init")
    lat.add_argument("--backend", choices=list(BACKENDS), default=DEFAULT_BACKEND,
                     help="what runs the actor step (policies.runner): torch fp32, onnxruntime fp32, "
                          "onnxruntime with the int8 5,775→256 layer, sparse (exact fp32 skipping zero "
                          "activations), sparse-int16 (the same with int16 dense layers; the companion's "
                          "default), sparse-int8 (int8 dense layers, a wider error budget), or auto "
                          "(the first that agrees)")
    lat.add_argument("--decisions", type=cli_args.positive_int, default=2000, help="timed decisions")
    lat.add_argument("--seed", type=cli_args.non_negative_int, default=0, help="episode seed of the recording")
    lat.add_argument("--no-pin", action="store_true")
    lat.add_argument("--json", metavar="PATH")
    sc = sub.add_parser("scaling", help="uav-eval throughput with 1 worker against N, alternated rounds")
    sc.add_argument("--methods", default="proposed")
    sc.add_argument("--scenarios", default="a")
    sc.add_argument("--instances", type=cli_args.positive_int, default=1, help="instances per scenario")
    sc.add_argument("--episodes", type=cli_args.positive_int, default=150, help="episodes per instance")
    sc.add_argument("--workers", type=cli_args.positive_int, default=2, help="workers of the N-worker runs (>= 2)")
    sc.add_argument("--rounds", type=cli_args.positive_int, default=4, help="1-worker / N-worker pairs, order alternated")
    sc.add_argument("--weights", default=None)
    sc.add_argument("--backend", choices=list(BACKENDS), default=DEFAULT_BACKEND)
    sc.add_argument("--json", metavar="PATH")
    st = sub.add_parser("startup", help="a fresh process's policy load and env build, repeated")
    st.add_argument("--method", default="proposed")
    st.add_argument("--weights", default=None)
    st.add_argument("--backend", choices=list(BACKENDS), default=DEFAULT_BACKEND)
    st.add_argument("--rounds", type=cli_args.positive_int, default=5, help="fresh processes timed")
    st.add_argument("--json", metavar="PATH")
    tr = sub.add_parser("train", help="uav-train's env steps/s and update FLOP/s beside stock sb3-contrib")
    tr.add_argument("--config", type=Path, help="uav-train TOML (default: uav-train's defaults)")
    tr.add_argument("--set", dest="overrides", action="append", default=[], metavar="KEY=VALUE",
                    help="override a uav-train config field, as uav-train --set")
    tr.add_argument("--updates", type=cli_args.positive_int, default=4,
                    help="PPO updates per run (default 4: one validation at the default "
                         "evaluation.every_updates)")
    tr.add_argument("--no-stock", action="store_true", help="skip the stock RecurrentPPO run")
    tr.add_argument("--json", metavar="PATH")
    rs = sub.add_parser("response", help="velocity step, reversal and climb response per controller "
                                         "(simulator.response; docs/vehicle.md)")
    rs.add_argument("--controller", default="cascaded,dsl-pid",
                    help="comma-separated controllers: cascaded, dsl-pid")
    rs.add_argument("--json", metavar="PATH", help="write JSON ('-' = stdout, the table to stderr)")
    args = ap.parse_args(argv)
    from companion.core.errors import CompanionError

    try:  # inputs and outputs checked before any timing starts
        if getattr(args, "json", None) not in (None, "-"):
            cli_args.output_file(args.json, "--json")
        if args.what == "env":
            from simulator.scenarios import scenario_names

            if args.scenario not in scenario_names():
                raise CompanionError(f"--scenario: unknown scenario {args.scenario!r}; known: "
                                     f"{', '.join(scenario_names())}")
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
        _emit(result, args.json, out, _startup_table)
        return 0
    if args.what == "scaling":
        if args.workers < 2 or args.rounds < 1 or args.episodes < 1 or args.instances < 1:
            print("uav-bench scaling: --workers must be >= 2; --rounds, --episodes, --instances >= 1",
                  file=sys.stderr)
            return 2
        from companion.core.errors import CompanionError

        try:
            result = bench_scaling([m.strip() for m in args.methods.split(",") if m.strip()],
                                   [s.strip() for s in args.scenarios.split(",") if s.strip()], args.instances,
                                   args.episodes, args.workers, args.rounds, args.weights, args.backend)
        except CompanionError as exc:
            print(f"uav-bench scaling: {exc}", file=sys.stderr)
            return 2
        _emit(result, args.json, out, _scaling_table)
        return 0
    if args.what == "latency":
        cpu = None if args.no_pin else _pin_one_core()
        result = bench_latency(args.weights, args.backend, args.decisions, args.seed)
        result["cpu"] = cpu
        _emit(result, args.json, out)
    if args.what == "env":
        cpu = None if args.no_pin else _pin_one_core()
        result = bench_env(args.scenario, args.steps, args.seed)
        result["cpu"] = cpu
        _emit(result, args.json, out)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
