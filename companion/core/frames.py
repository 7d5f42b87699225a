"""Frames and the only place where they are converted.

- ENU: PyBullet world, x east, y north, z up.
- NED: MAVLink local frame, x north, y east, z down. Origin: arena centre on the ground.
- Heading frame: gravity-aligned, rotated by vehicle yaw only; x forward, y left, z up.
  LiDAR sectors, goal vector, velocity, actions and the shield all live in it.

Yaw conventions: ``yaw_ned_rad`` is clockwise from north (MAVLink ATTITUDE.yaw);
``yaw_enu_rad`` is counter-clockwise from east (PyBullet). They are related by
``yaw_ned = pi/2 - yaw_enu``.
"""

from __future__ import annotations

import math

import numpy as np


def wrap_angle(angle_rad: float | np.ndarray) -> float | np.ndarray:
    """Wrap to [-pi, pi)."""
    return (np.asarray(angle_rad) + math.pi) % (2.0 * math.pi) - math.pi


def enu_to_ned(vec_enu: np.ndarray) -> np.ndarray:
    """(x, y, z) ENU → (y, x, -z) NED; works on (..., 3)."""
    v = np.asarray(vec_enu, dtype=np.float64)
    if v.shape == (3,):  # the per-decision case: scalar math beats three slice writes
        x, y, z = v.tolist()
        return np.array([y, x, -z])
    out = np.empty(v.shape)
    out[..., 0] = v[..., 1]
    out[..., 1] = v[..., 0]
    out[..., 2] = -v[..., 2]
    return out


def ned_to_enu(vec_ned: np.ndarray) -> np.ndarray:
    """(n, e, d) NED → (e, n, -d) ENU; the map is its own inverse."""
    return enu_to_ned(vec_ned)


def _wrap_scalar(angle_rad: float) -> float:
    return (angle_rad + math.pi) % (2.0 * math.pi) - math.pi


def yaw_enu_to_ned(yaw_enu_rad: float) -> float:
    return _wrap_scalar(math.pi / 2.0 - float(yaw_enu_rad))


def yaw_ned_to_enu(yaw_ned_rad: float) -> float:
    return _wrap_scalar(math.pi / 2.0 - float(yaw_ned_rad))


def quat_to_yaw(quat_xyzw: np.ndarray | tuple[float, float, float, float]) -> float:
    """Yaw (rotation about +z) of a quaternion (x, y, z, w), radians.

    For a PyBullet (ENU) orientation this is ``yaw_enu_rad``; for a MAVLink (NED, w first
    reordered to xyzw) orientation it is ``yaw_ned_rad``: the formula is frame-agnostic.
    """
    x, y, z, w = quat_xyzw
    return math.atan2(2.0 * (w * z + x * y), 1.0 - 2.0 * (y * y + z * z))


def ned_to_heading(vec_ned: np.ndarray, yaw_ned_rad: float) -> np.ndarray:
    """NED vector → heading frame (forward, left, up) for a vehicle with NED yaw."""
    v = np.asarray(vec_ned, dtype=np.float64)
    c, s = math.cos(yaw_ned_rad), math.sin(yaw_ned_rad)
    if v.shape == (3,):
        n, e, d = v.tolist()
        return np.array([c * n + s * e, s * n - c * e, -d])
    out = np.empty(v.shape)
    out[..., 0] = c * v[..., 0] + s * v[..., 1]
    out[..., 1] = s * v[..., 0] - c * v[..., 1]  # left = -right
    out[..., 2] = -v[..., 2]
    return out


def heading_to_ned(vec_heading: np.ndarray, yaw_ned_rad: float) -> np.ndarray:
    """Heading frame (forward, left, up) → NED; inverse of :func:`ned_to_heading`."""
    v = np.asarray(vec_heading, dtype=np.float64)
    c, s = math.cos(yaw_ned_rad), math.sin(yaw_ned_rad)
    if v.shape == (3,):
        f, left, u = v.tolist()
        return np.array([c * f + s * left, s * f - c * left, -u])
    forward, right = v[..., 0], -v[..., 1]
    out = np.empty(v.shape)
    out[..., 0] = c * forward - s * right
    out[..., 1] = s * forward + c * right
    out[..., 2] = -v[..., 2]
    return out


def enu_to_heading(vec_enu: np.ndarray, yaw_enu_rad: float) -> np.ndarray:
    """ENU vector → heading frame for a vehicle with ENU yaw (simulator side)."""
    v = np.asarray(vec_enu, dtype=np.float64)
    c, s = math.cos(yaw_enu_rad), math.sin(yaw_enu_rad)
    if v.shape == (3,):
        x, y, z = v.tolist()
        return np.array([c * x + s * y, -s * x + c * y, z])
    out = np.empty(v.shape)
    out[..., 0] = c * v[..., 0] + s * v[..., 1]
    out[..., 1] = -s * v[..., 0] + c * v[..., 1]
    out[..., 2] = v[..., 2]
    return out


def heading_to_enu(vec_heading: np.ndarray, yaw_enu_rad: float) -> np.ndarray:
    v = np.asarray(vec_heading, dtype=np.float64)
    c, s = math.cos(yaw_enu_rad), math.sin(yaw_enu_rad)
    if v.shape == (3,):
        f, left, u = v.tolist()
        return np.array([c * f - s * left, s * f + c * left, u])
    out = np.empty(v.shape)
    out[..., 0] = c * v[..., 0] - s * v[..., 1]
    out[..., 1] = s * v[..., 0] + c * v[..., 1]
    out[..., 2] = v[..., 2]
    return out
