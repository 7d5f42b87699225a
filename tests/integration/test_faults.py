"""Fault matrix over the real processes: the companion killed mid-flight, a lossy and
reordering MAVLink link, vehicle state gone stale while the LiDAR still streams. (LiDAR dropout, hostile frames, sim killed and a mode change by a
second client are in test_companion_hil.py.)"""

from __future__ import annotations

import json
import re
import signal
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


def test_flight_over_a_link_that_drops_10_percent_and_reorders(tmp_path: Path) -> None:
    with hil(tmp_path, goal="4.5,0,-2", companion_args=("--policy", "goal-shield"),
             lossy_link={"drop": 0.1, "reorder": 0.1, "seed": 3}) as h:
        rc = h["companion"].wait(timeout=120)
        result = json.loads((h["tmp"] / "result.json").read_text())
        counts = dict(h["lossy"].counts)
    assert counts["dropped"] > 50 and counts["reordered"] > 50, counts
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
