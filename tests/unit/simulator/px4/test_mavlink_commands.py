"""MessageHandler: target filtering, COMMAND_ACK routing, parameters, requests, setpoints."""

from __future__ import annotations

import math
import struct

import numpy as np
import pytest

from companion.core.mavlink import mavlink2 as mav
from simulator.px4.autopilot import Autopilot, VehicleSample
from simulator.px4.commands import MessageHandler, Source
from simulator.px4.input_rejects import RejectLog
from simulator.px4.modes import AUTO_LOITER, AUTO_TAKEOFF, OFFBOARD
from simulator.px4.params import MAV_PARAM_TYPE_INT32, ParamStore, decode_value, encode_value
from simulator.px4.telemetry import Telemetry

GCS = Source(0, ("127.0.0.1", 5000), 255, 190)
OTHER = Source(1, ("127.0.0.1", 6000), 245, 190)


@pytest.fixture
def h() -> MessageHandler:
    sample = VehicleSample(np.zeros(3), np.zeros(3), 0.0, 0.0, 0.0)
    params = ParamStore({"MIS_TAKEOFF_ALT": 2.0})
    ap = Autopilot(params, sample)
    ap.update(0.0, sample)
    stamps: list[int] = []
    handler = MessageHandler(ap, params, Telemetry(ap), RejectLog(), 488.0, on_setpoint=stamps.append)
    handler.stamps = stamps
    return handler


def cmd(command: int, *params: float, target=(1, 1)):
    p = [*params, *[0.0] * 7][:7]
    return mav.MAVLink_command_long_message(target[0], target[1], command, 0, *p)


def roundtrip(msg, src: Source = GCS):
    """Pack as the sender would and decode, so the header carries the sender's ids."""
    packer = mav.MAVLink(None, srcSystem=src.system, srcComponent=src.component)
    return mav.MAVLink(None).decode(bytearray(msg.pack(packer)))


def acks(out) -> list:
    return [o for o in out if o.msg.get_type() == "COMMAND_ACK"]


def test_ack_matches_command_and_targets_the_sender(h) -> None:
    out = h.handle(roundtrip(cmd(400, 1)), GCS, 0.0)
    (ack,) = acks(out)
    assert (ack.msg.command, ack.msg.result) == (400, mav.MAV_RESULT_ACCEPTED)
    assert (ack.msg.target_system, ack.msg.target_component) == (255, 190)
    assert ack.to == GCS
    assert h.ap.armed


def test_reply_goes_back_on_the_link_it_came_from(h) -> None:
    (ack,) = acks(h.handle(cmd(400, 0), OTHER, 0.0))
    assert ack.to == OTHER and ack.msg.target_system == 245


def test_commands_for_another_system_or_component_fail(h) -> None:
    # mavlink_receiver.cpp evaluate_target_ok: FAILED, and the command does nothing
    for target in ((2, 1), (1, 191), (0, 0)):
        (ack,) = acks(h.handle(cmd(400, 1, target=target), GCS, 0.0))
        assert ack.msg.result == mav.MAV_RESULT_FAILED and ack.to == GCS
    assert not h.ap.armed
    assert h.rejects.counts["other_target"] == 3
    (ack,) = acks(h.handle(cmd(520, 1, target=(0, 0)), GCS, 0.0))  # capabilities: system 0 is fine
    assert ack.msg.result == mav.MAV_RESULT_ACCEPTED
    (ack,) = acks(h.handle(cmd(400, 1, target=(1, 0)), GCS, 0.0))  # component 0: for us
    assert ack.msg.result == mav.MAV_RESULT_ACCEPTED and h.ap.armed


def test_arm_disarm_answers_as_commander(h) -> None:
    out = h.handle(cmd(400, 2), GCS, 0.0)
    assert acks(out) == [] and "Unsupported ARM_DISARM param" in out[0].msg.text  # no ACK at all
    h.ap.landed_state = 2  # in the air
    (ack,) = acks(h.handle(cmd(400, 1, 21196), GCS, 0.0))
    assert ack.msg.result == mav.MAV_RESULT_TEMPORARILY_REJECTED  # the force code does not skip pre-arm checks


def test_messages_claiming_our_own_ids_are_ignored(h) -> None:
    assert h.handle(cmd(400, 1), Source(0, ("127.0.0.1", 1), 1, 1), 0.0) == []
    assert not h.ap.armed


def test_unknown_command_is_unsupported(h) -> None:
    (ack,) = acks(h.handle(cmd(31337), GCS, 0.0))
    assert ack.msg.result == mav.MAV_RESULT_UNSUPPORTED


def test_takeoff_nan_uses_mis_takeoff_alt_and_p7_is_amsl(h) -> None:
    h.handle(cmd(400, 1), GCS, 0.0)
    (ack,) = acks(h.handle(cmd(22, 0, 0, 0, math.nan, math.nan, math.nan, math.nan), GCS, 0.0))
    assert ack.msg.result == 0 and h.ap.mode == AUTO_TAKEOFF
    assert h.ap.hold_ned_m[2] == pytest.approx(-2.0)
    h.handle(cmd(22, 0, 0, 0, math.nan, math.nan, math.nan, 488.0 + 3.0), GCS, 0.0)  # 3 m above the origin
    assert h.ap.hold_ned_m[2] == pytest.approx(-3.0)


def test_command_int_takeoff_relative_frame(h) -> None:
    h.handle(cmd(400, 1), GCS, 0.0)
    m = mav.MAVLink_command_int_message(1, 1, mav.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT, 22, 0, 0, 0, 0, 0, math.nan,
                                      0, 0, 2.5)
    (ack,) = acks(h.handle(m, GCS, 0.0))
    assert ack.msg.command == 22 and ack.msg.result == 0
    assert h.ap.hold_ned_m[2] == pytest.approx(-2.5)


def test_do_set_mode_and_set_mode_message(h) -> None:
    (ack,) = acks(h.handle(cmd(176, 1, 6, 0), GCS, 0.0))
    assert ack.msg.result == mav.MAV_RESULT_TEMPORARILY_REJECTED  # no setpoint stream yet
    (ack,) = acks(h.handle(cmd(176, 0, 4, 3), GCS, 0.0))
    assert ack.msg.result == mav.MAV_RESULT_ACCEPTED and h.ap.mode == AUTO_LOITER  # no flag: nothing requested
    (ack,) = acks(h.handle(cmd(176, 1, 4, 99), GCS, 0.0))
    assert ack.msg.result == mav.MAV_RESULT_TEMPORARILY_REJECTED  # unsupported auto mode
    (ack,) = acks(h.handle(cmd(176, 1, 5, 0), GCS, 0.0))
    assert ack.msg.result == mav.MAV_RESULT_TEMPORARILY_REJECTED  # ACRO: not flyable here
    out = h.handle(mav.MAVLink_set_mode_message(1, 1, 0x00030000), GCS, 0.0)
    (ack,) = acks(out)
    assert (ack.msg.command, ack.msg.result) == (176, 0)
    assert h.ap.mode == 0x00030000


def test_request_message_sends_it_before_the_ack(h) -> None:
    out = h.handle(cmd(512, 242), GCS, 0.0)
    assert [o.msg.get_type() for o in out] == ["HOME_POSITION", "COMMAND_ACK"]
    assert all(o.to == GCS for o in out)
    out = h.handle(cmd(512, 148), GCS, 0.0)
    assert out[0].msg.get_type() == "AUTOPILOT_VERSION"
    assert out[0].msg.capabilities & mav.MAV_PROTOCOL_CAPABILITY_PARAM_ENCODE_BYTEWISE
    out = h.handle(cmd(520, 1), GCS, 0.0)
    assert [o.msg.get_type() for o in out] == ["AUTOPILOT_VERSION", "COMMAND_ACK"]
    (ack,) = acks(h.handle(cmd(512, 9999), GCS, 0.0))
    assert ack.msg.result == mav.MAV_RESULT_DENIED  # handle_request_message_command: not sent


def count_due(telemetry: Telemetry, msg_type: str, seconds: float = 2.0) -> int:
    n = 0
    for k in range(1, round(seconds * 240) + 1):
        n += sum(m.get_type() == msg_type for m in telemetry.due(k / 240))
    return n


def test_set_message_interval_changes_the_rate(h) -> None:
    (ack,) = acks(h.handle(cmd(511, mav.MAVLINK_MSG_ID_LOCAL_POSITION_NED, 100_000), GCS, 0.0))
    assert ack.msg.result == 0
    assert count_due(h.telemetry, "LOCAL_POSITION_NED") == pytest.approx(20, abs=1)  # 10 Hz
    out = h.handle(cmd(510, mav.MAVLINK_MSG_ID_LOCAL_POSITION_NED), GCS, 0.0)
    assert out[0].msg.get_type() == "MESSAGE_INTERVAL" and out[0].msg.interval_us == 100_000
    h.handle(cmd(511, mav.MAVLINK_MSG_ID_LOCAL_POSITION_NED, -1), GCS, 0.0)
    assert count_due(h.telemetry, "LOCAL_POSITION_NED") == 0
    (ack,) = acks(h.handle(cmd(511, 9999, 1000), GCS, 0.0))
    assert ack.msg.result == mav.MAV_RESULT_FAILED
    (ack,) = acks(h.handle(cmd(511, mav.MAVLINK_MSG_ID_HEARTBEAT, 100_000), GCS, 0.0))
    assert ack.msg.result == mav.MAV_RESULT_FAILED  # HEARTBEAT is constant-rate


def test_param_list_read_and_set(h) -> None:
    out = h.handle(mav.MAVLink_param_request_list_message(1, 1), GCS, 0.0)
    assert len(out) == len(h.params) + 1 and all(o.to == GCS for o in out)
    hash_check, out = out[0], out[1:]
    assert (hash_check.msg.param_id, hash_check.msg.param_index) == ("_HASH_CHECK", 65535)
    assert hash_check.msg.param_type == mav.MAV_PARAM_TYPE_UINT32
    names = {o.msg.param_id: o.msg for o in out}
    assert names["MIS_TAKEOFF_ALT"].param_value == pytest.approx(2.0)
    assert {o.msg.param_index for o in out} == set(range(len(h.params)))
    assert all(o.msg.param_count == len(h.params) for o in out)
    (v,) = h.handle(mav.MAVLink_param_request_read_message(1, 1, b"COM_OF_LOSS_T", -1), GCS, 0.0)
    assert v.msg.param_value == pytest.approx(1.0) and v.msg.param_type == 9
    (v,) = h.handle(mav.MAVLink_param_request_read_message(1, 1, b"", 0), GCS, 0.0)
    assert v.msg.param_index == 0
    (e,) = h.handle(mav.MAVLink_param_request_read_message(1, 1, b"NOPE", -1), GCS, 0.0)
    assert e.msg.get_type() == "PARAM_ERROR" and e.msg.param_id == "NOPE" and e.to == GCS
    assert e.msg.error == mav.MAV_PARAM_ERROR_DOES_NOT_EXIST and e.msg.target_system == 255
    (e,) = h.handle(mav.MAVLink_param_request_read_message(1, 1, b"", 9999), GCS, 0.0)
    assert e.msg.get_type() == "PARAM_ERROR" and e.msg.param_index == 9999
    (e,) = h.handle(mav.MAVLink_param_set_message(1, 1, b"NOPE", 1.0, 9), GCS, 0.0)
    assert e.msg.get_type() == "PARAM_ERROR"
    assert h.handle(mav.MAVLink_param_request_read_message(0, 0, b"COM_OF_LOSS_T", -1), GCS, 0.0) == []
    assert h.handle(mav.MAVLink_param_set_message(1, 1, b"COM_OF_LOSS_T", 1.0, 6), GCS, 0.0) == []  # wrong type
    # an INT32 set byte-wise; the change goes to every link
    (v,) = h.handle(mav.MAVLink_param_set_message(1, 1, b"COM_OBL_RC_ACT", encode_value(4, 6), 6), GCS, 0.0)
    assert v.to is None and decode_value(v.msg.param_value, MAV_PARAM_TYPE_INT32) == 4
    assert h.params["COM_OBL_RC_ACT"] == 4


def test_param_set_stores_out_of_bounds_values_as_px4_but_refuses_nan(h) -> None:
    (v,) = h.handle(mav.MAVLink_param_set_message(1, 1, b"MPC_XY_VEL_MAX", 2.5, 9), GCS, 0.0)
    assert v.msg.param_value == pytest.approx(2.5) and h.params["MPC_XY_VEL_MAX"] == 2.5  # above its max
    out = h.handle(mav.MAVLink_param_set_message(1, 1, b"MPC_XY_VEL_MAX", math.nan, 9), GCS, 0.0)
    kinds = [o.msg.get_type() for o in out]
    assert kinds == ["STATUSTEXT", "PARAM_VALUE"]
    assert out[1].msg.param_value == pytest.approx(2.5)


def test_setpoints_are_validated_and_reported_for_lockstep(h) -> None:
    good = mav.MAVLink_set_position_target_local_ned_message(4321, 1, 1, 1, 0x9C7, 0, 0, 0, 0.5, 0, 0, 0, 0, 0, 0, 0)
    bad = mav.MAVLink_set_position_target_local_ned_message(4322, 1, 1, 1, 0x9C7, 0, 0, 0, math.nan, 0, 0, 0, 0, 0,
                                                          0, 0)
    other = mav.MAVLink_set_position_target_local_ned_message(4323, 2, 1, 1, 0x9C7, 0, 0, 0, 9.0, 0, 0, 0, 0, 0, 0, 0)
    assert h.handle(good, GCS, 0.0) == []
    h.handle(bad, GCS, 0.1)
    h.handle(other, GCS, 0.2)
    assert h.ap.setpoint.velocity_ned_m_s[0] == 0.5  # the NaN one did not replace it
    assert h.rejects.counts["setpoint_non_finite"] == 1
    assert h.stamps == [4321, 4322]  # addressed ones answer lockstep frames; the other system's does not


def test_timesync_is_answered_in_ns(h) -> None:
    (r,) = h.handle(mav.MAVLink_timesync_message(0, 777), GCS, 1.5)
    assert (r.msg.tc1, r.msg.ts1) == (1_500_000_000, 777)
    assert h.handle(mav.MAVLink_timesync_message(5, 777), GCS, 1.5) == []


def test_offboard_after_a_stream_through_the_handler(h) -> None:
    for k in range(25):
        sp = mav.MAVLink_set_position_target_local_ned_message(k, 1, 1, 1, 0x9C7, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0)
        h.handle(sp, GCS, k * 0.05)
    (ack,) = acks(h.handle(cmd(176, 1, 6, 0), GCS, 1.21))
    assert ack.msg.result == 0 and h.ap.mode == OFFBOARD


def test_the_hash_check_changes_with_any_value(h) -> None:
    def hash_value() -> bytes:  # the value's bytes (as a float it may be a NaN)
        (v,) = h.handle(mav.MAVLink_param_request_read_message(1, 1, b"_HASH_CHECK", -1), GCS, 0.0)
        assert v.msg.param_id == "_HASH_CHECK"
        return struct.pack("<f", v.msg.param_value)

    assert hash_value() == hash_value()
    before = hash_value()
    h.handle(mav.MAVLink_param_set_message(1, 1, b"NAV_ACC_RAD", 0.5, 9), GCS, 0.0)
    assert hash_value() != before
