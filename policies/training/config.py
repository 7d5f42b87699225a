"""The ``uav-train`` configuration: one frozen pydantic root model, loadable from TOML.

Defaults are the paper's Table 2 (docs/design.md §10) plus what it leaves open (``n_epochs``,
the curriculum boundaries, the evaluation set), chosen as noted on each field.
``--set section.key=value`` overrides parse the value as JSON when they can (numbers,
booleans, lists) and as a string otherwise. Unknown keys or out-of-bounds values raise
:class:`companion.core.errors.ConfigError` naming the field, e.g.
``train.curriculum.beta_start: Input should be less than or equal to 1``.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Any, Literal

from pydantic import Field, model_validator

from companion.core import config_file
from companion.core.config_file import FrozenModel, set_overrides
from companion.core.spec import REWARD
from policies.net.netspec import FEEDFORWARD, SINGLE_FRAME, Exploration, NetworkSpec, Variant


class CurriculumConfig(FrozenModel):
    """Stages as fractions of ``total_timesteps``; β (goal-guidance blend) ramps linearly."""

    stage1_scenario: str = Field("curriculum-1", description="fixed static layout")
    stage2_scenarios: tuple[str, ...] = Field(
        ("curriculum-2a", "curriculum-2b", "curriculum-2c"),
        description="randomised layouts (instance=None), obstacle counts growing")
    stage3_scenario: str = Field("curriculum-3", description="mixture of a-d, beta = 1")
    stage_ends: tuple[float, ...] = Field(
        (0.10, 0.20, 0.30, 0.45),
        description="end fraction of stage 1 and of each stage-2 scenario; stage 3 runs to 1.0")
    beta_start: float = Field(0.3, ge=0.0, le=1.0, description="beta at step 0")
    beta_ramp_begin: float = Field(
        0.0, ge=0.0, lt=1.0,
        description="fraction of training until which beta stays at beta_start (e.g. the end of stage 1)")
    beta_ramp_fraction: float = Field(0.4, gt=0.0, le=1.0,
                                      description="fraction of training at which beta reaches 1")

    @model_validator(mode="after")
    def _check_stages(self) -> CurriculumConfig:
        if len(self.stage_ends) != 1 + len(self.stage2_scenarios):
            raise ValueError("stage_ends needs one entry for stage 1 plus one per stage-2 scenario")
        prev = 0.0
        for f in self.stage_ends:
            if not prev <= f <= 1.0:
                raise ValueError("stage_ends must be non-decreasing fractions in [0, 1]")
            prev = f
        if self.beta_ramp_begin >= self.beta_ramp_fraction:
            raise ValueError("beta_ramp_begin must come before beta_ramp_fraction")
        return self


class EvalConfig(FrozenModel):
    """Fixed validation set: every (scenario, instance, episode seed), deterministic actions."""

    every_updates: int = Field(4, ge=1, description="evaluate after every N PPO updates")
    scenarios: tuple[str, ...] = ("a", "b", "c", "d")
    instances: tuple[int, ...] = (0, 1)
    episode_seeds: tuple[int, ...] = (0, 1, 2)
    max_steps: int = Field(1000, gt=0, description="decision steps per evaluation episode")
    response_spread: float = Field(
        0.0, ge=0.0, le=1.0, description="the validation episodes' autopilot response spread (UAVNav-v0 "
                                         "response_spread; drawn per episode from its seeds, the same at every "
                                         "validation): 0 the nominal vehicle, so the best actor is the best on it")
    keep_actors: bool = Field(
        False, description="also keep every evaluated actor as actors/actor_<steps>.safetensors in the run "
                           "dir (8.6 MB each; uav-plot checkpoints evaluates a selection of them)")
    warm_start: bool = Field(
        True, description="a run that starts from a warm start (a uav-pretrain resume directory at step 0) "
                          "validates it before the first update, so the run's best can be the warm start "
                          "itself when PPO does not improve on it")

    @property
    def n_episodes(self) -> int:
        return len(self.scenarios) * len(self.instances) * len(self.episode_seeds)


class TrainConfig(FrozenModel):
    """Root config of ``uav-train``; every field can be set from TOML or ``--set``."""

    variant: Variant = Field("proposed", description="proposed | no-stack | no-lstm | no-shield | ppo "
                                                     "(feedforward, one frame: the PPO baseline)")
    total_timesteps: int = Field(1_500_000, gt=0, description="env steps (decisions) in total")
    seed: int = Field(0, ge=0)
    n_envs: int = Field(16, ge=1, le=64, description="envs stepped per policy call")
    vec_env: Literal["dummy", "subproc", "grouped"] = Field(
        "dummy", description="dummy: every env in the training process; subproc: SB3's process per env "
                             "(measured slower than dummy on 2 cores); grouped: env_processes worker "
                             "processes of several envs each (policies/training/vec_env.py)")
    env_processes: int = Field(2, ge=1, le=64, description="worker processes of vec_env = \"grouped\"")
    rollout_steps: int = Field(19_200, gt=0, description="n_steps * n_envs per update (Table 2)")
    n_epochs: int = Field(
        3, ge=1, le=50, description="not in the paper; 3 fits 1 M steps in 75 min on 2 cores")
    batch_size: int = Field(256, gt=1)
    learning_rate: float = Field(2.5e-4, gt=0.0, lt=1.0)
    learning_rate_final: float | None = Field(
        None, ge=0.0, lt=1.0,
        description="anneal the learning rate linearly from learning_rate at step 0 to this at "
                    "total_timesteps, by the run's own step count (a resume continues the same "
                    "schedule); unset: constant learning_rate")
    gamma: float = Field(0.99, gt=0.0, le=1.0)
    gae_lambda: float = Field(0.95, ge=0.0, le=1.0)
    clip_range: float = Field(0.2, gt=0.0, lt=1.0)
    ent_coef: float = Field(0.015, ge=0.0)
    ent_coef_final: float | None = Field(
        None, ge=0.0,
        description="anneal the entropy coefficient linearly from ent_coef at step 0 to this at "
                    "total_timesteps, by the run's own step count, set before each update (a resume "
                    "continues the same schedule); unset: constant ent_coef")
    vf_coef: float = Field(0.5, ge=0.0)
    std_cap_start: float | None = Field(
        None, gt=0.0, allow_inf_nan=False,
        description="a ceiling on every action's exploration spread sigma = exp(log_std) from step "
                    "std_cap_from on, applied before each rollout (the log-std clipped to it, the held "
                    "noise redrawn); it falls linearly from this to std_cap_final at total_timesteps "
                    "(exploration gaussian or held); unset: no ceiling")
    std_cap_final: float | None = Field(
        None, gt=0.0, allow_inf_nan=False,
        description="the ceiling at total_timesteps (held there after); unset: std_cap_start throughout")
    std_cap_from: int = Field(0, ge=0, description="the step the ceiling begins at (a resume may begin it at "
                                                    "its own step)")
    max_grad_norm: float = Field(0.5, gt=0.0)
    target_kl: float | None = Field(
        None, gt=0.0, description="stop an update's epochs once the approx. KL passes this "
                                  "(SB3 target_kl); unset: always run n_epochs")
    collision_reward: float = Field(
        REWARD.collision_reward, lt=0.0, allow_inf_nan=False,
        description="the training envs' terminal reward of a collision, an obstacle, the fence or an altitude-band "
                    "exit (UAVNav-v0 collision_reward): the paper's -150 by default; validation keeps -150")
    altitude_reward_gain: float = Field(
        REWARD.altitude_gain, ge=0.0, le=10.0, allow_inf_nan=False,
        description="the training envs' per-decision altitude penalty -gain x |goal height - vehicle height| / "
                    "0.5 m (UAVNav-v0 altitude_reward_gain; not in the paper: 0, off); validation keeps 0")
    vertical_progress_gain: float = Field(
        REWARD.vertical_progress_gain, ge=0.0, le=1000.0, allow_inf_nan=False,
        description="the training envs' per-decision reward gain x the fall of |goal height - vehicle height|, "
                    "per metre (UAVNav-v0 vertical_progress_gain; not in the paper: 0, off); validation keeps 0")
    detour_progress: bool = Field(
        False, description="the training envs' progress term pays for the fall of the distance plus the detour "
                           "around the static cylinders (UAVNav-v0 detour_progress; not in the paper: off); "
                           "validation keeps the paper's")
    detour_clearance_m: float = Field(
        REWARD.detour_clearance_m, ge=0.0, le=1.0, allow_inf_nan=False,
        description="with detour_progress, how far the way around keeps from the static cylinders (UAVNav-v0 "
                    "detour_clearance_m; default the shield's safety distance at v_max, 0.232 m)")
    reward_scale: float = Field(
        1.0, gt=0.0, description="PPO learns from reward x this (episode logs stay raw); resuming "
                                 "under a different scale rescales the critic's value head")
    warm_start_log_std: float | None = Field(
        None, description="set the policy log-std to this when training starts from a step-0 "
                          "warm start (a uav-pretrain resume directory); unset: keep its own")
    init_log_std: float | None = Field(
        None, ge=-5.0, le=2.0,
        description="log-std of the Gaussian of a model built from random initialisation (no "
                    "--resume); unset: SB3's 0, sigma = 1 on actions clipped to +-1")
    init_log_std_vertical: float | None = Field(
        None, ge=-5.0, le=2.0, allow_inf_nan=False,
        description="log-std of the vertical action alone in a model built from random initialisation "
                    "(no --resume), the horizontal ones keeping init_log_std; unset: as init_log_std")
    exploration: Exploration = Field(
        "gaussian", description="how training draws actions around the mean: gaussian, SB3's independent "
                                "Gaussian per decision; sde, SB3's state-dependent exploration (noise weights on "
                                "the pi head's output, redrawn every sde_sample_freq decisions); held, a Gaussian "
                                "per action whose draw is held for sde_sample_freq decisions, its spread "
                                "exp(log_std) as the Gaussian's (recurrent variants; docs/training.md, "
                                "\"Exploration the vehicle can feel\"); fixed for a run")
    sde_sample_freq: int = Field(
        -1, ge=-1, description="exploration = sde or held: decisions between draws of the noise (-1: once per "
                               "rollout; SB3 sde_sample_freq)")
    lstm_chunk_steps: int | None = Field(
        None, ge=1, description="cut each env's trajectory into LSTM sequences of at most this many steps "
                                "in the update, each started from the state the rollout recorded "
                                "(policies/training/recurrent_buffer.py); unset: sb3-contrib's sequences (episode "
                                "starts and minibatch edges only)")
    response_spread: float = Field(
        0.0, ge=0.0, le=1.0, description="the training envs' autopilot response randomisation "
                                         "(UAVNav-v0 response_spread, docs/vehicle.md): 0 the nominal vehicle, "
                                         "1 the full range; validation flies evaluation.response_spread (default 0)")
    shield_closing_horizon_s: float = Field(
        0.0, ge=0.0, le=2.0, allow_inf_nan=False,
        description="the shield's closing horizon on the training and validation envs (UAVNav-v0 "
                    "shield_closing_horizon_s; not the paper's: 0, off; docs/design.md §7)")
    shield_repulsion: float = Field(
        0.0, ge=0.0, le=1.0, allow_inf_nan=False,
        description="the shield's repulsion inside the safety distance on the training and validation envs "
                    "(UAVNav-v0 shield_repulsion; not the paper's: 0, off; docs/design.md §7)")
    torch_threads: int = Field(2, ge=1, le=64, description="intra-op threads for the update")
    update_precision: Literal["float32", "bfloat16"] = Field(
        "float32", description="bfloat16: the update's forward pass under CPU autocast (weights, gradients "
                               "and Adam stay float32); faster only where the CPU has bfloat16 "
                               "instructions (AVX512_BF16, AMX), slower elsewhere (docs/training.md, Throughput)")
    rollout_threads: int = Field(1, ge=1, le=64, description="intra-op threads while collecting")
    max_episode_steps: int = Field(1000, gt=0, description="decision steps before truncation")
    checkpoint_every_updates: int = Field(1, ge=1)
    keep_checkpoints: int = Field(3, ge=1, description="rolling checkpoints kept besides best")
    export_path: Path | None = Field(
        None, description="safetensors path for the best policy; default <run dir>/best.safetensors "
                          "(a run never replaces the shipped policies/weights/ unless told to here)")
    curriculum: CurriculumConfig = CurriculumConfig()
    evaluation: EvalConfig = EvalConfig()

    @model_validator(mode="after")
    def _check_rollout(self) -> TrainConfig:
        if self.rollout_steps % self.n_envs:
            raise ValueError(f"rollout_steps ({self.rollout_steps}) must be divisible by n_envs")
        if self.exploration == "held" and self.variant in FEEDFORWARD:
            raise ValueError("exploration: 'held' needs a recurrent variant (proposed, no-stack, no-shield)")
        if self.update_precision == "bfloat16" and self.variant in FEEDFORWARD:
            raise ValueError("update_precision: 'bfloat16' needs a recurrent variant (proposed, no-stack, "
                             "no-shield); the feedforward variants' SB3 policy has no autocast switch")
        if self.std_cap_start is None and self.std_cap_final is not None:
            raise ValueError("std_cap_final needs std_cap_start (the ceiling at std_cap_from)")
        if self.std_cap_start is not None:
            if self.exploration == "sde":
                raise ValueError("std_cap_start: gSDE's action spread depends on the state, so a ceiling "
                                 "on log_std is not one on the action's; exploration gaussian or held")
            if self.std_cap_from >= self.total_timesteps:
                raise ValueError(f"std_cap_from ({self.std_cap_from}) must be below total_timesteps "
                                 f"({self.total_timesteps})")
        if self.sde_sample_freq == 0:
            raise ValueError("sde_sample_freq: 0 draws no noise; -1 (once per rollout) or a number of decisions")
        if not self.shield and (self.shield_closing_horizon_s or self.shield_repulsion):
            raise ValueError("shield_closing_horizon_s, shield_repulsion: the no-shield variant trains without "
                             "the shield; drop them")
        return self

    def shield_kwargs(self) -> dict[str, float]:
        """The shield's extensions as UAVNav-v0 keywords: only those switched on, so a run with
        neither builds its envs exactly as before they existed."""
        from policies.runtime.runner import SHIELD_EXTENSIONS

        return {k: getattr(self, k) for k in SHIELD_EXTENSIONS if getattr(self, k)}

    def validation_options(self) -> dict[str, Any]:
        """The keywords of :func:`policies.training.validation.evaluate` that fly a run's validation
        as the run does (its shield and extensions, frames, episode length, vehicle spread): one place
        for the run's own validation and for re-flying its kept actors (tools/revalidate.py)."""
        return {"shield": self.shield, "frame_stack": self.frame_stack, "max_steps": self.evaluation.max_steps,
                "response_spread": self.evaluation.response_spread, "shield_kwargs": self.shield_kwargs()}

    def network_spec(self) -> NetworkSpec:
        """The network this config trains: the variant's, with the config's exploration."""
        return NetworkSpec.for_variant(self.variant, self.exploration)

    @property
    def n_steps(self) -> int:
        return self.rollout_steps // self.n_envs

    @property
    def shield(self) -> bool:
        return self.variant != "no-shield"

    @property
    def frame_stack(self) -> bool:
        return self.variant not in SINGLE_FRAME

    def resolved_export_path(self, run_dir: Path) -> Path:
        return self.export_path or Path(run_dir) / "best.safetensors"


@dataclass(frozen=True)
class LinearLearningRate:
    """SB3's learning-rate schedule from ``start`` to ``end``: SB3 calls it with the fraction of
    the run's budget left (1 at step 0, 0 at total_timesteps; on a resume, of the config's
    total, since uav-train continues with ``reset_num_timesteps=False``)."""

    start: float
    end: float

    def __call__(self, progress_remaining: float) -> float:
        return self.end + (self.start - self.end) * progress_remaining


def ent_coef_at(cfg: TrainConfig, step: int) -> float:
    """The entropy coefficient of the update that follows ``step`` env steps: ``ent_coef``, or with
    ``ent_coef_final`` set the linear schedule to it at ``total_timesteps`` (held there after)."""
    if cfg.ent_coef_final is None:
        return cfg.ent_coef
    frac = min(max(step / cfg.total_timesteps, 0.0), 1.0)
    return cfg.ent_coef + (cfg.ent_coef_final - cfg.ent_coef) * frac


def std_cap_at(cfg: TrainConfig, step: int) -> float | None:
    """The ceiling on each action's exploration spread for the rollout that begins at ``step``
    env steps: None before ``std_cap_from`` or without ``std_cap_start``; then linear from
    ``std_cap_start`` to ``std_cap_final`` at ``total_timesteps`` (held there after)."""
    if cfg.std_cap_start is None or step < cfg.std_cap_from:
        return None
    final = cfg.std_cap_start if cfg.std_cap_final is None else cfg.std_cap_final
    frac = min((step - cfg.std_cap_from) / (cfg.total_timesteps - cfg.std_cap_from), 1.0)
    return cfg.std_cap_start + (final - cfg.std_cap_start) * frac


def ppo_kwargs(cfg: TrainConfig) -> dict[str, Any]:
    """The PPO / RecurrentPPO constructor arguments ``cfg`` sets."""
    lr = (cfg.learning_rate if cfg.learning_rate_final is None
          else LinearLearningRate(cfg.learning_rate, cfg.learning_rate_final))
    return {
        "n_steps": cfg.n_steps, "batch_size": cfg.batch_size, "n_epochs": cfg.n_epochs,
        "learning_rate": lr, "gamma": cfg.gamma, "gae_lambda": cfg.gae_lambda,
        "clip_range": cfg.clip_range, "ent_coef": cfg.ent_coef, "vf_coef": cfg.vf_coef,
        "max_grad_norm": cfg.max_grad_norm, "target_kl": cfg.target_kl,
        **({"sde_sample_freq": cfg.sde_sample_freq} if cfg.network_spec().uses_sde else {}),
    }


def load_config(path: Path | None = None, overrides: list[str] | None = None,
                base: dict[str, Any] | None = None) -> TrainConfig:
    """``base`` (optional) + TOML file (optional) + ``--set`` overrides -> validated :class:`TrainConfig`."""
    return config_file.load_config(TrainConfig, "train", path, set_overrides(overrides or [], "train"), base)
