"""Signing timestamps follow the clock (MAVLink 2 signing spec: 10 µs units since 2015-01-01), so
a keyed peer that connects long after start accepts the stream (pymavlink refuses a new stream
more than a minute behind its own clock)."""

from __future__ import annotations

import os

from pymavlink.dialects.v20 import common as mav

from companion.core.signing import enable_signing, signing_timestamp

KEY = bytes(range(32))


def test_signed_frames_carry_the_wall_clock(start_target, own_sim, tmp_path) -> None:
    key = tmp_path / "signing.key"
    key.write_text(KEY.hex())
    os.chmod(key, 0o600)
    target = start_target("--signing-key", str(key))  # only heartbeats pass our unkeyed client
    c = target.client
    c.pump(3.0)  # the sim has sent a few hundred frames
    enable_signing(c.conn.mav, KEY, sign_outgoing=True)
    hb = c.recv("ATTITUDE", 3.0)  # refused unless the signature (and its timestamp) verify
    assert hb is not None
    stamp = int.from_bytes(hb.get_msgbuf()[-12:-6], "little")
    assert abs(stamp - signing_timestamp()) < 2 * 100_000  # within 2 s of the wall clock
    ack, _ = c.command(mav.MAV_CMD_REQUEST_MESSAGE, mav.MAVLINK_MSG_ID_AUTOPILOT_VERSION)
    assert ack is not None and ack.result == mav.MAV_RESULT_ACCEPTED  # our signed command is taken
