"""The companion's link with signing on: an unsigned heartbeat that claims to be the autopilot
(anyone on the network can send one; MAVLink lets heartbeats stay unsigned) is neither adopted
as the autopilot nor allowed to move its mode or liveness; the signed autopilot's is."""

from __future__ import annotations

import os
import time

os.environ.setdefault("MAVLINK20", "1")
import pytest
from pymavlink.dialects.v20 import common as mav

from companion.core import px4
from companion.core.signing import KEY_BYTES, enable_signing
from companion.service.link import MavlinkLink

KEY = bytes(range(KEY_BYTES))


def _heartbeat(custom_mode: int, key: bytes | None) -> bytes:
    m = mav.MAVLink(None, srcSystem=1, srcComponent=1)  # the vehicle's autopilot ids
    if key is not None:
        enable_signing(m, key, sign_outgoing=True, now_s=time.time())
    return m.heartbeat_encode(mav.MAV_TYPE_QUADROTOR, mav.MAV_AUTOPILOT_PX4,
                              mav.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED | mav.MAV_MODE_FLAG_SAFETY_ARMED,
                              custom_mode, mav.MAV_STATE_ACTIVE).pack(m)


def _feed(link: MavlinkLink, buf: bytes) -> None:
    for msg in link.conn.mav.parse_buffer(buf) or []:
        link.telemetry.handle(msg)


@pytest.fixture
def signed_link():
    lk = MavlinkLink("udpout:127.0.0.1:9", signing_key=KEY)  # never started: messages go to its telemetry directly
    yield lk
    lk.close()


def test_unsigned_autopilot_heartbeats_are_ignored_when_signing(signed_link: MavlinkLink) -> None:
    lk = signed_link
    _feed(lk, _heartbeat(px4.POSCTL, None))  # a stranger first: not adopted as the autopilot
    assert lk.state.sysid == 0 and lk.unsigned_heartbeats == 1
    _feed(lk, _heartbeat(px4.OFFBOARD, KEY))  # the real, signed autopilot
    assert (lk.state.sysid, lk.state.compid) == (1, 1) and lk.state.custom_mode == px4.OFFBOARD
    seen = lk.state.heartbeat_time
    time.sleep(0.01)
    _feed(lk, _heartbeat(px4.POSCTL, None))  # spoofed with the autopilot's own ids: no effect
    assert lk.state.custom_mode == px4.OFFBOARD and lk.state.heartbeat_time == seen
    assert lk.unsigned_heartbeats == 2
    _feed(lk, _heartbeat(px4.AUTO_LOITER, KEY))  # the autopilot's own mode change still counts
    assert lk.state.custom_mode == px4.AUTO_LOITER and lk.state.heartbeat_time > seen


def test_without_signing_an_unsigned_autopilot_heartbeat_is_the_autopilot() -> None:
    lk = MavlinkLink("udpout:127.0.0.1:9")
    try:
        _feed(lk, _heartbeat(px4.OFFBOARD, None))
        assert (lk.state.sysid, lk.state.custom_mode) == (1, px4.OFFBOARD) and lk.unsigned_heartbeats == 0
    finally:
        lk.close()


def test_waiting_for_an_unsigned_autopilot_says_why(signed_link: MavlinkLink) -> None:
    from companion.core.errors import LinkError

    _feed(signed_link, _heartbeat(px4.POSCTL, None))
    with pytest.raises(LinkError, match=r"1 unsigned autopilot heartbeats ignored.*signing with this --signing-key"):
        signed_link.wait_heartbeat(0.05)
