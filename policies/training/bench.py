"""``uav-bench train``: training throughput of ``uav-train`` beside a stock sb3-contrib set-up.

Both runs fly the same env (``UAVNav-v0`` through :func:`policies.training.train.make_vec_env`, the
same curriculum callback) with the same network size (the CNN-MLP encoder, two 256-unit
LSTMs, ``pi = vf = [256]``: 2,749,223 parameters, checked) and the same PPO settings:

* ``ours``: :func:`policies.training.train.train` itself — the default config (or ``--config``),
  rollouts, updates, checkpoints and the validation evaluations every
  ``evaluation.every_updates`` updates;
* ``stock``: ``RecurrentPPO("MultiInputLstmPolicy")`` with SB3's own optimizer settings
  and sb3-contrib's step-by-step LSTM in the update; no evaluations, no checkpoints.

Reported per run: env steps/s end to end, seconds per rollout, per update and per
evaluation (amortised), and the update's achieved FLOP/s against the machine's peak —
the theoretical one (cores × clock × FLOP/cycle from the CPU's vector units) and a
measured single-precision matrix multiply on the same threads. The update's work is
counted from the network: forward multiply-accumulates of actor and critic per sample
(:func:`update_flop`), × 3 for forward and backward, × samples × epochs.
"""

from __future__ import annotations

import json
import os
import platform
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

from policies.net.netspec import CONV1_CHANNELS, CONV1_KERNEL, CONV2_CHANNELS, CONV2_KERNEL, NetworkSpec


def forward_macs(spec: NetworkSpec) -> dict[str, int]:
    """Multiply-accumulates of one sample's forward pass, by part (actor and critic)."""
    h, w = spec.n_layers, spec.n_sectors
    w1 = w // 2  # stride (1, 2), padded to keep the width even
    w2 = w1 // 2
    conv1 = CONV1_CHANNELS * h * w1 * spec.frames * CONV1_KERNEL[0] * CONV1_KERNEL[1]
    conv2 = CONV2_CHANNELS * h * w2 * CONV1_CHANNELS * CONV2_KERNEL[0] * CONV2_KERNEL[1]
    f = spec.features_dim
    mlp = (spec.cnn_dim + spec.state_dim) * f + f * f
    lstm = 4 * spec.lstm_hidden * (f + spec.lstm_hidden) if spec.lstm_hidden else 0
    top = spec.lstm_hidden or f
    pi = top * spec.pi_hidden + spec.pi_hidden * spec.action_dim
    vf = top * spec.pi_hidden + spec.pi_hidden
    return {"encoder": conv1 + conv2 + mlp, "actor": lstm + pi, "critic": lstm + vf}


def update_flop(spec: NetworkSpec, samples: int, epochs: int) -> float:
    """FLOP of one PPO update: 2 FLOP per MAC, × 3 for forward + backward."""
    macs = sum(forward_macs(spec).values())
    return 2.0 * 3.0 * macs * samples * epochs


def _cpu_model() -> str:
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                return line.split(":", 1)[1].strip()
    except OSError:
        pass
    return platform.processor() or "unknown"


def theoretical_peak_flop_s(threads: int) -> dict[str, Any]:
    """fp32 peak from the CPU flags and clock: 2 FMA ports × lanes × 2 FLOP × GHz × threads."""
    flags: set[str] = set()
    mhz = 0.0
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("flags") and not flags:
                flags = set(line.split(":", 1)[1].split())
            elif line.startswith("cpu MHz"):
                mhz = max(mhz, float(line.split(":", 1)[1]))
    except (OSError, ValueError):
        pass
    lanes = 16 if "avx512f" in flags else (8 if "avx2" in flags else 4)
    per_cycle = 2 * lanes * 2  # two FMA ports, each lane a multiply and an add
    return {"isa": "avx512" if lanes == 16 else ("avx2" if lanes == 8 else "sse"), "mhz": mhz,
            "flop_per_cycle": per_cycle, "peak_flop_s": per_cycle * mhz * 1e6 * threads,
            "bfloat16_instructions": sorted(flags & {"avx512_bf16", "amx_bf16"})}


def measured_matmul_flop_s(threads: int, n: int = 2048, repeats: int = 5) -> float:
    """Best fp32 GEMM rate of ``repeats`` n×n products on ``threads`` torch threads."""
    import torch

    old = torch.get_num_threads()
    torch.set_num_threads(threads)
    try:
        a, b = torch.randn(n, n), torch.randn(n, n)
        torch.mm(a, b)
        best = float("inf")
        for _ in range(repeats):
            t0 = time.perf_counter()
            torch.mm(a, b)
            best = min(best, time.perf_counter() - t0)
    finally:
        torch.set_num_threads(old)
    return 2.0 * n ** 3 / best


class _PhaseTimer:
    """Sums the wall time of a model's ``collect_rollouts`` and ``train`` calls.

    The model's class is swapped for a subclass that times both (closures, not attributes:
    the checkpoints ``uav-train`` writes pickle the model's attributes). With ``label``, each
    finished update is reported on stderr (a run takes minutes, with nothing else to show)."""

    def __init__(self, model: Any, label: str | None = None, updates: int = 0) -> None:
        self.rollout_s: list[float] = []
        self.update_s: list[float] = []
        rollout_s, update_s = self.rollout_s, self.update_s
        base = type(model)

        class Timed(base):  # type: ignore[misc, valid-type]
            def collect_rollouts(self, *args: Any, **kwargs: Any) -> Any:
                t0 = time.perf_counter()
                try:
                    return super().collect_rollouts(*args, **kwargs)
                finally:
                    rollout_s.append(time.perf_counter() - t0)

            def train(self) -> None:
                t0 = time.perf_counter()
                try:
                    super().train()
                finally:
                    update_s.append(time.perf_counter() - t0)
                if label is not None:
                    print(f"uav-bench train: {label}: update {len(update_s)}/{updates} done (rollout "
                          f"{rollout_s[-1] if rollout_s else 0.0:.1f} s, update {update_s[-1]:.1f} s)",
                          file=sys.stderr, flush=True)

        Timed.__name__ = Timed.__qualname__ = base.__name__
        model.__class__ = Timed


def _summary(name: str, wall_s: float, steps: int, timer: _PhaseTimer, eval_s: list[float],
             flop_per_update: float, n_params: int) -> dict[str, Any]:
    updates = len(timer.update_s)
    update_mean = sum(timer.update_s) / max(updates, 1)
    return {
        "name": name, "parameters": n_params, "env_steps": steps, "updates": updates,
        "wall_s": wall_s, "env_steps_per_s": steps / wall_s,
        "rollout_s_mean": sum(timer.rollout_s) / max(len(timer.rollout_s), 1),
        "update_s_mean": update_mean,
        "evaluations": len(eval_s), "eval_s_total": sum(eval_s),
        "update_flop": flop_per_update,
        "update_flop_s": flop_per_update / update_mean if updates else 0.0,
    }


def _run_ours(cfg: Any, run_dir: Path) -> dict[str, Any]:
    from policies.net.network import count_parameters
    from policies.training.train import train

    holder: dict[str, Any] = {}

    def hook(model: Any) -> None:
        holder["timer"] = _PhaseTimer(model, "ours", cfg.total_timesteps // cfg.rollout_steps)
        holder["params"] = count_parameters(model.policy)

    t0 = time.perf_counter()
    train(cfg, run_dir, progress=False, on_model=hook)
    wall = time.perf_counter() - t0
    record = run_dir / "evaluations.json"
    evals = [float(e.get("eval_s", 0.0)) for e in json.loads(record.read_text())] if record.is_file() else []
    spec = cfg.network_spec()
    return _summary("ours", wall, cfg.total_timesteps, holder["timer"], evals,
                    update_flop(spec, cfg.rollout_steps, cfg.n_epochs), holder["params"])


def _run_stock(cfg: Any) -> dict[str, Any]:
    import torch
    from sb3_contrib import RecurrentPPO
    from stable_baselines3.common.callbacks import CallbackList

    from policies.net.network import LidarStateEncoder, count_parameters
    from policies.training.config import ppo_kwargs
    from policies.training.curriculum import CurriculumCallback
    from policies.training.train import make_vec_env

    spec = cfg.network_spec()
    if spec.lstm_hidden == 0:
        raise ValueError(f"the stock comparison is RecurrentPPO; variant {cfg.variant!r} has no LSTM")
    torch.set_num_threads(cfg.torch_threads)
    venv = make_vec_env(cfg)
    try:
        model = RecurrentPPO(
            "MultiInputLstmPolicy", venv, seed=cfg.seed, device="cpu", verbose=0,
            policy_kwargs={"features_extractor_class": LidarStateEncoder,
                           "features_extractor_kwargs": {"features_dim": spec.features_dim},
                           "net_arch": {"pi": [spec.pi_hidden], "vf": [spec.pi_hidden]},
                           "lstm_hidden_size": spec.lstm_hidden, "enable_critic_lstm": True,
                           "shared_lstm": False},
            **ppo_kwargs(cfg))
        timer = _PhaseTimer(model, "stock", cfg.total_timesteps // cfg.rollout_steps)
        t0 = time.perf_counter()
        model.learn(total_timesteps=cfg.total_timesteps,
                    callback=CallbackList([CurriculumCallback(cfg.curriculum, cfg.total_timesteps)]))
        wall = time.perf_counter() - t0
        n_params = count_parameters(model.policy)
    finally:
        venv.close()
    return _summary("stock", wall, cfg.total_timesteps, timer, [],
                    update_flop(spec, cfg.rollout_steps, cfg.n_epochs), n_params)


def bench_train(config: Path | None, overrides: list[str], updates: int,
                stock: bool = True, run_dir: Path | None = None) -> dict[str, Any]:
    """``updates`` PPO updates of ``uav-train``'s config (and of the stock set-up), timed."""
    from policies.training.config import load_config

    base = load_config(config, overrides)
    cfg = base.model_copy(update={"total_timesteps": updates * base.rollout_steps})
    threads = cfg.torch_threads
    result: dict[str, Any] = {
        "cpu": _cpu_model(), "cpus_available": len(os.sched_getaffinity(0)) if hasattr(
            os, "sched_getaffinity") else os.cpu_count(),
        "torch_threads": threads, "rollout_steps": cfg.rollout_steps, "n_envs": cfg.n_envs,
        "n_epochs": cfg.n_epochs, "batch_size": cfg.batch_size, "updates": updates,
        "evaluation_every_updates": cfg.evaluation.every_updates,
        "evaluation_episodes": cfg.evaluation.n_episodes,
        "vec_env": cfg.vec_env, "env_processes": cfg.env_processes if cfg.vec_env == "grouped" else None,
        "update_precision": cfg.update_precision,
        "peak": theoretical_peak_flop_s(threads),
        "matmul_flop_s": measured_matmul_flop_s(threads),
    }
    runs_named = ["ours", "stock"] if stock else ["ours"]
    print(f"uav-bench train: {' then '.join(runs_named)}, {updates} update{'s' * (updates != 1)} of {cfg.rollout_steps:,} env "
          f"steps each; a line per update", file=sys.stderr, flush=True)
    with tempfile.TemporaryDirectory(prefix="uav-bench-train-") as tmp:
        runs = [_run_ours(cfg, Path(run_dir or tmp) / "ours")]
    if stock:
        runs.append(_run_stock(cfg))
    for r in runs:
        r["update_fraction_of_peak"] = r["update_flop_s"] / result["peak"]["peak_flop_s"] if (
            result["peak"]["peak_flop_s"]) else None
        r["update_fraction_of_matmul"] = r["update_flop_s"] / result["matmul_flop_s"]
    result["runs"] = runs
    if stock:
        ours, theirs = runs
        result["ratio_env_steps_per_s"] = ours["env_steps_per_s"] / theirs["env_steps_per_s"]
        result["ratio_update_s"] = theirs["update_s_mean"] / ours["update_s_mean"]
    return result


def train_table(result: dict[str, Any], out: Any) -> None:
    """The short human table of :func:`bench_train` (stderr when ``--json -``)."""
    peak = result["peak"]
    print(f"cpu: {result['cpu']}  threads={result['torch_threads']}  peak {peak['isa']} "
          f"{peak['peak_flop_s'] / 1e9:.0f} GFLOP/s  sgemm {result['matmul_flop_s'] / 1e9:.0f} GFLOP/s",
          file=out)
    grouped = f" ({result['env_processes']} processes)" if result.get("env_processes") else ""
    bf16 = ", ".join(peak.get("bfloat16_instructions") or []) or "none"
    print(f"vec_env {result.get('vec_env', 'dummy')}{grouped}, update precision "
          f"{result.get('update_precision', 'float32')} (GFLOP/s and peak count float32 operations; "
          f"bfloat16 instructions: {bf16})", file=out)
    print(f"{'run':<6} {'steps/s':>8} {'rollout s':>9} {'update s':>9} {'eval s':>7} "
          f"{'GFLOP/s':>8} {'of peak':>7}", file=out)
    for r in result["runs"]:
        frac = r["update_fraction_of_peak"]
        print(f"{r['name']:<6} {r['env_steps_per_s']:>8.0f} {r['rollout_s_mean']:>9.1f} "
              f"{r['update_s_mean']:>9.1f} {r['eval_s_total']:>7.1f} {r['update_flop_s'] / 1e9:>8.1f} "
              f"{'' if frac is None else f'{100 * frac:.0f} %':>7}", file=out)
    if "ratio_env_steps_per_s" in result:
        print(f"ours / stock: env steps/s x{result['ratio_env_steps_per_s']:.2f}, "
              f"update x{result['ratio_update_s']:.2f} faster", file=out)
