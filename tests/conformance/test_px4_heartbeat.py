"""HEARTBEAT is a constant-rate 1 Hz stream (PX4-Autopilot src/modules/mavlink/streams/HEARTBEAT.hpp:
const_rate() is true): no extra heartbeat on arming or a mode change, and SET_MESSAGE_INTERVAL
cannot change it (mavlink_receiver.cpp set_message_interval: FAILED for HEARTBEAT)."""

from __future__ import annotations

import itertools
import time

from pymavlink.dialects.v20 import common as mav


def _heartbeat_times(client, seconds: float) -> list[float]:
    times = []
    deadline = time.monotonic() + seconds
    while (left := deadline - time.monotonic()) > 0:
        m = client.recv("HEARTBEAT", left, lambda m: m.get_srcSystem() == 1 and m.get_srcComponent() == 1)
        if m is not None:
            times.append(time.monotonic())
    return times


def test_heartbeat_is_1hz_and_arming_sends_no_extra_one(vehicle) -> None:
    c = vehicle.client
    c.wait_heartbeat(3.0)
    ack, _ = c.command(mav.MAV_CMD_COMPONENT_ARM_DISARM, 1)
    assert ack is not None and ack.result == mav.MAV_RESULT_ACCEPTED, ack
    times = _heartbeat_times(c, 2.6)
    ack, _ = c.command(mav.MAV_CMD_COMPONENT_ARM_DISARM, 0)
    assert ack is not None and ack.result == mav.MAV_RESULT_ACCEPTED, ack
    times += _heartbeat_times(c, 2.6)
    gaps = [b - a for a, b in itertools.pairwise(times)]
    assert 4 <= len(times) <= 6, times  # 5.2 s at 1 Hz
    assert min(gaps) > 0.5, gaps  # an extra heartbeat would leave a short gap


def test_set_message_interval_on_heartbeat_fails(vehicle) -> None:
    ack, _ = vehicle.client.command(mav.MAV_CMD_SET_MESSAGE_INTERVAL, mav.MAVLINK_MSG_ID_HEARTBEAT, 100_000)
    assert ack is not None and ack.result == mav.MAV_RESULT_FAILED
