"""Run every numba kernel of the per-frame decision path once, before the first real frame.

The kernels (decode, invalid-ray fill, pooling, frame stack, aux windows, shield) are compiled
once and cached on disk, but the first call in a process still loads and links them: ~0.1–1 s,
and more on a busy machine or a fresh checkout with no cache yet. A flight must not spend that
on its first LiDAR frame (the stale-input watchdog is 100 ms; a lockstep simulator waits
0.5 s), so the processes that decide call :func:`warm_up` while they start.
"""

from __future__ import annotations

import time

import numpy as np

from companion.core import wire
from companion.core.lidar import fill_invalid
from companion.core.pipeline import DecisionCore
from companion.core.spec import LIDAR, LidarGeometry
from companion.core.types import VehicleState


def warm_up(geometry: LidarGeometry = LIDAR) -> float:
    """One synthetic frame through decode → fill → observe → command; returns the seconds it took."""
    t0 = time.perf_counter()
    ranges = np.full((geometry.n_layers, geometry.rays_per_layer), 0.5 * geometry.max_range_m)
    ranges[0, 0] = np.nan  # an invalid ray: the fill's replacement branch
    frame = wire.decode(wire.encode(ranges, 0, 0, 0.0, geometry), geometry)
    filled, _ = fill_invalid(frame.ranges_m, None, geometry)
    filled, _ = fill_invalid(frame.ranges_m, filled, geometry)
    frame.ranges_or_max()  # the OBSTACLE_DISTANCE publisher's path
    for stack in (True, False):
        core = DecisionCore(frame_stack=stack, geometry=geometry)
        core.observe(filled, VehicleState(np.zeros(3), np.zeros(3), 0.0), np.array([1.0, 0.0, -1.0]))
        core.command(np.array([1.0, 0.0, 0.0]))
    return time.perf_counter() - t0
