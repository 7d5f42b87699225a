"""A ground station on uav-sim's --gcs link sees the real companion's HEARTBEAT and OBSTACLE_DISTANCE
(forwarded as PX4's MAV_x_FORWARD forwards them), with the companion's ids."""

from __future__ import annotations

import time
from pathlib import Path

import pytest
from pymavlink.dialects.v20 import common as mav

from companion.core import px4

from ..hil import hil

pytestmark = pytest.mark.slow


def test_gcs_sees_the_companions_heartbeat_and_obstacle_distance(tmp_path: Path) -> None:
    with hil(tmp_path, scenario="a", goal="0,0,-2", companion_args=("--policy", "goal-shield")) as h:
        gcs = h["gcs"]
        gcs.heartbeat()
        # PX4 passes messages on only to a link that has seen someone: the GCS says hello first
        gcs.conn.mav.heartbeat_send(mav.MAV_TYPE_GCS, mav.MAV_AUTOPILOT_INVALID, 0, 0, mav.MAV_STATE_ACTIVE)
        assert gcs.wait_mode(px4.OFFBOARD, 40.0) is not None
        seen: dict[str, object] = {}
        deadline = time.monotonic() + 5.0
        while time.monotonic() < deadline and len(seen) < 2:
            m = gcs.conn.recv_match(type=["HEARTBEAT", "OBSTACLE_DISTANCE"], blocking=True, timeout=0.5)
            if m is not None and (m.get_srcSystem(), m.get_srcComponent()) == (1, 191):
                seen[m.get_type()] = m
    assert seen["HEARTBEAT"].type == mav.MAV_TYPE_ONBOARD_CONTROLLER
    od = seen["OBSTACLE_DISTANCE"]
    assert od.increment_f == 5.0 and len(od.distances) == 72 and min(od.distances) < 500
