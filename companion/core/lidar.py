"""LiDAR conditioning: sanitising, millimetre quantisation and sector min-pooling."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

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
    r = np.array(ranges_m, dtype=np.float64, copy=True)
    bad = np.isnan(r)
    n_bad = int(np.count_nonzero(bad))
    if n_bad:
        r[bad] = geometry.max_range_m if previous_m is None else np.asarray(previous_m)[bad]
    r[r == np.inf] = geometry.max_range_m  # == inf: np.isposinf's mask in one ufunc
    return r, n_bad


def quantize_mm(ranges_m: np.ndarray) -> np.ndarray:
    """Round to whole millimetres, as the UDP stream carries them (uint16 mm)."""
    return np.rint(np.asarray(ranges_m, dtype=np.float64) * 1000.0) / 1000.0


def pool_sectors(ranges_m: np.ndarray, geometry: LidarGeometry = LIDAR) -> np.ndarray:
    """Sector min-pooling: (layers, rays) → (layers, sectors), metres.

    Sector ``k`` keeps the minimum of rays ``k*3 … k*3+2`` of its layer.
    """
    r = np.asarray(ranges_m, dtype=np.float64)
    expected = (geometry.n_layers, geometry.rays_per_layer)
    if r.shape != expected:
        raise ValueError(f"ranges_m has shape {r.shape}, expected {expected}")
    k = geometry.rays_per_sector
    # k strided views and k-1 elementwise minimums: ~10x faster than reshape(...).min(axis=2)
    out = r[:, 0::k].copy()
    for j in range(1, k):
        np.minimum(out, r[:, j::k], out=out)
    return out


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
