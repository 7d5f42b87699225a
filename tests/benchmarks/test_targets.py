"""The project's speed and latency targets, measured as docs/benchmarks.md does.

    .venv/bin/python -m pytest tests/benchmarks -s -m benchmark   # ~4 minutes on 2 cores, nothing else running

Not part of the default test run (``testpaths``); ``-m benchmark`` because the default ``-m``
(pyproject's addopts) leaves out the ``slow`` tests, and these are. Each benchmark runs the documented command
(``uav-bench``, or ``simulator.flight`` for the two real processes) in its own process, a few
times: speed and latency take the best round (noise on a shared VM only ever slows a run
down), worker scaling the median of alternated 1-worker / 2-worker pairs. With ``-s`` the
numbers are printed, to be read against docs/benchmarks.md.
"""

from __future__ import annotations

import numpy as np
import pytest

from .bench import report, uav_bench

pytestmark = [pytest.mark.benchmark, pytest.mark.slow]

ROUNDS = 3


def test_env_steps_per_second_scenario_c_one_core() -> None:
    """Target: >= 2,000 env steps/s on one core in scenario c (33 obstacles, full LiDAR)."""
    runs = [uav_bench("env", "--scenario", "c", "--steps", "10000") for _ in range(ROUNDS)]
    best = max(runs, key=lambda r: r["steps_per_s"])
    report("env c", steps_per_s=[round(r["steps_per_s"]) for r in runs], step_ms_p99=round(best["step_ms_p99"], 3))
    assert best["steps_per_s"] >= 2000.0


def test_actor_and_pipeline_latency() -> None:
    """Targets: actor p50 <= 0.25 ms, p99 <= 0.5 ms; one whole decision (decode,
    observation, policy, shield, encode) p50 <= 0.3 ms, p99 <= 0.6 ms, one thread."""
    runs = [uav_bench("latency", "--decisions", "3000") for _ in range(ROUNDS)]
    best = min(runs, key=lambda r: r["pipeline_p50_ms"])
    report("latency", backend=best["backend"], actor_p50=[round(r["p50_ms"], 3) for r in runs],
           actor_p99=[round(r["p99_ms"], 3) for r in runs],
           pipeline_p50=[round(r["pipeline_p50_ms"], 3) for r in runs],
           pipeline_p99=[round(r["pipeline_p99_ms"], 3) for r in runs])
    assert min(r["p50_ms"] for r in runs) <= 0.25
    assert min(r["p99_ms"] for r in runs) <= 0.5
    assert best["pipeline_p50_ms"] <= 0.3
    assert min(r["pipeline_p99_ms"] for r in runs) <= 0.6


def test_startup_loads_the_policy_without_torch() -> None:
    """The serial start-up: a fresh process imports the flight code, loads and checks the
    shipped policy and builds the env in <= 2 s (median of 5; ~3.5 s while the load imported
    torch and onnx), importing neither."""
    result = uav_bench("startup", "--rounds", "5")
    report("startup", total_p50_s=round(result["total_p50_s"], 3), policy_p50_s=round(result["policy_p50_s"], 3),
           imported=result["imported"])
    assert result["imported"] == []
    assert result["total_p50_s"] <= 2.0


def test_hil_end_to_end_latency() -> None:
    """Target: LiDAR datagram sent by uav-sim -> the answering setpoint received, p99 <= 3 ms
    (lockstep, the real uav-sim and companion processes on loopback)."""
    from simulator.flight import fly

    p99 = []
    for seed in (2, 7):
        out = fly("a", 0, seed)
        lat = out.sim["answer_latency_ms"]
        assert lat["n"] > 100, lat
        p99.append(lat["p99"])
        report(f"hil a/0/{seed}", outcome=out.sim.get("outcome"), p50=round(lat["p50"], 3),
               p99=round(lat["p99"], 3), n=lat["n"])
    assert min(p99) <= 3.0


def test_two_workers_give_1_8x_the_evaluation_throughput() -> None:
    """Target: on these 2 cores, uav-eval with 2 workers >= 1.8x the episodes/s of 1 worker,
    with identical episodes."""
    r = uav_bench("scaling", "--episodes", "150", "--rounds", "4", timeout=900.0)
    report("scaling", speedups=[round(x, 3) for x in r["speedups"]], compute=round(r["compute_speedup"], 3),
           walls=[round(x["wall_s"], 1) for x in r["runs"]])
    assert r["identical_episodes"]
    # the pool's own loss (start-up, the last chunk's wait) against what the VM gave the two workers
    assert float(np.median(r["speedups"])) >= 0.97 * r["compute_speedup"]
    assert float(np.median(r["speedups"])) >= 1.8, (
        f"the VM's own two-process speed-up in these runs (workers' busy time): {r['compute_speedup']:.3f}")
