"""uav-sim driven by MAVSDK 4.x (``mavsdk.asyncio``, no gRPC server): connect, health, arm,
take off, offboard velocity, hold, land, disarmed."""

from __future__ import annotations

import asyncio

import pytest

mavsdk = pytest.importorskip("mavsdk.asyncio")
from mavsdk.asyncio import ComponentType, Configuration, Mavsdk  # noqa: E402
from mavsdk.asyncio.plugins.action import ActionAsync  # noqa: E402
from mavsdk.asyncio.plugins.offboard import OffboardAsync, VelocityNedYaw  # noqa: E402
from mavsdk.asyncio.plugins.telemetry import FlightMode, LandedState, TelemetryAsync  # noqa: E402

from simulator.flight import free_udp_port  # noqa: E402 - the launcher's helper: one definition

from ..hil import until  # noqa: E402

pytestmark = pytest.mark.slow


async def flight(port: int) -> dict:
    seen: dict = {}
    cfg = Configuration.create_with_component_type(ComponentType.GROUND_STATION)
    async with Mavsdk(cfg) as m:
        await m.add_any_connection(f"udpin://127.0.0.1:{port}")
        system = await m.first_autopilot(timeout_s=30.0)
        assert system is not None, "MAVSDK found no autopilot"
        tel, act, off = TelemetryAsync(system), ActionAsync(system), OffboardAsync(system)
        assert await until(tel.health_all_ok, 10.0), await tel.health()
        seen["health"] = vars(await tel.health())
        await act.arm()
        assert await until(tel.armed, 3.0)
        await act.takeoff()
        assert await until(lambda: _mode_is(tel, FlightMode.TAKEOFF), 3.0)  # Hold before it, Hold after it
        assert await until(lambda: _mode_is(tel, FlightMode.HOLD), 25.0, 0.2), "takeoff did not end in Hold"
        await asyncio.sleep(1.5)
        seen["takeoff_down_m"] = (await tel.position_velocity_ned()).position.down_m
        assert await tel.in_air()

        yaw = (await tel.attitude_euler()).yaw_deg
        await off.set_velocity_ned(VelocityNedYaw(0.0, 0.0, 0.0, yaw))
        await asyncio.sleep(1.3)  # PX4 (and uav-sim) want the stream before OFFBOARD; MAVSDK resends at 20 Hz
        await off.start()
        assert await until(lambda: _mode_is(tel, FlightMode.OFFBOARD), 3.0)
        p0 = (await tel.position_velocity_ned()).position
        await off.set_velocity_ned(VelocityNedYaw(0.5, 0.0, 0.0, yaw))
        await asyncio.sleep(3.0)
        await off.set_velocity_ned(VelocityNedYaw(0.0, 0.0, 0.0, yaw))
        await asyncio.sleep(1.5)  # let it brake; the ramp-up lag and the braking distance roughly cancel
        p1 = (await tel.position_velocity_ned()).position
        seen["moved_north_m"] = p1.north_m - p0.north_m
        seen["moved_east_m"] = p1.east_m - p0.east_m
        await off.stop()  # → Hold
        assert await until(lambda: _mode_is(tel, FlightMode.HOLD), 3.0)
        await act.land()
        assert await until(lambda: _mode_is(tel, FlightMode.LAND), 3.0)
        assert await until(lambda: _not(tel.armed), 25.0, 0.2), "not disarmed after landing"
        seen["landed_state"] = await tel.landed_state()
    return seen


async def _mode_is(tel, mode) -> bool:
    return await tel.flight_mode() == mode


async def _not(fn) -> bool:
    return not await fn()


@pytest.mark.ci  # the slow group's representative in the default run
def test_mavsdk_flight(start_sim) -> None:
    port = free_udp_port()
    sim = start_sim("--scenario", "empty", "--mavlink", f"udpout:127.0.0.1:{port}", "--lidar-out",
                    f"127.0.0.1:{free_udp_port()}")
    seen = asyncio.run(asyncio.wait_for(flight(port), timeout=120.0))
    assert all(seen["health"].values()), seen["health"]
    assert seen["takeoff_down_m"] == pytest.approx(-2.0, abs=0.1)
    assert seen["moved_north_m"] == pytest.approx(1.5, abs=0.3)
    assert abs(seen["moved_east_m"]) < 0.2
    assert seen["landed_state"] == LandedState.ON_GROUND
    assert sim.alive()
