"""OBSTACLE_DISTANCE from the pooled LiDAR: what a ground station and PX4's collision
prevention read (MAVLink common, msg 330).

The middle (0° pitch) layer's 72 sectors go out as 72 distances in centimetres, 5° apart.
MAVLink counts angles clockwise (FRD / NED), our sectors counter-clockwise from forward
(FLU heading frame), so element ``i`` is sector ``(-i) mod 72`` and the first element's
angle is minus the first sector's centre azimuth (−1.67°).

* ``frame="body"`` (default): ``MAV_FRAME_BODY_FRD`` (12), angles from the vehicle's nose;
  PX4 rotates them with its own attitude estimate.
* ``frame="north"``: ``MAV_FRAME_LOCAL_NED`` (1), angles from north: the offset adds the
  heading of the scan.

A sector with no return is ``max_distance + 1`` ("no obstacle", per the message spec); a
sector whose value cannot be trusted (non-finite) is ``UINT16_MAX`` ("unknown").
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Literal

import numpy as np

from companion.core.spec import LIDAR, LidarGeometry

MAV_FRAME_LOCAL_NED = 1
MAV_FRAME_BODY_FRD = 12
MAV_DISTANCE_SENSOR_LASER = 0
UNKNOWN = 65535

ObstacleFrame = Literal["body", "north"]


@dataclass(frozen=True)
class ObstacleDistance:
    """The fields of one OBSTACLE_DISTANCE message (``time_usec`` left to the sender)."""

    distances_cm: np.ndarray  # (72,) uint16
    increment_deg: int
    increment_f_deg: float
    min_distance_cm: int
    max_distance_cm: int
    angle_offset_deg: float
    frame: int
    sensor_type: int = MAV_DISTANCE_SENSOR_LASER

    def angles_deg(self) -> np.ndarray:
        """Clockwise angle of each element in ``frame``, degrees."""
        return self.angle_offset_deg + self.increment_f_deg * np.arange(len(self.distances_cm))


def obstacle_distance(pooled_m: np.ndarray, yaw_ned_rad: float = 0.0, frame: ObstacleFrame = "body",
                      geometry: LidarGeometry = LIDAR) -> ObstacleDistance:
    """Build the message fields from pooled ranges (layers, sectors) in metres."""
    pooled = np.asarray(pooled_m, dtype=np.float64)
    if pooled.shape != (geometry.n_layers, geometry.sectors_per_layer):
        raise ValueError(f"pooled ranges must be {(geometry.n_layers, geometry.sectors_per_layer)}, "
                         f"got {pooled.shape}")
    n = geometry.sectors_per_layer
    if n > 72:
        raise ValueError("OBSTACLE_DISTANCE carries at most 72 sectors")
    middle = pooled[geometry.middle_layer]
    order = (-np.arange(n)) % n
    r = middle[order]
    min_cm = round(geometry.min_range_m * 100)
    max_cm = round(geometry.max_range_m * 100)
    cm = np.full(n, UNKNOWN, dtype=np.uint16)
    ok = np.isfinite(r)
    vals = np.clip(np.round(r[ok] * 100.0), min_cm, max_cm)
    vals[vals >= max_cm] = max_cm + 1  # nothing within range
    cm[ok] = vals.astype(np.uint16)
    step = 360.0 / n
    offset = -math.degrees(float(geometry.sector_azimuths_rad()[0]))
    if frame == "north":
        offset += math.degrees(yaw_ned_rad)
        mav_frame = MAV_FRAME_LOCAL_NED
    elif frame == "body":
        mav_frame = MAV_FRAME_BODY_FRD
    else:
        raise ValueError(f"obstacle distance frame must be 'body' or 'north', got {frame!r}")
    offset = (offset + 180.0) % 360.0 - 180.0
    return ObstacleDistance(cm, round(step), step, min_cm, max_cm, offset, mav_frame)
