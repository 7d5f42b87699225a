"""Adaptive artificial potential field on the LiDAR sectors (the paper's "Adaptive APF").

Attraction: the unit vector to the goal, tapered inside ``slow_radius_m``. Repulsion:
Khatib's ``k_rep (1/r − 1/ρ₀) / r²`` from every near-horizontal sector closer than the
influence distance ρ₀, integrated over azimuth (each sector weighs its 5° width), and
scaled by ``min(1, d_goal / ρ₀)`` so that a goal next to an obstacle stays reachable
(Ge & Cui's goal-nonreachable fix). The adaptive part is the escape from local minima:
when the field stops pulling toward the goal (its goal-ward component drops below
``stall_fraction`` of the attraction) a tangential "vortex" term turns the vehicle around
the obstacle, on the side that is nearer the goal direction, held until the repulsion is
gone so it does not dither between sides. Vertical: holds the goal altitude.
"""

from __future__ import annotations

import math

import numpy as np

from companion.core.spec import ACTION, LIDAR
from policies.baselines.common import (
    SECTOR_XY,
    altitude_action,
    goal_relative_m,
    planar_ranges_m,
    velocity_action,
)


class AdaptiveApfPolicy:
    name = "apf"
    frames = 2  # it reads the current frame; the env stacks two as for the shipped policy

    def __init__(self, influence_m: float = 1.2, k_rep: float = 0.35, slow_radius_m: float = 0.6,
                 stall_fraction: float = 0.3, vortex_gain: float = 1.0, altitude_gain_s: float = 1.5,
                 min_range_m: float = 0.05) -> None:
        self.influence_m = influence_m
        self.k_rep = k_rep
        self.slow_radius_m = slow_radius_m
        self.stall_fraction = stall_fraction
        self.vortex_gain = vortex_gain
        self.altitude_gain_s = altitude_gain_s
        self.min_range_m = min_range_m
        self._width = 2.0 * math.pi / LIDAR.sectors_per_layer
        self._side = 0.0

    def reset(self) -> None:
        self._side = 0.0

    def field(self, obs: dict[str, np.ndarray]) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(attraction, repulsion, total) horizontal force vectors, heading frame."""
        goal = goal_relative_m(obs)
        d = math.hypot(goal[0], goal[1])
        att = np.zeros(2) if d < 1e-9 else goal[:2] / d * min(1.0, d / self.slow_radius_m)
        r = np.maximum(planar_ranges_m(obs), self.min_range_m)
        near = r < self.influence_m
        rep = np.zeros(2)
        if near.any():
            rn = r[near]
            mag = self.k_rep * (1.0 / rn - 1.0 / self.influence_m) / (rn * rn) * self._width
            rep = -(mag[:, None] * SECTOR_XY[near]).sum(axis=0) * min(1.0, d / self.influence_m)
        total = att + rep
        if not near.any():
            self._side = 0.0
        elif d > 1e-9 and float(total @ goal[:2]) / d < self.stall_fraction * float(np.linalg.norm(att)):
            n = float(np.linalg.norm(rep))
            if n > 1e-9:
                if self._side == 0.0:
                    cross = rep[0] * goal[1] - rep[1] * goal[0]
                    self._side = 1.0 if cross >= 0.0 else -1.0
                tangent = self._side * np.array([-rep[1], rep[0]]) / n
                total = total + self.vortex_gain * tangent * max(float(np.linalg.norm(att)), 0.5)
        return att, rep, total

    def act(self, obs: dict[str, np.ndarray]) -> np.ndarray:
        goal = goal_relative_m(obs)
        _, _, f = self.field(obs)
        n = float(np.linalg.norm(f))
        v = f / n * min(1.0, n) * ACTION.v_max_m_s if n > 1e-9 else np.zeros(2)
        return velocity_action(v, altitude_action(goal, self.altitude_gain_s))
