"""PX4 flight modes and states as uav-sim implements them.

The custom-mode encoding itself is shared with the companion (:mod:`companion.core.px4`:
main mode in bits 16–23, sub mode in 24–31); this module adds what only the autopilot
side needs: which modes it can fly, MAV_CMD_DO_SET_MODE decoding, landed states.
"""

from __future__ import annotations

from enum import IntEnum

from companion.core.px4 import (
    AUTO_LAND,
    AUTO_LOITER,
    AUTO_RTL,
    AUTO_TAKEOFF,
    AUTOPILOT_COMPID,
    AUTOPILOT_SYSID,
    OFFBOARD,
    POSCTL,
    AutoSubMode,
    MainMode,
    custom_mode,
    mode_name,
    split_custom_mode,
)

__all__ = [
    "AUTOPILOT_COMPID",
    "AUTOPILOT_SYSID",
    "AUTO_LAND",
    "AUTO_LOITER",
    "AUTO_RTL",
    "AUTO_TAKEOFF",
    "FLYABLE_MODES",
    "OFFBOARD",
    "POSCTL",
    "AutoSubMode",
    "LandedState",
    "MainMode",
    "custom_mode",
    "mode_from_set_mode",
    "mode_name",
    "split_custom_mode",
]

MAV_MODE_FLAG_CUSTOM_MODE_ENABLED = 1
MAV_MODE_FLAG_SAFETY_ARMED = 128

# The modes this stand-in flies. POSCTL is position hold with centred sticks: there is no RC.
FLYABLE_MODES: frozenset[int] = frozenset({OFFBOARD, POSCTL, AUTO_TAKEOFF, AUTO_LOITER, AUTO_RTL, AUTO_LAND})


class LandedState(IntEnum):
    """MAV_LANDED_STATE as EXTENDED_SYS_STATE reports it."""

    UNDEFINED = 0
    ON_GROUND = 1
    IN_AIR = 2
    TAKEOFF = 3
    LANDING = 4


def mode_from_set_mode(base_mode: float, main_mode: float, sub_mode: float) -> int | None:
    """custom_mode named by DO_SET_MODE (param1 base mode, param2 main, param3 sub) or SET_MODE.

    None when the custom-mode flag is not set or a number is not a small whole number:
    PX4 only switches modes through its custom mode. A main mode without a sub mode
    (AUTO with sub 0) means AUTO.LOITER, as PX4 maps it.
    """
    values = (base_mode, main_mode, sub_mode)
    if not all(isinstance(v, int | float) and v == v and 0 <= v < 256 for v in values):
        return None
    if not int(base_mode) & MAV_MODE_FLAG_CUSTOM_MODE_ENABLED:
        return None
    main, sub = int(main_mode), int(sub_mode)
    if main != MainMode.AUTO:
        sub = 0
    elif sub == 0:
        sub = AutoSubMode.LOITER
    return custom_mode(main, sub)
