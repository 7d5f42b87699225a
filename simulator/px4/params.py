"""The autopilot parameters uav-sim uses, and the MAVLink parameter protocol's value encoding.

Names, types and meanings follow PX4; flight defaults are scaled to the 8 m arena and the
27 g quad (PX4's MPC_XY_VEL_MAX is 12 m/s, here 1 m/s; NAV_ACC_RAD 10 m, here 0.3 m). Besides
the ones uav-sim flies by, the set holds the parameters ground stations read at connect: the
list PX4 keeps for QGroundControl (PX4-Autopilot src/modules/mavlink/mavlink_parameters.cpp,
``MavlinkParametersManager::send``: BAT_*_THR, CAL_*, SENS_BOARD_*, SENS_DPRES_OFF,
TRIG_MODE, UAVCAN_ENABLE, SYS_PARAM_VER), the MAVLink identity (MAV_SYS_ID, MAV_COMP_ID,
MAV_TYPE, SYS_AUTOSTART) and forwarding (MAV_x_FORWARD, MAV_HB_FORW_EN:
src/modules/mavlink/module.yaml, mavlink_params.c). Integers travel byte-wise in
PARAM_VALUE.param_value, as PX4 does (AUTOPILOT_VERSION advertises
MAV_PROTOCOL_CAPABILITY_PARAM_ENCODE_BYTEWISE).
"""

from __future__ import annotations

import math
import struct
import zlib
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
    modelled: tuple[float, ...] | None = None  # the only values uav-sim flies by; others are refused


def _real(name: str, default: float, lo: float, hi: float, text: str) -> ParamSpec:
    return ParamSpec(name, MAV_PARAM_TYPE_REAL32, default, lo, hi, text)


def _int(name: str, default: int, lo: int, hi: int, text: str, read_only: bool = False,
         modelled: tuple[float, ...] | None = None) -> ParamSpec:
    return ParamSpec(name, MAV_PARAM_TYPE_INT32, default, lo, hi, text, read_only, modelled)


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
    # Return mode: PX4's names, types and defaults (src/modules/navigator/rtl_params.yaml,
    # navigator_params.c); simulator/px4/rtl.py flies by them
    _real("RTL_RETURN_ALT", 60.0, 0.0, 150.0, "return altitude above home, m (the cone lowers it near home)"),
    _real("RTL_DESCEND_ALT", 30.0, 0.0, 100.0, "loiter altitude above home after the return, m"),
    _real("RTL_LAND_DELAY", 0.0, -1.0, 300.0, "hold at RTL_DESCEND_ALT before landing, s (< 0: loiter, never land)"),
    _real("RTL_MIN_DIST", 10.0, 0.5, 100.0, "within this distance of home the return altitude follows the cone, m"),
    _int("RTL_CONE_ANG", 45, 0, 90, "half-angle of the return altitude cone over home, deg (0: always RTL_RETURN_ALT)"),
    _int("RTL_TYPE", 0, 0, 6, "return type; uav-sim flies 0 (direct to home) only", modelled=(0,)),
    _real("NAV_MC_ALT_RAD", 0.8, 0.05, 200.0, "multicopter altitude acceptance of the navigator's items, m (RTL)"),
    _int("SYS_HITL", 0, 0, 2, "hardware-in-the-loop flag (reported, not used)", read_only=True),
    _int("CAL_ACC0_ID", 1310988, 0, 2**31 - 1, "accelerometer device id (calibrated)", read_only=True),
    _int("CAL_GYRO0_ID", 1310988, 0, 2**31 - 1, "gyro device id (calibrated)", read_only=True),
    _int("CAL_MAG0_ID", 197388, 0, 2**31 - 1, "magnetometer device id (calibrated)", read_only=True),
    _int("CAL_MAG0_ROT", 0, -1, 40, "magnetometer 0 rotation (calibrated vehicle's value)"),
    _int("CAL_MAG1_ID", 0, 0, 2**31 - 1, "magnetometer 1 device id (none)"),
    _int("CAL_MAG1_ROT", -1, -1, 40, "magnetometer 1 rotation (-1: internal / none)"),
    _int("CAL_MAG2_ID", 0, 0, 2**31 - 1, "magnetometer 2 device id (none)"),
    _int("CAL_MAG2_ROT", -1, -1, 40, "magnetometer 2 rotation (-1: internal / none)"),
    _int("CAL_MAG3_ID", 0, 0, 2**31 - 1, "magnetometer 3 device id (none)"),
    _int("CAL_MAG3_ROT", -1, -1, 40, "magnetometer 3 rotation (-1: internal / none)"),
    _int("SENS_BOARD_ROT", 0, 0, 40, "board rotation (none)"),
    _real("SENS_BOARD_X_OFF", 0.0, -90.0, 90.0, "board roll offset, deg"),
    _real("SENS_BOARD_Y_OFF", 0.0, -90.0, 90.0, "board pitch offset, deg"),
    _real("SENS_BOARD_Z_OFF", 0.0, -90.0, 90.0, "board yaw offset, deg"),
    _real("SENS_DPRES_OFF", 0.0, -1e6, 1e6, "differential pressure offset (no airspeed sensor)"),
    _int("TRIG_MODE", 0, 0, 4, "camera trigger mode (0: disabled)"),
    _int("UAVCAN_ENABLE", 0, 0, 3, "UAVCAN (0: disabled)"),
    _int("SYS_PARAM_VER", 1, 0, 2**31 - 1, "parameter version"),
    _int("SYS_AUTOSTART", 0, 0, 9_999_999, "airframe id (PX4's default, 0)"),
    _int("MAV_SYS_ID", 1, 1, 250, "MAVLink system id (uav-sim answers as 1)", read_only=True),
    _int("MAV_COMP_ID", 1, 1, 250, "MAVLink component id (uav-sim answers as 1)", read_only=True),
    _int("MAV_TYPE", 2, 0, 100, "MAV_TYPE of the heartbeat (2: quadrotor)", read_only=True),
    _real("BAT_LOW_THR", 0.15, 0.12, 0.5, "battery low threshold, fraction (PX4 default)"),
    _real("BAT_CRIT_THR", 0.07, 0.05, 0.5, "battery critical threshold, fraction (PX4 default)"),
    _real("BAT_EMERGEN_THR", 0.05, 0.03, 0.5, "battery emergency threshold, fraction (PX4 default)"),
    _int("BAT1_N_CELLS", 1, 0, 14, "cells of battery 1 (the 1S pack of a 27 g quad)"),
    _real("BAT1_V_CHARGED", 4.05, 3.0, 5.0, "full cell voltage, V (uav-sim's pack)"),
    _real("BAT1_V_EMPTY", 3.6, 2.5, 4.0, "empty cell voltage, V (uav-sim's pack)"),
    _real("BAT1_CAPACITY", 250.0, -1.0, 100_000.0, "battery 1 capacity, mAh (uav-sim's 1S pack)"),
    _int("MAV_0_FORWARD", 1, 0, 1, "forward messages received on link 0 (--mavlink); on, as PX4 SITL starts its links"),
    _int("MAV_1_FORWARD", 1, 0, 1, "forward messages received on link 1 (--gcs); on, as PX4 SITL starts its links"),
    _int("MAV_HB_FORW_EN", 1, 0, 1, "forward heartbeats too (PX4 default 1)"),
    _real("NAV_ACC_RAD", 0.3, 0.05, 200.0, "mission acceptance radius, m (PX4 10 m; scaled to the arena)"),
    # geofence_params.c: GF_MAX_HOR_DIST 0 (disabled), GF_ACTION 2 (Hold)
    _real("GF_MAX_HOR_DIST", 0.0, 0.0, 10_000.0, "geofence: horizontal distance from home, m; 0 disabled "
          "(PX4's default); a large world's run starts with its fence, 45 m"),
    _int("GF_ACTION", 2, 0, 5, "geofence breach action (PX4's default 2, Hold); uav-sim flies Hold only",
         modelled=(2,)),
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

    def set(self, name: str, value: float, force: bool = False, bounds: bool = True) -> str | None:
        """Set a value; returns why it was refused, or None. ``force`` skips read-only;
        ``bounds`` False skips the [minimum, maximum] check (PARAM_SET: PX4 stores any value)."""
        spec = self.spec(name)
        if spec is None:
            return "unknown parameter"
        if spec.read_only and not force:
            return "read-only"
        if not math.isfinite(value):
            return "not finite"
        if spec.kind == MAV_PARAM_TYPE_INT32 and value != int(value):
            return "not an integer"
        if spec.modelled is not None and value not in spec.modelled:
            return f"only {', '.join(f'{v:g}' for v in spec.modelled)} modelled"
        if bounds and not spec.minimum <= value <= spec.maximum:
            return f"outside [{spec.minimum:g}, {spec.maximum:g}]"
        self._values[self._index[name]] = float(value)
        return None

    def items(self) -> list[tuple[int, ParamSpec, float]]:
        return [(i, s, self._values[i]) for i, s in enumerate(self.specs)]

    def hash(self) -> int:
        """The _HASH_CHECK value: a CRC-32 of every name and value (it changes with any value)."""
        crc = 0
        for _i, spec, value in self.items():
            crc = zlib.crc32(spec.name.encode(), crc)
            crc = zlib.crc32(struct.pack("<f", encode_value(value, spec.kind)), crc)
        return crc
