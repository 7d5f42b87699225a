"""What flies: the one policy interface of the env's episodes, the evaluation and the service.

The shipped weights' runner (``policies.runtime.runner.PolicyRunner``) and every scripted
baseline (``policies.baselines``) implement it. A policy may also define
``begin_episode(episode)``, called after ``reset`` with the episode's start, goal and obstacles
(``simulator.world.scenarios.Episode``; planners such as RRT-DWA plan on its static map).
"""

from __future__ import annotations

from typing import Protocol

import numpy as np


class Policy(Protocol):
    @property
    def name(self) -> str:
        """The method's name in results and logs."""
        ...

    @property
    def frames(self) -> int:
        """LiDAR frames its observation stacks: 2, or 1 for the single-frame ablation; the
        env and the decision core are built to match (``frame_stack = frames == 2``)."""
        ...

    def reset(self) -> None:
        """Clear recurrent state (called before each episode, and when offboard starts)."""
        ...

    def act(self, obs: dict[str, np.ndarray]) -> np.ndarray:
        """Deterministic action in [-1, 1]^3 for one observation."""
        ...
