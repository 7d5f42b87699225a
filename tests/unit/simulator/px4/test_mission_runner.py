"""AUTO.MISSION in the autopilot: items flown in order, MISSION_ITEM_REACHED once each, MISSION_CURRENT
on every change, "Mission finished, loitering" and a hold at the last item; NAV_LAND lands;
DO_CHANGE_SPEED items change the cruise speed; no mission: Mission mode is refused."""

from __future__ import annotations

import math

from companion.core.mavlink import mavlink2 as mav
from companion.core.mission import MissionItem
from simulator.px4.autopilot import ACCEPTED, TEMPORARILY_REJECTED
from simulator.px4.mission import MissionServer
from simulator.px4.mission_runner import MissionRunner
from simulator.px4.modes import AUTO_MISSION, LandedState
from simulator.px4.telemetry import GeoOrigin

from .test_autopilot import Sim

LOCAL = mav.MAV_FRAME_LOCAL_NED


def wp(seq: int, n: float, e: float, d: float, command: int = mav.MAV_CMD_NAV_WAYPOINT, p2: float = 0.0):
    return MissionItem(seq, LOCAL, command, 0.0, p2, 0.0, math.nan, round(n * 1e4), round(e * 1e4), d)


def setup(items) -> tuple[Sim, MissionServer, MissionRunner]:
    s = Sim(NAV_ACC_RAD=0.2)
    srv = MissionServer()
    srv.items = list(items)
    srv.version += 1
    runner = MissionRunner(srv, GeoOrigin())
    s.ap.mission_runner = runner
    return s, srv, runner


def kinds(runner) -> list[tuple[str, int]]:
    out = [(o.msg.get_type(), int(o.msg.seq)) for o in runner.outbox]
    runner.outbox.clear()
    return out


def test_no_mission_means_mission_mode_is_refused() -> None:
    s, _srv, _runner = setup([])
    assert s.ap.set_mode(0.0, AUTO_MISSION) == TEMPORARILY_REJECTED


def test_waypoints_are_flown_reported_and_held_at_the_end() -> None:
    s, srv, runner = setup([wp(0, 1.0, -2.0, -2.0), wp(1, 2.0, -2.0, -2.0),
                            MissionItem(2, LOCAL, mav.MAV_CMD_DO_CHANGE_SPEED, 1, 0.3, -1, 0, 0, 0, 0),
                            wp(3, 2.0, -1.0, -2.0)])
    s.ap.arm(0.0)
    assert s.ap.set_mode(0.0, AUTO_MISSION) == ACCEPTED
    s.run(30.0, until=lambda: runner.finished)
    assert runner.finished and s.ap.mode == AUTO_MISSION
    events = [k for k in kinds(runner) if k[0] == "MISSION_ITEM_REACHED"]
    assert events == [("MISSION_ITEM_REACHED", 0), ("MISSION_ITEM_REACHED", 1), ("MISSION_ITEM_REACHED", 3)]
    assert srv.current == 3 and srv.mission_current().mission_state == mav.MISSION_STATE_COMPLETE
    assert s.ap.cruise_speed() == 0.3  # the DO_CHANGE_SPEED item between 1 and 3
    assert any("Mission finished, loitering" in t for _sev, t in s.ap.statustexts)
    s.run(2.0)
    assert abs(s.veh.p[0] - 2.0) < 0.1 and abs(s.veh.p[1] + 1.0) < 0.1 and abs(s.veh.p[2] + 2.0) < 0.1


def test_current_item_changes_are_announced() -> None:
    s, _srv, runner = setup([wp(0, 1.0, -2.0, -2.0), wp(1, 1.5, -2.0, -2.0)])
    s.ap.arm(0.0)
    s.ap.set_mode(0.0, AUTO_MISSION)
    s.run(20.0, until=lambda: runner.finished)
    currents = [seq for t, seq in kinds(runner) if t == "MISSION_CURRENT"]
    assert currents[0] == 1 and currents[-1] == 1  # moved to item 1, then the final report


def test_a_land_item_lands_and_disarms() -> None:
    s, _srv, _runner = setup([wp(0, 1.0, -1.0, -1.5), wp(1, 1.0, -1.0, 0.0, command=mav.MAV_CMD_NAV_LAND)])
    s.ap.arm(0.0)
    s.ap.set_mode(0.0, AUTO_MISSION)
    s.run(40.0, until=lambda: not s.ap.armed)
    assert s.ap.landed_state == LandedState.ON_GROUND and not s.ap.armed
    assert abs(s.veh.p[1] + 1.0) < 0.1
