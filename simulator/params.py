"""The autopilot parameters uav-sim uses, and the MAVLink parameter protocol's value encoding.

Names, types and meanings follow PX4; defaults are scaled to the 8 m arena and the
27 g quad (PX4's MPC_XY_VEL_MAX is 12 m/s, here 1 m/s). Integers travel byte-wise in
PARAM_VALUE.param_value, as PX4 does (AUTOPILOT_VERSION advertises
MAV_PROTOCOL_CAPABILITY_PARAM_ENCODE_BYTEWISE).
"""

from __future__ import annotations

import math
import struct
from dataclasses import dataclass

MAV_PARAM_TYPE_INT32 = 6
MAV_PARAM_TYPE_REAL32 = 9


@dataclass(frozen=True)
class ParamSpec:
    """One parameter: ``kind`` is MAV_PARAM_TYPE_REAL32 or MAV_PARAM_TYPE_INT32."""

    name: str
    kind: int
    default: float
    minimum: float
    maximum: float
    description: str
    read_only: bool = False


def _real(name: str, default: float, lo: float, hi: float, text: str) -> ParamSpec:
    return ParamSpec(name, MAV_PARAM_TYPE_REAL32, default, lo, hi, text)


def _int(name: str, default: int, lo: int, hi: int, text: str, read_only: bool = False) -> ParamSpec:
    return ParamSpec(name, MAV_PARAM_TYPE_INT32, default, lo, hi, text, read_only)


PARAMS: tuple[ParamSpec, ...] = (
    _real("MIS_TAKEOFF_ALT", 2.5, 0.0, 80.0, "takeoff altitude above home, m (uav-sim: the episode start altitude)"),
    _real("COM_OF_LOSS_T", 1.0, 0.0, 60.0, "offboard setpoint timeout before the failsafe, s"),
    _int("COM_OBL_RC_ACT", 0, 0, 7, "offboard-loss action: 0-2 and 5 Hold (no RC here), 3 RTL, 4 Land, 6-7 disarm"),
    _real("COM_DISARM_LAND", 2.0, -1.0, 20.0, "auto-disarm this long after landing, s (<= 0 off)"),
    _real("COM_DISARM_PRFLT", 10.0, -1.0, 20.0, "auto-disarm this long after arming without takeoff, s (<= 0 off)"),
    _real("MPC_XY_VEL_MAX", 1.0, 0.0, 20.0, "horizontal speed limit, m/s"),
    _real("MPC_XY_CRUISE", 0.6, 0.0, 20.0, "horizontal speed in auto modes (RTL), m/s"),
    _real("MPC_Z_VEL_MAX_UP", 1.0, 0.1, 8.0, "climb speed limit, m/s"),
    _real("MPC_Z_VEL_MAX_DN", 1.0, 0.1, 4.0, "descent speed limit, m/s"),
    _real("MPC_TKO_SPEED", 0.8, 0.1, 5.0, "takeoff climb speed, m/s"),
    _real("MPC_LAND_SPEED", 0.7, 0.1, 4.0, "landing descent speed above 1 m, m/s"),
    _real("MPC_LAND_CRWL", 0.3, 0.1, 1.0, "landing descent speed below 1 m, m/s"),
    _real("MPC_XY_P", 0.95, 0.0, 2.0, "horizontal position gain, 1/s"),
    _real("MPC_Z_P", 1.0, 0.0, 2.0, "vertical position gain, 1/s"),
    _real("RTL_RETURN_ALT", 2.0, 0.0, 150.0, "minimum altitude for the return leg, m"),
    _int("SYS_HITL", 0, 0, 2, "hardware-in-the-loop flag (reported, not used)", read_only=True),
    _int("CAL_ACC0_ID", 1310988, 0, 2**31 - 1, "accelerometer device id (calibrated)", read_only=True),
    _int("CAL_GYRO0_ID", 1310988, 0, 2**31 - 1, "gyro device id (calibrated)", read_only=True),
    _int("CAL_MAG0_ID", 197388, 0, 2**31 - 1, "magnetometer device id (calibrated)", read_only=True),
)


def encode_value(value: float, kind: int) -> float:
    """The float that carries ``value`` in PARAM_VALUE/PARAM_SET (byte-wise for integers)."""
    if kind == MAV_PARAM_TYPE_INT32:
        return struct.unpack("<f", struct.pack("<i", int(value)))[0]
    return float(value)


def decode_value(wire: float, kind: int) -> float:
    """Inverse of :func:`encode_value`."""
    if kind == MAV_PARAM_TYPE_INT32:
        return float(struct.unpack("<i", struct.pack("<f", wire))[0])
    return float(wire)


class ParamStore:
    """Current values by name, in the fixed order of :data:`PARAMS` (that order is the index)."""

    def __init__(self, overrides: dict[str, float] | None = None,
                 specs: tuple[ParamSpec, ...] = PARAMS) -> None:
        self.specs = specs
        self._index = {s.name: i for i, s in enumerate(specs)}
        self._values = [float(s.default) for s in specs]
        for name, value in (overrides or {}).items():
            error = self.set(name, value, force=True)
            if error:
                raise ValueError(f"{name}: {error}")

    def __len__(self) -> int:
        return len(self.specs)

    def __getitem__(self, name: str) -> float:
        return self._values[self._index[name]]

    def index(self, name: str) -> int | None:
        return self._index.get(name)

    def spec(self, name: str) -> ParamSpec | None:
        i = self._index.get(name)
        return None if i is None else self.specs[i]

    def set(self, name: str, value: float, force: bool = False) -> str | None:
        """Set a value; returns why it was refused, or None. ``force`` skips read-only."""
        spec = self.spec(name)
        if spec is None:
            return "unknown parameter"
        if spec.read_only and not force:
            return "read-only"
        if not math.isfinite(value):
            return "not finite"
        if spec.kind == MAV_PARAM_TYPE_INT32 and value != int(value):
            return "not an integer"
        if not spec.minimum <= value <= spec.maximum:
            return f"outside [{spec.minimum:g}, {spec.maximum:g}]"
        self._values[self._index[name]] = float(value)
        return None

    def items(self) -> list[tuple[int, ParamSpec, float]]:
        return [(i, s, self._values[i]) for i, s in enumerate(self.specs)]
