"""The timing runs of ``uav-bench`` (:mod:`policies.commands.uav_bench`): p50/p99, never
pass/fail — env steps/s, the companion's per-decision latency, uav-eval's scaling over workers,
a fresh process's start-up."""

from __future__ import annotations

import gc
import json
import os
import subprocess
import sys
import time
from types import SimpleNamespace
from typing import TextIO

import numpy as np

from policies.runtime.backends import DEFAULT_BACKEND


def pin_one_core() -> int | None:
    """Pin this process to one CPU so the number means 'one core'; returns the CPU."""
    if not hasattr(os, "sched_setaffinity"):
        return None
    cpu = min(os.sched_getaffinity(0))
    os.sched_setaffinity(0, {cpu})
    return cpu


def bench_env(scenario: str, steps: int, seed: int, warmup: int = 200) -> dict:
    """Step ``UAVNav-v0`` (a large scenario: its missions, ``MissionEnv``) with uniform random actions;
    time every step."""
    from simulator.world.env import UAVNavEnv
    from simulator.world.large_world import LARGE_PRESETS

    if scenario in LARGE_PRESETS:
        from simulator.world.mission_env import MissionEnv

        env = MissionEnv(scenario=scenario, timing=True)
    else:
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
        "steps_per_s_without_resets": steps / float(per_step.sum()),
        "step_ms_p50": 1e3 * float(np.percentile(per_step, 50)),
        "step_ms_p99": 1e3 * float(np.percentile(per_step, 99)),
        "breakdown": breakdown,
    }


def _record_frames(scenario: str, n: int, seed: int) -> list[tuple[bytes, object]]:
    """Fly the goal-shield baseline in-process and keep (LiDAR datagram, vehicle state)."""
    from companion.core import wire
    from policies.baselines.goal_shield import GoalShieldPolicy
    from simulator.world.env import UAVNavEnv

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
    from companion.core.decide import DecideStep
    from companion.core.mavlink import mavlink2
    from companion.core.pipeline import DecisionCore
    from companion.core.setpoint_wire import SetpointPacker
    from policies.runtime.runner import PolicyRunner, limit_torch_threads

    if weights == "untrained":  # torch's initialisation (the sparse engine's speed depends on the zeros)
        from policies.net.network import ActorNet, NetworkSpec

        runner = PolicyRunner(ActorNet(NetworkSpec()), backend=backend)
    else:
        runner = PolicyRunner.load(weights, backend=backend) if weights else PolicyRunner.load(backend=backend)
    limit_torch_threads(1)
    recorded = _record_frames(scenario, n + 50, seed)
    step = DecideStep(DecisionCore(frame_stack=runner.frames == 2), runner)  # as the companion decides
    gc.collect()  # as the companion does once loaded (companion.commands.companion)
    gc.freeze()
    packer = SetpointPacker(SimpleNamespace(mav=mavlink2.MAVLink(None, srcSystem=1, srcComponent=191)))
    goal = recorded[-1][1].position_ned_m + 3.0
    stages = {k: np.empty(n) for k in ("decode", "observation", "policy", "shield", "encode", "total")}
    pc = time.perf_counter
    marks: list[float] = []
    for i, (datagram, state) in enumerate(recorded):
        marks.clear()
        t0 = pc()
        frame = wire.decode(datagram)
        # stamps after conditioning the scan, observe, act, command (companion.core.decide)
        v = step.decide(frame.ranges_m, state, goal, marks=marks).velocity_ned_m_s
        t1, t2, t3, t4 = marks
        vn, ve, vd = v.tolist()  # as the link's OffboardStream.send_velocity packs it
        packer.pack((frame.stamp_us // 1000) & 0xFFFFFFFF, 1, 1, vn, ve, vd, frame.yaw_ned_rad)
        t5 = pc()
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


def _one_pool_run(calls: list[tuple], workers: int, on_chunk=None) -> tuple[dict, list]:
    from policies.evaluation.runs import pool_map

    t0 = time.time()
    chunks = []
    for chunk in pool_map([(_timed_chunk, *c) for c in calls], workers):
        chunks.append(chunk)
        if on_chunk is not None:
            on_chunk(len(chunk[3]))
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
    The episodes of every run must be identical apart from their timing column. A progress line
    on stderr counts the episodes of all the runs."""
    from companion.core.cli_args import ProgressLine
    from policies.evaluation.runs import load_methods, plan_calls

    load_methods(methods, weights, backend)  # as uav-eval: a bad name fails now, workers inherit imports
    plan = {w: plan_calls(["inprocess"], methods, scenarios, instances, episodes, w, weights, None, backend)
            for w in (1, workers)}
    runs, speedups, reference = [], [], None
    identical = True
    per_run = sum(len(c[4]) for c in plan[1])
    progress = ProgressLine("uav-bench scaling", f"{rounds} rounds of {per_run} episodes on 1 and on {workers} workers:",
                            2 * rounds * per_run, "episodes")
    done = [0]

    def _count(n: int) -> None:
        done[0] += n
        progress.update(done[0])

    progress.update(0)
    for r in range(rounds):
        order = (1, workers) if r % 2 == 0 else (workers, 1)
        walls = {}
        for w in order:
            run, rows = _one_pool_run(plan[w], w, _count)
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


def bench_startup(method: str, weights: str | None, backend: str, rounds: int) -> dict:
    """A fresh interpreter's start-up, ``rounds`` times: importing the policy code, loading
    ``method`` (building and self-checking the backend), and building and resetting the env.
    This is the serial part of every ``uav-eval`` and what a companion spends before its first
    decision; ``imported`` lists the heavy packages it pulled in
    (:mod:`policies.commands.startup_probe` is what each round runs)."""
    runs = []
    for _ in range(rounds):
        probe = [sys.executable, "-m", "policies.commands.startup_probe", method, weights or "-", backend]
        proc = subprocess.run(probe, capture_output=True, text=True, timeout=300, check=False)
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


def startup_table(result: dict, out: TextIO) -> None:
    print(f"{'round':>5s} {'import s':>8s} {'policy s':>8s} {'env s':>6s} {'total s':>7s}", file=out)
    for i, r in enumerate(result["runs"]):
        print(f"{i:5d} {r['import_s']:8.3f} {r['policy_s']:8.3f} {r['env_s']:6.3f} {r['total_s']:7.3f}", file=out)
    print(f"{result['method']} on {result['backend']}: median {result['total_p50_s']:.3f} s (import "
          f"{result['import_p50_s']:.3f}, policy {result['policy_p50_s']:.3f}, env {result['env_p50_s']:.3f}); "
          f"heavy imports: {', '.join(result['imported']) or 'none'}", file=out)


def emit(result: dict, json_path: str | None, out: TextIO, table=None) -> None:
    """The result as JSON on stdout (``json_path`` "-"), else as a table (``table(result, out)``,
    default: one line per key) and, with a path, also as a JSON file."""
    if json_path == "-":
        print(json.dumps(result, indent=2), file=out)
        return
    (table or key_table)(result, out)
    if json_path:
        with open(json_path, "w") as f:
            json.dump(result, f, indent=2)


def key_table(result: dict, out: TextIO) -> None:
    for k, v in result.items():
        if isinstance(v, dict):
            for kk, vv in v.items():
                print(f"  {kk:24s} {vv:10.2f}", file=out)
        elif isinstance(v, float):
            print(f"{k:26s} {v:10.3f}", file=out)
        else:
            print(f"{k:26s} {v!s:>10s}", file=out)


def scaling_table(result: dict, out: TextIO) -> None:
    print(f"{'round':>5s} {'workers':>7s} {'wall s':>8s} {'ep/s':>7s} {'busy ms/ep':>10s} {'start s':>7s} "
          f"{'tail s':>6s}", file=out)
    for r in result["runs"]:
        print(f"{r['round']:5d} {r['workers']:7d} {r['wall_s']:8.2f} {r['episodes_per_s']:7.2f} "
              f"{1e3 * r['busy_s_per_episode']:10.1f} {r['first_chunk_start_s']:7.2f} {r['last_worker_idle_s']:6.2f}",
              file=out)
    print(f"speed-up, {result['workers']} workers over 1: median {result['speedup_median']:.3f} "
          f"(rounds {', '.join(f'{x:.3f}' for x in result['speedups'])}); compute {result['compute_speedup']:.3f}; "
          f"{result['episodes']} episodes, identical: {result['identical_episodes']}", file=out)
