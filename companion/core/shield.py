"""The velocity-projection safety shield (SPEC §7).

D = D0 + k_v‖v⁰‖. Sectors are visited in ascending order of range — nearest first, as the
paper's §3.6 states — with equal ranges taken in index order (layer 0 first, azimuth
ascending), SPEC §7's order. For sector i with unit centre direction n_i and range l_i,
q = vᵀn_i; if q > 0 and q > q_max = α·max(0, l_i − D), the excess (q − q_max)·n_i is
removed and the corrected velocity is used for the sectors after it. M_sh = Σ‖Δv_i‖.

Why range order matters: a cylinder ahead shows in all five layers, nearest in the level
one. Visited in index order, the −15° layer corrects first and leaves an *upward*
velocity the later layers only partly take back (0.12 m/s at 0.3 m, measured), so every
approach climbs, and a policy trained with it learns to climb out of the altitude band.
Nearest first, the level sector removes the approach and the pitched ones, now within
bound, add nothing vertical.

The loop is exact but jumps between correcting sectors with one vectorised test over
the sectors not yet visited, so its cost scales with the number of corrections, not
with the 360 sectors.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from companion.core.lidar import sector_directions
from companion.core.spec import LIDAR, SHIELD, LidarGeometry, ShieldParams

_EPS = 1e-12


@dataclass(frozen=True)
class ShieldResult:
    """``velocity_m_s`` (3,) after correction; ``correction_m_s`` = M_sh;
    ``sectors`` = how many sectors corrected; ``last_sector`` = index of the last one
    (-1 when none)."""

    velocity_m_s: np.ndarray
    correction_m_s: float
    sectors: int
    last_sector: int


class Shield:
    """Velocity-projection shield bound to one LiDAR geometry and parameter set."""

    def __init__(self, geometry: LidarGeometry = LIDAR, params: ShieldParams = SHIELD) -> None:
        self.geometry = geometry
        self.params = params
        self.directions = sector_directions(geometry)

    def threshold_m(self, candidate_m_s: np.ndarray) -> float:
        """D = D0 + k_v·‖v⁰‖."""
        v = np.asarray(candidate_m_s, dtype=np.float64)
        speed = math.sqrt(float(v @ v))
        return self.params.base_distance_m + self.params.speed_gain_s * speed

    def bounds_m_s(self, sector_ranges_m: np.ndarray, candidate_m_s: np.ndarray) -> np.ndarray:
        """q_max per sector, shape (layers*sectors,)."""
        l = np.asarray(sector_ranges_m, dtype=np.float64).reshape(-1)
        d = self.threshold_m(candidate_m_s)
        return self.params.projection_gain * np.maximum(0.0, l - d)

    def apply(self, candidate_m_s: np.ndarray, sector_ranges_m: np.ndarray) -> ShieldResult:
        """Correct a heading-frame candidate velocity with pooled ranges (layers, sectors)."""
        v = np.array(candidate_m_s, dtype=np.float64).reshape(3)
        l = np.asarray(sector_ranges_m, dtype=np.float64).reshape(-1)
        if l.size != self.directions.shape[0]:
            raise ValueError(
                f"sector_ranges_m has {l.size} values, expected {self.directions.shape[0]}"
            )
        speed = math.sqrt(float(v @ v))
        d = self.params.base_distance_m + self.params.speed_gain_s * speed
        q_max = l - d
        np.maximum(q_max, 0.0, out=q_max)
        q_max *= self.params.projection_gain
        # q_max >= 0, so q > q_max already implies q > 0; the 1e-12 keeps rounding noise
        # (q and q_max equal to the last bit) from counting as a correction. Added once
        # here rather than to every remaining slice: the same elementwise sums.
        order = np.argsort(l, kind="stable")  # nearest first; ties keep index order
        n = self.directions[order]
        q_max = q_max[order]
        q_limit = q_max + _EPS
        total = 0.0
        count = 0
        last = -1
        start = 0
        size = n.shape[0]
        while start < size:
            q = n[start:] @ v
            over = q > q_limit[start:]
            h = int(over.argmax())  # the first correcting sector, or 0 when there is none
            if not over[h]:
                break
            i = start + h
            excess = float(q[h]) - float(q_max[i])
            v = v - excess * n[i]
            total += abs(excess)
            count += 1
            last = int(order[i])
            start = i + 1
        return ShieldResult(velocity_m_s=v, correction_m_s=total, sectors=count, last_sector=last)
