"""The companion publishes OBSTACLE_DISTANCE at 10 Hz on schedule; decoded by pymavlink it matches the
pooled scan of the LiDAR frame it came from."""

from __future__ import annotations

import os
import time
from pathlib import Path

import numpy as np
import pytest

os.environ.setdefault("MAVLINK20", "1")
from pymavlink import mavutil

from companion.core import px4, wire
from companion.core.lidar import pool_sectors
from companion.core.obstacle_distance import MAV_FRAME_BODY_FRD, obstacle_distance

from .hil import hil

pytestmark = pytest.mark.slow


def test_obstacle_distance_matches_the_pooled_scan(tmp_path: Path) -> None:
    frames: dict[int, bytes] = {}

    def record(d: bytes) -> list[bytes]:
        frames[wire.decode(d).stamp_us] = d
        return [d]

    with hil(tmp_path, scenario="a", goal="0,0,-2", companion_args=("--policy", "goal-shield")) as h:
        h["relay"].mutate = record
        h["gcs"].heartbeat()
        assert h["gcs"].wait_mode(px4.OFFBOARD, 40.0) is not None
        time.sleep(3.0)
    tlog = mavutil.mavlink_connection(str(tmp_path / "logs" / "flight.tlog"), dialect="common")
    msgs = []
    while (m := tlog.recv_match(type="OBSTACLE_DISTANCE")) is not None:
        msgs.append(m)
    matched = [m for m in msgs if m.time_usec in frames]
    assert len(matched) >= 20, (len(msgs), len(matched))
    stamps = np.array([m.time_usec for m in msgs], dtype=np.int64)
    # one per >= 0.1 s of wall time; the sim runs in real time, so ~10 Hz in its clock too
    gap_ms = np.median(np.diff(stamps)) / 1e3
    assert 95.0 <= gap_ms <= 140.0, gap_ms
    # on schedule: 10 Hz on average over the flight by the .tlog's clock (when each went out),
    # though the frames come at 30 Hz and each message waits for one (a next time taken from
    # "now" instead of from the schedule gave 8.3 Hz)
    sent = np.array([m._timestamp for m in msgs])
    rate_hz = (len(sent) - 1) / (sent[-1] - sent[0])
    assert 9.8 <= rate_hz <= 10.2, rate_hz
    near = 0
    for m in matched:
        want = obstacle_distance(pool_sectors(wire.decode(frames[m.time_usec]).ranges_or_max()))
        assert list(m.distances) == want.distances_cm.tolist()
        assert m.frame == MAV_FRAME_BODY_FRD and m.increment_f == 5.0
        assert m.angle_offset == pytest.approx(want.angle_offset_deg, abs=1e-4)
        assert (m.min_distance, m.max_distance) == (5, 500)
        near += int(min(m.distances) < 500)
    assert near > 0  # scenario a has cylinders in range: the test saw real obstacles
