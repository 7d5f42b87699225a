"""A listening UDP link answers the autopilot only: real sockets on loopback, two senders.

pymavlink's listening ``mavudp`` writes every frame to every address it ever heard from, so a
stranger on the network got copies of every setpoint, and K source ports made K copies.
"""

from __future__ import annotations

import os
import socket
import time

os.environ.setdefault("MAVLINK20", "1")
import numpy as np
import pytest
from pymavlink.dialects.v20 import common as mav

from companion.core import px4
from companion.core.mavlink import mavutil
from companion.service.link import MavlinkLink
from companion.service.udp_peer import UdpPeer
from simulator.flight import free_udp_port


def _encoder(sysid: int = 1, compid: int = 1) -> mav.MAVLink:
    return mav.MAVLink(None, srcSystem=sysid, srcComponent=compid)


def _heartbeat(m: mav.MAVLink, mode: int = px4.POSCTL) -> bytes:
    return m.heartbeat_encode(mav.MAV_TYPE_QUADROTOR, mav.MAV_AUTOPILOT_PX4,
                              mav.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, mode, mav.MAV_STATE_ACTIVE).pack(m)


def _position(m: mav.MAVLink, x: float) -> bytes:
    return m.local_position_ned_encode(0, x, 0.0, -1.0, 0.0, 0.0, 0.0).pack(m)


def _sender() -> socket.socket:
    s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    s.bind(("127.0.0.1", 0))
    s.settimeout(0.3)
    return s


def _frames(sock: socket.socket, wait_s: float = 0.3) -> list[str]:
    """Message types of everything that arrives at ``sock`` within ``wait_s``."""
    parser = _encoder(255, 0)
    out: list[str] = []
    end = time.monotonic() + wait_s
    while time.monotonic() < end:
        sock.settimeout(max(0.01, end - time.monotonic()))
        try:
            data = sock.recv(65535)
        except TimeoutError:
            break
        out += [m.get_type() for m in parser.parse_buffer(data) or []]
    return out


def _wait(pred, timeout_s: float = 3.0) -> None:
    end = time.monotonic() + timeout_s
    while time.monotonic() < end:
        if pred():
            return
        time.sleep(0.01)
    raise AssertionError("condition not reached")


@pytest.fixture
def listening():
    port = free_udp_port()
    link = MavlinkLink(f"udpin:127.0.0.1:{port}")
    link.start()
    autopilot, stranger = _sender(), _sender()
    yield link, port, autopilot, stranger
    link.close()
    autopilot.close()
    stranger.close()


def test_setpoints_go_to_the_autopilot_alone(listening) -> None:
    link, port, autopilot, stranger = listening
    gcs = _encoder(255, 190)  # heard first: a ground station's heartbeat is not the autopilot's
    stranger.sendto(gcs.heartbeat_encode(mav.MAV_TYPE_GCS, mav.MAV_AUTOPILOT_INVALID, 0, 0, 0).pack(gcs),
                    ("127.0.0.1", port))
    _wait(lambda: link.udp_peer.peers)
    assert link.state.sysid == 0 and link.udp_peer.pinned is None  # pymavlink's way till then
    assert "HEARTBEAT" in _frames(stranger, 1.5)  # (our 1 Hz heartbeat)
    ap = _encoder()
    autopilot.sendto(_heartbeat(ap), ("127.0.0.1", port))
    _wait(lambda: link.state.sysid == 1 and link.udp_peer.pinned is not None)
    assert link.udp_peer.pinned == autopilot.getsockname()
    _frames(stranger, 0.05)
    link.send_velocity(np.array([1.0, 0.0, 0.0]), 0.0, 1)
    assert "SET_POSITION_TARGET_LOCAL_NED" in _frames(autopilot)
    assert _frames(stranger) == []


def test_after_the_pin_other_senders_are_dropped_unread(listening) -> None:
    link, port, autopilot, stranger = listening
    ap = _encoder()
    autopilot.sendto(_heartbeat(ap), ("127.0.0.1", port))
    autopilot.sendto(_position(ap, 2.0), ("127.0.0.1", port))
    _wait(lambda: link.state.position_time > 0)
    # a stranger with the autopilot's own ids, from many source ports: a spoofed position
    # 1 km away and a mode change; none of it is parsed, none of it is answered
    spoof = _encoder()
    extra = [_sender() for _ in range(20)]
    try:
        for s in [stranger, *extra]:
            s.sendto(_heartbeat(spoof, px4.AUTO_LOITER) + _position(spoof, 1000.0), ("127.0.0.1", port))
        _wait(lambda: link.udp_peer.foreign_datagrams >= 21)
        autopilot.sendto(_heartbeat(ap), ("127.0.0.1", port))
        time.sleep(0.1)
        assert link.state.position_ned_m[0] == 2.0 and link.state.mode == px4.mode_name(px4.POSCTL)
        assert link.udp_peer.peers == [autopilot.getsockname()]
        link.send_velocity(np.array([1.0, 0.0, 0.0]), 0.0, 1)
        assert all(_frames(s, 0.05) == [] for s in [stranger, *extra])
    finally:
        for s in extra:
            s.close()


def test_the_pin_moves_only_after_the_autopilot_fell_silent(listening) -> None:
    link, port, autopilot, stranger = listening
    link.udp_peer.silent_s = 0.3
    ap = _encoder()
    autopilot.sendto(_heartbeat(ap), ("127.0.0.1", port))
    _wait(lambda: link.udp_peer.pinned == autopilot.getsockname())
    stranger.sendto(_heartbeat(_encoder()), ("127.0.0.1", port))  # same ids, while it is alive
    _wait(lambda: link.udp_peer.foreign_datagrams == 1)
    assert link.udp_peer.pinned == autopilot.getsockname()
    time.sleep(0.4)  # the autopilot restarts on another port ("stranger" is it now)
    stranger.sendto(_heartbeat(_encoder()), ("127.0.0.1", port))
    _wait(lambda: link.udp_peer.pinned == stranger.getsockname())


def test_before_the_pin_answers_are_bounded() -> None:
    port = free_udp_port()
    conn = mavutil.mavlink_connection(f"udpin:127.0.0.1:{port}", source_system=1, source_component=191)
    peer = UdpPeer(conn, max_peers=4)
    socks = [_sender() for _ in range(10)]
    try:
        for s in socks:
            s.sendto(b"\x00", ("127.0.0.1", port))
        _wait(lambda: (conn.recv_msg() or True) and len(peer.peers) == 4 and
              peer.peers[-1] == socks[-1].getsockname())
        conn.mav.heartbeat_send(mav.MAV_TYPE_ONBOARD_CONTROLLER, mav.MAV_AUTOPILOT_INVALID, 0, 0, 0)
        got = [bool(_frames(s, 0.05)) for s in socks]
        assert got == [False] * 6 + [True] * 4  # the four most recently heard
    finally:
        conn.close()
        for s in socks:
            s.close()


def test_each_message_is_attributed_to_the_datagram_that_carried_it() -> None:
    port = free_udp_port()
    conn = mavutil.mavlink_connection(f"udpin:127.0.0.1:{port}", source_system=1, source_component=191)
    peer = UdpPeer(conn)
    a, b = _sender(), _sender()
    try:
        ap, other = _encoder(), _encoder(9, 1)
        a.sendto(_position(ap, 1.0) + _heartbeat(ap), ("127.0.0.1", port))  # two frames, one datagram
        b.sendto(_position(other, 5.0)[:10], ("127.0.0.1", port))  # a cut frame ...
        a.sendto(_position(ap, 3.0), ("127.0.0.1", port))  # ... must not swallow the next sender's
        time.sleep(0.1)
        got = []
        for _ in range(20):
            m = conn.recv_msg()
            if m is not None:
                got.append((m.get_type(), m.get_srcSystem(), peer.last_address))
        assert got == [("LOCAL_POSITION_NED", 1, a.getsockname()), ("HEARTBEAT", 1, a.getsockname()),
                       ("LOCAL_POSITION_NED", 1, a.getsockname())]
    finally:
        conn.close()
        a.close()
        b.close()


def test_other_connections_are_left_to_pymavlink() -> None:
    link = MavlinkLink(f"udpout:127.0.0.1:{free_udp_port()}")
    try:
        assert link.udp_peer is None
        with pytest.raises(TypeError, match="listening"):
            UdpPeer(link.conn)
    finally:
        link.close()
