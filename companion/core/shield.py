"""The velocity-projection safety shield (docs/design.md §7).

D = D0 + k_v‖v⁰‖. Sectors are visited in ascending order of range — nearest first, as the
paper's §3.6 states — with equal ranges taken in index order (layer 0 first, azimuth
ascending), the order of docs/design.md §7. For sector i with unit centre direction n_i and
range l_i, q = vᵀn_i; if q > 0 and q > q_max = α·max(0, l_i − D), the excess (q − q_max)·n_i is
removed and the corrected velocity is used for the sectors after it. M_sh = Σ‖Δv_i‖.

Why range order matters: a cylinder ahead shows in all five layers, nearest in the level
one. Visited in index order, the −15° layer corrects first and leaves an *upward*
velocity the later layers only partly take back (0.12 m/s at 0.3 m, measured), so every
approach climbs, and a policy trained with it learns to climb out of the altitude band.
Nearest first, the level sector removes the approach and the pitched ones, now within
bound, add nothing vertical.

The loop is one numba kernel (compiled once, cached on disk): the numpy version it
replaced spent ~0.15 ms a decision in call overhead, the kernel a few microseconds, and it
runs in both the env step and the companion's decision.

Two extensions, both off by default (``ShieldParams``; docs/design.md §7):

- *closing horizon* τ: before the projection each range is shortened by τ × its closing rate,
  ``(l_{t−1} − l_t) / Δt`` clipped to [0, ``closing_limit_m_s``] (:func:`closing_ranges`), so a
  cylinder moving in, or a vehicle whose velocity loop has not yet shed its approach, is met
  where it will be τ from now rather than where it is;
- *repulsion* r: inside the safety distance the bound goes negative, q_max = r·α·(l − D), so
  the corrected velocity leaves the obstacle at up to r·α·(D − l) instead of only stopping.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numba import njit

from companion.core.lidar import sector_directions
from companion.core.spec import LIDAR, SHIELD, LidarGeometry, ShieldParams

#: an excess below this is rounding noise (q and q_max equal to the last bit), not a correction
CORRECTION_EPS = 1e-12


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

    def ranges_ahead(self, sector_ranges_m: np.ndarray, previous_ranges_m: np.ndarray) -> np.ndarray:
        """The ranges the projection meets, flat (n,): ``sector_ranges_m`` shortened by the closing
        horizon from their rate since ``previous_ranges_m`` (the same ranges when it is off)."""
        l = np.asarray(sector_ranges_m, dtype=np.float64).reshape(-1)
        p = self.params
        if p.closing_horizon_s == 0.0:
            return l
        prev = np.asarray(previous_ranges_m, dtype=np.float64).reshape(-1)
        if prev.size != l.size:
            raise ValueError(f"previous_ranges_m has {prev.size} values, expected {l.size}")
        out = np.empty(l.size)
        closing_ranges(l, prev, p.closing_horizon_s, p.decision_period_s, p.closing_limit_m_s, out)
        return out

    def apply(self, candidate_m_s: np.ndarray, sector_ranges_m: np.ndarray,
              previous_ranges_m: np.ndarray | None = None) -> ShieldResult:
        """Correct a heading-frame candidate velocity with pooled ranges (layers, sectors);
        ``previous_ranges_m``, the decision before's, feeds the closing horizon (none: no rate)."""
        v = np.array(candidate_m_s, dtype=np.float64).reshape(3)
        l = np.asarray(sector_ranges_m, dtype=np.float64).reshape(-1)
        if l.size != self.directions.shape[0]:
            raise ValueError(
                f"sector_ranges_m has {l.size} values, expected {self.directions.shape[0]}"
            )
        p = self.params
        if previous_ranges_m is not None:
            l = self.ranges_ahead(l, previous_ranges_m)
        out = np.empty(3)
        total, count, last = project(v, l, self.directions, p.base_distance_m, p.speed_gain_s,
                                     p.projection_gain, p.repulsion, CORRECTION_EPS, out)
        return ShieldResult(velocity_m_s=out, correction_m_s=total, sectors=int(count), last_sector=int(last))


@njit(cache=True, nogil=True)
def closing_ranges(l: np.ndarray, prev: np.ndarray, horizon_s: float, period_s: float, limit_m_s: float,
                   out: np.ndarray) -> None:  # pragma: no cover - compiled
    """The closing horizon of the module doc: ``out = l − horizon·clip((prev − l)/period, 0, limit)``,
    all (n,). A NaN stays NaN (the shield treats it as a candidate, see :func:`project`)."""
    for i in range(l.shape[0]):
        rate = (prev[i] - l[i]) / period_s
        if rate > limit_m_s:
            rate = limit_m_s
        out[i] = l[i] - horizon_s * rate if rate > 0.0 else l[i]


@njit(cache=True, nogil=True)
def project(v: np.ndarray, l: np.ndarray, directions: np.ndarray, base_m: float, gain_s: float,
            alpha: float, repulsion: float, eps: float, out: np.ndarray) -> tuple[float, int, int]:  # pragma: no cover
    """The sequential projection of the module doc on ``v`` (3,), ranges ``l`` (n,) and unit
    sector directions (n, 3): the corrected v into ``out`` (3,; may be ``v`` itself); returns
    (M_sh, corrections, last corrected sector). ``repulsion`` 0 is the paper's bound.
    Arrays out, scalars back: see the note above :func:`companion.core.lidar._fill`."""
    vx, vy, vz = v[0], v[1], v[2]
    speed = math.sqrt(vx * vx + vy * vy + vz * vz)
    d = base_m + gain_s * speed
    total = 0.0
    count = 0
    last = -1
    # Without repulsion a correction never lengthens v (|v - e·n|² = |v|² - e·(q + q_max) with
    # e > 0), so q = vᵀn <= speed all along and a sector whose q_max exceeds it cannot correct:
    # only the near sectors (usually a handful of the 360) need sorting. Visiting order among
    # them, and so the result, is the full sort's. A repulsive correction may lengthen v, so
    # then every sector is a candidate.
    limit = speed * (1.0 + 1e-9) + eps if repulsion == 0.0 else math.inf
    near = np.empty(l.shape[0], dtype=np.int64)
    n_near = 0
    for i in range(l.shape[0]):
        if not alpha * max(0.0, l[i] - d) > limit:  # "not >": a NaN range stays a candidate, as before
            near[n_near] = i
            n_near += 1
    near = near[:n_near]
    for i in near[np.argsort(l[near], kind="mergesort")]:  # nearest first; ties keep index order
        nx, ny, nz = directions[i, 0], directions[i, 1], directions[i, 2]
        q = nx * vx + ny * vy + nz * vz
        gap = l[i] - d
        if gap > 0.0:
            q_max = alpha * gap
        elif gap <= 0.0:
            q_max = repulsion * alpha * gap
        else:  # a NaN range: bound 0, the approach stopped, as max(0, NaN) gives
            q_max = 0.0
        # without repulsion q_max >= 0, so q > q_max already implies q > 0; eps keeps rounding
        # noise (q and q_max equal to the last bit) from counting as a correction
        if q > q_max + eps:
            excess = q - q_max
            vx -= excess * nx
            vy -= excess * ny
            vz -= excess * nz
            total += abs(excess)
            count += 1
            last = i
    out[0], out[1], out[2] = vx, vy, vz
    return total, count, last
