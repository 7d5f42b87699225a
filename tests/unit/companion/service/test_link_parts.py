"""The link's four parts through their public interfaces: the connection (one send lock, the
tlog both ways, receive errors counted), the telemetry (messages in, state, acks and
parameters out; strangers ignored), the commands and the offboard stream (the bytes a
pymavlink connection is given, decoded back)."""

from __future__ import annotations

import math
import os
import threading
import time

os.environ.setdefault("MAVLINK20", "1")
import numpy as np
import pytest
from pymavlink.dialects.v20 import common as mav

from companion.core import px4
from companion.core.obstacle_distance import obstacle_distance
from companion.core.signing import KEY_BYTES, enable_signing
from companion.service.link import MavlinkLink
from companion.service.link_commands import AutopilotCommands
from companion.service.link_connection import LinkConnection
from companion.service.link_offboard import OffboardStream
from companion.service.link_telemetry import Telemetry

AUTOPILOT = (1, 1)


class FakeConn:
    """What the link uses of a pymavlink connection: ``mav`` (a real encoder writing into
    ``written``), ``write``, ``recv_match`` (from ``inbox``; an exception there is raised) and
    ``close``."""

    def __init__(self) -> None:
        self.written = bytearray()
        self.mav = mav.MAVLink(self, srcSystem=1, srcComponent=px4.ONBOARD_COMPID)
        self.inbox: list = []
        self.closed = False

    def write(self, buf: bytes) -> None:
        self.written += buf

    def recv_match(self, blocking: bool = True, timeout: float | None = None):
        if not self.inbox:
            return None
        item = self.inbox.pop(0)
        if isinstance(item, Exception):
            raise item
        return item

    def close(self) -> None:
        self.closed = True

    def sent(self) -> list:
        """Every message written so far, decoded."""
        out = mav.MAVLink(None).parse_buffer(bytes(self.written)) or []
        self.written.clear()
        return out


class FakeTlog:
    def __init__(self) -> None:
        self.frames: list[bytes] = []

    def write(self, frame: bytes) -> None:
        self.frames.append(bytes(frame))


def _from(msg, src: tuple[int, int] = AUTOPILOT, key: bytes | None = None):
    """``msg`` as received from ``src``: packed and parsed again."""
    packer = mav.MAVLink(None, srcSystem=src[0], srcComponent=src[1])
    parser = mav.MAVLink(None)
    if key is not None:  # signed, and parsed by a link that checks signatures
        enable_signing(packer, key, sign_outgoing=True)
        enable_signing(parser, key, sign_outgoing=False)
    (out,) = parser.parse_buffer(msg.pack(packer))
    return out


def _heartbeat(custom_mode: int = px4.POSCTL, armed: bool = True, mav_type: int = mav.MAV_TYPE_QUADROTOR):
    base = mav.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED | (mav.MAV_MODE_FLAG_SAFETY_ARMED if armed else 0)
    return mav.MAVLink_heartbeat_message(mav_type, mav.MAV_AUTOPILOT_PX4, base, custom_mode, mav.MAV_STATE_ACTIVE, 3)


def _found() -> Telemetry:
    t = Telemetry()
    t.handle(_from(_heartbeat()), now=1.0)
    return t


# -- connection --------------------------------------------------------------------------
def test_the_connection_sends_through_pymavlink_and_copies_both_ways_to_the_tlog() -> None:
    conn, tlog = FakeConn(), FakeTlog()
    c = LinkConnection("fake:", tlog=tlog, conn=conn)  # type: ignore[arg-type]
    assert c.own_ids == (1, px4.ONBOARD_COMPID) and not c.signing and c.udp_peer is None
    c.send_heartbeat()
    (hb,) = conn.sent()
    assert hb.get_type() == "HEARTBEAT" and hb.type == mav.MAV_TYPE_ONBOARD_CONTROLLER
    assert hb.autopilot == mav.MAV_AUTOPILOT_INVALID
    assert len(tlog.frames) == 1 and tlog.frames[0] == hb.get_msgbuf()
    got = _from(mav.MAVLink_attitude_message(0, 0, 0, 0.5, 0, 0, 0))
    conn.inbox.append(got)
    assert c.receive(0.0) is got and tlog.frames[-1] == got.get_msgbuf()
    assert c.receive(0.0) is None and len(tlog.frames) == 2


def test_a_receive_error_is_counted_and_never_raised() -> None:
    conn = FakeConn()
    c = LinkConnection("fake:", conn=conn)  # type: ignore[arg-type]
    conn.inbox += [ValueError("bad bytes"), OSError("port gone")]
    assert c.receive(0.0) is None and c.receive(0.0) is None
    assert c.rx_errors == 2
    c.close()
    assert conn.closed


def test_a_frame_written_inside_sending_holds_the_send_lock() -> None:
    conn, tlog = FakeConn(), FakeTlog()
    c = LinkConnection("fake:", tlog=tlog, conn=conn)  # type: ignore[arg-type]
    other = threading.Thread(target=c.send_heartbeat)
    with c.sending() as m:
        assert m is conn.mav
        other.start()
        other.join(0.05)
        assert other.is_alive()  # the heartbeat waits for the lock
        c.write(b"\xfd frame")
        assert bytes(conn.written) == b"\xfd frame" and tlog.frames == [b"\xfd frame"]
    other.join(1.0)
    assert not other.is_alive() and len(tlog.frames) == 2


def test_signing_is_switched_on_for_outgoing_frames() -> None:
    conn = FakeConn()
    c = LinkConnection("fake:", signing_key=bytes(range(KEY_BYTES)), conn=conn)  # type: ignore[arg-type]
    assert c.signing and conn.mav.signing.sign_outgoing
    c.send_heartbeat()
    assert conn.written[0] == 0xFD and conn.written[2] & 0x01  # MAVLink 2, incompat flag SIGNED


# -- telemetry ---------------------------------------------------------------------------
def test_the_first_autopilot_heartbeat_is_the_autopilot() -> None:
    pins: list[int] = []
    t = Telemetry(on_autopilot_heartbeat=lambda: pins.append(1))
    t.handle(_from(_heartbeat(mav_type=mav.MAV_TYPE_GCS), src=(255, 190)), now=0.5)  # a ground station
    assert t.snapshot().sysid == 0 and not pins
    t.handle(_from(_heartbeat(px4.OFFBOARD, armed=True)), now=1.0)
    st = t.snapshot()
    assert (st.sysid, st.compid, st.custom_mode, st.armed) == (1, 1, px4.OFFBOARD, True)
    assert st.heartbeat_time == st.last_rx_time == 1.0 and st.mode == px4.mode_name(px4.OFFBOARD)
    assert pins == [1] and t.target() == AUTOPILOT
    t.handle(_from(_heartbeat(px4.POSCTL), src=(2, 1)), now=2.0)  # another vehicle's autopilot
    assert t.snapshot().custom_mode == px4.OFFBOARD and pins == [1]


def test_the_target_is_the_broadcast_default_until_the_autopilot_is_found() -> None:
    assert Telemetry().target() == (1, 1)
    t = Telemetry()
    t.handle(_from(_heartbeat(), src=(7, 3)), now=1.0)
    assert t.target() == (7, 3)


def test_state_messages_fill_the_state_and_non_finite_values_are_dropped() -> None:
    t = _found()
    t.handle(_from(mav.MAVLink_attitude_message(0, 0.1, 0.2, 1.25, 0, 0, 0)), now=2.0)
    t.handle(_from(mav.MAVLink_local_position_ned_message(0, 1.0, 2.0, -3.0, 0.5, 0.0, -0.1)), now=2.1)
    t.handle(_from(mav.MAVLink_extended_sys_state_message(0, 2)), now=2.2)
    st = t.snapshot()
    assert st.yaw_ned_rad == pytest.approx(1.25) and st.attitude_time == 2.0
    assert st.position_ned_m.tolist() == [1.0, 2.0, -3.0] and st.position_time == 2.1
    assert st.velocity_ned_m_s == pytest.approx([0.5, 0.0, -0.1])
    assert (st.landed_state, st.landed_state_time, st.last_rx_time) == (2, 2.2, 2.2)
    t.handle(_from(mav.MAVLink_attitude_message(0, 0, 0, math.nan, 0, 0, 0)), now=3.0)
    t.handle(_from(mav.MAVLink_local_position_ned_message(0, math.inf, 0, 0, 0, 0, 0)), now=3.0)
    st = t.snapshot()
    assert st.attitude_time == 2.0 and st.position_time == 2.1 and st.position_ned_m[0] == 1.0
    st.position_ned_m[0] = 99.0  # a snapshot is a copy
    assert t.snapshot().position_ned_m[0] == 1.0


def test_nothing_from_a_stranger_moves_the_state() -> None:
    t = _found()
    t.handle(_from(mav.MAVLink_local_position_ned_message(0, 5, 5, 5, 0, 0, 0), src=(1, 2)), now=2.0)
    t.handle(_from(mav.MAVLink_command_ack_message(400, 0, 0, 0, 1, px4.ONBOARD_COMPID), src=(9, 1)), now=2.0)
    st = t.snapshot()
    assert st.position_time == -math.inf and st.last_rx_time == 1.0 and t.acks() == {}


def test_acks_are_kept_per_command_only_when_addressed_to_us() -> None:
    t = _found()
    t.handle(_from(mav.MAVLink_command_ack_message(400, 1, 0, 0, 1, px4.ONBOARD_COMPID)), now=2.0)
    t.handle(_from(mav.MAVLink_command_ack_message(176, 0, 0, 0, 1, 190)), now=2.1)  # the GCS's
    t.handle(_from(mav.MAVLink_command_ack_message(400, 0, 0, 0, 0, 0)), now=2.2)  # broadcast: ours
    assert t.acks() == {400: (0, 2.2)}


def test_parameters_home_mission_and_statustext() -> None:
    t = _found()
    t.handle(_from(mav.MAVLink_param_value_message(b"MIS_TAKEOFF_ALT", 2.5, mav.MAV_PARAM_TYPE_REAL32, 1, 0)),
             now=2.0)
    assert t.params == {"MIS_TAKEOFF_ALT": (2.5, 2.0)}
    t.handle(_from(mav.MAVLink_home_position_message(473977000, 85456000, 488000, 0.0, 0.0, 0.0,
                                                     [1, 0, 0, 0], 0, 0, 0, 0)), now=2.0)
    lat, lon, alt, local = t.snapshot().home
    assert (lat, lon, alt) == pytest.approx((47.3977, 8.5456, 488.0)) and local == (0.0, 0.0, 0.0)
    t.handle(_from(mav.MAVLink_mission_current_message(2, 5, 0, 0)), now=2.0)
    t.handle(_from(mav.MAVLink_mission_count_message(1, px4.ONBOARD_COMPID, 5, 0)), now=2.0)
    t.handle(_from(mav.MAVLink_mission_count_message(1, 190, 5, 0)), now=2.0)  # for the GCS: not ours
    assert t.snapshot().mission_current == (2, 5)
    got = [t.mission_inbox.get_nowait().get_type() for _ in range(t.mission_inbox.qsize())]
    assert got == ["MISSION_CURRENT", "MISSION_COUNT"]
    t.handle(_from(mav.MAVLink_statustext_message(6, b"Episode goal: reached")), now=3.0)
    st = t.snapshot()
    assert st.statustext_count == 1 and list(st.statustext) == [(3.0, 6, "Episode goal: reached")]


def test_with_signing_an_unsigned_autopilot_heartbeat_is_ignored_and_counted() -> None:
    key = bytes(range(KEY_BYTES))
    t = Telemetry(signing=True)
    t.handle(_from(_heartbeat()), now=1.0)
    assert t.snapshot().sysid == 0 and t.unsigned_heartbeats == 1
    t.handle(_from(_heartbeat(px4.OFFBOARD), key=key), now=2.0)
    assert t.snapshot().custom_mode == px4.OFFBOARD and t.unsigned_heartbeats == 1


def test_a_signature_reject_is_counted() -> None:
    t = Telemetry(signing=True)
    bad = mav.MAVLink_bad_data(b"\xfd", "Invalid signature")
    t.handle(bad, now=1.0)
    assert t.signature_rejects == 1 and t.snapshot().sysid == 0


# -- commands and offboard ---------------------------------------------------------------
def _parts() -> tuple[FakeConn, FakeTlog, Telemetry, AutopilotCommands, OffboardStream]:
    conn, tlog = FakeConn(), FakeTlog()
    c = LinkConnection("fake:", tlog=tlog, conn=conn)  # type: ignore[arg-type]
    t = Telemetry(c.own_ids)
    t.handle(_from(_heartbeat()), now=1.0)
    return conn, tlog, t, AutopilotCommands(c, t), OffboardStream(c, t)


def test_a_command_goes_to_the_autopilot_padded_to_seven_params() -> None:
    conn, _tlog, _t, cmds, _off = _parts()
    cmds.send_command(400, (1.0,), confirmation=2)
    (m,) = conn.sent()
    assert m.get_type() == "COMMAND_LONG" and (m.target_system, m.target_component) == AUTOPILOT
    assert (m.command, m.confirmation, m.param1, m.param7) == (400, 2, 1.0, 0.0)


def test_a_parameter_read_and_a_mission_message() -> None:
    conn, _tlog, _t, cmds, _off = _parts()
    cmds.request_param("MIS_TAKEOFF_ALT")
    cmds.send_mission("mission_request_list", 0)
    read, req = conn.sent()
    assert read.get_type() == "PARAM_REQUEST_READ" and read.param_id == "MIS_TAKEOFF_ALT" and read.param_index == -1
    assert req.get_type() == "MISSION_REQUEST_LIST" and (req.target_system, req.target_component) == AUTOPILOT


@pytest.mark.parametrize("signing", [False, True])
def test_a_velocity_setpoint_as_pymavlink_would_send_it(signing: bool) -> None:
    conn, tlog = FakeConn(), FakeTlog()
    c = LinkConnection("fake:", tlog=tlog, conn=conn,  # type: ignore[arg-type]
                       signing_key=bytes(range(KEY_BYTES)) if signing else None)
    t = Telemetry(c.own_ids, signing=signing)
    off = OffboardStream(c, t)
    seq = conn.mav.seq
    off.send_velocity(np.array([0.5, -0.25, 0.1]), 1.5, 2**32 + 7)
    (m,) = mav.MAVLink(None).parse_buffer(bytes(conn.written))
    assert m.get_type() == "SET_POSITION_TARGET_LOCAL_NED" and m.time_boot_ms == 7
    assert (m.vx, m.vy, m.vz, m.yaw) == pytest.approx((0.5, -0.25, 0.1, 1.5))
    assert m.type_mask == px4.TYPE_MASK_VELOCITY_YAW and m.coordinate_frame == mav.MAV_FRAME_LOCAL_NED
    assert conn.mav.seq == (seq + 1) % 256 and tlog.frames == [bytes(conn.written)]


def test_obstacle_distance_goes_out_with_its_extension_fields() -> None:
    conn, _tlog, _t, _cmds, off = _parts()
    from companion.core.spec import LIDAR

    od = obstacle_distance(np.full((LIDAR.n_layers, LIDAR.sectors_per_layer), 4.0), 0.3, "body")
    off.send_obstacle_distance(od, 123456)
    (m,) = conn.sent()
    assert m.get_type() == "OBSTACLE_DISTANCE" and m.time_usec == 123456 and m.frame == od.frame
    assert list(m.distances) == [int(v) for v in od.distances_cm]
    assert m.increment_f == pytest.approx(od.increment_f_deg)


# -- the link as one object ----------------------------------------------------------------
def test_the_link_runs_its_parts_over_one_connection() -> None:
    conn = FakeConn()
    conn.inbox.append(_from(_heartbeat(px4.AUTO_LOITER)))
    link = MavlinkLink("fake:", conn=conn)
    assert link.conn is conn and link.connection.conn is conn
    link.start()
    try:
        st = link.wait_heartbeat(2.0)
        assert st.sysid == 1 and st.custom_mode == px4.AUTO_LOITER
        link.send_command(176, (1.0, 4.0, 3.0))
    finally:
        link.close()
    assert conn.closed
    kinds = [m.get_type() for m in conn.sent()]
    assert "HEARTBEAT" in kinds and "COMMAND_LONG" in kinds


def test_catch_up_puts_every_message_already_received_into_the_state_before_it_returns() -> None:
    """What the control loop does on a LiDAR frame: the state sent before the frame is the state
    it decides on, not whatever the receive thread has got to."""
    conn = FakeConn()
    link = MavlinkLink("fake:", conn=conn)  # no receive thread: only catch_up reads
    conn.inbox += [_from(_heartbeat(px4.OFFBOARD)), ValueError("bad bytes"),
                   _from(mav.MAVLink_local_position_ned_message(4321, 1.0, 2.0, -3.0, 0.5, 0.0, -0.1)),
                   _from(mav.MAVLink_local_position_ned_message(4354, 1.5, 2.0, -3.0, 0.5, 0.0, -0.1))]
    assert link.catch_up() == 4 and link.connection.rx_errors == 1
    st = link.snapshot()
    assert st.custom_mode == px4.OFFBOARD and st.position_ned_m.tolist() == [1.5, 2.0, -3.0]
    assert st.position_boot_ms == 4354  # which LOCAL_POSITION_NED: the autopilot's time_boot_ms
    assert link.catch_up() == 0
    link.close()


def test_the_receive_thread_and_catch_up_share_the_messages_without_losing_one() -> None:
    conn = FakeConn()
    conn.inbox.append(_from(_heartbeat()))
    link = MavlinkLink("fake:", conn=conn)
    link.start()
    try:
        link.wait_heartbeat(2.0)
        for i in range(300):
            conn.inbox.append(_from(mav.MAVLink_local_position_ned_message(i, float(i), 0, 0, 0, 0, 0)))
            if i % 7 == 0:
                link.catch_up()
        deadline = time.monotonic() + 2.0
        while link.snapshot().position_boot_ms != 299 and time.monotonic() < deadline:
            time.sleep(0.01)
        assert link.snapshot().position_boot_ms == 299 and not conn.inbox
    finally:
        link.close()
