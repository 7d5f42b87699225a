"""Forwarding between links as PX4's MAV_x_FORWARD (src/modules/mavlink/mavlink_main.cpp
forward_message; SITL starts its links with -f): a companion's HEARTBEAT and OBSTACLE_DISTANCE
on one link reach a ground station on the other, byte for byte with the companion's ids; a
message addressed to the autopilot itself stays there."""

from __future__ import annotations

import pytest
from pymavlink.dialects.v20 import common as mav

COMPANION = (1, 191)


@pytest.fixture
def links(vehicle):
    if vehicle.gcs is None:
        pytest.skip("needs a second link (UAV_CONFORMANCE_GCS_URL)")
    gcs = vehicle.gcs
    assert gcs.wait_heartbeat(5.0) is not None
    # PX4 passes a message on only to links that have seen the target (for a broadcast: anyone)
    gcs.send(gcs.conn.mav.heartbeat_send, mav.MAV_TYPE_GCS, mav.MAV_AUTOPILOT_INVALID, 0, 0, 0)
    gcs.pump(0.3)
    return vehicle.client, gcs


def _companion_packer():
    return mav.MAVLink(None, srcSystem=COMPANION[0], srcComponent=COMPANION[1])


def test_companion_heartbeat_and_obstacle_distance_reach_the_gcs(links) -> None:
    companion, gcs = links
    packer = _companion_packer()
    hb = packer.heartbeat_encode(mav.MAV_TYPE_ONBOARD_CONTROLLER, mav.MAV_AUTOPILOT_INVALID, 0, 0, 4)
    ranges = [250] * 72
    od = packer.obstacle_distance_encode(123456, mav.MAV_DISTANCE_SENSOR_LASER, ranges, 5, 10, 1200, 5.0, 0.0,
                                         mav.MAV_FRAME_BODY_FRD)
    gcs.drain()
    for _ in range(3):
        companion.conn.write(hb.pack(packer))
        companion.conn.write(od.pack(packer))
        gcs.pump(0.2)
    got_hb = gcs.recv("HEARTBEAT", 2.0, lambda m: (m.get_srcSystem(), m.get_srcComponent()) == COMPANION) \
        or next((m for m in gcs.inbox if m.get_type() == "HEARTBEAT"
                 and (m.get_srcSystem(), m.get_srcComponent()) == COMPANION), None)
    assert got_hb is not None and got_hb.type == mav.MAV_TYPE_ONBOARD_CONTROLLER
    got_od = next((m for m in gcs.inbox if m.get_type() == "OBSTACLE_DISTANCE"), None) \
        or gcs.recv("OBSTACLE_DISTANCE", 2.0)
    assert got_od is not None and (got_od.get_srcSystem(), got_od.get_srcComponent()) == COMPANION
    assert list(got_od.distances[:72]) == ranges and got_od.time_usec == 123456


def test_a_message_for_the_autopilot_itself_is_not_forwarded(links) -> None:
    companion, gcs = links
    packer = _companion_packer()
    req = packer.param_request_read_encode(1, 1, b"MAV_SYS_ID", -1)
    gcs.drain()
    companion.conn.write(req.pack(packer))
    assert gcs.recv("PARAM_REQUEST_READ", 1.0) is None
