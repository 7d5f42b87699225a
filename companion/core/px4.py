"""PX4 facts both sides of the link need: custom-mode encoding and the ids used.

PX4 packs its flight mode into HEARTBEAT.custom_mode: main mode in bits 16–23, sub mode
in bits 24–31 (docs/design.md §11).
"""

from __future__ import annotations

from enum import IntEnum

AUTOPILOT_SYSID = 1
AUTOPILOT_COMPID = 1
ONBOARD_COMPID = 191  # MAV_COMP_ID_ONBOARD_COMPUTER


class MainMode(IntEnum):
    MANUAL = 1
    ALTCTL = 2
    POSCTL = 3
    AUTO = 4
    ACRO = 5
    OFFBOARD = 6
    STABILIZED = 7


class AutoSubMode(IntEnum):
    READY = 1
    TAKEOFF = 2
    LOITER = 3
    MISSION = 4
    RTL = 5
    LAND = 6


def custom_mode(main: int, sub: int = 0) -> int:
    return (int(main) << 16) | (int(sub) << 24)


def split_custom_mode(mode: int) -> tuple[int, int]:
    """custom_mode → (main, sub)."""
    return (mode >> 16) & 0xFF, (mode >> 24) & 0xFF


OFFBOARD = custom_mode(MainMode.OFFBOARD)  # 0x00060000
POSCTL = custom_mode(MainMode.POSCTL)  # 0x00030000
AUTO_TAKEOFF = custom_mode(MainMode.AUTO, AutoSubMode.TAKEOFF)  # 0x02040000
AUTO_LOITER = custom_mode(MainMode.AUTO, AutoSubMode.LOITER)  # 0x03040000 (Hold)
AUTO_RTL = custom_mode(MainMode.AUTO, AutoSubMode.RTL)  # 0x05040000
AUTO_LAND = custom_mode(MainMode.AUTO, AutoSubMode.LAND)  # 0x06040000

_NAMES = {
    OFFBOARD: "OFFBOARD",
    POSCTL: "POSCTL",
    AUTO_TAKEOFF: "AUTO.TAKEOFF",
    AUTO_LOITER: "AUTO.LOITER",
    AUTO_RTL: "AUTO.RTL",
    AUTO_LAND: "AUTO.LAND",
    custom_mode(MainMode.MANUAL): "MANUAL",
    custom_mode(MainMode.ALTCTL): "ALTCTL",
    custom_mode(MainMode.AUTO, AutoSubMode.MISSION): "AUTO.MISSION",
    custom_mode(MainMode.AUTO, AutoSubMode.READY): "AUTO.READY",
    custom_mode(MainMode.STABILIZED): "STABILIZED",
    custom_mode(MainMode.ACRO): "ACRO",
}


def mode_name(mode: int) -> str:
    """Human name of a PX4 custom_mode, e.g. 0x00060000 → "OFFBOARD"."""
    return _NAMES.get(int(mode), f"0x{int(mode):08X}")


# SET_POSITION_TARGET_LOCAL_NED type_mask: velocity + yaw used, the rest ignored.
# bits: 1|2|4 position, 64|128|256 acceleration, 2048 yaw rate → 0x9C7 (MAVSDK's value)
TYPE_MASK_VELOCITY_YAW = 0x9C7
