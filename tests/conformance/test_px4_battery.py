"""BATTERY_STATUS as PX4 streams it (src/modules/mavlink/streams/BATTERY_STATUS.hpp; 0.5 Hz in
mavlink_main.cpp's Onboard and Normal stream sets), its rate set by SET_MESSAGE_INTERVAL, and the
same through MAVSDK (set_rate_battery, battery telemetry, a parameter read, set_current_speed)."""

from __future__ import annotations

import asyncio
import time

import pytest
from pymavlink.dialects.v20 import common as mav


def test_battery_status_is_streamed_as_px4_fills_it(vehicle) -> None:
    m = vehicle.client.recv("BATTERY_STATUS", 4.5)  # 0.5 Hz
    assert m is not None
    assert (m.id, m.battery_function, m.type) == (0, mav.MAV_BATTERY_FUNCTION_ALL, mav.MAV_BATTERY_TYPE_LIPO)
    assert 0 <= m.battery_remaining <= 100 and m.voltages[0] not in (0, 0xFFFF)
    assert m.energy_consumed == -1


def test_set_message_interval_changes_the_battery_rate(vehicle) -> None:
    c = vehicle.client
    ack, _ = c.command(mav.MAV_CMD_SET_MESSAGE_INTERVAL, mav.MAVLINK_MSG_ID_BATTERY_STATUS, 200_000)  # 5 Hz
    assert ack is not None and ack.result == mav.MAV_RESULT_ACCEPTED
    c.drain()
    t0, n = time.monotonic(), 0
    while time.monotonic() - t0 < 2.0:
        n += c.recv("BATTERY_STATUS", 0.5) is not None
    assert 6 <= n <= 14, n
    ack, _ = c.command(mav.MAV_CMD_SET_MESSAGE_INTERVAL, mav.MAVLINK_MSG_ID_BATTERY_STATUS, 0)  # default again
    assert ack is not None and ack.result == mav.MAV_RESULT_ACCEPTED


mavsdk = pytest.importorskip("mavsdk.asyncio")


async def _mavsdk_session(url: str) -> dict:
    from mavsdk.asyncio import ComponentType, Configuration, Mavsdk
    from mavsdk.asyncio.plugins.action import ActionAsync
    from mavsdk.asyncio.plugins.param import ParamAsync
    from mavsdk.asyncio.plugins.telemetry import TelemetryAsync

    seen: dict = {}
    cfg = Configuration.create_with_component_type(ComponentType.GROUND_STATION)
    async with Mavsdk(cfg) as m:
        await m.add_any_connection(url)
        system = await m.first_autopilot(timeout_s=30.0)
        assert system is not None, "MAVSDK found no autopilot"
        tel, act, par = TelemetryAsync(system), ActionAsync(system), ParamAsync(system)
        await tel.set_rate_battery(2.0)  # raises when the autopilot refuses
        for _ in range(50):  # the latest BATTERY_STATUS MAVSDK holds (NaN until one came)
            seen["battery"] = await tel.battery()
            if seen["battery"].remaining_percent == seen["battery"].remaining_percent:
                break
            await asyncio.sleep(0.1)
        seen["sys_id"] = await par.get_param_int("MAV_SYS_ID")
        await act.set_current_speed(0.5)  # DO_CHANGE_SPEED; raises unless ACCEPTED
    return seen


def test_mavsdk_battery_rate_params_and_speed(mavsdk_target) -> None:
    seen = asyncio.run(asyncio.wait_for(_mavsdk_session(mavsdk_target), 60.0))
    assert seen["sys_id"] == 1
    assert 0.0 < seen["battery"].remaining_percent <= 100.0 and seen["battery"].voltage_v > 3.0
