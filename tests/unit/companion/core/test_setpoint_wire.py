"""The setpoint packer writes pymavlink's bytes: byte for byte on random fields, with the
connection's sequence number carried on; signing and MAVLink 1 go through pymavlink."""

from __future__ import annotations

import os
import socket
import time
from pathlib import Path

os.environ.setdefault("MAVLINK20", "1")
import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st
from pymavlink.dialects.v10 import common as mav1
from pymavlink.dialects.v20 import common as mav2

from companion.core import px4
from companion.core.setpoint_wire import SetpointPacker
from companion.core.signing import KEY_BYTES, enable_signing
from companion.service.link import MavlinkLink
from companion.service.tlog import TlogWriter


class _Conn:
    """What SetpointPacker reads from a pymavlink connection: its ``mav``."""

    def __init__(self, mav) -> None:
        self.mav = mav


def _pymavlink_frame(m: mav2.MAVLink, t: int, ts: int, tc: int, v: tuple[float, float, float], yaw: float) -> bytes:
    return mav2.MAVLink_set_position_target_local_ned_message(
        t, ts, tc, mav2.MAV_FRAME_LOCAL_NED, px4.TYPE_MASK_VELOCITY_YAW, 0.0, 0.0, 0.0, *v,
        0.0, 0.0, 0.0, yaw, 0.0).pack(m)


floats = st.one_of(st.floats(width=32), st.sampled_from([0.0, -0.0, 1.0, -1e-45]))


@settings(max_examples=400, deadline=None)
@given(t=st.integers(0, 2**32 - 1), ts=st.integers(0, 255), tc=st.integers(0, 255),
       v=st.tuples(floats, floats, floats), yaw=floats, seq=st.integers(0, 255),
       src=st.tuples(st.integers(0, 255), st.integers(0, 255)))
def test_the_frame_is_pymavlinks_byte_for_byte(t, ts, tc, v, yaw, seq, src) -> None:
    m = mav2.MAVLink(None, srcSystem=src[0], srcComponent=src[1])
    m.seq = seq
    ours = SetpointPacker(_Conn(m)).pack(t, ts, tc, *v, yaw)
    assert ours == _pymavlink_frame(m, t, ts, tc, v, yaw)
    (msg,) = mav2.MAVLink(None).parse_buffer(ours)
    assert (msg.get_type(), msg.type_mask, msg.coordinate_frame) == \
        ("SET_POSITION_TARGET_LOCAL_NED", px4.TYPE_MASK_VELOCITY_YAW, mav2.MAV_FRAME_LOCAL_NED)


def test_all_zero_fields_still_go_out_whole() -> None:
    """MAVLink 2 cuts trailing zero bytes; the last field (coordinate_frame, LOCAL_NED = 1)
    never is one, so the payload keeps its 53 bytes, as pymavlink's does."""
    m = mav2.MAVLink(None, srcSystem=1, srcComponent=191)
    m.seq = 0
    frame = SetpointPacker(_Conn(m)).pack(0, 0, 0, 0.0, 0.0, 0.0, 0.0)
    assert frame == _pymavlink_frame(m, 0, 0, 0, (0.0, 0.0, 0.0), 0.0)
    assert frame[1] == 53 and len(frame) == 10 + 53 + 2


def test_signing_and_mavlink1_fall_back_to_pymavlink() -> None:
    m = mav2.MAVLink(None, srcSystem=1, srcComponent=191)
    enable_signing(m, bytes(range(KEY_BYTES)), sign_outgoing=True, now_s=time.time())
    assert SetpointPacker(_Conn(m)).pack(1, 1, 1, 0.5, 0.0, 0.0, 0.0) is None
    assert SetpointPacker(_Conn(mav1.MAVLink(None))).pack(1, 1, 1, 0.5, 0.0, 0.0, 0.0) is None


def test_the_link_sends_it_in_sequence_and_logs_it(tmp_path: Path) -> None:
    """Through MavlinkLink over a real socket: pymavlink's heartbeat and ours share one
    sequence; the tlog holds exactly what went out."""
    rx = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    rx.bind(("127.0.0.1", 0))
    rx.settimeout(2.0)
    tlog = TlogWriter(tmp_path / "out.tlog")
    link = MavlinkLink(f"udpout:127.0.0.1:{rx.getsockname()[1]}", tlog=tlog)
    try:
        link.conn.mav.heartbeat_send(mav2.MAV_TYPE_ONBOARD_CONTROLLER, mav2.MAV_AUTOPILOT_INVALID, 0, 0, 0)
        for k in range(3):
            link.send_velocity(np.array([0.5 * k, -0.25, 0.1]), 1.5, 1000 + k)
        link.conn.mav.heartbeat_send(mav2.MAV_TYPE_ONBOARD_CONTROLLER, mav2.MAV_AUTOPILOT_INVALID, 0, 0, 0)
        frames = [rx.recv(512) for _ in range(5)]
    finally:
        link.close()
        rx.close()
        tlog.close()
    parser = mav2.MAVLink(None)
    msgs = [parser.parse_buffer(f)[0] for f in frames]
    assert [m.get_type() for m in msgs] == ["HEARTBEAT"] + ["SET_POSITION_TARGET_LOCAL_NED"] * 3 + ["HEARTBEAT"]
    seqs = [m.get_seq() for m in msgs]
    assert seqs == [(seqs[0] + i) % 256 for i in range(5)]
    sp = msgs[2]
    assert (sp.time_boot_ms, sp.vx, sp.vy, sp.yaw) == (1001, 0.5, -0.25, 1.5)
    assert (sp.get_srcSystem(), sp.get_srcComponent()) == (1, px4.ONBOARD_COMPID)
    assert link.conn.mav.total_packets_sent == 5
    logged = (tmp_path / "out.tlog").read_bytes()
    for f in frames:
        assert f in logged
