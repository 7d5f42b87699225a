"""The policy slot of the control loop: a :class:`companion.core.policy.Policy` by name."""

from __future__ import annotations

from pathlib import Path

from companion.core.errors import PolicyLoadError
from companion.core.policy import Policy
from policies.runtime.backends import DEFAULT_BACKEND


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
