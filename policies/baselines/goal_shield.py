"""The scripted baseline: fly straight at the goal and let the shield avoid.

Needs no training. It sees the same observation as the learned policy and returns an
action in [-1, 1]^3 whose mapped velocity points at the goal at full speed; the env's
shield (the same one the learned policy goes through) does all the avoiding.
"""

from __future__ import annotations

import math

import numpy as np

from companion.core.spec import ACTION, OBSERVATION


class GoalShieldPolicy:
    """Goal-seeking velocity; ``slow_radius_m`` tapers speed near the goal.

    Horizontal: full speed toward the goal. Vertical: ``altitude_gain_s`` × the goal's
    height error, so it holds the goal altitude even when the shield's projections on
    the pitched LiDAR layers push the velocity up or down.
    """

    name = "goal-shield"
    frames = 2  # it reads the current frame; the env stacks two as for the shipped policy

    def __init__(self, slow_radius_m: float = 0.6, altitude_gain_s: float = 1.5) -> None:
        self.slow_radius_m = slow_radius_m
        self.altitude_gain_s = altitude_gain_s

    def reset(self) -> None:
        """Stateless; present for the policy interface."""

    def act(self, obs: dict[str, np.ndarray]) -> np.ndarray:
        goal = np.asarray(obs["state"][0:3], dtype=np.float64) * OBSERVATION.goal_scale_m
        dist = math.sqrt(float(goal @ goal))
        if dist < 1e-9:
            return np.zeros(3)
        speed = min(1.0, dist / self.slow_radius_m)
        horizontal = math.hypot(goal[0], goal[1])
        ax, ay = (goal[0] / horizontal * speed, goal[1] / horizontal * speed) if horizontal > 1e-9 else (0.0, 0.0)
        # invert the action mapping v_z = v_max·s_z·a_z for v_z = k·Δz
        az = self.altitude_gain_s * goal[2] / (ACTION.v_max_m_s * ACTION.vertical_scale)
        return np.clip(np.array([ax, ay, az]), -1.0, 1.0)
