"""uav-sim as a pymavlink client sees it: identity, arming, takeoff, offboard, land, disarm,
plus the parameter protocol, message requests and the offboard rules (refusal, failsafe)."""

from __future__ import annotations

import json
import math
import time

import pytest
from pymavlink.dialects.v20 import common as mav

from simulator.flight import free_udp_port  # the launcher's helper: one definition

OFFBOARD, LOITER, TAKEOFF, LAND = 0x00060000, 0x03040000, 0x02040000, 0x06040000
pytestmark = pytest.mark.slow


def read_json(path, timeout_s: float = 10.0) -> dict:
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        if path.exists():
            return json.loads(path.read_text())
        time.sleep(0.05)
    raise AssertionError(f"{path} never appeared")


def sim_args(client, tmp_path, *extra: str) -> list[str]:
    return ["--scenario", "empty", "--mavlink", f"udpout:127.0.0.1:{client.port}", "--lidar-out",
            f"127.0.0.1:{free_udp_port()}", "--outcome-json", str(tmp_path / "outcome.json"), *extra]


@pytest.mark.ci  # the slow group's representative in the default run
def test_full_flight(client, start_sim, tmp_path) -> None:
    sim = start_sim(*sim_args(client, tmp_path))
    hb = client.wait_heartbeat()
    assert hb is not None, "no HEARTBEAT from uav-sim"
    assert (hb.get_srcSystem(), hb.get_srcComponent()) == (1, 1)
    assert (hb.type, hb.autopilot) == (mav.MAV_TYPE_QUADROTOR, mav.MAV_AUTOPILOT_PX4)
    assert hb.base_mode & mav.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED and not hb.base_mode & 128
    assert hb.custom_mode == LOITER and hb.system_status == mav.MAV_STATE_STANDBY

    ack, dt = client.command(mav.MAV_CMD_COMPONENT_ARM_DISARM, 1)
    assert ack.result == mav.MAV_RESULT_ACCEPTED and dt < 0.5
    assert (ack.target_system, ack.target_component) == (255, 190)
    assert client.wait_heartbeat(3.0, lambda m: m.base_mode & 128 and m.system_status == mav.MAV_STATE_ACTIVE)

    ack, _ = client.command(mav.MAV_CMD_NAV_TAKEOFF, 0, 0, 0, math.nan, math.nan, math.nan, math.nan)
    assert ack.result == mav.MAV_RESULT_ACCEPTED
    assert client.wait_mode(TAKEOFF, 3.0) is not None
    assert client.wait_mode(LOITER, 20.0) is not None
    client.pump(1.0)
    pos = client.position()
    assert pos.z == pytest.approx(-2.0, abs=0.1)  # MIS_TAKEOFF_ALT of the empty arena
    client.drain()
    ess = client.recv("EXTENDED_SYS_STATE", 2.0)
    assert ess.landed_state == mav.MAV_LANDED_STATE_IN_AIR

    client.start_stream()
    client.pump(1.3)
    ack, _ = client.set_mode(OFFBOARD)
    assert ack.result == mav.MAV_RESULT_ACCEPTED
    assert client.wait_mode(OFFBOARD, 2.0) is not None
    p0 = client.position()
    client.stream_velocity = (0.0, 0.5, 0.0)  # east
    client.pump(2.0)
    client.stream_velocity = (0.0, 0.0, 0.0)
    client.pump(1.0)
    p1 = client.position()
    assert p1.y - p0.y == pytest.approx(1.25, abs=0.35)  # 2 s at 0.5 m/s plus the PID's catch-up
    assert abs(p1.x - p0.x) < 0.2 and abs(p1.z - p0.z) < 0.2

    ack, _ = client.command(mav.MAV_CMD_NAV_LAND, 0, 0, 0, math.nan, math.nan, math.nan, math.nan)
    assert ack.result == mav.MAV_RESULT_ACCEPTED
    assert client.wait_mode(LAND, 2.0) is not None
    client.stop_stream()
    disarmed = client.wait_heartbeat(20.0, lambda m: not m.base_mode & 128)
    assert disarmed is not None, "never disarmed after landing"
    assert client.position().z > -0.05
    assert sim.alive()
    assert sim.stop() == 130  # stopped by SIGTERM: the outcome written, the exit says interrupted
    out = read_json(tmp_path / "outcome.json")
    assert out["outcome"] == "aborted" and out["free_flight"] and out["stop_reason"] == "signal SIGTERM"


def test_ground_services_and_offboard_rules(client, make_client, start_sim, tmp_path) -> None:
    gcs = make_client(sysid=254)
    start_sim(*sim_args(client, tmp_path, "--gcs", f"udpout:127.0.0.1:{gcs.port}"))
    assert client.wait_heartbeat() is not None
    assert gcs.wait_heartbeat() is not None  # the second link gets telemetry too
    ack, _ = gcs.command(mav.MAV_CMD_REQUEST_MESSAGE, mav.MAVLINK_MSG_ID_AUTOPILOT_VERSION)
    assert ack.result == mav.MAV_RESULT_ACCEPTED and ack.target_system == 254
    assert gcs.seen("AUTOPILOT_VERSION") is not None  # sent just before the ack, to the asker
    client.drain()
    assert client.recv("COMMAND_ACK", 0.5) is None  # the answer went to the GCS link only

    # parameter protocol
    client.send(client.conn.mav.param_request_list_send, 1, 1)
    values = {}
    deadline = time.monotonic() + 5.0
    while time.monotonic() < deadline:
        m = client.recv("PARAM_VALUE", 1.0)
        if m is None:
            break
        values[m.param_id] = m
        if len(values) == m.param_count + 1:  # PX4 sends _HASH_CHECK first
            break
    assert values["_HASH_CHECK"].param_index == 65535
    assert {"MIS_TAKEOFF_ALT", "COM_OF_LOSS_T", "COM_OBL_RC_ACT", "MPC_XY_VEL_MAX", "MPC_Z_VEL_MAX_UP"} <= set(values)
    assert values["MIS_TAKEOFF_ALT"].param_type == mav.MAV_PARAM_TYPE_REAL32
    assert values["COM_OBL_RC_ACT"].param_type == mav.MAV_PARAM_TYPE_INT32
    client.send(client.conn.mav.param_set_send, 1, 1, b"MIS_TAKEOFF_ALT", 2.25, mav.MAV_PARAM_TYPE_REAL32)
    m = client.recv("PARAM_VALUE", 2.0, lambda m: m.param_id == "MIS_TAKEOFF_ALT")
    assert m.param_value == pytest.approx(2.25)
    client.send(client.conn.mav.param_set_send, 1, 1, b"COM_OF_LOSS_T", math.nan, mav.MAV_PARAM_TYPE_REAL32)
    m = client.recv("PARAM_VALUE", 2.0, lambda m: m.param_id == "COM_OF_LOSS_T")
    assert m.param_value == pytest.approx(1.0)  # refused: not finite

    # requests and unknown commands
    client.inbox.clear()
    ack, _ = client.command(mav.MAV_CMD_REQUEST_MESSAGE, mav.MAVLINK_MSG_ID_HOME_POSITION)
    assert ack.result == mav.MAV_RESULT_ACCEPTED and client.seen("HOME_POSITION") is not None
    ack, _ = client.command(mav.MAV_CMD_REQUEST_AUTOPILOT_CAPABILITIES, 1)
    assert ack.result == mav.MAV_RESULT_ACCEPTED
    ack, _ = client.command(31000)
    assert ack.result == mav.MAV_RESULT_UNSUPPORTED
    ack, _ = client.command(mav.MAV_CMD_COMPONENT_ARM_DISARM, 1, target=(7, 1), timeout_s=0.7)
    assert ack.result == mav.MAV_RESULT_FAILED  # another system's command: FAILED, as PX4
    ack, _ = client.command(mav.MAV_CMD_SET_MESSAGE_INTERVAL, mav.MAVLINK_MSG_ID_SYS_STATUS, 50_000)
    assert ack.result == mav.MAV_RESULT_ACCEPTED
    t0, n = time.monotonic(), 0
    while time.monotonic() - t0 < 2.0:
        n += client.recv("SYS_STATUS", 0.5) is not None
    assert 20 <= n <= 60  # 20 Hz instead of 5 Hz (loose: real-time pacing on a busy machine)

    # offboard: refused without a stream, accepted after one, Hold within COM_OF_LOSS_T + 0.2 s of its end
    ack, _ = client.set_mode(OFFBOARD)
    assert ack.result == mav.MAV_RESULT_TEMPORARILY_REJECTED
    client.start_stream()
    client.pump(0.4)
    ack, _ = client.set_mode(OFFBOARD)
    assert ack.result != mav.MAV_RESULT_ACCEPTED  # streaming, but not for a second yet
    client.pump(1.0)
    ack, _ = client.set_mode(OFFBOARD)
    assert ack.result == mav.MAV_RESULT_ACCEPTED
    assert client.wait_mode(OFFBOARD, 2.0) is not None
    client.pump(0.5)
    stopped = client.stop_stream()
    # the failsafe's STATUSTEXT goes out at once; the 1 Hz heartbeat shows Hold up to a second later
    text = client.recv("STATUSTEXT", 3.0, lambda m: "offboard signal lost" in m.text)
    took = time.monotonic() - stopped
    assert text is not None and took <= 1.0 + 0.2, f"failsafe after {took:.2f} s"
    assert client.wait_mode(LOITER, 1.5) is not None
