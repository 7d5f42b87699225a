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
    "AUTO_MISSION",
    "AUTO_RTL",
    "AUTO_TAKEOFF",
    "FLYABLE_MODES",
    "NO_MODE_REQUESTED",
    "OFFBOARD",
    "POSCTL",
    "AutoSubMode",
    "LandedState",
    "MainMode",
    "custom_mode",
    "heartbeat_base_mode",
    "mode_from_set_mode",
    "mode_name",
    "split_custom_mode",
]

MAV_MODE_FLAG_CUSTOM_MODE_ENABLED = 1
MAV_MODE_FLAG_AUTO_ENABLED = 4
MAV_MODE_FLAG_GUIDED_ENABLED = 8
MAV_MODE_FLAG_STABILIZE_ENABLED = 16
MAV_MODE_FLAG_MANUAL_INPUT_ENABLED = 64
MAV_MODE_FLAG_SAFETY_ARMED = 128

AUTO_MISSION = custom_mode(MainMode.AUTO, AutoSubMode.MISSION)
#: DO_SET_MODE that names no mode (PX4 accepts it and changes nothing)
NO_MODE_REQUESTED = -1

# The modes this stand-in flies. POSCTL is position hold with centred sticks: there is no RC.
FLYABLE_MODES: frozenset[int] = frozenset({OFFBOARD, POSCTL, AUTO_TAKEOFF, AUTO_LOITER, AUTO_RTL, AUTO_LAND,
                                           AUTO_MISSION})
_AUTO_SUB_MODES = frozenset(int(m) for m in AutoSubMode if m != AutoSubMode.READY) | {7, 8}  # + FOLLOW, PRECLAND


class LandedState(IntEnum):
    """MAV_LANDED_STATE as EXTENDED_SYS_STATE reports it."""

    UNDEFINED = 0
    ON_GROUND = 1
    IN_AIR = 2
    TAKEOFF = 3
    LANDING = 4


def mode_from_set_mode(base_mode: float, main_mode: float, sub_mode: float) -> int | None:
    """custom_mode named by DO_SET_MODE (param1 base mode, param2 main, param3 sub) or SET_MODE,
    as PX4-Autopilot src/modules/commander/Commander.cpp (``VEHICLE_CMD_DO_SET_MODE``) decodes it.

    With the custom-mode flag: the main mode, and for AUTO the sub mode (0 means AUTO.MISSION;
    an unknown sub mode gives None, which PX4 answers TEMPORARILY_REJECTED). Without it: the
    AUTO flag means AUTO.MISSION, MANUAL_INPUT with GUIDED means POSCTL (with STABILIZE
    Stabilized, alone Manual); no flag at all requests nothing (:data:`NO_MODE_REQUESTED`).
    None too when a number is not a small whole number.
    """
    values = (base_mode, main_mode, sub_mode)
    if not all(isinstance(v, int | float) and v == v and 0 <= v < 256 for v in values):
        return None
    base, main, sub = int(base_mode), int(main_mode), int(sub_mode)
    if not base & MAV_MODE_FLAG_CUSTOM_MODE_ENABLED:
        if base & MAV_MODE_FLAG_AUTO_ENABLED:
            return AUTO_MISSION
        if base & MAV_MODE_FLAG_MANUAL_INPUT_ENABLED:
            if base & MAV_MODE_FLAG_GUIDED_ENABLED:
                return POSCTL
            return custom_mode(MainMode.STABILIZED if base & MAV_MODE_FLAG_STABILIZE_ENABLED else MainMode.MANUAL)
        return NO_MODE_REQUESTED
    if main != MainMode.AUTO:
        return custom_mode(main) if main in set(MainMode) else NO_MODE_REQUESTED
    if sub == 0:
        return AUTO_MISSION
    return custom_mode(main, sub) if sub in _AUTO_SUB_MODES else None


def heartbeat_base_mode(mode: int, armed: bool) -> int:
    """HEARTBEAT.base_mode as PX4 fills it (``src/modules/mavlink/streams/HEARTBEAT.hpp``) from
    the control-mode flags of each navigation state (``src/modules/commander/ModeUtil/control_mode.cpp``):
    CUSTOM_MODE_ENABLED always, SAFETY_ARMED when armed; manual modes set MANUAL_INPUT, those that
    control attitude STABILIZE, the AUTO modes AUTO | GUIDED | STABILIZE; OFFBOARD with velocity or
    position setpoints (the only ones uav-sim accepts) controls attitude: STABILIZE."""
    base = MAV_MODE_FLAG_CUSTOM_MODE_ENABLED | (MAV_MODE_FLAG_SAFETY_ARMED if armed else 0)
    main, _sub = split_custom_mode(mode)
    if main in (MainMode.MANUAL, MainMode.STABILIZED, MainMode.ALTCTL, MainMode.POSCTL):
        base |= MAV_MODE_FLAG_MANUAL_INPUT_ENABLED | MAV_MODE_FLAG_STABILIZE_ENABLED
    elif main == MainMode.ACRO:
        base |= MAV_MODE_FLAG_MANUAL_INPUT_ENABLED
    elif main == MainMode.AUTO:
        base |= MAV_MODE_FLAG_AUTO_ENABLED | MAV_MODE_FLAG_GUIDED_ENABLED | MAV_MODE_FLAG_STABILIZE_ENABLED
    elif main == MainMode.OFFBOARD:
        base |= MAV_MODE_FLAG_STABILIZE_ENABLED
    return base
