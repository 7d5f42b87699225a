"""AUTO.RTL as PX4's navigator flies a multicopter home (RTL_TYPE 0, direct to home).

PX4 behaviour imitated (PX4-Autopilot, the release line uav-sim reports, 1.15):

* ``src/modules/navigator/rtl.cpp`` (``RTL::computeReturnAltitude``): the return altitude.
  With RTL_CONE_ANG > 0 (a rotary wing) it is home + RTL_RETURN_ALT far away; within
  RTL_MIN_DIST of home it is the altitude of the cone over home (distance / tan(angle)),
  at least home + 2 NAV_ACC_RAD; within NAV_ACC_RAD, home + 2 × the distance; the result is
  constrained to [current altitude, home + RTL_RETURN_ALT]. With RTL_CONE_ANG = 0 it is
  max(current altitude, home + RTL_RETURN_ALT).
* ``src/modules/navigator/rtl_direct.cpp`` (``RtlDirect::set_rtl_item``,
  ``getActivationLandState``): landed at activation → idle (no flight); below the return
  altitude → CLIMB (loiter-to-altitude at the current position); then RETURN (waypoint over
  home at the return altitude); DESCEND (loiter-to-altitude over home, to
  min(home + RTL_DESCEND_ALT, return altitude)); HOLD there RTL_LAND_DELAY seconds — a
  negative delay holds for ever and says "RTL: completed, loitering"; MOVE_TO_LAND_HOVER
  (waypoint over home at that altitude); LAND at home, saying "RTL: land at destination".
  On activation it says "RTL: start return at <AMSL m> m (<m above home> m above destination)".
  Each phase ends when the navigator's item is reached (``mission_block.cpp``,
  ``is_mission_item_reached``): horizontally within NAV_ACC_RAD, vertically within
  NAV_MC_ALT_RAD (a loiter-to-altitude only vertically: its horizontal test is NAV_ACC_RAD
  plus the loiter radius, always met by a multicopter hovering over the item).
* The mode stays AUTO.RTL through every phase; EXTENDED_SYS_STATE reports LANDING only while
  the current setpoint is the land item (``src/modules/mavlink/streams/EXTENDED_SYS_STATE.hpp``);
  Commander disarms COM_DISARM_LAND after touchdown (handled by :class:`Autopilot`).

PX4's main branch (2026) renames the texts "Return: ..." and folds RETURN/DESCEND/HOLD into one
ARRIVAL state with the same items; the flight is the same.
"""

from __future__ import annotations

import enum
import logging
import math
from typing import TYPE_CHECKING

if TYPE_CHECKING:
    from simulator.px4.autopilot import Autopilot

log = logging.getLogger(__name__)
SEV_INFO = 6


class RtlPhase(enum.IntEnum):
    """RtlDirect's states for a multicopter (the VTOL-only MOVE_TO_LAND / TRANSITION_TO_MC left out)."""

    IDLE = 0  # landed at activation, or landed at the end
    CLIMB = 1
    RETURN = 2
    DESCEND = 3
    HOLD = 4
    MOVE_TO_LAND_HOVER = 5
    LAND = 6


def return_altitude(params, distance_m: float, altitude_m: float) -> float:
    """``RTL::computeReturnAltitude`` for a rotary wing, in metres above home: ``distance_m``
    horizontal distance to home, ``altitude_m`` the vehicle's height above home."""
    max_alt = params["RTL_RETURN_ALT"]
    cone_deg = params["RTL_CONE_ANG"]
    if cone_deg <= 0:
        return max(altitude_m, max_alt)
    acc = params["NAV_ACC_RAD"]
    alt = max_alt
    if distance_m <= acc:
        alt = 2.0 * distance_m
    else:
        if distance_m <= params["RTL_MIN_DIST"]:
            half_angle = math.radians(min(max(float(cone_deg), 1.0), 89.0))
            alt = min(distance_m / math.tan(half_angle), alt)
        alt = max(alt, 2.0 * acc)
    return min(max(alt, altitude_m), max_alt)  # PX4's constrain(value, current, max)


class RtlNavigator:
    """The phase logic of one RTL activation (see module doc). :meth:`target` is called every
    tick in AUTO.RTL and gives the NED position to fly to (z NaN: descend as AUTO.LAND does)."""

    def __init__(self) -> None:
        self.phase = RtlPhase.IDLE
        self.return_alt_m = 0.0  # above home
        self.loiter_alt_m = 0.0
        self.hold_since_s: float | None = None
        self.hold_delay_s = 0.0  # RTL_LAND_DELAY when the hold began (the item keeps it)
        self.phase_log: list[tuple[float, RtlPhase]] = []  # (sim time, phase entered), for tests and logs
        self._climb_xy = (0.0, 0.0)

    @property
    def landing(self) -> bool:
        return self.phase == RtlPhase.LAND

    def begin(self, ap: Autopilot, now_s: float) -> None:
        """on_activation: the return altitude and the first phase, from where the vehicle is now."""
        p = ap.params
        s = ap.sample
        pos = s.position_ned_m
        home = ap.home_ned_m
        dist = math.hypot(float(pos[0] - home[0]), float(pos[1] - home[1]))
        self.return_alt_m = return_altitude(p, dist, s.altitude_m)
        self.loiter_alt_m = min(p["RTL_DESCEND_ALT"], self.return_alt_m)
        self.hold_since_s = None
        self.phase_log = []
        self._climb_xy = (float(pos[0]), float(pos[1]))
        if ap.on_ground:
            first = RtlPhase.IDLE  # "For safety reasons don't go into RTL if landed."
        elif s.altitude_m < self.return_alt_m:
            first = RtlPhase.CLIMB
        else:
            first = RtlPhase.RETURN
        amsl = ap.home_amsl_m + self.return_alt_m
        ap.say(SEV_INFO, f"RTL: start return at {math.ceil(amsl):d} m ({math.ceil(self.return_alt_m):d} m above destination)")
        log.info("event=rtl_begin return_alt_m=%.2f loiter_alt_m=%.2f distance_m=%.2f delay_s=%g",
                 self.return_alt_m, self.loiter_alt_m, dist, p["RTL_LAND_DELAY"])
        self._enter(ap, first, now_s)

    def _enter(self, ap: Autopilot, phase: RtlPhase, now_s: float) -> None:
        self.phase = phase
        self.phase_log.append((now_s, phase))
        log.info("event=rtl_phase phase=%s t=%.3f", phase.name, now_s)
        if phase == RtlPhase.HOLD:
            self.hold_since_s = now_s
            self.hold_delay_s = ap.params["RTL_LAND_DELAY"]
            if self.hold_delay_s < 0:
                ap.say(SEV_INFO, "RTL: completed, loitering")
        elif phase == RtlPhase.LAND:
            ap.say(SEV_INFO, "RTL: land at destination")

    def landed(self, ap: Autopilot, now_s: float) -> None:
        """The land item is reached (landed): RtlDirect goes idle; the mode stays AUTO.RTL."""
        if self.phase != RtlPhase.IDLE:
            self._enter(ap, RtlPhase.IDLE, now_s)

    def target(self, now_s: float, ap: Autopilot) -> tuple[float, float, float]:
        s = ap.sample
        x, y, z = (float(c) for c in s.position_ned_m)
        hx, hy = float(ap.home_ned_m[0]), float(ap.home_ned_m[1])
        p = ap.params
        acc, alt_acc = p["NAV_ACC_RAD"], p["NAV_MC_ALT_RAD"]
        alt = -z
        dxy = math.hypot(hx - x, hy - y)
        for _ in range(len(RtlPhase)):  # items reached at once (e.g. no descent) pass in one tick
            ph = self.phase
            if ph == RtlPhase.IDLE:
                return (x, y, z)
            if ph == RtlPhase.CLIMB:
                if abs(alt - self.return_alt_m) <= alt_acc:
                    self._enter(ap, RtlPhase.RETURN, now_s)
                    continue
                return (*self._climb_xy, -self.return_alt_m)
            if ph == RtlPhase.RETURN:
                if dxy <= acc and abs(alt - self.return_alt_m) <= alt_acc:
                    self._enter(ap, RtlPhase.DESCEND, now_s)
                    continue
                return (hx, hy, -self.return_alt_m)
            if ph == RtlPhase.DESCEND:
                if abs(alt - self.loiter_alt_m) <= alt_acc:
                    self._enter(ap, RtlPhase.HOLD, now_s)
                    continue
                return (hx, hy, -self.loiter_alt_m)
            if ph == RtlPhase.HOLD:
                delay = self.hold_delay_s
                if delay >= 0 and now_s - self.hold_since_s >= delay:
                    self._enter(ap, RtlPhase.MOVE_TO_LAND_HOVER, now_s)
                    continue
                return (hx, hy, -self.loiter_alt_m)
            if ph == RtlPhase.MOVE_TO_LAND_HOVER:
                if dxy <= acc and abs(alt - self.loiter_alt_m) <= alt_acc:
                    self._enter(ap, RtlPhase.LAND, now_s)
                    continue
                return (hx, hy, -self.loiter_alt_m)
            return (hx, hy, math.nan)  # LAND
        return (hx, hy, math.nan)
