"""COMMAND_ACK results as PX4 gives them for the commands clients send
(src/modules/mavlink/mavlink_receiver.cpp, src/modules/commander/Commander.cpp,
src/modules/navigator/navigator_main.cpp). Every test leaves the vehicle landed and disarmed."""

from __future__ import annotations

from pymavlink.dialects.v20 import common as mav

OFFBOARD = (1, 6, 0)  # DO_SET_MODE params: custom-mode flag, main mode, sub mode


def test_a_command_for_another_system_fails(vehicle) -> None:
    ack, _ = vehicle.client.command(mav.MAV_CMD_COMPONENT_ARM_DISARM, 1, target=(7, 1))
    assert ack is not None and ack.result == mav.MAV_RESULT_FAILED


def test_a_broadcast_command_fails_except_capabilities(vehicle) -> None:
    ack, _ = vehicle.client.command(mav.MAV_CMD_COMPONENT_ARM_DISARM, 1, target=(0, 0))
    assert ack is not None and ack.result == mav.MAV_RESULT_FAILED
    ack, _ = vehicle.client.command(mav.MAV_CMD_REQUEST_AUTOPILOT_CAPABILITIES, 1, target=(0, 0))
    assert ack is not None and ack.result == mav.MAV_RESULT_ACCEPTED


def test_an_unknown_command_is_unsupported(vehicle) -> None:
    ack, _ = vehicle.client.command(31010)
    assert ack is not None and ack.result == mav.MAV_RESULT_UNSUPPORTED


def test_arm_disarm_with_a_bad_param_gets_no_ack(vehicle) -> None:
    ack, _ = vehicle.client.command(mav.MAV_CMD_COMPONENT_ARM_DISARM, 3, timeout_s=1.0)
    assert ack is None


def test_offboard_without_a_setpoint_stream_is_temporarily_rejected(vehicle) -> None:
    ack, _ = vehicle.client.command(mav.MAV_CMD_DO_SET_MODE, *OFFBOARD)
    assert ack is not None and ack.result == mav.MAV_RESULT_TEMPORARILY_REJECTED


def test_an_unsupported_auto_sub_mode_is_temporarily_rejected(vehicle) -> None:
    ack, _ = vehicle.client.command(mav.MAV_CMD_DO_SET_MODE, 1, 4, 99)
    assert ack is not None and ack.result == mav.MAV_RESULT_TEMPORARILY_REJECTED


def test_request_message_for_a_message_that_is_not_sent_is_denied(vehicle) -> None:
    ack, _ = vehicle.client.command(mav.MAV_CMD_REQUEST_MESSAGE, 60000)
    assert ack is not None and ack.result == mav.MAV_RESULT_DENIED


def test_request_message_sends_it(vehicle) -> None:
    c = vehicle.client
    c.inbox.clear()
    ack, _ = c.command(mav.MAV_CMD_REQUEST_MESSAGE, mav.MAVLINK_MSG_ID_AUTOPILOT_VERSION)
    assert ack is not None and ack.result == mav.MAV_RESULT_ACCEPTED
    c.pump(0.3)
    v = c.seen("AUTOPILOT_VERSION")
    assert v is not None and v.capabilities & mav.MAV_PROTOCOL_CAPABILITY_PARAM_ENCODE_BYTEWISE


def test_set_message_interval_for_an_unknown_message_fails(vehicle) -> None:
    ack, _ = vehicle.client.command(mav.MAV_CMD_SET_MESSAGE_INTERVAL, 60000, 100_000)
    assert ack is not None and ack.result == mav.MAV_RESULT_FAILED


def test_do_change_speed_is_accepted(vehicle) -> None:
    ack, _ = vehicle.client.command(mav.MAV_CMD_DO_CHANGE_SPEED, 1, 0.5, -1)
    assert ack is not None and ack.result == mav.MAV_RESULT_ACCEPTED
    ack, _ = vehicle.client.command(mav.MAV_CMD_DO_CHANGE_SPEED, 1, -1, -1)  # back to the default
    assert ack is not None and ack.result == mav.MAV_RESULT_ACCEPTED


def test_mission_start_without_a_mission_is_denied(vehicle) -> None:
    c = vehicle.client
    c.send(c.conn.mav.mission_clear_all_send, 1, 1, mav.MAV_MISSION_TYPE_MISSION)
    assert c.recv("MISSION_ACK", 2.0) is not None
    ack, _ = c.command(mav.MAV_CMD_MISSION_START, 0, 0)
    assert ack is not None and ack.result == mav.MAV_RESULT_DENIED


def test_disarm_when_disarmed_is_accepted(vehicle) -> None:
    ack, _ = vehicle.client.command(mav.MAV_CMD_COMPONENT_ARM_DISARM, 0)
    assert ack is not None and ack.result == mav.MAV_RESULT_ACCEPTED


def test_set_mission_current_out_of_range_fails(vehicle) -> None:
    c = vehicle.client
    c.send(c.conn.mav.mission_clear_all_send, 1, 1, mav.MAV_MISSION_TYPE_MISSION)
    assert c.recv("MISSION_ACK", 2.0) is not None
    ack, _ = c.command(mav.MAV_CMD_DO_SET_MISSION_CURRENT, 5)
    assert ack is not None and ack.result == mav.MAV_RESULT_FAILED


def test_land_start_without_a_landing_in_the_mission_is_accepted(vehicle) -> None:
    ack, _ = vehicle.client.command(mav.MAV_CMD_DO_LAND_START)
    assert ack is not None and ack.result == mav.MAV_RESULT_ACCEPTED


def test_arming_and_disarming_say_why(vehicle) -> None:
    c = vehicle.client
    c.statustexts.clear()
    ack, _ = c.command(mav.MAV_CMD_COMPONENT_ARM_DISARM, 1)
    assert ack is not None and ack.result == mav.MAV_RESULT_ACCEPTED
    ack, _ = c.command(mav.MAV_CMD_COMPONENT_ARM_DISARM, 0)
    assert ack is not None and ack.result == mav.MAV_RESULT_ACCEPTED
    c.pump(0.5)
    assert "Armed by external command" in c.statustexts and "Disarmed by external command" in c.statustexts
