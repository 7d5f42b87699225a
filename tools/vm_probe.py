#!/usr/bin/env python3
"""How much this machine gives two processes, independent of the project's code.

    .venv/bin/python tools/vm_probe.py --rounds 2

Each kernel runs alone on CPU 0, alone on CPU 1, then once on each at the same time (pinned
with sched_setaffinity). ``ratio`` is the throughput of the pair over the mean throughput
alone: 2.0 on two independent cores. ``uav-bench scaling``'s speed-up cannot exceed what
this shows for kernels like the evaluation's (numpy and compiled loops over a few MB), so
run it beside a scaling measurement to tell the machine's ceiling from the software's loss.

Kernels: ``spin`` (a pure-Python loop, registers only), ``l2`` (numpy over 256 KB),
``mem`` (copies of 64 MB arrays), ``gather`` (random reads over 32 MB).
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import time

KERNELS = ("spin", "l2", "mem", "gather")


def run_kernel(kind: str) -> float:
    import numpy as np

    t0 = time.perf_counter()
    if kind == "spin":
        x = 0
        for i in range(30_000_000):
            x += i
    elif kind == "l2":
        a = np.random.rand(32_768)
        b = np.empty_like(a)
        for _ in range(60_000):
            np.multiply(a, 0.5, out=b)
            np.add(b, 0.25, out=a)
    elif kind == "mem":
        a = np.random.rand(8_000_000)
        b = np.empty_like(a)
        for _ in range(150):
            np.copyto(b, a)
            np.copyto(a, b)
    elif kind == "gather":
        a = np.random.rand(4_000_000)
        idx = np.random.randint(0, a.size, 2_000_000)
        for _ in range(60):
            a[idx].sum()
    else:
        raise ValueError(f"unknown kernel {kind!r}; expected one of {KERNELS}")
    return time.perf_counter() - t0


def _start(kind: str, cpu: int) -> subprocess.Popen:
    return subprocess.Popen([sys.executable, __file__, "--child", kind, "--cpu", str(cpu)],
                            stdout=subprocess.PIPE, text=True)


def _seconds(proc: subprocess.Popen) -> float:
    out, _ = proc.communicate(timeout=600)
    if proc.returncode != 0:
        raise RuntimeError(f"probe child failed (rc {proc.returncode})")
    return float(out.strip())


def probe(kind: str, cpus: tuple[int, int]) -> dict:
    alone = [_seconds(_start(kind, c)) for c in cpus]
    pair = [_start(kind, c) for c in cpus]
    together = [_seconds(p) for p in pair]
    ratio = sum(1.0 / t for t in together) / (sum(1.0 / t for t in alone) / len(alone))
    return {"kernel": kind, "alone_s": alone, "together_s": together, "ratio": ratio,
            "utc": time.strftime("%H:%M:%S", time.gmtime())}


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--rounds", type=int, default=1)
    ap.add_argument("--kernels", default=",".join(KERNELS))
    ap.add_argument("--json", metavar="PATH", help="also write the rows as JSON")
    ap.add_argument("--child", help=argparse.SUPPRESS)
    ap.add_argument("--cpu", type=int, help=argparse.SUPPRESS)
    args = ap.parse_args()
    if args.child:
        os.sched_setaffinity(0, {args.cpu})
        print(run_kernel(args.child))
        return 0
    cpus = sorted(os.sched_getaffinity(0))
    if len(cpus) < 2:
        print("vm_probe: needs two CPUs", file=sys.stderr)
        return 2
    kinds = [k.strip() for k in args.kernels.split(",") if k.strip()]
    bad = [k for k in kinds if k not in KERNELS]
    if bad or args.rounds < 1:
        print(f"vm_probe: --kernels from {KERNELS}, --rounds >= 1 (got {bad or args.rounds})", file=sys.stderr)
        return 2
    rows = []
    alone = [f"alone cpu{c}" for c in cpus[:2]]
    print(f"{'utc':>8s} {'kernel':>6s} {alone[0]:>11s} {alone[1]:>11s} {'together':>13s} {'ratio':>6s}")
    for _ in range(args.rounds):
        for k in kinds:
            r = probe(k, (cpus[0], cpus[1]))
            rows.append(r)
            print(f"{r['utc']:>8s} {k:>6s} {r['alone_s'][0]:11.3f} {r['alone_s'][1]:11.3f} "
                  f"{r['together_s'][0]:6.3f},{r['together_s'][1]:6.3f} {r['ratio']:6.3f}", flush=True)
    if args.json:
        with open(args.json, "w") as f:
            json.dump(rows, f, indent=2)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
