"""AUTO.MISSION flies the uploaded mission as PX4's navigator does: MISSION_ITEM_REACHED for every
item and MISSION_CURRENT on every change (src/modules/mavlink/mavlink_mission.cpp), then "Mission
finished, loitering" holding in Mission mode (src/modules/navigator/mission_base.cpp); and the same
through MAVSDK (upload_mission, start_mission, is_mission_finished)."""

from __future__ import annotations

import asyncio
import math
import time

import pytest
from pymavlink.dialects.v20 import common as mav

from companion.core.frames import ned_to_geodetic

pytestmark = pytest.mark.slow
MISSION_MODE = (1, 4, 4)
LEGS_NE_M = ((1.0, 0.0), (1.0, 1.0))
ALT_M = 2.0


def _home(client):
    ack, _ = client.command(mav.MAV_CMD_REQUEST_MESSAGE, mav.MAVLINK_MSG_ID_HOME_POSITION)
    assert ack is not None and ack.result == mav.MAV_RESULT_ACCEPTED
    home = client.seen("HOME_POSITION") or client.recv("HOME_POSITION", 3.0)
    assert home is not None
    return home.latitude / 1e7, home.longitude / 1e7, home.altitude / 1e3


def _upload(client, items) -> None:
    c = client
    c.send(c.conn.mav.mission_count_send, 1, 1, len(items), mav.MAV_MISSION_TYPE_MISSION)
    deadline = time.monotonic() + 10.0
    while time.monotonic() < deadline:
        m = c.recv(("MISSION_REQUEST_INT", "MISSION_REQUEST", "MISSION_ACK"), 2.0)
        assert m is not None, "upload stalled"
        if m.get_type() == "MISSION_ACK":
            assert m.type == mav.MAV_MISSION_ACCEPTED, m
            return
        lat, lon, rel = items[m.seq]
        c.send(c.conn.mav.mission_item_int_send, 1, 1, m.seq, mav.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT,
               mav.MAV_CMD_NAV_WAYPOINT, int(m.seq == 0), 1, 0, 0, 0, math.nan, round(lat * 1e7), round(lon * 1e7),
               rel, mav.MAV_MISSION_TYPE_MISSION)
    raise AssertionError("no MISSION_ACK")


def test_mission_mode_flies_the_items_and_reports_them(start_target) -> None:
    t = start_target()
    c = t.client
    lat0, lon0, alt0 = _home(c)
    items = [(*ned_to_geodetic((n, e, -ALT_M), lat0, lon0, alt0)[:2], ALT_M) for n, e in LEGS_NE_M]
    _upload(c, items)
    c.arm_and_take_off()
    c.statustexts.clear()
    ack, _ = c.command(mav.MAV_CMD_DO_SET_MODE, *MISSION_MODE)
    assert ack is not None and ack.result == mav.MAV_RESULT_ACCEPTED
    reached, currents = [], []
    deadline = time.monotonic() + 40.0
    while time.monotonic() < deadline and len(reached) < len(items):
        m = c.recv(("MISSION_ITEM_REACHED", "MISSION_CURRENT"), 1.0)
        if m is None:
            continue
        if m.get_type() == "MISSION_ITEM_REACHED":
            reached.append(m.seq)
        else:
            currents.append(m.seq)
    assert reached == [0, 1], reached
    assert 1 in currents
    c.pump(1.0)
    assert any("Mission finished, loitering" in s for s in c.statustexts), c.statustexts
    hb = c.wait_heartbeat(2.0)
    assert hb is not None and hb.custom_mode == 0x04040000  # still AUTO.MISSION, holding
    pos = c.position()
    assert abs(pos.x - 1.0) < 0.3 and abs(pos.y - 1.0) < 0.3 and abs(pos.z + ALT_M) < 0.3
    # RTL as PX4 says it (Commander.cpp, rtl_direct.cpp), down to the disarm after landing
    ack, _ = c.command(mav.MAV_CMD_NAV_RETURN_TO_LAUNCH)
    assert ack is not None and ack.result == mav.MAV_RESULT_ACCEPTED
    c.recv("STATUSTEXT", 30.0, lambda m: "Disarmed by landing" in m.text)
    said = c.statustexts
    for text in ("Returning to launch", "RTL: land at destination", "Disarmed by landing"):
        assert text in said, said
    assert said.index("Returning to launch") < said.index("RTL: land at destination")


mavsdk = pytest.importorskip("mavsdk.asyncio")


async def _mavsdk_mission(url: str) -> dict:
    from mavsdk.asyncio import ComponentType, Configuration, Mavsdk
    from mavsdk.asyncio.plugins.action import ActionAsync
    from mavsdk.asyncio.plugins.mission import MissionAsync, MissionItem, MissionPlan
    from mavsdk.asyncio.plugins.telemetry import FlightMode, TelemetryAsync

    from ..integration.hil import until

    seen: dict = {}
    cfg = Configuration.create_with_component_type(ComponentType.GROUND_STATION)
    async with Mavsdk(cfg) as m:
        await m.add_any_connection(url)
        system = await m.first_autopilot(timeout_s=30.0)
        tel, act, mis = TelemetryAsync(system), ActionAsync(system), MissionAsync(system)
        assert await until(tel.health_all_ok, 10.0)
        home = await tel.home()
        items = []
        for n, e in LEGS_NE_M:
            lat, lon, _ = ned_to_geodetic((n, e, -ALT_M), home.latitude_deg, home.longitude_deg,
                                          home.absolute_altitude_m)
            items.append(MissionItem(latitude_deg=lat, longitude_deg=lon, relative_altitude_m=ALT_M,
                                     is_fly_through=False, acceptance_radius_m=0.3))
        await mis.upload_mission(MissionPlan(items))
        await act.arm()
        await act.takeoff()
        assert await until(lambda: _mode_is(tel, FlightMode.TAKEOFF), 5.0, 0.2)
        assert await until(lambda: _mode_is(tel, FlightMode.HOLD), 25.0, 0.2), "takeoff did not end in Hold"
        await mis.start_mission()  # "not supported" before uav-sim flew missions
        assert await until(lambda: _mode_is(tel, FlightMode.MISSION), 5.0)
        seen["finished"] = await until(mis.is_mission_finished, 60.0, 0.3)
        seen["mode"] = await tel.flight_mode()
        await act.land()
    return seen


async def _mode_is(tel, mode) -> bool:
    return await tel.flight_mode() == mode


def test_mavsdk_start_mission_flies_it(mavsdk_target) -> None:
    seen = asyncio.run(asyncio.wait_for(_mavsdk_mission(mavsdk_target), 120.0))
    assert seen["finished"], seen
