"""What the scripted baselines read from the observation (heading frame throughout)."""

from __future__ import annotations

import numpy as np

from companion.core.spec import ACTION, LIDAR, OBSERVATION

#: Unit (x, y) of each sector centre, shape (sectors, 2).
SECTOR_XY = np.stack([np.cos(LIDAR.sector_azimuths_rad()), np.sin(LIDAR.sector_azimuths_rad())], axis=-1)
#: The near-horizontal layers (−7.5°, 0°, +7.5°): what a planar planner treats as obstacles.
PLANAR_LAYERS = (1, 2, 3)


def goal_relative_m(obs: dict[str, np.ndarray]) -> np.ndarray:
    """Goal minus vehicle, heading frame, metres (3,)."""
    return np.asarray(obs["state"][0:3], dtype=np.float64) * OBSERVATION.goal_scale_m


def velocity_m_s(obs: dict[str, np.ndarray]) -> np.ndarray:
    return np.asarray(obs["state"][3:6], dtype=np.float64) * OBSERVATION.velocity_scale_m_s


def planar_ranges_m(obs: dict[str, np.ndarray], layers: tuple[int, ...] = PLANAR_LAYERS) -> np.ndarray:
    """Per-sector minimum range over ``layers`` of the current frame, metres (sectors,).

    A sector with no return reads the maximum range (the observation's 1.0)."""
    lidar = np.asarray(obs["lidar"][0], dtype=np.float64)
    return lidar[list(layers)].min(axis=0) * LIDAR.max_range_m


def obstacle_points_xy(obs: dict[str, np.ndarray], max_range_m: float | None = None) -> np.ndarray:
    """(k, 2) heading-frame points of the sectors that returned closer than ``max_range_m``."""
    r = planar_ranges_m(obs)
    limit = LIDAR.max_range_m * 0.999 if max_range_m is None else max_range_m
    hit = r < limit
    return SECTOR_XY[hit] * r[hit, None]


def altitude_action(goal_rel_m: np.ndarray, gain_s: float) -> float:
    """a_z that commands v_z = gain·Δz through the action mapping v_z = v_max·s_z·a_z."""
    return float(np.clip(gain_s * goal_rel_m[2] / (ACTION.v_max_m_s * ACTION.vertical_scale), -1.0, 1.0))


def velocity_action(v_xy_m_s: np.ndarray, az: float) -> np.ndarray:
    """A horizontal velocity (m/s) and a_z as an action in [-1, 1]^3."""
    a = np.array([v_xy_m_s[0] / ACTION.v_max_m_s, v_xy_m_s[1] / ACTION.v_max_m_s, az])
    return np.clip(a, -1.0, 1.0)
