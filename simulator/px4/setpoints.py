"""Offboard setpoints: SET_POSITION_TARGET_LOCAL_NED validation and the stream-rate check.

Socket-free: :func:`decode_setpoint` takes the message's fields, :class:`SetpointStream`
takes times. A type_mask bit that is *set* means "ignore this field" (MAVLink
POSITION_TARGET_TYPEMASK): 1|2|4 position x/y/z, 8|16|32 velocity, 64|128|256
acceleration, 512 force, 1024 yaw, 2048 yaw rate. MAVSDK's velocity+yaw mask is 0x9C7.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

FRAME_LOCAL_NED = 1
FRAME_BODY_NED = 8

MASK_POSITION = (1, 2, 4)
MASK_VELOCITY = (8, 16, 32)
MASK_ACCELERATION = (64, 128, 256)
MASK_FORCE = 512
MASK_YAW = 1024
MASK_YAW_RATE = 2048

# PX4 wants the stream faster than 2 Hz before it lets OFFBOARD engage (docs/design.md §11).
STREAM_MAX_GAP_S = 0.5
STREAM_MIN_DURATION_S = 1.0


@dataclass(frozen=True)
class Setpoint:
    """A validated setpoint, resolved into local NED at receipt.

    ``position_ned_m`` and ``velocity_ned_m_s`` are (3,) with NaN on the axes that are not
    controlled that way; ``yaw_ned_rad`` / ``yaw_rate_rad_s`` are None when ignored.
    ``received_s`` is simulation time; ``time_boot_ms`` is the sender's stamp.
    """

    position_ned_m: np.ndarray
    velocity_ned_m_s: np.ndarray
    yaw_ned_rad: float | None
    yaw_rate_rad_s: float | None
    time_boot_ms: int
    received_s: float
    type_mask: int
    frame: int


@dataclass(frozen=True)
class Rejected:
    """Why a setpoint was refused; ``kind`` is a short stable key for counting."""

    kind: str
    detail: str


def _finite(values: tuple[float, ...]) -> bool:
    return all(isinstance(v, int | float) and math.isfinite(v) for v in values)


def decode_setpoint(msg, yaw_ned_rad: float, now_s: float) -> Setpoint | Rejected:
    """Check one SET_POSITION_TARGET_LOCAL_NED (pymavlink message or alike).

    ``yaw_ned_rad`` is the vehicle yaw now; BODY_NED velocities are rotated by it.
    Acceleration fields are accepted as feed-forward but not used (the PID tracks
    velocity); a setpoint with acceleration only is refused, as is the force flag.
    """
    mask = int(msg.type_mask)
    frame = int(msg.coordinate_frame)
    if frame not in (FRAME_LOCAL_NED, FRAME_BODY_NED):
        return Rejected("frame", f"coordinate_frame {frame} (only LOCAL_NED=1, BODY_NED=8)")
    if mask & MASK_FORCE:
        return Rejected("force", "type_mask has the force bit (512); PX4 does not support force setpoints")
    pos_used = [not mask & b for b in MASK_POSITION]
    vel_used = [not mask & b for b in MASK_VELOCITY]
    acc_used = [not mask & b for b in MASK_ACCELERATION]
    pos = (msg.x, msg.y, msg.z)
    vel = (msg.vx, msg.vy, msg.vz)
    acc = (msg.afx, msg.afy, msg.afz)
    used_values = tuple(v for v, u in zip(pos, pos_used, strict=True) if u)
    used_values += tuple(v for v, u in zip(vel, vel_used, strict=True) if u)
    used_values += tuple(v for v, u in zip(acc, acc_used, strict=True) if u)
    yaw_used = not mask & MASK_YAW
    rate_used = not mask & MASK_YAW_RATE
    if yaw_used:
        used_values += (msg.yaw,)
    if rate_used:
        used_values += (msg.yaw_rate,)
    if not _finite(used_values):
        return Rejected("non_finite", "a field the type_mask uses is NaN or infinite")
    if not any(pos_used) and not any(vel_used):
        what = "acceleration" if any(acc_used) else "nothing"
        return Rejected("no_position_or_velocity", f"type_mask 0x{mask:X} controls {what}; need position or velocity")
    if frame == FRAME_BODY_NED and any(pos_used):
        return Rejected("body_position", "position in BODY_NED is not supported; send LOCAL_NED positions")
    p = np.array([float(v) if u else math.nan for v, u in zip(pos, pos_used, strict=True)])
    v = np.array([float(x) if u else math.nan for x, u in zip(vel, vel_used, strict=True)])
    if frame == FRAME_BODY_NED:
        c, s = math.cos(yaw_ned_rad), math.sin(yaw_ned_rad)
        fwd, right = np.nan_to_num(v[0]), np.nan_to_num(v[1])
        rotated = np.array([c * fwd - s * right, s * fwd + c * right])
        if vel_used[0] or vel_used[1]:
            v[0], v[1] = rotated
    return Setpoint(
        position_ned_m=p,
        velocity_ned_m_s=v,
        yaw_ned_rad=float(msg.yaw) if yaw_used else None,
        yaw_rate_rad_s=float(msg.yaw_rate) if rate_used else None,
        time_boot_ms=int(msg.time_boot_ms),
        received_s=now_s,
        type_mask=mask,
        frame=frame,
    )


class SetpointStream:
    """Tracks whether valid setpoints arrive fast enough, and for how long.

    A gap longer than :data:`STREAM_MAX_GAP_S` restarts the stream. ``ready`` is the
    OFFBOARD entry condition; ``age_s`` feeds the COM_OF_LOSS_T failsafe.
    """

    def __init__(self, max_gap_s: float = STREAM_MAX_GAP_S, min_duration_s: float = STREAM_MIN_DURATION_S) -> None:
        self.max_gap_s = max_gap_s
        self.min_duration_s = min_duration_s
        self.started_s: float | None = None
        self.last_s: float | None = None
        self.count = 0

    def note(self, now_s: float) -> None:
        if self.last_s is None or now_s - self.last_s > self.max_gap_s:
            self.started_s = now_s
        self.last_s = now_s
        self.count += 1

    def age_s(self, now_s: float) -> float:
        return math.inf if self.last_s is None else now_s - self.last_s

    def ready(self, now_s: float) -> bool:
        if self.started_s is None or self.age_s(now_s) > self.max_gap_s:
            return False
        return now_s - self.started_s >= self.min_duration_s - 1e-9
