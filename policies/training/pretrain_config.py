"""The ``uav-pretrain`` configuration (:mod:`policies.training.imitation` says what each
field does to the DAgger rounds), and the ``uav-train`` config its resume directory carries."""

from __future__ import annotations

from pathlib import Path
from typing import Literal

from pydantic import Field, model_validator

from companion.core import config_file
from companion.core.config_file import FrozenModel, set_overrides
from policies.net.netspec import Variant
from policies.training.config import TrainConfig, load_config

FINETUNE_CONFIG = Path(__file__).resolve().parents[1] / "configs" / "finetune.toml"


class PretrainConfig(FrozenModel):
    """Root config of ``uav-pretrain``; ``--set key=value`` overrides any field."""

    variant: Variant = "proposed"
    expert: Literal["goal-shield", "apf", "rrt-dwa", "cost-to-go"] = Field(
        "goal-shield", description="scripted teacher; rrt-dwa plans on the static map, cost-to-go on the true obstacle field (both privileged)")
    scenario: str = Field("curriculum-3", description="scenario or mixture flown (train split)")
    n_envs: int = Field(16, ge=1, le=64)
    steps_per_round: tuple[int, ...] = (150_000, 100_000, 100_000, 100_000)
    expert_fraction: tuple[float, ...] = Field(
        (1.0, 0.5, 0.25, 0.0), description="probability an episode is flown by the expert, per round")
    epochs_per_round: tuple[int, ...] = (2, 1, 1, 1)
    seq_len: int = Field(32, ge=1, description="BPTT chunk length")
    refresh_states: bool = Field(True, description="recompute the chunks' initial LSTM states before each epoch")
    batch_sequences: int = Field(16, ge=1, description="chunks per gradient step")
    learning_rate: float = Field(5e-4, gt=0.0, lt=1.0)
    value_coef: float = Field(0.5, ge=0.0)
    gamma: float = Field(0.99, gt=0.0, le=1.0)
    max_grad_norm: float = Field(1.0, gt=0.0)
    init_log_std: float = Field(-1.0, description="log std of the Gaussian handed to PPO")
    action_noise: float = Field(
        0.3, ge=0.0, le=2.0, description="std of Gaussian noise on the executed action (DART); the label "
                                         "stays clean. Breaks the copy-the-previous-action shortcut")
    prev_action_noise: float = Field(
        0.0, ge=0.0, le=2.0, description="std of Gaussian noise on the *observed* previous action in "
                                         "training batches only (clipped to [-1, 1], fresh each epoch): "
                                         "a teacher whose labels change slowly makes a_{t-1} the best "
                                         "predictor of a_t, and the clone then repeats itself")
    max_episode_steps: int = Field(1000, gt=0)
    response_spread: float = Field(
        0.0, ge=0.0, le=1.0, description="the rounds fly a vehicle whose autopilot response is drawn per episode "
                                         "within this spread (UAVNav-v0 response_spread, docs/vehicle.md; 0 the "
                                         "nominal vehicle); the resume directory's fine-tune config carries it")
    seed: int = Field(0, ge=0)
    torch_threads: int = Field(2, ge=1, le=64)
    state_init_gain: float = Field(
        10.0, gt=0.0, le=100.0,
        description="scale of the initial weights from the 15 state inputs into the first fused layer; "
                    "beside 5,760 CNN features they start too small for BC to find the goal (see module doc)")
    init_from: Path | None = Field(
        None, description="start from this train-state directory's policy (e.g. an earlier uav-pretrain's "
                          "resume/) instead of a fresh network; state_init_gain is then not applied")
    init_actor: Path | None = Field(
        None, description="start the actor from this exported policy (.safetensors + .json, e.g. "
                          "policies/weights/no-stack.safetensors) and the critic from scratch; with "
                          "fit = \"critic\" this turns any shipped actor into a PPO warm start")
    fit: Literal["actor-critic", "critic"] = Field(
        "actor-critic", description="what the rounds train: the actor (on the expert's labels) and the "
                                    "critic, or only the critic (the actor path, shared encoder "
                                    "included, frozen: its exported weights come out unchanged)")
    validation: bool = Field(True, description="fly the uav-train validation set after each round")
    fresh_data: tuple[bool, ...] = Field(
        (), description="per round: drop the data of the rounds before it (default: keep all, as DAgger "
                        "does); the shipped policy's last round started from fresh data")

    @model_validator(mode="after")
    def _check_rounds(self) -> PretrainConfig:
        n = len(self.steps_per_round)
        if n == 0 or len(self.expert_fraction) != n or len(self.epochs_per_round) != n:
            raise ValueError("steps_per_round, expert_fraction and epochs_per_round need one "
                             "entry per round (and at least one round)")
        if any(s <= 0 for s in self.steps_per_round) or any(e < 0 for e in self.epochs_per_round):
            raise ValueError("steps_per_round must be positive and epochs_per_round non-negative")
        if any(not 0.0 <= f <= 1.0 for f in self.expert_fraction):
            raise ValueError("expert_fraction entries must lie in [0, 1]")
        if self.fresh_data and len(self.fresh_data) != n:
            raise ValueError("fresh_data needs one entry per round (or none)")
        if self.init_from is not None and self.init_actor is not None:
            raise ValueError("init_from and init_actor both set: start from one of them")
        return self


def load_pretrain_config(path: Path | None, overrides: list[str]) -> PretrainConfig:
    return config_file.load_config(PretrainConfig, "pretrain", path, set_overrides(overrides, "pretrain"))


def finetune_config(cfg: PretrainConfig, path: Path | None) -> TrainConfig:
    base = {"variant": cfg.variant, "seed": cfg.seed, "n_envs": cfg.n_envs,
            "max_episode_steps": cfg.max_episode_steps}
    if cfg.response_spread:
        base["response_spread"] = cfg.response_spread
    return load_config(path or FINETUNE_CONFIG, [], base=base)
