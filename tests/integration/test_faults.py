"""Fault matrix over the real processes: the companion killed mid-flight, a lossy and
reordering MAVLink link, vehicle state gone stale while the LiDAR still streams, a stranger
flooding the companion's MAVLink port. (LiDAR dropout, hostile frames, sim killed and a mode
change by a second client are in test_companion_hil.py.)"""

from __future__ import annotations

import json
import random
import re
import signal
import socket
import threading
import time
from pathlib import Path

import pytest

from companion.core import px4

from .hil import hil

pytestmark = pytest.mark.slow
COM_OF_LOSS_T = 1.0  # uav-sim's default, as PX4's


def test_companion_sigkill_mid_flight_puts_the_sim_in_hold(tmp_path: Path) -> None:
    with hil(tmp_path, goal="4.5,0,-2", companion_args=("--policy", "goal-shield")) as h:
        gcs = h["gcs"]
        gcs.heartbeat()
        gcs.wait_mode(px4.OFFBOARD, 40.0)
        time.sleep(1.0)
        h["companion"].send_signal(signal.SIGKILL)
        t_kill = time.monotonic()
        h["companion"].wait(timeout=5)
        gcs.drain()
        gcs.wait_mode(px4.AUTO_LOITER, 5.0)
        seen_after = time.monotonic() - t_kill
    # the sim's own clock: the failsafe fired this long after the last setpoint arrived
    log = (tmp_path / "sim.log").read_text()
    m = re.search(r"event=offboard_lost age_s=([0-9.]+) action=(\d+)", log)
    assert m is not None, log[-2000:]
    assert COM_OF_LOSS_T <= float(m.group(1)) <= COM_OF_LOSS_T + 0.2, m.group(0)
    # and the ground station sees Hold (heartbeats are 1 Hz, so up to 1 s later)
    assert seen_after <= COM_OF_LOSS_T + 0.2 + 1.0, seen_after


@pytest.mark.ci  # the slow group's representative in the default run
def test_flight_over_a_link_that_drops_10_percent_and_reorders(tmp_path: Path) -> None:
    """PX4's timing too: the autopilot's heartbeats pass at 1 Hz only (no extra one on a mode
    change), so 10 % of them are lost as well; the takeoff must still complete at altitude."""
    with hil(tmp_path, goal="4.5,0,-2", companion_args=("--policy", "goal-shield"),
             lossy_link={"drop": 0.1, "reorder": 0.1, "seed": 3, "px4_heartbeats": True}) as h:
        rc = h["companion"].wait(timeout=120)
        result = json.loads((h["tmp"] / "result.json").read_text())
        counts = dict(h["lossy"].counts)
        requests = h["lossy"].offboard_requests()
    assert counts["dropped"] > 50 and counts["reordered"] > 50, counts
    assert requests and all(alt >= 0.9 * result["stats"]["takeoff_target_alt_m"] for _t, alt in requests), requests
    # a safe, documented end: the goal, or a watchdog's Hold with its exit code
    assert (rc, result["outcome"]) in {(0, "goal"), (6, "lidar_lost"), (6, "state_lost"), (7, "link_lost"),
                                       (8, "rejected")}, (rc, result)
    assert rc == 0, result  # and in practice commands are retried and the flight completes


def test_stale_vehicle_state_zero_velocity_then_hold(tmp_path: Path) -> None:
    """The LiDAR keeps coming but ATTITUDE and LOCAL_POSITION_NED stop: zero-velocity setpoints
    once the state is 100 ms old, Hold and exit 6 once it is 1 s old; the vehicle holds."""
    with hil(tmp_path, goal="4.5,0,-2", companion_args=("--policy", "goal-shield"),
             lossy_link={"drop": 0.0, "reorder": 0.0}) as h:
        gcs = h["gcs"]
        gcs.heartbeat()
        gcs.wait_mode(px4.OFFBOARD, 40.0)
        time.sleep(1.0)
        h["lossy"].block = {30, 32}  # ATTITUDE, LOCAL_POSITION_NED
        t0 = time.monotonic()
        rc = h["companion"].wait(timeout=10)
        took = time.monotonic() - t0
        result = json.loads((h["tmp"] / "result.json").read_text())
        gcs.drain()
        gcs.wait_mode(px4.AUTO_LOITER, 5.0)
        blocked = h["lossy"].counts["blocked"]
    assert (rc, result["outcome"]) == (6, "state_lost"), result
    assert "vehicle state" in result["reason"] and blocked > 20
    assert result["stats"]["zero_setpoints"] > 0  # the 100 ms stage came first
    assert 1.0 <= took <= 3.0, took


def _stranger_frames(rng: random.Random) -> list[bytes]:
    """What a stranger on the network sends a companion: another "autopilot" (sysid 42, and
    component 99 of the vehicle's own system) claiming POSCTL, a position 1 km away and a
    denied mode change; frames cut short; random bytes."""
    from pymavlink.dialects.v20 import common as mav

    out = []
    for sysid, compid in ((42, 1), (1, 99)):
        enc = mav.MAVLink(None, srcSystem=sysid, srcComponent=compid)
        msgs = [mav.MAVLink_heartbeat_message(mav.MAV_TYPE_QUADROTOR, mav.MAV_AUTOPILOT_PX4,
                                              mav.MAV_MODE_FLAG_SAFETY_ARMED | mav.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED,
                                              px4.POSCTL, mav.MAV_STATE_ACTIVE, 3),
                mav.MAVLink_local_position_ned_message(0, 1000.0, -1000.0, -50.0, 9.0, 9.0, 9.0),
                mav.MAVLink_attitude_message(0, 0.0, 0.0, 3.0, 0.0, 0.0, 0.0),
                mav.MAVLink_command_ack_message(mav.MAV_CMD_DO_SET_MODE, mav.MAV_RESULT_DENIED, 0, 0, 255, 191)]
        for m in msgs:
            b = bytes(m.pack(enc))
            out += [b, b[: rng.randrange(1, len(b))]]
    out += [rng.randbytes(rng.randrange(1, 280)) for _ in range(8)]
    return out


def test_a_stranger_flooding_the_companion_changes_nothing(tmp_path: Path) -> None:
    """~1.5 kHz of spoofed heartbeats (another system, another component of the vehicle),
    spoofed state, denied acks, cut frames and random bytes at the companion's MAVLink port,
    mid-flight: the companion keeps following its autopilot and reaches the goal."""
    rng = random.Random(5)
    frames = _stranger_frames(rng)
    with hil(tmp_path, goal="4.5,0,-2", companion_args=("--policy", "goal-shield")) as h:
        gcs = h["gcs"]
        gcs.heartbeat()
        gcs.wait_mode(px4.OFFBOARD, 40.0)
        sent = {"n": 0}
        done = threading.Event()

        def flood() -> None:
            with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
                t_end = time.monotonic() + 6.0
                while not done.is_set() and time.monotonic() < t_end:
                    for _ in range(15):
                        s.sendto(rng.choice(frames), ("127.0.0.1", h["companion_port"]))
                        sent["n"] += 1
                    time.sleep(0.01)

        t = threading.Thread(target=flood, daemon=True)
        t.start()
        try:
            rc = h["companion"].wait(timeout=90)
        finally:
            done.set()
            t.join(timeout=2)
        result = json.loads((h["tmp"] / "result.json").read_text())
        rows = [json.loads(line) for line in (h["tmp"] / "logs" / "decisions.jsonl").read_text().splitlines()]
    assert sent["n"] > 1000, sent
    assert (rc, result["outcome"]) == (0, "goal"), result  # not "pilot" (the spoofed POSCTL), not lost
    # the spoofed state was never used: in the empty world the way to the goal is due north, and
    # a position 1 km south-east of the truth would have turned every command round
    ok = [r for r in rows if r["watchdog"] == "ok"]
    assert all(r["velocity_ned_m_s"][0] >= -0.2 and abs(r["velocity_ned_m_s"][1]) <= 0.5 for r in ok), ok
    # the flood costs the receive thread time: on a loaded machine the real state can pass the
    # 100 ms staleness limit now and then, and those frames are answered with zero velocity (safe)
    assert {r["watchdog"] for r in rows} <= {"ok", "stale"} and len(ok) >= 0.9 * len(rows)
