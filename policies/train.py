"""``uav-train``: RecurrentPPO with the CNN-LSTM policy, curriculum and shield in the loop.

Examples::

    uav-train --describe                               # parameter counts as JSON
    uav-train --out runs/proposed                      # the paper's Table 2 defaults
    uav-train --config my.toml --set n_epochs=3 --set curriculum.beta_start=0.4
    uav-train --resume runs/proposed/checkpoints/ckpt_000192000.zip

A run directory holds ``config.json`` / ``config.toml`` (the resolved config),
``logs/`` (TensorBoard + CSV), ``checkpoints/`` (SB3 zips with model, optimizer and step
count, plus ``*.state.json``), ``best.zip``, ``latest.safetensors`` and
``evaluations.json``. The best actor so far is exported to ``policies/weights/<variant>``
(or ``export_path``) at every evaluation that improves on it.
"""

from __future__ import annotations

import argparse
import json
import logging
import sys
import time
from pathlib import Path
from typing import Any

import gymnasium as gym
import torch
from stable_baselines3.common.callbacks import CallbackList
from stable_baselines3.common.logger import configure
from stable_baselines3.common.monitor import Monitor
from stable_baselines3.common.utils import set_random_seed
from stable_baselines3.common.vec_env import DummyVecEnv, SubprocVecEnv, VecEnv

import simulator  # noqa: F401  (registers UAVNav-v0)
from companion.core.errors import ConfigError
from policies.callbacks import (
    EpisodeStatsCallback,
    EvalCheckpointCallback,
    ProgressCallback,
    ThreadsCallback,
    TrainState,
    state_path,
)
from policies.config import TrainConfig, config_to_toml, load_config
from policies.curriculum import CurriculumCallback
from policies.model import algorithm_class, build_model, describe, variant_spec
from policies.network import VARIANTS

logger = logging.getLogger(__name__)


def env_kwargs(cfg: TrainConfig) -> dict[str, Any]:
    """``UAVNav-v0`` kwargs for training envs (the curriculum callback sets scenario and β)."""
    return {
        "scenario": cfg.curriculum.stage1_scenario,
        "instance": 0,
        "split": "train",
        "shield": cfg.shield,
        "shield_reward": cfg.shield,
        "frame_stack": cfg.frame_stack,
        "guidance_beta": cfg.curriculum.beta_start,
        "max_steps": cfg.max_episode_steps,
    }


class _EnvFactory:
    """Picklable env constructor (SubprocVecEnv workers call it)."""

    def __init__(self, kwargs: dict[str, Any]) -> None:
        self.kwargs = kwargs

    def __call__(self) -> gym.Env:
        torch.set_num_threads(1)
        return Monitor(gym.make("UAVNav-v0", **self.kwargs))


def make_vec_env(cfg: TrainConfig) -> VecEnv:
    fns = [_EnvFactory(env_kwargs(cfg)) for _ in range(cfg.n_envs)]
    if cfg.vec_env == "subproc" and cfg.n_envs > 1:
        return SubprocVecEnv(fns, start_method="forkserver")
    return DummyVecEnv(fns)


def ppo_kwargs(cfg: TrainConfig) -> dict[str, Any]:
    return {
        "n_steps": cfg.n_steps, "batch_size": cfg.batch_size, "n_epochs": cfg.n_epochs,
        "learning_rate": cfg.learning_rate, "gamma": cfg.gamma, "gae_lambda": cfg.gae_lambda,
        "clip_range": cfg.clip_range, "ent_coef": cfg.ent_coef, "vf_coef": cfg.vf_coef,
        "max_grad_norm": cfg.max_grad_norm,
    }


def parse_args(argv: list[str] | None) -> argparse.Namespace:
    p = argparse.ArgumentParser(
        prog="uav-train", description=__doc__.split("\n\n")[0],
        formatter_class=argparse.RawDescriptionHelpFormatter,
        epilog="Config keys: see policies/config.py (TrainConfig); nested keys use dots.")
    p.add_argument("--config", type=Path, help="TOML file with TrainConfig fields")
    p.add_argument("--set", dest="overrides", action="append", default=[], metavar="KEY=VALUE",
                   help="override one config field, e.g. n_epochs=3 or evaluation.every_updates=2")
    p.add_argument("--variant", choices=VARIANTS, help="network/env variant (same as --set variant=)")
    p.add_argument("--out", type=Path, help="run directory (default runs/<variant>-<time>)")
    p.add_argument("--resume", type=Path, metavar="CKPT",
                   help="continue from a checkpoint zip (model, optimizer, steps, curriculum)")
    p.add_argument("--describe", action="store_true", help="print parameter counts as JSON and exit")
    p.add_argument("--no-progress", action="store_true", help="no progress bar")
    p.add_argument("--log-level", default="INFO", help="logging level (default INFO)")
    return p.parse_args(argv)


def resolve_config(args: argparse.Namespace) -> tuple[TrainConfig, Path]:
    overrides = list(args.overrides)
    if args.variant:
        overrides.insert(0, f"variant={json.dumps(args.variant)}")
    base: dict[str, Any] | None = None
    run_dir = args.out
    if args.resume is not None:
        if not args.resume.is_file():
            raise ConfigError(f"train.resume: checkpoint not found: {args.resume}")
        run_dir = run_dir or args.resume.resolve().parent.parent
        saved = run_dir / "config.json"
        if args.config is None and saved.is_file():
            base = json.loads(saved.read_text())
    cfg = load_config(args.config, overrides, base=base)
    if run_dir is None:
        run_dir = Path("runs") / f"{cfg.variant}-{time.strftime('%Y%m%d-%H%M%S')}"
    return cfg, run_dir


def train(cfg: TrainConfig, run_dir: Path, resume: Path | None = None,
          progress: bool = True) -> dict[str, Any]:
    """Run (or continue) training; returns the last evaluation record."""
    run_dir.mkdir(parents=True, exist_ok=True)
    (run_dir / "config.json").write_text(cfg.model_dump_json(indent=2) + "\n")
    (run_dir / "config.toml").write_text(config_to_toml(cfg))
    logger.info("run dir=%s config=%s", run_dir, cfg.model_dump_json())
    torch.set_num_threads(cfg.torch_threads)
    set_random_seed(cfg.seed)
    venv = make_vec_env(cfg)
    spec = variant_spec(cfg.variant)
    if resume is not None:
        model = algorithm_class(spec).load(resume, env=venv, device="cpu")
        state = TrainState.load(state_path(resume))
        logger.info("resumed checkpoint=%s steps=%d", resume, model.num_timesteps)
    else:
        model = build_model(spec, venv, seed=cfg.seed, **ppo_kwargs(cfg))
        state = TrainState()
    model.set_logger(configure(str(run_dir / "logs"), ["tensorboard", "csv"]))
    stats = EpisodeStatsCallback()
    callbacks: list[Any] = [
        ThreadsCallback(cfg.rollout_threads, cfg.torch_threads),
        CurriculumCallback(cfg.curriculum, cfg.total_timesteps),
        stats,
        EvalCheckpointCallback(cfg, run_dir, state),
    ]
    if progress:
        callbacks.append(ProgressCallback(cfg.total_timesteps, stats))
    remaining = cfg.total_timesteps - model.num_timesteps
    try:
        if remaining > 0:
            model.learn(total_timesteps=remaining, callback=CallbackList(callbacks),
                        reset_num_timesteps=resume is None, progress_bar=False)
    finally:
        venv.close()
    return state.evaluations[-1] if state.evaluations else {}


def main(argv: list[str] | None = None) -> int:
    args = parse_args(argv)
    logging.basicConfig(level=getattr(logging, str(args.log_level).upper(), logging.INFO),
                        format="%(asctime)s %(levelname)s %(name)s: %(message)s")
    try:
        cfg, run_dir = resolve_config(args)
    except ConfigError as exc:
        print(f"uav-train: {exc}", file=sys.stderr)
        return 2
    if args.describe:
        print(json.dumps(describe(variant_spec(cfg.variant))))
        return 0
    last = train(cfg, run_dir, resume=args.resume, progress=not args.no_progress)
    if last:
        print(f"{'steps':>10} {'success':>8} {'collision':>9} {'timeout':>8} {'return':>9}")
        print(f"{last['steps']:>10} {last['success_rate']:>8.3f} {last['collision_rate']:>9.3f} "
              f"{last['timeout_rate']:>8.3f} {last['mean_return']:>9.1f}")
    print(f"run dir: {run_dir}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
