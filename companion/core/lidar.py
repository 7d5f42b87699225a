"""LiDAR conditioning: sanitising, millimetre quantisation and sector min-pooling."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numba import njit

from companion.core.spec import LIDAR, LidarGeometry


@dataclass(frozen=True)
class SanitizeReport:
    """What :func:`sanitize_ranges` replaced: counts per kind of bad value."""

    non_finite: int = 0
    negative: int = 0
    below_min: int = 0
    above_max: int = 0

    @property
    def total(self) -> int:
        return self.non_finite + self.negative + self.below_min + self.above_max


def sanitize_ranges(
    ranges_m: np.ndarray, geometry: LidarGeometry = LIDAR
) -> tuple[np.ndarray, SanitizeReport]:
    """Replace values a range sensor cannot mean, and say how many were replaced.

    NaN, ±inf and negative ranges are treated as "no return" (max range), the common
    driver convention; ranges in (0, min_range) become min_range (something is there,
    closer than the sensor can resolve); ranges above max_range are clipped.
    Returns a new float64 array of the same shape.
    """
    r = np.array(ranges_m, dtype=np.float64, copy=True)
    finite = np.isfinite(r)
    n_nonfinite = int(r.size - np.count_nonzero(finite))
    r[~finite] = geometry.max_range_m
    negative = r < 0.0
    below = (r >= 0.0) & (r < geometry.min_range_m)
    above = r > geometry.max_range_m
    r[negative] = geometry.max_range_m
    r[below] = geometry.min_range_m
    r[above] = geometry.max_range_m
    report = SanitizeReport(
        non_finite=n_nonfinite,
        negative=int(np.count_nonzero(negative)),
        below_min=int(np.count_nonzero(below)),
        above_max=int(np.count_nonzero(above)),
    )
    return r, report


def fill_invalid(ranges_m: np.ndarray, previous_m: np.ndarray | None,
                 geometry: LidarGeometry = LIDAR) -> tuple[np.ndarray, int]:
    """Replace NaN (invalid) rays with the previous scan's value for the same ray, or with
    max range when there is none; +inf (no return) becomes max range.

    Returns (ranges, number of invalid rays). Holding the last reading is what range
    drivers commonly do for a single dropped return; callers decide what fraction of
    invalid rays makes a scan unusable.
    """
    r = np.ascontiguousarray(ranges_m, dtype=np.float64)
    out = np.empty_like(r)
    if previous_m is None:
        return out, _fill(r, r, False, geometry.max_range_m, out)
    prev = np.ascontiguousarray(previous_m, dtype=np.float64)
    if prev.shape != r.shape:
        raise ValueError(f"previous_m has shape {prev.shape}, ranges_m {r.shape}")
    return out, _fill(r, prev, True, geometry.max_range_m, out)


#: a scan with more invalid (sensor-flagged) rays than this fraction is not flown on: the
#: companion answers it with zero velocity and does not run the policy on it; the env's
#: ``lidar_invalid`` perturbation does the same (``simulator.world.env``)
MAX_INVALID_FRACTION = 0.2


def condition_scan(ranges_m: np.ndarray, previous_m: np.ndarray | None,
                   geometry: LidarGeometry = LIDAR) -> tuple[np.ndarray, int, bool]:
    """:func:`fill_invalid`, and whether the scan may be flown on (at most
    :data:`MAX_INVALID_FRACTION` of its rays invalid). Returns (ranges, invalid rays, usable);
    the filled ranges are the next scan's ``previous_m`` whether usable or not."""
    ranges, n_bad = fill_invalid(ranges_m, previous_m, geometry)
    return ranges, n_bad, n_bad <= MAX_INVALID_FRACTION * ranges.size


# The two per-frame passes below are numba kernels (compiled once, cached on disk): as numpy
# they were a copy, two masks and a masked store each, ~15 us of call overhead a decision.
# Like every kernel on the decision path they write into arrays the caller allocates and
# return scalars only: numba boxes a returned array through a Python call
# (numba.core.serialize._numba_unpickle), the first Python code to run after the kernel, so
# that is where a signal that arrived during it is handled, and an exception its handler
# raises there (Ctrl-C's KeyboardInterrupt, a worker's SystemExit) comes out as SystemError.
@njit(cache=True, nogil=True)
def _fill(r: np.ndarray, prev: np.ndarray, has_prev: bool, max_range: float,
          out: np.ndarray) -> int:  # pragma: no cover - compiled
    src = r.reshape(-1)
    old = prev.reshape(-1)
    dst = out.reshape(-1)
    n_bad = 0
    for i in range(src.size):
        x = src[i]
        if x != x:  # NaN: the sensor flagged the ray invalid
            n_bad += 1
            x = old[i] if has_prev else max_range
        if x == np.inf:
            x = max_range
        dst[i] = x
    return n_bad


def quantize_mm(ranges_m: np.ndarray) -> np.ndarray:
    """Round to whole millimetres, as the UDP stream carries them (uint16 mm)."""
    return np.rint(np.asarray(ranges_m, dtype=np.float64) * 1000.0) / 1000.0


def pool_sectors(ranges_m: np.ndarray, geometry: LidarGeometry = LIDAR) -> np.ndarray:
    """Sector min-pooling: (layers, rays) → (layers, sectors), metres.

    Sector ``k`` keeps the minimum of rays ``k*3 … k*3+2`` of its layer; NaN propagates.
    """
    return pool_sectors_finite(ranges_m, geometry)[0]


def pool_sectors_finite(ranges_m: np.ndarray, geometry: LidarGeometry = LIDAR) -> tuple[np.ndarray, bool]:
    """:func:`pool_sectors` and whether every pooled value is finite, in one pass."""
    r = np.asarray(ranges_m, dtype=np.float64)
    expected = (geometry.n_layers, geometry.rays_per_layer)
    if r.shape != expected:
        raise ValueError(f"ranges_m has shape {r.shape}, expected {expected}")
    k = geometry.rays_per_sector
    out = np.empty((expected[0], expected[1] // k))
    return out, _pool(np.ascontiguousarray(r), k, out)


@njit(cache=True, nogil=True)
def _pool(r: np.ndarray, k: int, out: np.ndarray) -> bool:  # pragma: no cover - compiled
    """Min over each run of ``k`` rays into ``out`` (NaN propagates, as with np.minimum); all finite?"""
    layers, rays = r.shape
    finite = True
    for layer in range(layers):
        for s in range(rays // k):
            m = r[layer, s * k]
            for j in range(1, k):
                x = r[layer, s * k + j]
                if x < m or x != x:  # once NaN, m stays NaN (x < NaN is false)
                    m = x
            out[layer, s] = m
            finite = finite and abs(m) < np.inf  # False for ±inf and NaN
    return finite


def sector_directions(geometry: LidarGeometry = LIDAR) -> np.ndarray:
    """Unit vector of each sector centre in the heading frame, shape (layers*sectors, 3).

    Row order is the shield's visiting order: layer 0 first, azimuth ascending.
    """
    az = geometry.sector_azimuths_rad()
    pitch = geometry.layer_pitches_rad()
    cp = np.cos(pitch)[:, None]
    dirs = np.stack(
        [
            cp * np.cos(az)[None, :],
            cp * np.sin(az)[None, :],
            np.broadcast_to(np.sin(pitch)[:, None], (pitch.size, az.size)),
        ],
        axis=-1,
    )
    return np.ascontiguousarray(dirs.reshape(-1, 3))


def ray_directions(geometry: LidarGeometry = LIDAR) -> np.ndarray:
    """Unit vector of every ray in the heading frame, shape (layers, rays, 3)."""
    az = geometry.ray_azimuths_rad()
    pitch = geometry.layer_pitches_rad()
    cp = np.cos(pitch)[:, None]
    return np.stack(
        [
            cp * np.cos(az)[None, :],
            cp * np.sin(az)[None, :],
            np.broadcast_to(np.sin(pitch)[:, None], (pitch.size, az.size)),
        ],
        axis=-1,
    )
