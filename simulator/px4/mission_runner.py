"""AUTO.MISSION: uav-sim flies the uploaded mission, reporting progress as PX4 does.

PX4 behaviour imitated (PX4-Autopilot):

* ``src/modules/mavlink/mavlink_mission.cpp`` (``MavlinkMissionManager::send``): when the
  navigator's current item changes, MISSION_CURRENT goes out (besides its stream); when an
  item is reached, MISSION_ITEM_REACHED with its index, once per item;
* ``src/modules/navigator/navigator_params.c``: an item is reached within NAV_ACC_RAD, or
  within the waypoint's own acceptance radius (NAV_WAYPOINT param2) when that is set;
* ``src/modules/navigator/mission_base.cpp`` (``advance_mission``): after the last item the
  vehicle stays in AUTO.MISSION holding the last setpoint and says "Mission finished,
  loitering" (or "Mission finished, landed" on the ground);
* ``navigator_main.cpp``: DO_CHANGE_SPEED sets the cruise speed (here also as a mission item).

Items are turned into local NED targets by the companion's own reader
(:func:`companion.core.mission.waypoints`: NAV_WAYPOINT / NAV_LOITER_*, NAV_LAND, and
NAV_RETURN_TO_LAUNCH, in local NED or global frames). uav-sim's own simplifications: the
vertical acceptance equals the horizontal one; a waypoint's hold time (param1) is waited at
the waypoint; a mission started on the ground climbs straight up to the first waypoint's
altitude (at least MIS_TAKEOFF_ALT) before it flies there; NAV_LAND descends at the item
and lands (auto-disarm follows); reaching an RTL item switches to AUTO.RTL.
"""

from __future__ import annotations

import logging
import math
from typing import TYPE_CHECKING

import numpy as np

from companion.core.mavlink import mavlink2
from companion.core.mission import NAV_RETURN_TO_LAUNCH, Home, Waypoint, waypoints
from simulator.px4.mavlink_types import Outgoing
from simulator.px4.mission import MissionServer

if TYPE_CHECKING:
    from simulator.px4.autopilot import Autopilot
    from simulator.px4.telemetry import GeoOrigin

log = logging.getLogger(__name__)
MSG = mavlink2
MIN_VERTICAL_ACCEPT_M = 0.15


class MissionRunner:
    """Progress through :class:`MissionServer`'s items in AUTO.MISSION."""

    def __init__(self, mission: MissionServer, origin: GeoOrigin) -> None:
        self.mission = mission
        self.origin = origin
        self.outbox: list[Outgoing] = []  # MISSION_ITEM_REACHED / MISSION_CURRENT, drained by the loop
        self._wps: list[Waypoint] = []
        self._index = 0
        self._version = -1
        self._reached_at_s: float | None = None
        self.finished = False
        self.landing = False

    def has_mission(self) -> bool:
        return bool(self.mission.items)

    # -- life cycle ---------------------------------------------------------------------
    def begin(self, ap: Autopilot) -> None:
        """Entering AUTO.MISSION: fly from the current item."""
        home = ap.home_ned_m
        lat, lon, alt = self.origin.to_global(home)
        self._wps, notes = waypoints(self.mission.items, Home(lat, lon, alt, tuple(float(c) for c in home)))
        for n in notes:
            log.info("event=mission_item_skipped note=%r", n)
        self._version = self.mission.version
        self._index = next((i for i, w in enumerate(self._wps) if w.seq >= self.mission.current), len(self._wps))
        self._reached_at_s = None
        self.finished = not self._wps or self._index >= len(self._wps)
        self.landing = False
        self.mission.state = MSG.MISSION_STATE_ACTIVE
        if not self.finished:
            self._set_current(self._wps[self._index].seq)

    def _set_current(self, seq: int) -> None:
        if seq != self.mission.current:
            self.outbox.extend(self.mission.set_current(seq))

    def _finish(self, ap: Autopilot) -> None:
        self.finished = True
        self.mission.state = MSG.MISSION_STATE_COMPLETE
        ap.say(6, "Mission finished, landed" if ap.on_ground else "Mission finished, loitering")
        self.outbox.append(Outgoing(self.mission.mission_current(), None))

    # -- the tick -----------------------------------------------------------------------
    def target(self, now_s: float, ap: Autopilot) -> tuple[float, float, float]:
        """The NED position AUTO.MISSION flies to now; advances through the items."""
        if self._version != self.mission.version:
            self.begin(ap)
        s = ap.sample
        pos = s.position_ned_m
        if self.finished or not self._wps:
            return tuple(float(c) for c in ap.hold_ned_m)
        wp = self._wps[self._index]
        tx, ty, tz = wp.ned_m
        radius = wp.acceptance_m or ap.params["NAV_ACC_RAD"]
        dxy = math.hypot(tx - float(pos[0]), ty - float(pos[1]))
        climb_to = min(tz, -ap.params["MIS_TAKEOFF_ALT"])
        if wp.land:
            if dxy < radius or self.landing:
                self.landing = True
                return (tx, ty, math.nan)
            return (tx, ty, tz)
        if s.altitude_m < -0.5 * climb_to and dxy > radius:
            return (float(pos[0]), float(pos[1]), climb_to)  # take off first, straight up
        if self._reached_at_s is None and dxy < radius and abs(tz - float(pos[2])) < max(radius, MIN_VERTICAL_ACCEPT_M):
            self._reached_at_s = now_s
            log.info("event=mission_item_reached seq=%d t=%.3f", wp.seq, now_s)
            self.outbox.append(Outgoing(MSG.MAVLink_mission_item_reached_message(wp.seq), None))
            if self._item(wp.seq).command == NAV_RETURN_TO_LAUNCH:
                self._finish(ap)
                ap.return_to_launch(now_s)
                return (tx, ty, tz)
        if self._reached_at_s is not None and now_s - self._reached_at_s >= self._hold_s(wp.seq):
            self._advance(ap, wp.seq)
            ap.hold_ned_m = np.array([tx, ty, tz])
            if self.finished:
                return (tx, ty, tz)
            return self.target(now_s, ap)
        return (tx, ty, tz)

    def _item(self, seq: int):
        return self.mission.items[seq] if 0 <= seq < len(self.mission.items) else None

    def _hold_s(self, seq: int) -> float:
        it = self._item(seq)
        if it is None or it.command != MSG.MAV_CMD_NAV_WAYPOINT:
            return 0.0
        return float(it.param1) if math.isfinite(it.param1) and it.param1 > 0 else 0.0

    def _advance(self, ap: Autopilot, passed_seq: int) -> None:
        self._index += 1
        self._reached_at_s = None
        nxt = self._wps[self._index].seq if self._index < len(self._wps) else len(self.mission.items)
        for it in self.mission.items[passed_seq + 1:nxt]:  # DO_ items between two waypoints
            if it.command == MSG.MAV_CMD_DO_CHANGE_SPEED:
                ap.change_speed(it.param2)
        if self._index >= len(self._wps):
            self._finish(ap)
        else:
            self._set_current(self._wps[self._index].seq)
