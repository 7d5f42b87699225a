"""OBSTACLE_DISTANCE fields from pooled ranges: angles, units, sentinels, frames."""

from __future__ import annotations

import math

import numpy as np
import pytest

from companion.core.obstacle_distance import (
    MAV_FRAME_BODY_FRD,
    MAV_FRAME_LOCAL_NED,
    UNKNOWN,
    obstacle_distance,
)
from companion.core.spec import LIDAR


def _pooled(fill: float = LIDAR.max_range_m) -> np.ndarray:
    return np.full((LIDAR.n_layers, LIDAR.sectors_per_layer), fill)


def test_each_element_reports_the_sector_at_its_clockwise_angle() -> None:
    pooled = _pooled()
    az_ccw = np.degrees(LIDAR.sector_azimuths_rad())
    pooled[LIDAR.middle_layer] = 1.0 + np.arange(LIDAR.sectors_per_layer) * 0.05  # distinct per sector
    od = obstacle_distance(pooled)
    assert od.frame == MAV_FRAME_BODY_FRD and od.increment_deg == 5 and od.increment_f_deg == 5.0
    assert (od.min_distance_cm, od.max_distance_cm) == (5, 500)
    for i, angle_cw in enumerate(od.angles_deg()):
        sector = int(np.argmin(np.abs(((-angle_cw) - az_ccw + 180.0) % 360.0 - 180.0)))
        assert od.distances_cm[i] == round(pooled[LIDAR.middle_layer, sector] * 100)
    assert od.angle_offset_deg == pytest.approx(-360.0 / 216.0)


def test_an_obstacle_on_the_left_is_at_minus_90_degrees_clockwise() -> None:
    pooled = _pooled()
    az = np.degrees(LIDAR.sector_azimuths_rad())
    pooled[LIDAR.middle_layer, np.argmin(np.abs(az - 91.67))] = 0.8  # CCW +90: left
    od = obstacle_distance(pooled)
    i = int(np.argmin(od.distances_cm))
    assert od.distances_cm[i] == 80
    assert ((od.angles_deg()[i] + 180.0) % 360.0 - 180.0) == pytest.approx(-91.67, abs=0.01)


def test_no_return_unknown_and_clamping() -> None:
    pooled = _pooled()
    mid = pooled[LIDAR.middle_layer]
    mid[0], mid[1], mid[2] = np.nan, 0.01, 4.9999
    od = obstacle_distance(pooled)
    assert od.distances_cm[0] == UNKNOWN                           # sector 0 is element 0
    assert od.distances_cm[-1] == 5                                # sector 1 is element 71: clamped up
    assert od.distances_cm[-2] == 501                              # rounds to max: "no obstacle"
    assert np.all(od.distances_cm[1:-2] == 501)


def test_north_frame_adds_the_heading() -> None:
    od = obstacle_distance(_pooled(), yaw_ned_rad=math.radians(30.0), frame="north")
    assert od.frame == MAV_FRAME_LOCAL_NED
    assert od.angle_offset_deg == pytest.approx(30.0 - 360.0 / 216.0)


def test_wrong_shape_or_frame_is_refused() -> None:
    with pytest.raises(ValueError, match="pooled ranges"):
        obstacle_distance(np.ones((3, 72)))
    with pytest.raises(ValueError, match="frame"):
        obstacle_distance(_pooled(), frame="enu")  # type: ignore[arg-type]
