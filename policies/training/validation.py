"""Deterministic evaluation of an actor on a fixed set of validation episodes.

Each episode is fixed exactly by (scenario, instance, episode seed) on the
``validation`` split, so two evaluations of the same weights give the same numbers.
The actor is the deployed :class:`~policies.net.network.ActorNet` (Gaussian mean, clipped),
so training-time evaluation exercises the same path as the runner.
"""

from __future__ import annotations

import logging
from collections.abc import Iterable
from dataclasses import asdict, dataclass, field
from typing import Any

import gymnasium as gym
import numpy as np
import torch

import simulator  # noqa: F401  (registers UAVNav-v0)
from policies.net.network import ActorNet
from policies.training.config import EvalConfig

logger = logging.getLogger(__name__)


@dataclass(frozen=True)
class EpisodeResult:
    scenario: str
    instance: int
    episode_seed: int
    outcome: str
    episode_return: float
    steps: int
    path_length_m: float
    shield_activations: int
    shield_correction_total: float
    #: a collision's kind: "obstacle", "fence" or "altitude" (left the band); "" otherwise
    collision_kind: str = ""


@dataclass
class EvalSummary:
    """Aggregates over the set; rates in [0, 1], return summed reward per episode."""

    n_episodes: int
    success_rate: float
    collision_rate: float
    timeout_rate: float
    mean_return: float
    mean_steps: float
    mean_shield_activations: float
    per_scenario_success: dict[str, float] = field(default_factory=dict)
    #: the episodes that ended by leaving the altitude band (counted in collision_rate)
    altitude_exit_rate: float = 0.0

    def score(self) -> tuple[float, float, float]:
        """Ordering for best-checkpoint keeping: success, then fewer collisions, then return."""
        return (self.success_rate, -self.collision_rate, self.mean_return)

    def as_dict(self) -> dict[str, Any]:
        return asdict(self)


def summarise(results: list[EpisodeResult]) -> EvalSummary:
    n = max(len(results), 1)
    outcomes = [r.outcome for r in results]
    per: dict[str, list[bool]] = {}
    for r in results:
        per.setdefault(r.scenario, []).append(r.outcome == "goal")
    return EvalSummary(
        n_episodes=len(results),
        success_rate=outcomes.count("goal") / n,
        collision_rate=outcomes.count("collision") / n,
        timeout_rate=outcomes.count("timeout") / n,
        mean_return=float(np.mean([r.episode_return for r in results])) if results else 0.0,
        mean_steps=float(np.mean([r.steps for r in results])) if results else 0.0,
        mean_shield_activations=float(np.mean([r.shield_activations for r in results])) if results else 0.0,
        per_scenario_success={k: float(np.mean(v)) for k, v in per.items()},
        altitude_exit_rate=sum(r.collision_kind == "altitude" for r in results) / n,
    )


def episode_set(cfg: EvalConfig) -> list[tuple[str, int, int]]:
    """The fixed (scenario, instance, episode seed) triples of ``cfg``."""
    return [(s, i, k) for s in cfg.scenarios for i in cfg.instances for k in cfg.episode_seeds]


@torch.no_grad()
def run_episode(actor: ActorNet, env: gym.Env, instance: int, episode_seed: int) -> tuple[float, dict]:
    """One deterministic episode; returns (return, final-step info)."""
    obs, _ = env.reset(options={"episode_seed": episode_seed, "instance": instance})
    h, c = actor.initial_state(1)
    total = 0.0
    while True:
        lidar = torch.from_numpy(np.asarray(obs["lidar"], np.float32)).unsqueeze(0)
        state = torch.from_numpy(np.asarray(obs["state"], np.float32)).unsqueeze(0)
        action, h, c = actor(lidar, state, h, c)
        obs, reward, terminated, truncated, info = env.step(action.squeeze(0).numpy())
        total += float(reward)
        if terminated or truncated:
            return total, info


def evaluate(actor: ActorNet, episodes: Iterable[tuple[str, int, int]], *, shield: bool = True,
             frame_stack: bool = True, max_steps: int = 1000, split: str = "validation",
             response_spread: float = 0.0, shield_kwargs: dict[str, float] | None = None) -> EvalSummary:
    """Fly every episode once, deterministically (β = 1, no goal guidance), on the nominal
    vehicle or with the autopilot's response drawn per episode within ``response_spread``;
    ``shield_kwargs``: the shield's extensions as UAVNav-v0 takes them (the run's own)."""
    actor = actor.eval()
    results: list[EpisodeResult] = []
    env: gym.Env | None = None
    try:
        for scenario, instance, seed in episodes:
            if env is None:
                env = gym.make("UAVNav-v0", scenario=scenario, instance=instance, split=split,
                               shield=shield, frame_stack=frame_stack, guidance_beta=1.0,
                               max_steps=max_steps, response_spread=response_spread, **(shield_kwargs or {}))
            env.unwrapped.set_scenario(scenario, instance)
            ret, info = run_episode(actor, env, instance, seed)
            results.append(EpisodeResult(
                scenario=scenario, instance=instance, episode_seed=seed,
                outcome=str(info["outcome"]), episode_return=ret, steps=int(info["steps"]),
                path_length_m=float(info["path_length_m"]),
                shield_activations=int(info["shield_activations"]),
                shield_correction_total=float(info["shield_correction_total"]),
                collision_kind=str(info.get("collision_kind") or "") if info["outcome"] == "collision" else "",
            ))
    finally:
        if env is not None:
            env.close()
    summary = summarise(results)
    logger.info("eval episodes=%d success=%.3f collision=%.3f return=%.1f", summary.n_episodes,
                summary.success_rate, summary.collision_rate, summary.mean_return)
    return summary
