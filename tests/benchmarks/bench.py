"""Helpers of the benchmark suite: run a documented command in its own process."""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

BIN = Path(sys.executable).parent


def uav_bench(*args: str, timeout: float = 600.0) -> dict:
    """Run ``uav-bench ... --json -`` in a fresh process; its JSON result."""
    env = {**os.environ, "OMP_NUM_THREADS": "1", "MAVLINK20": "1"}
    proc = subprocess.run([str(BIN / "uav-bench"), *args, "--json", "-"], capture_output=True, text=True,
                          timeout=timeout, env=env, check=False)
    assert proc.returncode == 0, proc.stderr[-2000:]
    return json.loads(proc.stdout)


def report(name: str, **values: object) -> None:
    print(f"\n[benchmark] {name}: " + ", ".join(f"{k}={v}" for k, v in values.items()))
