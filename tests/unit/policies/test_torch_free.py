"""The flight-time path never imports torch or the onnx package: the companion's policy load,
uav-eval's in-process chunk for every learned variant and baseline, and uav-bench latency.

Run in a fresh interpreter, since the test session itself has imported both."""

from __future__ import annotations

import subprocess
import sys

import pytest

CODE = """
import sys
from companion.policy import load_policy
from policies.bench import bench_latency
from policies.eval_cli import _inprocess_chunk, load_methods

runner = load_policy("proposed")
load_methods(["proposed", "ppo", "no-lstm", "no-stack", "no-shield", "goal-shield", "apf", "rrt-dwa"], None)
rows = _inprocess_chunk("proposed", "a", 0, [0], None)
lat = bench_latency(None, "sparse-int16", 60, 0)
heavy = sorted(m for m in ("torch", "onnx", "stable_baselines3", "sb3_contrib", "ml_dtypes") if m in sys.modules)
print(runner.backend, rows[0].outcome, lat["backend"], lat["threads"], heavy)
"""


@pytest.mark.slow
def test_flight_path_imports_neither_torch_nor_onnx() -> None:
    out = subprocess.run([sys.executable, "-c", CODE], capture_output=True, text=True, timeout=300, check=False)
    assert out.returncode == 0, out.stderr[-3000:]
    backend, outcome, bench_backend, threads, heavy = out.stdout.strip().splitlines()[-1].split(" ", 4)
    assert backend == bench_backend == "sparse-int16" and threads == "1"
    assert outcome in ("goal", "collision", "timeout")
    assert heavy == "[]", heavy
