"""Hostile input against a hovering uav-sim in OFFBOARD: random bytes, truncated frames,
commands and setpoints for other systems, NaN/inf and force setpoints, a 10 kHz flood.
The process must live, keep answering, stay in OFFBOARD and not move."""

from __future__ import annotations

import json
import math
import os
import random
import socket
import time

import numpy as np
import pytest
from pymavlink.dialects.v20 import common as mav

from simulator.flight import free_udp_port  # the launcher's helper: one definition

pytestmark = pytest.mark.slow
OFFBOARD = 0x00060000


def pack(msg, sysid: int = 250, compid: int = 190) -> bytes:
    return bytes(msg.pack(mav.MAVLink(None, srcSystem=sysid, srcComponent=compid)))


def setpoint(vx: float, target=(1, 1), mask=0xDC7, vy: float = 0.0):
    return mav.MAVLink_set_position_target_local_ned_message(0, target[0], target[1], 1, mask, 0.0, 0.0, 0.0, vx, vy,
                                                           0.0, 0.0, 0.0, 0.0, 0.0, 0.0)


def hostile_datagrams(rng: random.Random) -> list[bytes]:
    """One of each kind of bad input; none of it may move the vehicle."""
    good = pack(setpoint(1.0))
    out = [os.urandom(rng.randint(1, 300)) for _ in range(50)]
    out += [good[: rng.randint(1, len(good) - 1)] for _ in range(50)]  # truncated setpoints
    out += [pack(setpoint(1.0, target=(2, 1))), pack(setpoint(1.0, target=(1, 99)))]  # another system's
    out += [pack(mav.MAVLink_command_long_message(5, 1, 400, 0, 0, 21196, 0, 0, 0, 0, 0))]  # force-disarm, not ours
    out += [pack(mav.MAVLink_command_long_message(1, 2, 21, 0, 0, 0, 0, 0, 0, 0, 0))]  # land, for compid 2
    out += [pack(setpoint(v)) for v in (math.nan, math.inf, -math.inf)]
    out += [pack(setpoint(0.0, vy=math.nan)), pack(setpoint(1.0, mask=0xDC7 | 512))]  # NaN vy, force bit
    out += [pack(setpoint(1.0), sysid=1, compid=1)]  # claims to be the autopilot itself
    bad_crc = bytearray(good)
    bad_crc[-1] ^= 0x55
    out += [bytes(bad_crc)]
    unknown = bytearray(pack(mav.MAVLink_heartbeat_message(6, 8, 0, 0, 4, 3)))
    unknown[7:10] = b"\xfe\xfe\x00"
    out += [bytes(unknown)]
    return out


@pytest.mark.ci  # the slow group's representative in the default run
def test_bad_input_neither_kills_nor_moves(client, start_sim, tmp_path) -> None:
    outcome = tmp_path / "outcome.json"
    sim = start_sim("--scenario", "empty", "--mavlink", f"udpout:127.0.0.1:{client.port}", "--lidar-out",
                    f"127.0.0.1:{free_udp_port()}", "--outcome-json", str(outcome))
    assert client.wait_heartbeat() is not None
    client.arm_and_take_off()
    client.start_stream()
    client.pump(1.3)
    ack, _ = client.set_mode(OFFBOARD)
    assert ack is not None and ack.result == mav.MAV_RESULT_ACCEPTED
    client.pump(1.5)  # settle
    p0 = client.position()
    (sim_addr,) = client.conn.clients  # the sim's udpout socket, where its messages come from

    rng = random.Random(7)
    bad = hostile_datagrams(rng)
    attacker = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    try:
        for _ in range(3):
            for d in bad:
                attacker.sendto(d, sim_addr)
        client.pump(0.5)
        # 10 kHz for 1 s: bursts of 10 datagrams every millisecond
        t0 = time.monotonic()
        sent = 0
        while (elapsed := time.monotonic() - t0) < 1.0:
            while sent < 10_000 * elapsed:
                attacker.sendto(bad[sent % len(bad)], sim_addr)
                sent += 1
            time.sleep(0.001)
    finally:
        attacker.close()
    assert sent >= 9_000
    assert sim.alive()
    hb = client.wait_heartbeat(3.0)
    assert hb is not None and hb.custom_mode == OFFBOARD and hb.base_mode & 128, hb
    client.pump(1.0)
    p1 = client.position()
    drift = np.linalg.norm(np.array([p1.x, p1.y, p1.z]) - [p0.x, p0.y, p0.z])
    assert drift < 0.15, f"vehicle moved {drift:.3f} m under rejected input"
    ack, _ = client.command(mav.MAV_CMD_REQUEST_MESSAGE, mav.MAVLINK_MSG_ID_HOME_POSITION)
    assert ack is not None and ack.result == mav.MAV_RESULT_ACCEPTED  # still answering

    assert sim.stop() == 130  # stopped by SIGTERM: the outcome written, the exit says interrupted
    rejects = json.loads(outcome.read_text())["input_rejects"]
    for kind in ("other_target", "setpoint_non_finite", "setpoint_force", "own_ids", "truncated"):
        assert rejects.get(kind, 0) > 0, (kind, rejects)
    assert rejects.get("bad_data", 0) + rejects.get("unknown_msgid", 0) > 0, rejects
