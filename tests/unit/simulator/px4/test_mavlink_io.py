"""Datagram parsing that bad bytes cannot break, URL parsing, and per-sender reply routing
on real loopback sockets."""

from __future__ import annotations

import os
import socket
import time

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from companion.core.errors import ConfigError
from companion.core.mavlink import mavlink2 as mav
from simulator.flight import free_udp_port
from simulator.px4.commands import Outgoing
from simulator.px4.input_rejects import RejectLog
from simulator.px4.mavlink_io import LinkUrl, MavlinkLinks, new_parser, parse_datagram


def packed(msg, sysid=255, compid=190) -> bytes:
    return bytes(msg.pack(mav.MAVLink(None, srcSystem=sysid, srcComponent=compid)))


HB = mav.MAVLink_heartbeat_message(6, 8, 0, 0, 4, 3)


def test_a_good_datagram_parses() -> None:
    msgs, errors = parse_datagram(new_parser(), packed(HB) + packed(HB))
    assert [m.get_type() for m in msgs] == ["HEARTBEAT", "HEARTBEAT"] and errors == []
    assert msgs[0].get_srcSystem() == 255


def test_truncated_frame_is_dropped_and_does_not_eat_the_next_datagram() -> None:
    parser = new_parser()
    msgs, errors = parse_datagram(parser, packed(HB)[:-4])
    assert msgs == [] and errors[0][0] == "truncated"
    msgs, errors = parse_datagram(parser, packed(HB))
    assert [m.get_type() for m in msgs] == ["HEARTBEAT"] and errors == []


def test_corrupt_crc_and_unknown_ids_are_reported() -> None:
    buf = bytearray(packed(HB))
    buf[-1] ^= 0xFF
    msgs, errors = parse_datagram(new_parser(), bytes(buf))
    assert msgs == [] and errors[0][0] == "bad_data"
    unknown = bytearray(packed(HB))
    unknown[7] = 0xEE  # message id low byte → an id no dialect knows
    msgs, errors = parse_datagram(new_parser(), bytes(unknown))
    assert msgs == [] and errors and errors[0][0] in ("unknown_msgid", "bad_data")


@settings(max_examples=300, deadline=None)
@given(st.binary(max_size=600))
def test_random_bytes_never_raise(data: bytes) -> None:
    parser = new_parser()
    msgs, errors = parse_datagram(parser, data)
    assert isinstance(msgs, list) and isinstance(errors, list)
    msgs, errors = parse_datagram(parser, packed(HB))  # the parser is still usable afterwards
    assert [m.get_type() for m in msgs] == ["HEARTBEAT"]


@settings(max_examples=100, deadline=None)
@given(st.integers(0, 200), st.binary(min_size=1, max_size=8))
def test_mangled_real_frames_never_raise(cut: int, junk: bytes) -> None:
    frame = packed(mav.MAVLink_set_position_target_local_ned_message(1, 1, 1, 1, 0x9C7, *[0.0] * 11))
    parse_datagram(new_parser(), frame[:cut] + junk + frame[cut:])


def test_link_url_parsing() -> None:
    assert LinkUrl.parse("udpout:127.0.0.1:14540") == LinkUrl("out", "127.0.0.1", 14540)
    assert LinkUrl.parse("udpin:0.0.0.0:14550").mode == "in"
    assert LinkUrl.parse("udp:127.0.0.1:1").mode == "in"
    for bad in ("tcp:127.0.0.1:1", "udpout:127.0.0.1", "udpout::14540", "udpin:1.2.3.4:99999"):
        with pytest.raises(ConfigError, match="mavlink"):
            LinkUrl.parse(bad)


def _recv(sock: socket.socket, timeout: float = 2.0) -> list:
    sock.settimeout(timeout)
    data, _ = sock.recvfrom(65535)
    msgs, _ = parse_datagram(new_parser(), data)
    return msgs


def test_udpin_link_answers_each_sender_and_broadcasts_to_all() -> None:
    port = free_udp_port()
    links = MavlinkLinks([("links.mavlink", f"udpin:127.0.0.1:{port}")], RejectLog(), time.monotonic)
    a, b = (socket.socket(socket.AF_INET, socket.SOCK_DGRAM) for _ in range(2))
    try:
        for s in (a, b):
            s.bind(("127.0.0.1", 0))
            s.sendto(packed(HB), ("127.0.0.1", port))
        got = []
        deadline = time.monotonic() + 2.0
        while len(got) < 2 and time.monotonic() < deadline:
            got += links.poll(0.1, 64)
        assert {src.address for _, src in got} == {a.getsockname(), b.getsockname()}
        _, src_b = next(g for g in got if g[1].address == b.getsockname())
        links.send(Outgoing(mav.MAVLink_command_ack_message(400, 0, 0, 0, 255, 190), src_b))
        assert [m.get_type() for m in _recv(b)] == ["COMMAND_ACK"]
        links.send(Outgoing(mav.MAVLink_statustext_message(6, b"hello", 0, 0), None))
        for s in (a, b):
            (m,) = _recv(s)
            assert m.get_type() == "STATUSTEXT" and (m.get_srcSystem(), m.get_srcComponent()) == (1, 1)
    finally:
        a.close()
        b.close()
        links.close()


def test_udpout_link_sends_from_an_ephemeral_port_with_our_ids() -> None:
    listener = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    listener.bind(("127.0.0.1", 0))
    port = listener.getsockname()[1]
    links = MavlinkLinks([("links.mavlink", f"udpout:127.0.0.1:{port}")], RejectLog(), time.monotonic)
    try:
        links.send(Outgoing(HB, None))
        listener.settimeout(2.0)
        data, addr = listener.recvfrom(65535)
        (m,) = parse_datagram(new_parser(), data)[0]
        assert (m.get_srcSystem(), m.get_srcComponent()) == (1, 1) and addr[1] != port
        listener.sendto(os.urandom(40), addr)  # garbage back: counted, nothing returned
        time.sleep(0.05)
        assert links.poll(0.2, 64) == []
        assert links.rejects.total() >= 1
    finally:
        listener.close()
        links.close()


def test_flood_is_read_in_bounded_batches() -> None:
    port = free_udp_port()
    links = MavlinkLinks([("links.mavlink", f"udpin:127.0.0.1:{port}")], RejectLog(), time.monotonic)
    s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    try:
        buf = packed(HB)
        for _ in range(300):
            s.sendto(buf, ("127.0.0.1", port))
        time.sleep(0.05)
        first = links.poll(0.1, 64)
        assert len(first) == 64
    finally:
        s.close()
        links.close()
