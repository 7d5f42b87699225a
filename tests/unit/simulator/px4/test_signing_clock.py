"""Signing timestamps follow the clock (MAVLink 2 signing spec): a correctly keyed peer that
first hears a stream long after it started accepts its frames; timestamps never repeat."""

from __future__ import annotations

import os

os.environ.setdefault("MAVLINK20", "1")
import itertools

from pymavlink.dialects.v20 import common as mav

from companion.core.signing import enable_signing, signing_timestamp
from simulator.px4.input_rejects import RejectLog
from simulator.px4.mavlink_io import MavlinkLinks, parse_datagram

KEY = bytes(range(32))


class FakeClock:
    def __init__(self, t: float) -> None:
        self.t = t

    def __call__(self) -> float:
        return self.t


def _heartbeat(packer: mav.MAVLink) -> bytes:
    return packer.heartbeat_encode(mav.MAV_TYPE_QUADROTOR, mav.MAV_AUTOPILOT_PX4, 0, 0, 0).pack(packer)


def test_a_peer_that_connects_two_minutes_late_accepts_the_frames() -> None:
    clock = FakeClock(1_800_000_000.0)
    sender = mav.MAVLink(None, srcSystem=1, srcComponent=1)
    enable_signing(sender, KEY, sign_outgoing=True, clock=clock)
    for _ in range(1000):  # 1000 frames in the first seconds
        _heartbeat(sender)
    clock.t += 120.0  # the peer starts two minutes later, its clock agrees with ours
    late_peer = mav.MAVLink(None, srcSystem=255, srcComponent=190)
    enable_signing(late_peer, KEY, sign_outgoing=False, unsigned_ok=frozenset(), clock=clock)
    msgs = late_peer.parse_buffer(_heartbeat(sender))
    assert msgs and msgs[0].get_type() == "HEARTBEAT", msgs
    stamp = int.from_bytes(msgs[0].get_msgbuf()[-12:-6], "little")
    assert abs(stamp - signing_timestamp(clock.t)) <= 1


def test_timestamps_strictly_increase_even_when_the_clock_stands_or_steps_back() -> None:
    clock = FakeClock(1_800_000_000.0)
    sender = mav.MAVLink(None, srcSystem=1, srcComponent=1)
    enable_signing(sender, KEY, sign_outgoing=True, clock=clock)
    stamps = []
    for i in range(50):
        if i == 25:
            clock.t -= 10.0  # NTP step backwards
        stamps.append(int.from_bytes(_heartbeat(sender)[-12:-6], "little"))
    assert all(b > a for a, b in itertools.pairwise(stamps))


def test_uav_sim_packers_sign_with_the_clock() -> None:
    clock = FakeClock(1_800_000_000.0)
    links = MavlinkLinks([("links.mavlink", "udpout:127.0.0.1:9")], RejectLog(), clock, signing_key=KEY)
    try:
        ep = links.endpoints[0]
        ep.pack(ep.packer.heartbeat_encode(2, 12, 0, 0, 0))
        real_now = signing_timestamp()
        frame = ep.pack(ep.packer.heartbeat_encode(2, 12, 0, 0, 0))
        stamp = int.from_bytes(frame[-12:-6], "little")
        assert abs(stamp - real_now) < 100_000  # within a second of the wall clock, not of the start
        parser = mav.MAVLink(None)
        enable_signing(parser, KEY, sign_outgoing=False, unsigned_ok=frozenset())
        msgs, errors = parse_datagram(parser, frame)
        assert not errors and msgs[0].get_type() == "HEARTBEAT"
    finally:
        links.close()
