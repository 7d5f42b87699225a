"""Vertical cylinder obstacles: static and constant-velocity dynamic ones.

Positions live here, in numpy, as the exact geometry the LiDAR caster and the
collision test use; the PyBullet bodies in :mod:`simulator.world.world` mirror them for the
GUI and the rayTestBatch cross-check.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numba import njit


@njit(cache=True)
def _advance(centres, velocities, radii, dt, bound):  # pragma: no cover - jitted
    for i in range(centres.shape[0]):
        for k in range(2):
            v = velocities[i, k]
            if v == 0.0:
                continue
            lim = bound - radii[i]
            x = centres[i, k] + v * dt
            if x > lim:
                x = 2.0 * lim - x
                velocities[i, k] = -v
            elif x < -lim:
                x = -2.0 * lim - x
                velocities[i, k] = -v
            centres[i, k] = x


@njit(cache=True)
def _first_contact(px, py, centres, radii, clearance):  # pragma: no cover - jitted
    for i in range(centres.shape[0]):
        dx = px - centres[i, 0]
        dy = py - centres[i, 1]
        rr = radii[i] + clearance
        if dx * dx + dy * dy < rr * rr:
            return i
    return -1


@dataclass
class ObstacleField:
    """``centres_m`` (N, 2) ENU x/y, ``velocities_m_s`` (N, 2), ``radii_m`` (N,),
    ``dynamic`` (N,) bool; every cylinder stands on the ground, ``height_m`` tall.

    Dynamic obstacles move at constant velocity; a component is reflected when the
    cylinder's edge reaches the core-region boundary ``±bound_m``, so it never leaves.
    """

    centres_m: np.ndarray
    velocities_m_s: np.ndarray
    radii_m: np.ndarray
    dynamic: np.ndarray
    height_m: float = 4.0
    bound_m: float = 4.0

    def __post_init__(self) -> None:
        self.centres_m = np.ascontiguousarray(self.centres_m, dtype=np.float64).reshape(-1, 2)
        self.velocities_m_s = np.ascontiguousarray(self.velocities_m_s, dtype=np.float64).reshape(-1, 2)
        self.radii_m = np.ascontiguousarray(self.radii_m, dtype=np.float64).reshape(-1)
        self.dynamic = np.asarray(self.dynamic, dtype=bool).reshape(-1)
        n = self.centres_m.shape[0]
        if not (self.velocities_m_s.shape[0] == self.radii_m.shape[0] == self.dynamic.shape[0] == n):
            raise ValueError("obstacle arrays disagree in length")
        self.velocities_m_s[~self.dynamic] = 0.0

    @classmethod
    def empty(cls) -> ObstacleField:
        return cls(np.zeros((0, 2)), np.zeros((0, 2)), np.zeros(0), np.zeros(0, dtype=bool))

    def __len__(self) -> int:
        return int(self.radii_m.shape[0])

    def copy(self) -> ObstacleField:
        return ObstacleField(self.centres_m.copy(), self.velocities_m_s.copy(), self.radii_m.copy(),
                             self.dynamic.copy(), self.height_m, self.bound_m)

    def advance(self, dt_s: float) -> None:
        """Move the dynamic obstacles by ``dt_s`` seconds, reflecting at the boundary."""
        if len(self):
            _advance(self.centres_m, self.velocities_m_s, self.radii_m, dt_s, self.bound_m)

    def contact(self, position_enu_m: np.ndarray, clearance_m: float) -> int:
        """Index of a cylinder closer than ``clearance_m`` to the point's axis, or -1."""
        if not len(self) or position_enu_m[2] > self.height_m + clearance_m:
            return -1
        return int(_first_contact(float(position_enu_m[0]), float(position_enu_m[1]),
                                  self.centres_m, self.radii_m, clearance_m))
