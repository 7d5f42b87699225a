"""``uav-train``: RecurrentPPO with the CNN-LSTM policy, curriculum and shield in the loop.

Examples::

    uav-train --describe                               # parameter counts as JSON
    uav-train --out runs/proposed                      # the paper's Table 2 defaults
    uav-train --config my.toml --set n_epochs=3 --set curriculum.beta_start=0.4
    uav-train --resume runs/proposed/checkpoints/ckpt_000192000.zip
    uav-train --resume policies/weights/proposed-train --out runs/proposed
    uav-train --convert-checkpoint runs/proposed/checkpoints/ckpt_000345600.zip \\
              --out policies/weights/proposed-train

A run directory holds ``config.json`` / ``config.toml`` (the resolved config),
``logs/`` (TensorBoard + CSV), ``checkpoints/`` (SB3 zips with model, optimizer and step
count, plus ``*.state.json``), ``resume/`` (the same state as the newest checkpoint,
pickle-free), ``best-resume/`` (the best so far, the same way),
``latest.safetensors`` and ``evaluations.json``. The best actor
so far is exported to ``best.safetensors`` (+ ``.json``) in the run directory (or to
``export_path``) at every evaluation that improves on it; shipping it is a deliberate copy
to ``policies/weights/<variant>.*``, never a side effect of a run.

Resuming: ``--resume`` takes an SB3 checkpoint zip or a resume directory
(:mod:`policies.training.train_state`: ``policy.safetensors``, ``optimizer.safetensors``,
``train_state.json``; no pickle). The SB3 zips are cloudpickled and live under the
git-ignored ``runs/``; a resume directory is what to commit, e.g. as
``policies/weights/proposed-train/`` (copy ``runs/<run>/resume/`` or convert a zip with
``--convert-checkpoint``), so a later checkout can continue. Resuming from a directory
starts from its saved config (``--config`` replaces it, ``--set`` overrides apply, e.g.
``--set total_timesteps=1500000``) and that config's PPO hyperparameters take effect (a
zip resume keeps the zip's). The run directory defaults to the zip's run
(``<run>/checkpoints/..``), to ``<run>`` for ``<run>/resume``, and to a new
``runs/<variant>-<time>`` otherwise. The curriculum stage follows from the step count,
which both formats restore.
"""

from __future__ import annotations

import argparse
import csv
import json
import logging
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

import gymnasium as gym
import torch
from stable_baselines3.common.callbacks import CallbackList
from stable_baselines3.common.logger import CSVOutputFormat, configure
from stable_baselines3.common.monitor import Monitor
from stable_baselines3.common.utils import set_random_seed
from stable_baselines3.common.vec_env import DummyVecEnv, SubprocVecEnv, VecEnv, VecEnvWrapper

import simulator  # noqa: F401  (registers UAVNav-v0)
from companion.core.config_file import config_to_toml
from companion.core.errors import ConfigError
from companion.core.spec import REWARD
from policies.net.model import SequenceLstmPolicy, algorithm_class, build_model
from policies.training.callbacks import (
    ActionSpreadCallback,
    EntropyScheduleCallback,
    EpisodeStatsCallback,
    EvalCheckpointCallback,
    ProgressCallback,
    StdCapCallback,
    ThreadsCallback,
)
from policies.training.config import TrainConfig, load_config, ppo_kwargs
from policies.training.curriculum import CurriculumCallback
from policies.training.recurrent_buffer import use_chunked_buffer
from policies.training.train_state import (
    META_FILE,
    TrainState,
    load_train_state,
    read_train_state_meta,
    state_path,
)
from policies.training.vec_env import GroupedVecEnv

__all__ = ["init_log_std", "make_vec_env", "ppo_kwargs", "resolve_config", "train"]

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
        **({"response_spread": cfg.response_spread} if cfg.response_spread else {}),
        **cfg.shield_kwargs(),
        **({"collision_reward": cfg.collision_reward} if cfg.collision_reward != REWARD.collision_reward else {}),
        **({"altitude_reward_gain": cfg.altitude_reward_gain} if cfg.altitude_reward_gain else {}),
        **({"vertical_progress_gain": cfg.vertical_progress_gain} if cfg.vertical_progress_gain else {}),
        **({"detour_progress": True, "detour_clearance_m": cfg.detour_clearance_m} if cfg.detour_progress else {}),
    }


def init_log_std(model: Any, cfg: TrainConfig) -> None:
    """Set a freshly built model's log-std as ``cfg`` asks (``init_log_std``, then
    ``init_log_std_vertical`` on the vertical action); the last axis of the log-std is the
    action's (x, y, z), whether it is the Gaussian's vector or gSDE's matrix."""
    if cfg.init_log_std is None and cfg.init_log_std_vertical is None:
        return
    with torch.no_grad():
        if cfg.init_log_std is not None:
            model.policy.log_std.fill_(cfg.init_log_std)
        if cfg.init_log_std_vertical is not None:  # z, the vertical
            model.policy.log_std[..., 2] = cfg.init_log_std_vertical
    logger.info("fresh model: log_std set to %s", torch.unique(model.policy.log_std).tolist())


class _EnvFactory:
    """Picklable env constructor (SubprocVecEnv workers call it)."""

    def __init__(self, kwargs: dict[str, Any]) -> None:
        self.kwargs = kwargs

    def __call__(self) -> gym.Env:
        torch.set_num_threads(1)
        return Monitor(gym.make("UAVNav-v0", **self.kwargs))


class ScaleReward(VecEnvWrapper):
    """Multiply the rewards PPO learns from by ``scale``; the per-env Monitors underneath
    still log raw episode returns, so ``rollout/ep_rew_mean`` keeps the paper's units."""

    def __init__(self, venv: VecEnv, scale: float) -> None:
        super().__init__(venv)
        self.scale = float(scale)

    def reset(self) -> Any:
        return self.venv.reset()

    def step_wait(self) -> Any:
        obs, rewards, dones, infos = self.venv.step_wait()
        return obs, rewards * self.scale, dones, infos


class ResumableCSV(CSVOutputFormat):
    """SB3's ``progress.csv`` writer, but a resumed run continues the file instead of
    truncating it (SB3 opens it with ``"w+"``: resuming a run erased its curve). Rows logged
    after ``resume_steps`` (past the checkpoint, by the run that was stopped) are dropped, so
    the curve has each step once."""

    def __init__(self, filename: str, resume_steps: int | None = None) -> None:
        path = Path(filename)
        rows: list[list[str]] = []
        if resume_steps is not None and path.is_file() and path.stat().st_size:
            with path.open(newline="") as f:
                rows = list(csv.reader(f))
        super().__init__(filename)  # truncates; the kept rows are written back below
        if rows:
            self.keys = rows[0]
            col = self.keys.index("time/total_timesteps") if "time/total_timesteps" in self.keys else None
            keep = [r for r in rows[1:] if col is None or not r[col] or float(r[col]) <= resume_steps]
            w = csv.writer(self.file, lineterminator="\n")
            w.writerow(self.keys)
            w.writerows(keep)
            self.file.flush()


def make_vec_env(cfg: TrainConfig) -> VecEnv:
    fns = [_EnvFactory(env_kwargs(cfg)) for _ in range(cfg.n_envs)]
    if cfg.vec_env == "subproc" and cfg.n_envs > 1:
        venv: VecEnv = SubprocVecEnv(fns, start_method="forkserver")
    elif cfg.vec_env == "grouped" and cfg.n_envs > 1:
        venv = GroupedVecEnv(fns, groups=cfg.env_processes)
    else:
        venv = DummyVecEnv(fns)
    return ScaleReward(venv, cfg.reward_scale) if cfg.reward_scale != 1.0 else venv


def set_update_precision(policy: Any, precision: str) -> None:
    """``TrainConfig.update_precision`` onto the policy (:class:`SequenceLstmPolicy`'s
    ``update_autocast``); the feedforward variants' SB3 policy has no such switch."""
    if precision == "float32":
        if isinstance(policy, SequenceLstmPolicy):
            policy.update_autocast = None
        return
    if not isinstance(policy, SequenceLstmPolicy):
        raise ConfigError(f"train.update_precision: {precision!r} is for the recurrent variants; "
                          f"this variant's policy is {type(policy).__name__}")
    policy.update_autocast = torch.bfloat16


def adapt_resumed(model: Any, cfg: TrainConfig, saved: dict[str, Any]) -> None:
    """Make a model loaded from a resume directory fit ``cfg`` where the saved config differs.

    * ``reward_scale`` changed: the critic predicts returns in the saved scale, so the value
      head's last layer is multiplied by new/old (values scale linearly with rewards).
    * ``warm_start_log_std`` set and the state is a step-0 warm start: the Gaussian's log-std
      is set to it (a clone's deterministic actions are good; PPO's exploration noise around
      them is this knob).
    """
    ratio = cfg.reward_scale / float(saved.get("reward_scale", 1.0))
    with torch.no_grad():
        if ratio != 1.0:
            model.policy.value_net.weight.mul_(ratio)
            model.policy.value_net.bias.mul_(ratio)
            logger.info("value head rescaled by %g (reward_scale %g -> %g)", ratio,
                        saved.get("reward_scale", 1.0), cfg.reward_scale)
        if cfg.warm_start_log_std is not None and model.num_timesteps == 0:
            model.policy.log_std.fill_(cfg.warm_start_log_std)
            logger.info("warm start: log_std set to %g", cfg.warm_start_log_std)


def resolve_config(args: argparse.Namespace) -> tuple[TrainConfig, Path]:
    """The config and run directory (for ``--convert-checkpoint``: the output directory)."""
    overrides = list(args.overrides)
    if args.variant:
        overrides.insert(0, f"variant={json.dumps(args.variant)}")
    base: dict[str, Any] | None = None
    meta: dict[str, Any] | None = None
    run_dir = args.out
    source = args.convert_checkpoint or args.resume
    if args.convert_checkpoint is not None and args.out is None:
        raise ConfigError("--convert-checkpoint: --out DIR (the directory to write) is required")
    if source is not None and source.is_dir():
        if args.convert_checkpoint is not None:
            raise ConfigError(f"--convert-checkpoint: expects an SB3 zip, got a directory: {source}")
        meta = read_train_state_meta(source)
        if run_dir is None and source.resolve().name == "resume" and (
                source.resolve().parent / "config.json").is_file():
            run_dir = source.resolve().parent
        if args.config is None:
            base = meta.get("config")
    elif source is not None:
        if not source.is_file():
            what = "--convert-checkpoint" if args.convert_checkpoint is not None else "--resume"
            raise ConfigError(f"{what}: checkpoint not found: {source} "
                              f"(expected an SB3 zip or a directory with {META_FILE})")
        ckpt_run = source.resolve().parent.parent
        run_dir = run_dir or ckpt_run
        saved = ckpt_run / "config.json"
        if args.config is None and saved.is_file():
            base = json.loads(saved.read_text())
        elif args.config is None and args.convert_checkpoint is not None:
            raise ConfigError(f"--convert-checkpoint: {saved} not found; pass the run's --config")
    cfg = load_config(args.config, overrides, base=base)
    if meta is not None and meta.get("variant") != cfg.variant:  # before anything is written
        raise ConfigError(f"train.variant: {cfg.variant!r} requested but {source} holds "
                          f"{meta.get('variant')!r}")
    if run_dir is None:
        run_dir = Path("runs") / f"{cfg.variant}-{time.strftime('%Y%m%d-%H%M%S')}"
    return cfg, run_dir


def train(cfg: TrainConfig, run_dir: Path, resume: Path | None = None,
          progress: bool = True, on_model: Callable[[Any], None] | None = None) -> dict[str, Any]:
    """Run (or continue) training; returns the last evaluation record.

    ``resume``: an SB3 checkpoint zip or a resume directory (:mod:`policies.training.train_state`).
    ``on_model``: called with the algorithm once it is built, before the first rollout
    (``uav-bench train`` times its phases through it).
    """
    run_dir.mkdir(parents=True, exist_ok=True)
    (run_dir / "config.json").write_text(cfg.model_dump_json(indent=2) + "\n")
    (run_dir / "config.toml").write_text(config_to_toml(cfg))
    logger.info("run dir=%s config=%s", run_dir, cfg.model_dump_json())
    torch.set_num_threads(cfg.torch_threads)
    set_random_seed(cfg.seed)
    venv = make_vec_env(cfg)
    spec = cfg.network_spec()
    if resume is not None and resume.is_dir():
        try:
            model, state, _ = load_train_state(resume, venv, cfg=cfg)
            adapt_resumed(model, cfg, read_train_state_meta(resume).get("config") or {})
        except BaseException:
            venv.close()
            raise
        logger.info("resumed dir=%s steps=%d", resume, model.num_timesteps)
    elif resume is not None:
        model = algorithm_class(spec).load(resume, env=venv, device="cpu")
        state = TrainState.load(state_path(resume))
        logger.info("resumed checkpoint=%s steps=%d", resume, model.num_timesteps)
    else:
        model = build_model(spec, venv, seed=cfg.seed, **ppo_kwargs(cfg))
        init_log_std(model, cfg)
        state = TrainState()
    use_chunked_buffer(model, cfg.lstm_chunk_steps)
    try:
        set_update_precision(model.policy, cfg.update_precision)
    except ConfigError:
        venv.close()
        raise
    sb3_logger = configure(str(run_dir / "logs"), ["tensorboard"])
    sb3_logger.output_formats.append(ResumableCSV(
        str(run_dir / "logs" / "progress.csv"), model.num_timesteps if resume is not None else None))
    model.set_logger(sb3_logger)
    if on_model is not None:
        on_model(model)
    stats = EpisodeStatsCallback()
    callbacks: list[Any] = [
        ThreadsCallback(cfg.rollout_threads, cfg.torch_threads),
        CurriculumCallback(cfg.curriculum, cfg.total_timesteps),
        EntropyScheduleCallback(cfg),
        StdCapCallback(cfg),
        stats,
        ActionSpreadCallback(),
        EvalCheckpointCallback(cfg, run_dir, state, warm_started=resume is not None and model.num_timesteps == 0),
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
