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


def quat_to_matrix(x: float, y: float, z: float, w: float) -> tuple[float, float, float, float, float, float,
                                                                   float, float, float]:
    """The rotation matrix of a unit quaternion (x, y, z, w), row-major (r00, r01, …, r22):
    body → world. The one place it is written out; the simulator's controllers call it jitted
    (``simulator.world.quad.quat_matrix``)."""
    return (1.0 - 2.0 * (y * y + z * z), 2.0 * (x * y - z * w), 2.0 * (x * z + y * w),
            2.0 * (x * y + z * w), 1.0 - 2.0 * (x * x + z * z), 2.0 * (y * z - x * w),
            2.0 * (x * z - y * w), 2.0 * (y * z + x * w), 1.0 - 2.0 * (x * x + y * y))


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
    """ENU vector → heading frame for a vehicle with ENU yaw (simulator side); vectors (..., 3),
    or horizontal ones (..., 2)."""
    v = np.asarray(vec_enu, dtype=np.float64)
    c, s = math.cos(yaw_enu_rad), math.sin(yaw_enu_rad)
    if v.shape == (3,):
        x, y, z = v.tolist()
        return np.array([c * x + s * y, -s * x + c * y, z])
    out = np.empty(v.shape)
    out[..., 0] = c * v[..., 0] + s * v[..., 1]
    out[..., 1] = -s * v[..., 0] + c * v[..., 1]
    out[..., 2:] = v[..., 2:]
    return out


def heading_to_enu(vec_heading: np.ndarray, yaw_enu_rad: float) -> np.ndarray:
    """Inverse of :func:`enu_to_heading`, (..., 3) or (..., 2)."""
    v = np.asarray(vec_heading, dtype=np.float64)
    c, s = math.cos(yaw_enu_rad), math.sin(yaw_enu_rad)
    if v.shape == (3,):
        f, left, u = v.tolist()
        return np.array([c * f - s * left, s * f + c * left, u])
    out = np.empty(v.shape)
    out[..., 0] = c * v[..., 0] - s * v[..., 1]
    out[..., 1] = s * v[..., 0] + c * v[..., 1]
    out[..., 2:] = v[..., 2:]
    return out


def enu_flu_to_ned_frd_attitude(
    quat_xyzw: np.ndarray | tuple[float, float, float, float],
    angular_velocity_enu_rad_s: np.ndarray | tuple[float, float, float],
) -> tuple[float, float, float, float, float, float]:
    """PyBullet attitude (FLU body in the ENU world) → MAVLink ATTITUDE (FRD body in NED).

    Returns (roll, pitch, yaw, rollspeed, pitchspeed, yawspeed): Euler ZYX angles in
    radians with yaw clockwise from north, and body rates in rad/s about the FRD axes.
    ``angular_velocity_enu_rad_s`` is the world-frame angular velocity PyBullet reports.
    """
    x, y, z, w = (float(v) for v in quat_xyzw)
    r00, r01, r02, r10, r11, r12, r20, r21, r22 = quat_to_matrix(x, y, z, w)  # body→world (FLU → ENU)
    # M = A·R·B with A = ENU→NED, B = FRD→FLU = diag(1, -1, -1): M20 = -r20, M21 = r21,
    # M22 = r22, M00 = r10, M10 = r00.
    roll = math.atan2(r21, r22)
    pitch = math.asin(max(-1.0, min(1.0, r20)))
    yaw = math.atan2(r00, r10)
    wx, wy, wz = (float(v) for v in angular_velocity_enu_rad_s)
    bx = r00 * wx + r10 * wy + r20 * wz  # Rᵀ ω: body FLU rates
    by = r01 * wx + r11 * wy + r21 * wz
    bz = r02 * wx + r12 * wy + r22 * wz
    return roll, pitch, yaw, bx, -by, -bz


EARTH_RADIUS_M = 6_371_000.0  # PX4's CONSTANTS_RADIUS_OF_EARTH


def ned_to_geodetic(position_ned_m: np.ndarray, origin_lat_deg: float, origin_lon_deg: float,
                    origin_alt_m: float) -> tuple[float, float, float]:
    """Local NED → (latitude deg, longitude deg, altitude m AMSL), flat-earth about the origin.

    Good to millimetres over the ±5 m arena; the origin is the local frame's (0, 0, 0).
    """
    n, e, d = (float(v) for v in position_ned_m)
    lat = origin_lat_deg + math.degrees(n / EARTH_RADIUS_M)
    lon = origin_lon_deg + math.degrees(e / (EARTH_RADIUS_M * math.cos(math.radians(origin_lat_deg))))
    return lat, lon, origin_alt_m - d


def geodetic_to_ned(lat_deg: float, lon_deg: float, alt_m: float, origin_lat_deg: float,
                    origin_lon_deg: float, origin_alt_m: float) -> np.ndarray:
    """Inverse of :func:`ned_to_geodetic`."""
    n = math.radians(lat_deg - origin_lat_deg) * EARTH_RADIUS_M
    e = math.radians(lon_deg - origin_lon_deg) * EARTH_RADIUS_M * math.cos(math.radians(origin_lat_deg))
    return np.array([n, e, origin_alt_m - alt_m])
