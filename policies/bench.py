"""``uav-bench``: timing runs that report p50/p99, never pass/fail.

    uav-bench env --scenario c --json -        env steps/s with a random policy, one core
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import time
from typing import TextIO

import numpy as np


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


def _emit(result: dict, json_path: str | None, out: TextIO) -> None:
    if json_path == "-":
        print(json.dumps(result, indent=2), file=out)
        return
    for k, v in result.items():
        if isinstance(v, dict):
            for kk, vv in v.items():
                print(f"  {kk:24s} {vv:10.2f}", file=out)
        elif isinstance(v, float):
            print(f"{k:26s} {v:10.3f}", file=out)
        else:
            print(f"{k:26s} {v!s:>10s}", file=out)
    if json_path:
        with open(json_path, "w") as f:
            json.dump(result, f, indent=2)


def main(argv: list[str] | None = None, out: TextIO = sys.stdout) -> int:
    ap = argparse.ArgumentParser(prog="uav-bench", description=__doc__,
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    sub = ap.add_subparsers(dest="what", required=True)
    e = sub.add_parser("env", help="env steps per second, random policy, one core")
    e.add_argument("--scenario", default="c")
    e.add_argument("--steps", type=int, default=5000)
    e.add_argument("--seed", type=int, default=0)
    e.add_argument("--no-pin", action="store_true", help="do not pin to one CPU")
    e.add_argument("--json", metavar="PATH", help="write JSON ('-' = stdout instead of the table)")
    args = ap.parse_args(argv)
    if args.what == "env":
        cpu = None if args.no_pin else _pin_one_core()
        result = bench_env(args.scenario, args.steps, args.seed)
        result["cpu"] = cpu
        _emit(result, args.json, out)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
