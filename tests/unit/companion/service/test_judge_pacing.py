"""Pure rules: the watchdogs' verdicts, the takeover judge, the 10 Hz schedule, command tries,
parameters decoded bytewise as PX4 sends them."""

from __future__ import annotations

import struct

import numpy as np
import pytest

from companion.core import px4
from companion.service.config import WatchdogConfig
from companion.service.judge import TakeoverJudge, link_lost, staleness
from companion.service.pacing import CommandTries, RateSchedule, Verdict
from companion.service.params import decode_param_value, encode_param_value

WD = WatchdogConfig()


def test_link_lost_needs_silence_or_twice_the_heartbeat_limit() -> None:
    assert link_lost(10.0, 8.0, 9.99, WD) is None
    assert link_lost(10.0, 6.9, 9.99, WD) is None  # two heartbeats lost, the state stream still arrives
    assert "silent" in link_lost(10.0, 6.9, 8.5, WD)
    assert "other messages" in link_lost(10.0, 3.9, 9.99, WD)


@pytest.mark.parametrize(("lidar", "state", "hb", "want"), [
    (0.05, 0.05, 0.5, ("ok", "")), (0.15, 0.05, 0.5, ("zero", "")), (0.05, 0.2, 0.5, ("zero", "")),
    (1.2, 0.05, 0.5, ("hold", "lidar_lost")), (1.2, 1.2, 1.2, ("hold", "link_lost")),
    (0.05, 1.1, 0.5, ("hold", "state_lost"))])
def test_staleness_verdicts(lidar: float, state: float, hb: float, want: tuple[str, str]) -> None:
    v = staleness(lidar, state, hb, WD)
    assert (v.action, v.outcome) == want


def test_takeover_ignores_a_heartbeat_that_can_predate_the_switch() -> None:
    j = TakeoverJudge(offboard_t=10.0)
    assert not j.left_offboard(9.5, px4.AUTO_LOITER)     # before the switch
    assert not j.left_offboard(10.1, px4.AUTO_LOITER)    # 0.1 s after it: may have been sent before
    assert j.left_offboard(10.3, px4.AUTO_LOITER)        # later: someone else switched
    j = TakeoverJudge(offboard_t=10.0)
    assert not j.left_offboard(10.05, px4.OFFBOARD)
    assert j.left_offboard(10.2, px4.AUTO_LOITER)        # after one that showed OFFBOARD: at once


def test_rate_schedule_keeps_10_hz_on_30_hz_frames() -> None:
    s = RateSchedule(0.1)
    rng = np.random.default_rng(0)
    frames = np.cumsum(rng.normal(1 / 30, 0.003, 3000))
    sent = [t for t in frames if s.due(t)]
    rate = (len(sent) - 1) / (sent[-1] - sent[0])
    assert rate == pytest.approx(10.0, abs=0.05)  # "now + period" gave 8.3 Hz on 30 Hz frames
    s = RateSchedule(0.1)
    assert s.due(0.0) and not s.due(0.05) and s.due(0.1)
    assert s.due(5.0) and not s.due(5.05)  # after a stall: no burst of catch-up sends


def test_command_tries_accept_on_effect_and_pace_refusals() -> None:
    c = CommandTries("arm", pace_s=1.0, max_tries=3, max_refusals=1)
    assert c.step(0.0, None, False) == Verdict.SEND
    assert c.step(0.5, (1, 0.1), False) == Verdict.WAITING  # refused once: wait the pace
    assert c.step(1.0, (1, 0.1), False) == Verdict.SEND
    assert c.step(1.2, (1, 1.1), False) == Verdict.REFUSED
    c = CommandTries("takeoff", pace_s=1.0, max_tries=3)
    c.step(0.0, None, False)
    assert c.step(0.4, (0, -1.0), False) == Verdict.WAITING  # an ack from before the command
    assert c.step(0.6, None, True) == Verdict.ACCEPTED       # the effect seen: accepted, ack lost
    c = CommandTries("x", pace_s=1.0, max_tries=2)
    c.step(0.0, None, False)
    assert c.step(0.9, (5, 0.9), False) == Verdict.WAITING   # IN_PROGRESS extends the wait
    assert c.step(1.5, None, False) == Verdict.WAITING
    assert c.step(1.95, None, False) == Verdict.SEND
    assert c.step(2.95, None, False) == Verdict.NO_ANSWER


def test_int32_parameters_decode_bytewise_as_px4_sends_them() -> None:
    wire = struct.unpack("<f", struct.pack("<i", 5))[0]   # PX4's COM_OBL_RC_ACT = 5 (Hold)
    assert float(wire) < 1e-40                               # what float(param_value) used to read
    assert decode_param_value(wire, 6) == 5
    assert decode_param_value(encode_param_value(-3, 6), 6) == -3
    assert decode_param_value(encode_param_value(1310988, 6), 6) == 1310988
    assert decode_param_value(0.7, 9) == pytest.approx(0.7)
