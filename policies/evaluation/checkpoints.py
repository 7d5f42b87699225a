"""A training run's saved actors on the test episodes: the paper's Figs. 6–8.

``uav-train`` with ``evaluation.keep_actors`` keeps every evaluated actor as
``<run>/actors/actor_<steps>.safetensors``. :func:`select` picks ``count`` of them evenly
spread over the run (first and last included); :func:`evaluate_checkpoints` flies each on
``uav-eval``'s fixed test episodes (in-process, the companion's default engine) and reports
per checkpoint the success rate, the shield activations per episode and the shield-correction
reward per episode, −k_sh·Σ M_sh (the reward term of ``companion.core.reward.shield``).
"""

from __future__ import annotations

import math
import re
from dataclasses import asdict, dataclass
from pathlib import Path

import numpy as np

from companion.core.errors import CompanionError
from companion.core.spec import REWARD

_ACTOR = re.compile(r"actor_(\d+)\.safetensors$")


@dataclass(frozen=True)
class CheckpointResult:
    steps: int
    path: str
    episodes: int
    success_rate: float
    collision_rate: float
    timeout_rate: float
    #: the episodes that ended by leaving the altitude band (counted in collision_rate)
    altitude_exit_rate: float
    shield_activations_mean: float
    shield_correction_reward_mean: float

    def as_dict(self) -> dict:
        return asdict(self)


def saved_actors(actors_dir: Path) -> list[tuple[int, Path]]:
    """``(steps, path)`` of every ``actor_<steps>.safetensors`` in ``actors_dir``, by steps."""
    if not actors_dir.is_dir():
        raise CompanionError(f"--actors: not a directory: {actors_dir}")
    found = sorted((int(m.group(1)), p) for p in actors_dir.iterdir() if (m := _ACTOR.search(p.name)))
    if not found:
        raise CompanionError(f"--actors: no actor_<steps>.safetensors in {actors_dir} "
                             "(train with evaluation.keep_actors = true)")
    return found


def select(actors: list[tuple[int, Path]], count: int) -> list[tuple[int, Path]]:
    """``count`` actors spread evenly by index over the run, first and last included."""
    if count < 1:
        raise CompanionError("--count must be >= 1")
    if count >= len(actors):
        return list(actors)
    if count == 1:
        return [actors[-1]]
    idx = sorted({round(k * (len(actors) - 1) / (count - 1)) for k in range(count)})
    return [actors[i] for i in idx]


def summarise(steps: int, path: Path, rows: list) -> CheckpointResult:
    n = len(rows)
    outcomes = [r.outcome for r in rows]
    corr = [r.shield_correction_m_s for r in rows if not math.isnan(r.shield_correction_m_s)]
    return CheckpointResult(
        steps=steps, path=str(path), episodes=n,
        success_rate=outcomes.count("goal") / n, collision_rate=outcomes.count("collision") / n,
        timeout_rate=outcomes.count("timeout") / n,
        altitude_exit_rate=sum(r.outcome == "collision" and r.collision_kind == "altitude" for r in rows) / n,
        shield_activations_mean=float(np.mean([r.shield_activations for r in rows])),
        shield_correction_reward_mean=-REWARD.shield_gain * float(np.mean(corr)) if corr else math.nan,
    )


def evaluate_checkpoints(selected: list[tuple[int, Path]], scenarios: list[str], instances: int,
                         episodes: int, workers: int) -> list[CheckpointResult]:
    """Each selected actor on the same test episodes (``uav-eval --methods proposed --weights``)."""
    from policies.evaluation.runs import fly_episodes, load_methods

    out = []
    for steps, path in selected:
        load_methods(["proposed"], str(path))
        rows = fly_episodes("proposed", scenarios, instances, episodes, workers, weights=str(path))
        out.append(summarise(steps, path, rows))
    return out
