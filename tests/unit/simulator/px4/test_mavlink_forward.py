"""Forwarder: PX4's forward_message rules (mavlink_main.cpp) on uav-sim's two links."""

from __future__ import annotations

from companion.core.mavlink import mavlink2 as mav
from simulator.px4.forward import Forwarder
from simulator.px4.params import ParamStore


def decoded(msg, sysid: int, compid: int):
    packer = mav.MAVLink(None, srcSystem=sysid, srcComponent=compid)
    return mav.MAVLink(None).decode(bytearray(msg.pack(packer)))


HB = mav.MAVLink_heartbeat_message(mav.MAV_TYPE_ONBOARD_CONTROLLER, 8, 0, 0, 4, 3)
GCS_HB = mav.MAVLink_heartbeat_message(mav.MAV_TYPE_GCS, 8, 0, 0, 4, 3)


def test_broadcasts_go_to_links_that_have_seen_someone() -> None:
    f = Forwarder(ParamStore(), 2)
    assert list(f.targets(decoded(HB, 1, 191), 0)) == []  # link 1 has seen nobody yet
    f.targets(decoded(GCS_HB, 255, 190), 1)
    assert list(f.targets(decoded(HB, 1, 191), 0)) == [1]
    assert f.forwarded >= 1


def test_messages_for_the_autopilot_stay_and_targets_must_be_seen() -> None:
    f = Forwarder(ParamStore(), 2)
    f.targets(decoded(GCS_HB, 255, 190), 1)
    to_ap = mav.MAVLink_param_request_read_message(1, 1, b"X", -1)
    assert list(f.targets(decoded(to_ap, 1, 191), 0)) == []
    to_gcs = mav.MAVLink_param_request_read_message(255, 190, b"X", -1)
    assert list(f.targets(decoded(to_gcs, 1, 191), 0)) == [1]
    to_unknown = mav.MAVLink_param_request_read_message(42, 1, b"X", -1)
    assert list(f.targets(decoded(to_unknown, 1, 191), 0)) == []


def test_forward_parameters_switch_it_off() -> None:
    params = ParamStore({"MAV_HB_FORW_EN": 0})
    f = Forwarder(params, 2)
    f.targets(decoded(GCS_HB, 255, 190), 1)
    assert list(f.targets(decoded(HB, 1, 191), 0)) == []  # heartbeats not forwarded
    params.set("MAV_HB_FORW_EN", 1)
    params.set("MAV_1_FORWARD", 0)
    assert list(f.targets(decoded(HB, 1, 191), 0)) == []  # the other link does not forward


def test_setup_signing_is_never_forwarded() -> None:
    f = Forwarder(ParamStore(), 2)
    f.targets(decoded(GCS_HB, 255, 190), 1)
    setup = mav.MAVLink_setup_signing_message(255, 190, bytes(32), 0)
    assert list(f.targets(decoded(setup, 1, 191), 0)) == []
