"""LiDAR conditioning (docs/design.md §5): sanitising, mm quantisation, pooling, sector geometry."""

from __future__ import annotations

import math

import numpy as np
import pytest

from companion.core.lidar import (
    MAX_INVALID_FRACTION,
    condition_scan,
    fill_invalid,
    pool_sectors,
    quantize_mm,
    ray_directions,
    sanitize_ranges,
    sector_directions,
)
from companion.core.spec import LIDAR

STEP_RAD = 2.0 * math.pi / 216.0  # one ray step, 360/216 = 5/3 degrees


def open_scan() -> np.ndarray:
    return np.full((5, 216), 5.0)


# ---------------------------------------------------------------- pooling


def test_pool_sectors_min_of_three_adjacent_rays() -> None:
    scan = open_scan()
    scan[2, 3:6] = [2.0, 1.5, 3.0]  # middle layer, sector 1 = rays 3..5 -> min 1.5
    scan[0, 0] = 0.7  # layer 0, ray 0 -> sector 0
    scan[0, 2] = 0.6  # ray 2 is still sector 0: min(0.7, 5, 0.6) = 0.6
    scan[0, 3] = 0.4  # ray 3 starts sector 1
    scan[4, 215] = 0.9  # last ray -> sector 71
    scan[3, 213] = 1.1  # ray 213 = 3*71 -> sector 71
    scan[1, 212] = 1.2  # ray 212 = 3*70 + 2 -> sector 70
    pooled = pool_sectors(scan)
    assert pooled.shape == (5, 72)
    assert pooled.dtype == np.float64
    expected = np.full((5, 72), 5.0)
    expected[2, 1] = 1.5
    expected[0, 0] = 0.6
    expected[0, 1] = 0.4
    expected[4, 71] = 0.9
    expected[3, 71] = 1.1
    expected[1, 70] = 1.2
    np.testing.assert_array_equal(pooled, expected)


def test_pool_sectors_matches_reshape_min() -> None:
    # an independent formulation: sector k = rays 3k..3k+2
    rng = np.random.default_rng(7)
    scan = rng.uniform(0.05, 5.0, size=(5, 216))
    np.testing.assert_array_equal(pool_sectors(scan), scan.reshape(5, 72, 3).min(axis=2))


def test_pool_sectors_does_not_modify_input() -> None:
    scan = open_scan()
    scan[2, 1] = 0.3
    before = scan.copy()
    pool_sectors(scan)
    np.testing.assert_array_equal(scan, before)


@pytest.mark.parametrize("shape", [(5, 215), (4, 216), (216, 5), (216,), (5, 72), (2, 5, 216)])
def test_pool_sectors_wrong_shape_raises(shape: tuple[int, ...]) -> None:
    with pytest.raises(ValueError, match="expected"):
        pool_sectors(np.full(shape, 5.0))


# ---------------------------------------------------------------- sanitising


def test_sanitize_replaces_and_counts() -> None:
    raw = np.array([np.nan, np.inf, -np.inf, -1.0, 0.0, 0.01, 0.05, 2.5, 5.0, 7.0])
    out, report = sanitize_ranges(raw)
    # NaN, +inf, -inf, -1 -> max (5); 0 and 0.01 -> min (0.05); 0.05 kept; 7 -> 5
    np.testing.assert_array_equal(out, [5.0, 5.0, 5.0, 5.0, 0.05, 0.05, 0.05, 2.5, 5.0, 5.0])
    assert report.non_finite == 3  # NaN, +inf, -inf (not also counted as negative)
    assert report.negative == 1
    assert report.below_min == 2
    assert report.above_max == 1
    assert report.total == 7


def test_sanitize_clean_scan_is_untouched_and_input_not_modified() -> None:
    raw = np.linspace(0.05, 5.0, 5 * 216).reshape(5, 216)
    before = raw.copy()
    out, report = sanitize_ranges(raw)
    np.testing.assert_array_equal(out, raw)
    assert out is not raw
    assert report.total == 0
    np.testing.assert_array_equal(raw, before)


def test_sanitize_keeps_shape_and_returns_float64() -> None:
    raw = np.full((5, 216), 3.0, dtype=np.float32)
    raw[1, 7] = np.nan
    out, report = sanitize_ranges(raw)
    assert out.shape == (5, 216)
    assert out.dtype == np.float64
    assert out[1, 7] == 5.0
    assert report.non_finite == 1
    assert np.isnan(raw[1, 7])


# ---------------------------------------------------------------- quantisation


def test_quantize_mm() -> None:
    # 1.2344 m = 1234.4 mm -> 1234; 1.2346 -> 1235; 2.0004 -> 2000; 4.9996 -> 5000
    np.testing.assert_allclose(
        quantize_mm(np.array([1.2344, 1.2346, 2.0004, 4.9996, 0.05])),
        [1.234, 1.235, 2.0, 5.0, 0.05],
        rtol=0.0,
        atol=1e-12,
    )


def test_quantize_mm_gives_whole_millimetres() -> None:
    rng = np.random.default_rng(3)
    q = quantize_mm(rng.uniform(0.05, 5.0, size=(5, 216)))
    mm = q * 1000.0
    np.testing.assert_allclose(mm, np.rint(mm), rtol=0.0, atol=1e-9)
    # idempotent: quantised values survive a uint16-mm round trip unchanged
    np.testing.assert_array_equal(quantize_mm(q), q)
    np.testing.assert_array_equal(np.rint(mm).astype(np.uint16) / 1000.0, q)


# ---------------------------------------------------------------- sector geometry


def test_sector_directions_shape_and_unit_norm() -> None:
    d = sector_directions()
    assert d.shape == (360, 3)
    np.testing.assert_allclose(np.linalg.norm(d, axis=1), 1.0, rtol=0.0, atol=1e-15)


def test_sector_zero_centre_is_one_ray_step() -> None:
    # sector 0 = rays 0, 1, 2; its middle ray 1 points at 1 * 360/216 = 5/3 degrees
    az = LIDAR.sector_azimuths_rad()
    assert az[0] == pytest.approx(STEP_RAD, abs=1e-15)
    assert math.degrees(az[0]) == pytest.approx(5.0 / 3.0)
    # centres are 5k + 5/3 degrees
    np.testing.assert_allclose(np.degrees(az), 5.0 * np.arange(72) + 5.0 / 3.0, atol=1e-12)


def test_sector_directions_first_row_by_hand() -> None:
    # row 0: layer 0 (pitch -15 deg), sector 0 (azimuth 5/3 deg)
    p, a = math.radians(-15.0), math.radians(5.0 / 3.0)
    expected = [math.cos(p) * math.cos(a), math.cos(p) * math.sin(a), math.sin(p)]
    np.testing.assert_allclose(sector_directions()[0], expected, atol=1e-15)
    # row 2*72 + 18: middle layer (pitch 0), sector 18 -> 90 + 5/3 deg: mostly left
    a18 = math.radians(91.0 + 2.0 / 3.0)
    np.testing.assert_allclose(
        sector_directions()[2 * 72 + 18], [math.cos(a18), math.sin(a18), 0.0], atol=1e-15
    )


def test_sector_directions_order_layer_first_then_azimuth() -> None:
    d = sector_directions().reshape(5, 72, 3)
    # layer pitch ascending: -15, -7.5, 0, 7.5, 15 (z = sin(pitch), constant within a layer)
    pitches = np.degrees(np.arcsin(d[:, :, 2]))
    np.testing.assert_allclose(pitches, np.repeat([[-15.0], [-7.5], [0.0], [7.5], [15.0]], 72, 1), atol=1e-12)
    # azimuth ascending within each layer
    az = np.mod(np.arctan2(d[:, :, 1], d[:, :, 0]), 2.0 * math.pi)
    assert np.all(np.diff(az, axis=1) > 0)
    np.testing.assert_allclose(az, np.broadcast_to(LIDAR.sector_azimuths_rad(), (5, 72)), atol=1e-12)


def test_sector_direction_is_its_middle_ray() -> None:
    rays = ray_directions()
    assert rays.shape == (5, 216, 3)
    np.testing.assert_allclose(sector_directions().reshape(5, 72, 3), rays[:, 1::3, :], atol=1e-15)


def test_ray_zero_points_forward_and_ray_54_left() -> None:
    rays = ray_directions()
    # middle layer, ray 0: forward (1, 0, 0); ray 54 = 54 * 5/3 = 90 deg: left (0, 1, 0)
    np.testing.assert_allclose(rays[2, 0], [1.0, 0.0, 0.0], atol=1e-15)
    np.testing.assert_allclose(rays[2, 54], [0.0, 1.0, 0.0], atol=1e-15)


def test_invalid_rays_are_held_from_the_last_scan_and_no_return_reads_max_range() -> None:
    prev = np.full((LIDAR.n_layers, LIDAR.rays_per_layer), 3.0)
    scan = np.full_like(prev, 5.0)
    scan[0, 0], scan[1, 7], scan[4, 215] = np.nan, np.inf, np.nan
    out, n_bad = fill_invalid(scan, prev)
    assert n_bad == 2 and out[0, 0] == 3.0 and out[4, 215] == 3.0 and out[1, 7] == LIDAR.max_range_m
    assert np.isnan(scan[0, 0])  # the input is left alone
    first, n = fill_invalid(scan, None)  # no previous scan: invalid reads as max range
    assert n == 2 and first[0, 0] == LIDAR.max_range_m
    with pytest.raises(ValueError, match="shape"):
        fill_invalid(scan, prev[:2])


def test_a_scan_over_the_invalid_limit_is_not_flown_on() -> None:
    size = LIDAR.n_layers * LIDAR.rays_per_layer
    limit = int(MAX_INVALID_FRACTION * size)  # 216 of 1,080
    for n_bad, usable in ((0, True), (limit, True), (limit + 1, False), (size, False)):
        scan = np.full(size, 4.0)
        scan[:n_bad] = np.nan
        out, n, ok = condition_scan(scan.reshape(LIDAR.n_layers, -1), None)
        assert (n, ok) == (n_bad, usable) and np.all(np.isfinite(out))
