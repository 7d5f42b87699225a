"""SB3 callbacks of ``uav-train``: episode statistics, progress bar, threads, evaluation,
checkpoints and export.

Order within one PPO iteration (SB3): ``on_rollout_start`` → steps → ``on_rollout_end``
→ update. "After update k" is therefore the next ``on_rollout_start`` (or training end).
"""

from __future__ import annotations

import json
import logging
import math
import time
from collections import deque
from pathlib import Path
from typing import Any

import numpy as np
import torch
from stable_baselines3.common.callbacks import BaseCallback
from tqdm import tqdm

from policies.net.model import actor_from_policy
from policies.training.config import TrainConfig, ent_coef_at, std_cap_at
from policies.training.export import export_actor
from policies.training.train_state import TrainState, save_train_state, state_path
from policies.training.validation import EvalSummary, episode_set, evaluate

logger = logging.getLogger(__name__)


class EpisodeStatsCallback(BaseCallback):
    """Logs outcome rates, episode length and shield use over the last ``window`` episodes."""

    def __init__(self, window: int = 100) -> None:
        super().__init__()
        self.episodes: deque[dict[str, Any]] = deque(maxlen=window)

    def _on_step(self) -> bool:
        for done, info in zip(self.locals["dones"], self.locals["infos"], strict=True):
            if done and "outcome" in info:
                self.episodes.append(info)
        return True

    def rates(self) -> dict[str, float]:
        if not self.episodes:
            return {}
        eps = list(self.episodes)
        out = [e["outcome"] for e in eps]
        n = len(eps)
        return {
            "success_rate": out.count("goal") / n,
            "collision_rate": out.count("collision") / n,
            # of those collisions, the episodes that left the altitude band
            "altitude_exit_rate": sum(e.get("collision_kind") == "altitude" for e in eps) / n,
            "timeout_rate": out.count("timeout") / n,
            "episode_length": float(np.mean([e["steps"] for e in eps])),
            "shield_activations": float(np.mean([e["shield_activations"] for e in eps])),
            "shield_correction": float(np.mean([e["shield_correction_total"] for e in eps])),
        }

    def _on_rollout_end(self) -> None:
        for k, v in self.rates().items():
            self.logger.record(f"episodes/{k}", v)


class ActionSpreadCallback(BaseCallback):
    """Logs ``rollout/action_std_{x,y,z}``: the standard deviation of the distribution the
    rollout's actions were drawn from, per action, averaged over ``samples`` of its decisions
    (each recomputed from its stored observation and LSTM state). For SB3's Gaussian that is
    exp(log_std); for gSDE it depends on the state, and SB3's own ``train/std`` (the mean of
    exp(log_std), the noise weights' spread) is not the action's."""

    def __init__(self, samples: int = 256) -> None:
        super().__init__()
        self.samples = samples

    def _on_step(self) -> bool:
        return True

    def _on_rollout_end(self) -> None:
        buf = self.model.rollout_buffer
        policy = self.model.policy
        n_steps, n_envs = buf.buffer_size, buf.n_envs
        rng = np.random.default_rng(self.num_timesteps)
        t, e = np.divmod(rng.integers(0, n_steps * n_envs, size=min(self.samples, n_steps * n_envs)), n_envs)
        obs = {k: torch.as_tensor(v[t, e]) for k, v in buf.observations.items()}
        with torch.no_grad():
            if hasattr(buf, "hidden_states_pi"):  # recurrent: one LSTM step from the stored state
                state = (torch.as_tensor(buf.hidden_states_pi[t, :, e]).swapaxes(0, 1).contiguous(),
                         torch.as_tensor(buf.cell_states_pi[t, :, e]).swapaxes(0, 1).contiguous())
                dist, _ = policy.get_distribution(obs, state, torch.as_tensor(buf.episode_starts[t, e]))
            else:
                dist = policy.get_distribution(obs)
            std = dist.distribution.stddev.mean(dim=0)
        for axis, value in zip("xyz", std.tolist(), strict=True):
            self.logger.record(f"rollout/action_std_{axis}", value)


class ProgressCallback(BaseCallback):
    """tqdm bar over env steps with ETA and the recent success rate."""

    def __init__(self, total_steps: int, stats: EpisodeStatsCallback) -> None:
        super().__init__()
        self.total_steps = total_steps
        self.stats = stats
        self.bar: tqdm | None = None

    def _on_training_start(self) -> None:
        self.bar = tqdm(total=self.total_steps, initial=self.num_timesteps, unit="step",
                        dynamic_ncols=True, mininterval=5.0, smoothing=0.05)

    def _on_step(self) -> bool:
        if self.bar is not None:
            self.bar.update(self.training_env.num_envs)
        return True

    def _on_rollout_end(self) -> None:
        if self.bar is not None and (r := self.stats.rates()):
            self.bar.set_postfix(success=f"{r['success_rate']:.2f}",
                                 collision=f"{r['collision_rate']:.2f}", refresh=False)

    def _on_training_end(self) -> None:
        if self.bar is not None:
            self.bar.close()


class EntropyScheduleCallback(BaseCallback):
    """Sets the model's entropy coefficient by the run's step count before each update
    (:func:`~policies.training.config.ent_coef_at`) and logs it as ``train/ent_coef``."""

    def __init__(self, cfg: TrainConfig) -> None:
        super().__init__()
        self.cfg = cfg

    def _on_rollout_end(self) -> None:
        self.model.ent_coef = ent_coef_at(self.cfg, self.num_timesteps)
        self.logger.record("train/ent_coef", self.model.ent_coef)

    def _on_step(self) -> bool:
        return True


class StdCapCallback(BaseCallback):
    """Clips every action's exploration spread to the run's ceiling before each rollout
    (:func:`~policies.training.config.std_cap_at`; nothing without one) and logs it as
    ``train/std_cap``. SB3 draws held noise before ``on_rollout_start``, so it is redrawn here at the
    clipped spread; the update may raise the log-std again, and the next rollout clips it back."""

    def __init__(self, cfg: TrainConfig) -> None:
        super().__init__()
        self.cfg = cfg

    def _on_rollout_start(self) -> None:
        cap = std_cap_at(self.cfg, self.num_timesteps)
        if cap is None:
            return
        policy = self.model.policy
        with torch.no_grad():
            policy.log_std.clamp_(max=math.log(cap))
        if self.model.use_sde:
            policy.reset_noise(self.model.get_env().num_envs)
        self.logger.record("train/std_cap", cap)

    def _on_step(self) -> bool:
        return True


class ThreadsCallback(BaseCallback):
    """Few intra-op threads while collecting (the envs share the cores), more for the update."""

    def __init__(self, rollout_threads: int, update_threads: int) -> None:
        super().__init__()
        self.rollout_threads = rollout_threads
        self.update_threads = update_threads
        self.rollout_started = 0.0
        self.update_started = 0.0

    def _on_rollout_start(self) -> None:
        now = time.perf_counter()
        if self.update_started:
            self.logger.record("time/update_s", now - self.update_started)
        torch.set_num_threads(self.rollout_threads)
        self.rollout_started = now

    def _on_rollout_end(self) -> None:
        now = time.perf_counter()
        dt = now - self.rollout_started
        self.logger.record("time/rollout_s", dt)
        self.logger.record("time/rollout_steps_per_s", self.model.n_steps * self.training_env.num_envs / dt)
        torch.set_num_threads(self.update_threads)
        self.update_started = now

    def _on_step(self) -> bool:
        return True


class EvalCheckpointCallback(BaseCallback):
    """After every update: checkpoint (SB3 zip and the pickle-free ``resume/``); every
    ``evaluation.every_updates``: evaluate, export the latest actor to the run dir and, when
    it is the best so far, to the export path and as the resume directory ``best-resume/``."""

    def __init__(self, cfg: TrainConfig, run_dir: Path, state: TrainState, warm_started: bool = False) -> None:
        super().__init__()
        self.warm_started = warm_started  # resumed from a step-0 state (a uav-pretrain warm start)
        self.cfg = cfg
        self.run_dir = run_dir
        self.ckpt_dir = run_dir / "checkpoints"
        self.ckpt_dir.mkdir(parents=True, exist_ok=True)
        self.state = state
        self.episodes = episode_set(cfg.evaluation)
        self.last_update = -1

    def _on_training_start(self) -> None:
        self.last_update = self._update_index()  # a resumed run already checkpointed this one
        if (self.cfg.evaluation.warm_start and self.num_timesteps == 0 and self.warm_started
                and not self.state.evaluations):
            # the warm start competes for best: a fine-tune that only makes it worse exports it
            self.evaluate_and_export()
            self.logger.dump(step=0)

    def _update_index(self) -> int:
        return self.num_timesteps // self.cfg.rollout_steps

    def _on_rollout_start(self) -> None:
        k = self._update_index()
        if k > 0 and k != self.last_update:
            self.after_update(k, final=False)

    def _on_training_end(self) -> None:
        self.after_update(self._update_index(), final=True)
        # SB3 writes progress.csv's row when a rollout ends, before that rollout's update, so the
        # last update's train/* figures and the final validation would reach no row: they get
        # one of their own, at the run's last step
        self.logger.record("time/total_timesteps", self.num_timesteps)
        self.logger.dump(step=self.num_timesteps)

    def _on_step(self) -> bool:
        return True

    def after_update(self, k: int, final: bool) -> None:
        self.last_update = k
        if final or k % self.cfg.evaluation.every_updates == 0:
            self.evaluate_and_export()
        if final or k % self.cfg.checkpoint_every_updates == 0:
            self.checkpoint(self.ckpt_dir / f"ckpt_{self.num_timesteps:09d}.zip")
            self.prune()

    def checkpoint(self, path: Path) -> None:
        """SB3 zip + ``.state.json`` at ``path``, and the pickle-free ``run_dir/resume/``
        (:mod:`policies.training.train_state`, swapped in atomically) at the same step."""
        self.model.save(path)
        self.state.save(state_path(path))
        save_train_state(self.model, self.state, self.cfg, self.run_dir / "resume", source=str(path))
        latest = self.run_dir / "latest_checkpoint.txt"
        latest.write_text(str(path) + "\n")
        logger.info("checkpoint path=%s steps=%d", path, self.num_timesteps)

    def prune(self) -> None:
        ckpts = sorted(self.ckpt_dir.glob("ckpt_*.zip"))
        for old in ckpts[: -self.cfg.keep_checkpoints]:
            old.unlink(missing_ok=True)
            state_path(old).unlink(missing_ok=True)

    def evaluate_and_export(self) -> EvalSummary:
        threads = torch.get_num_threads()
        torch.set_num_threads(1)
        t0 = time.perf_counter()
        try:
            actor = actor_from_policy(self.model.policy, self.cfg.network_spec())
            summary = evaluate(actor, self.episodes, **self.cfg.validation_options())
        finally:
            torch.set_num_threads(threads)
        dt = time.perf_counter() - t0
        for key in ("success_rate", "collision_rate", "altitude_exit_rate", "timeout_rate", "mean_return",
                    "mean_steps", "mean_shield_activations"):
            self.logger.record(f"eval/{key}", getattr(summary, key))
        for scen, rate in summary.per_scenario_success.items():
            self.logger.record(f"eval/success_{scen}", rate)
        self.logger.record("time/eval_s", dt)
        record = {"steps": self.num_timesteps, "eval_s": round(dt, 2), **summary.as_dict()}
        self.state.evaluations.append(record)
        meta = {"run_dir": str(self.run_dir), "config": self.cfg.model_dump(mode="json")}
        export_actor(actor, self.run_dir / "latest.safetensors", training_steps=self.num_timesteps,
                     evaluation=record, extra=meta)
        if self.cfg.evaluation.keep_actors:
            export_actor(actor, self.run_dir / "actors" / f"actor_{self.num_timesteps:09d}.safetensors",
                         training_steps=self.num_timesteps, evaluation=record, extra=meta)
        score = list(summary.score())
        if self.state.best_score is None or score > self.state.best_score:
            self.state.best_score = score
            self.state.best_steps = self.num_timesteps
            export_actor(actor, self.cfg.resolved_export_path(self.run_dir), training_steps=self.num_timesteps,
                         evaluation=record, extra=meta)
            # the best as a pickle-free resume directory (model, optimizer, steps, history): what
            # to commit next to its weights (policies/weights/<variant>-train) so a checkout
            # continues from the shipped policy; `--resume` takes it like any resume directory
            save_train_state(self.model, self.state, self.cfg, self.run_dir / "best-resume",
                             source=f"best of {self.run_dir} at {self.num_timesteps} steps")
            logger.info("new best steps=%d success=%.3f", self.num_timesteps, summary.success_rate)
        (self.run_dir / "evaluations.json").write_text(json.dumps(self.state.evaluations, indent=1))
        return summary
