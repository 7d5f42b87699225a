"""uav-sim's mission protocol, message by message (no sockets)."""

from __future__ import annotations

import os

os.environ.setdefault("MAVLINK20", "1")
from pymavlink.dialects.v20 import common as mav

from simulator.px4.mavlink_types import Source
from simulator.px4.mission import MissionServer

GCS = Source(0, ("127.0.0.1", 14550), 255, 190)
OTHER = Source(1, ("127.0.0.1", 14540), 1, 191)


def _wp(seq: int, lat_e7: int, lon_e7: int, alt: float, frame=mav.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT):
    return mav.MAVLink_mission_item_int_message(1, 1, seq, frame, mav.MAV_CMD_NAV_WAYPOINT, 0, 1, 0, 0, 0, 0,
                                                lat_e7, lon_e7, alt, 0)


def _types(out) -> list[str]:
    return [o.msg.get_type() for o in out]


def _upload(srv: MissionServer, items, src=GCS, t=0.0):
    out = srv.handle(mav.MAVLink_mission_count_message(1, 1, len(items), 0), src, t)
    for it in items:
        assert _types(out) == ["MISSION_REQUEST_INT"] and out[0].msg.seq == it.seq and out[0].to == src
        out = srv.handle(it, src, t)
    return out


def test_upload_download_clear_and_current() -> None:
    srv = MissionServer()
    out = _upload(srv, [_wp(0, 473977420, 85455940, 2.0), _wp(1, 473977500, 85456000, 2.0)])
    assert _types(out) == ["MISSION_ACK", "MISSION_CURRENT"]
    assert out[0].msg.type == mav.MAV_MISSION_ACCEPTED and out[1].to is None  # broadcast
    assert out[1].msg.total == 2 and srv.version == 1
    # download, as a companion would
    (cnt,) = srv.handle(mav.MAVLink_mission_request_list_message(1, 1, 0), OTHER, 1.0)
    assert cnt.msg.get_type() == "MISSION_COUNT" and cnt.msg.count == 2 and cnt.to == OTHER
    (item,) = srv.handle(mav.MAVLink_mission_request_int_message(1, 1, 1, 0), OTHER, 1.0)
    assert (item.msg.seq, item.msg.x, item.msg.y, item.msg.z) == (1, 473977500, 85456000, 2.0)
    (legacy,) = srv.handle(mav.MAVLink_mission_request_message(1, 1, 0, 0), OTHER, 1.0)
    assert legacy.msg.get_type() == "MISSION_ITEM" and abs(legacy.msg.x - 47.397742) < 1e-6
    (bad,) = srv.handle(mav.MAVLink_mission_request_int_message(1, 1, 7, 0), OTHER, 1.0)
    assert bad.msg.type == mav.MAV_MISSION_INVALID_SEQUENCE
    # current item
    (cur,) = srv.handle(mav.MAVLink_mission_set_current_message(1, 1, 1), GCS, 2.0)
    assert cur.msg.seq == 1 and srv.current == 1
    srv.handle(mav.MAVLink_mission_set_current_message(1, 1, 9), GCS, 2.0)
    assert srv.current == 1  # out of range: unchanged
    out = srv.handle(mav.MAVLink_mission_clear_all_message(1, 1, 0), GCS, 3.0)
    assert _types(out) == ["MISSION_ACK", "MISSION_CURRENT"] and srv.items == [] and srv.version == 2


def test_out_of_order_items_are_re_requested_and_a_stall_is_abandoned() -> None:
    srv = MissionServer(timeout_s=0.5, retries=2)
    srv.handle(mav.MAVLink_mission_count_message(1, 1, 2, 0), GCS, 0.0)
    out = srv.handle(_wp(1, 1, 1, 2.0), GCS, 0.1)  # skipped item 0
    assert _types(out) == ["MISSION_REQUEST_INT"] and out[0].msg.seq == 0
    srv.handle(_wp(0, 1, 1, 2.0), GCS, 0.2)
    assert srv.tick(0.3) == []
    out = srv.tick(0.8)
    assert _types(out) == ["MISSION_REQUEST_INT"] and out[0].msg.seq == 1
    srv.tick(1.4)
    out = srv.tick(2.0)
    assert _types(out) == ["MISSION_ACK"] and out[0].msg.type == mav.MAV_MISSION_OPERATION_CANCELLED
    assert srv.items == [] and srv.version == 0  # the stored mission is untouched


def test_a_second_uploader_is_refused_and_bad_frames_end_the_upload() -> None:
    srv = MissionServer()
    srv.handle(mav.MAVLink_mission_count_message(1, 1, 2, 0), GCS, 0.0)
    (deny,) = srv.handle(mav.MAVLink_mission_count_message(1, 1, 1, 0), OTHER, 0.1)
    assert deny.msg.type == mav.MAV_MISSION_DENIED
    (ack,) = srv.handle(_wp(0, 1, 1, 2.0, frame=mav.MAV_FRAME_BODY_FRD), GCS, 0.2)
    assert ack.msg.type == mav.MAV_MISSION_UNSUPPORTED_FRAME and srv.items == []
    # fence / rally: empty accepted (QGroundControl sends them), others unsupported
    (a,) = srv.handle(mav.MAVLink_mission_count_message(1, 1, 0, mav.MAV_MISSION_TYPE_FENCE), GCS, 1.0)
    (b,) = srv.handle(mav.MAVLink_mission_count_message(1, 1, 3, mav.MAV_MISSION_TYPE_RALLY), GCS, 1.0)
    assert (a.msg.type, b.msg.type) == (mav.MAV_MISSION_ACCEPTED, mav.MAV_MISSION_UNSUPPORTED)
