"""The policy slot of the control loop: anything with ``reset()`` and ``act(obs)``."""

from __future__ import annotations

from pathlib import Path
from typing import Protocol

import numpy as np

from companion.core.errors import PolicyLoadError
from policies.runtime.backends import DEFAULT_BACKEND


class Policy(Protocol):
    name: str

    def reset(self) -> None:
        """Clear recurrent state (called when offboard starts)."""
        ...

    def act(self, obs: dict[str, np.ndarray]) -> np.ndarray:
        """Deterministic action in [-1, 1]^3 for one observation."""
        ...


def load_policy(name: str, weights: Path | None = None, backend: str = DEFAULT_BACKEND,
                threads: int = 1) -> Policy:
    """``proposed`` (the learned CNN-LSTM; ``weights`` or the shipped file) or ``goal-shield``."""
    if name == "goal-shield":
        from policies.baselines.goal_shield import GoalShieldPolicy

        return GoalShieldPolicy()
    if name == "proposed":
        from policies.runtime.runner import DEFAULT_WEIGHTS, PolicyRunner, limit_torch_threads

        runner = PolicyRunner.load(weights if weights is not None else DEFAULT_WEIGHTS, backend=backend,
                                   threads=threads)
        limit_torch_threads(threads)  # the torch backend: batch 1 at 30 Hz, more threads only add jitter
        return runner
    raise PolicyLoadError(f"policy.name: unknown policy {name!r}")
