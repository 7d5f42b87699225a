"""The setup sequencer on scripted observations: PX4's 1 Hz heartbeats, acks lost or late."""

from __future__ import annotations

import itertools
import math

from companion.core import px4
from companion.service.config import MissionConfig
from companion.service.setup import (
    MAV_CMD_COMPONENT_ARM_DISARM,
    MAV_CMD_DO_SET_MODE,
    MAV_CMD_NAV_TAKEOFF,
    Finish,
    Observation,
    Phase,
    ReadParam,
    SendCommand,
    SetupSequencer,
    StartOffboard,
)

IN_AIR, TAKEOFF_STATE = 2, 3


def _seq(**kw) -> SetupSequencer:
    return SetupSequencer(MissionConfig(takeoff=True, **kw), pace_s=1.0, max_tries=3)


def _sends(actions, command: int | None = None) -> list[SendCommand]:
    return [a for a in actions if isinstance(a, SendCommand) and (command is None or a.command == command)]


def _obs(t: float, **kw) -> Observation:
    base = {"heartbeat_time": 0.0, "custom_mode": px4.AUTO_LOITER, "position_time": t, "takeoff_alt_param_m": 2.0}
    return Observation(now=t, **{**base, **kw})


def test_arm_is_sent_at_a_pace_not_every_tick_and_gives_up_after_its_tries() -> None:
    seq = _seq()
    sent = []
    t = 0.0
    while t < 5.0:  # 30 Hz ticks, no ack, only the pre-command heartbeat (disarmed)
        acts = seq.step(_obs(t))
        sent += [(t, a) for a in _sends(acts, MAV_CMD_COMPONENT_ARM_DISARM)]
        fin = [a for a in acts if isinstance(a, Finish)]
        if fin:
            break
        t += 1 / 30
    assert len(sent) == 3 and [a.confirmation for _t, a in sent] == [0, 1, 2]
    assert all(b[0] - a[0] >= 1.0 - 1e-9 for a, b in itertools.pairwise(sent))
    assert fin and fin[0].outcome == "rejected" and "no answer to arm after 3 tries" in fin[0].reason


def test_arm_accepted_by_ack_then_takeoff_once() -> None:
    seq = _seq()
    assert _sends(seq.step(_obs(0.0)), MAV_CMD_COMPONENT_ARM_DISARM)
    acks = {MAV_CMD_COMPONENT_ARM_DISARM: (0, 0.05)}
    acts = seq.step(_obs(0.06, acks=acks))  # the ack: armed (PX4 acks ARM after arming)
    assert seq.phase == Phase.TAKEOFF and not _sends(acts)
    acts = seq.step(_obs(0.1, acks=acks))
    assert len(_sends(acts, MAV_CMD_NAV_TAKEOFF)) == 1
    for i in range(20):  # no ack yet: nothing re-sent within the pace
        assert not _sends(seq.step(_obs(0.1 + i * 0.03, acks=acks)))


def test_armed_heartbeat_from_before_the_command_is_not_taken_as_the_answer() -> None:
    seq = _seq()
    seq.step(_obs(1.0, heartbeat_time=0.9, armed=True))  # armed bit, but received before we asked
    assert seq.phase == Phase.ARM
    seq.step(_obs(1.5, heartbeat_time=1.4, armed=True))  # one received after: armed (the ack was lost)
    assert seq.phase == Phase.TAKEOFF


def _to_climb(seq: SetupSequencer) -> float:
    seq.step(_obs(0.0))
    seq.step(_obs(0.1, acks={MAV_CMD_COMPONENT_ARM_DISARM: (0, 0.05)}))
    seq.step(_obs(0.2))
    seq.step(_obs(0.3, acks={MAV_CMD_NAV_TAKEOFF: (0, 0.25)}))
    assert seq.phase == Phase.CLIMB
    return 0.3


def test_the_stale_pre_takeoff_heartbeat_never_completes_the_takeoff() -> None:
    """The bug PX4 timing showed: the last heartbeat before the takeoff says AUTO.LOITER."""
    seq = _seq()
    t = _to_climb(seq)
    # climbing at 0.5 m/s; heartbeats at 1 Hz: the first after the command shows AUTO.LOITER
    # (sent before the takeoff was processed), the next ones AUTO.TAKEOFF
    actions = []
    while t < 3.5:
        t += 1 / 30
        hb = math.floor(t)
        mode = px4.AUTO_LOITER if hb < 1 else px4.AUTO_TAKEOFF
        actions += seq.step(_obs(t, heartbeat_time=hb + 0.001, custom_mode=mode, altitude_m=0.5 * (t - 0.3),
                                 landed_state=TAKEOFF_STATE, landed_state_time=t))
    assert seq.phase == Phase.CLIMB and not _sends(actions, MAV_CMD_DO_SET_MODE)


def test_takeoff_completes_at_altitude_on_a_later_report_then_offboard_after_prestream() -> None:
    seq = _seq(prestream_s=1.2)
    t = _to_climb(seq)
    alt = 0.0
    done_t = None
    while seq.phase == Phase.CLIMB and t < 10:
        t += 1 / 30
        alt = min(2.0, alt + 0.5 / 30)
        at_top = alt >= 1.95
        seq.step(_obs(t, heartbeat_time=math.floor(t) + 0.001, custom_mode=px4.AUTO_TAKEOFF, altitude_m=alt,
                      landed_state=IN_AIR if at_top else TAKEOFF_STATE, landed_state_time=t))
        done_t = t
    assert seq.phase == Phase.PRESTREAM and alt >= 1.95  # on EXTENDED_SYS_STATE IN_AIR, at altitude
    sends = []
    while t < done_t + 1.5:
        t += 1 / 30
        acts = seq.step(_obs(t, heartbeat_time=math.floor(t) + 0.001, custom_mode=px4.AUTO_LOITER, altitude_m=alt))
        sends += [(t, s) for s in _sends(acts, MAV_CMD_DO_SET_MODE)]
    assert len(sends) == 1 and sends[0][0] - done_t >= 1.2
    assert seq.offboard_request_alt_m >= 0.9 * 2.0
    acts = seq.step(_obs(t + 0.05, acks={MAV_CMD_DO_SET_MODE: (0, t + 0.04)}, altitude_m=alt))
    assert any(isinstance(a, StartOffboard) for a in acts) and seq.phase == Phase.OFFBOARD


def test_loiter_below_the_altitude_is_not_done() -> None:
    """PX4 may switch to AUTO.LOITER within its altitude acceptance radius, below the target."""
    seq = _seq()
    t = _to_climb(seq)
    for _i in range(90):
        t += 1 / 30
        seq.step(_obs(t, heartbeat_time=t, custom_mode=px4.AUTO_LOITER, altitude_m=1.5, landed_state=IN_AIR,
                      landed_state_time=t))
    assert seq.phase == Phase.CLIMB


def test_a_mode_change_by_someone_else_during_the_climb_is_a_yield() -> None:
    seq = _seq()
    t = _to_climb(seq)
    seq.step(_obs(t + 0.8, heartbeat_time=t + 0.7, custom_mode=px4.AUTO_TAKEOFF, altitude_m=0.4))
    acts = seq.step(_obs(t + 1.8, heartbeat_time=t + 1.7, custom_mode=px4.POSCTL, altitude_m=0.8))
    assert [a.outcome for a in acts if isinstance(a, Finish)] == ["yielded"]


def test_mis_takeoff_alt_is_read_at_a_pace_and_its_absence_is_a_clear_refusal() -> None:
    seq = _seq()
    reads = []
    t = _to_climb(seq)
    fin = []
    t = 0.0
    seq2 = _seq()
    while t < 12 and not fin:
        acts = seq2.step(_obs(t, takeoff_alt_param_m=None, acks={MAV_CMD_COMPONENT_ARM_DISARM: (0, 0.01),
                                                                  MAV_CMD_NAV_TAKEOFF: (0, 0.3)}))
        reads += [t for a in acts if isinstance(a, ReadParam)]
        fin = [a for a in acts if isinstance(a, Finish)]
        t += 1 / 30
    assert len(reads) == 5 and all(b - a >= 1.0 - 1e-9 for a, b in itertools.pairwise(reads))
    assert fin[0].outcome == "rejected" and "--takeoff-alt" in fin[0].reason
    assert seq.phase == Phase.CLIMB


def test_takeoff_alt_is_sent_amsl_and_the_higher_of_it_and_mis_takeoff_alt_is_the_target() -> None:
    seq = _seq(takeoff_altitude_m=1.5)
    seq.step(_obs(0.0))
    seq.step(_obs(0.1, acks={MAV_CMD_COMPONENT_ARM_DISARM: (0, 0.05)}))
    (cmd,) = _sends(seq.step(_obs(0.2, home_amsl_m=488.0)), MAV_CMD_NAV_TAKEOFF)
    assert cmd.params[6] == 489.5  # PX4's param 7 is AMSL
    seq.step(_obs(0.3, acks={MAV_CMD_NAV_TAKEOFF: (0, 0.25)}))
    seq.step(_obs(0.4, takeoff_alt_param_m=2.0))
    assert seq.target_alt_m == 2.0


def test_offboard_refused_is_retried_at_the_pace_then_reported() -> None:
    seq = SetupSequencer(MissionConfig(takeoff=False), pace_s=1.0, max_tries=3)
    t = 0.0
    seq.step(_obs(t, armed=True, custom_mode=px4.AUTO_LOITER))
    assert seq.phase == Phase.PRESTREAM
    sends, fin = [], []
    while t < 30 and not fin:
        t += 1 / 30
        last = sends[-1][0] if sends else -1.0
        acks = {MAV_CMD_DO_SET_MODE: (1, last + 0.01)} if sends and t > last + 0.01 else {}
        acts = seq.step(_obs(t, armed=True, acks=acks))
        sends += [(t, s) for s in _sends(acts)]
        fin = [a for a in acts if isinstance(a, Finish)]
    assert len(sends) == 11 and all(b[0] - a[0] >= 1.0 - 1e-9 for a, b in itertools.pairwise(sends))
    assert fin[0].outcome == "rejected" and "OFFBOARD refused (MAV_RESULT 1" in fin[0].reason


def test_takeoff_alt_waits_a_bounded_time_for_the_home_position() -> None:
    from companion.service.setup import HOME_WAIT_S

    seq = _seq(takeoff_altitude_m=3.0)
    seq.step(_obs(0.0))
    seq.step(_obs(0.1, acks={MAV_CMD_COMPONENT_ARM_DISARM: (0, 0.05)}))
    assert _sends(seq.step(_obs(0.2)), MAV_CMD_NAV_TAKEOFF) == []  # param 7 is AMSL: wait for home
    assert _sends(seq.step(_obs(0.1 + HOME_WAIT_S - 0.05)), MAV_CMD_NAV_TAKEOFF) == []
    (cmd,) = _sends(seq.step(_obs(0.2 + HOME_WAIT_S)), MAV_CMD_NAV_TAKEOFF)
    assert math.isnan(cmd.params[6])  # no home: the autopilot's MIS_TAKEOFF_ALT, so that is the target
    seq.step(_obs(0.3 + HOME_WAIT_S, acks={MAV_CMD_NAV_TAKEOFF: (0, 0.25 + HOME_WAIT_S)}))
    seq.step(_obs(0.4 + HOME_WAIT_S, takeoff_alt_param_m=2.0))
    assert seq.target_alt_m == 2.0


def test_takeoff_alt_is_sent_once_the_home_position_arrives() -> None:
    seq = _seq(takeoff_altitude_m=3.0)
    seq.step(_obs(0.0))
    seq.step(_obs(0.1, acks={MAV_CMD_COMPONENT_ARM_DISARM: (0, 0.05)}))
    assert _sends(seq.step(_obs(0.2)), MAV_CMD_NAV_TAKEOFF) == []
    (cmd,) = _sends(seq.step(_obs(1.5, home_amsl_m=488.0)), MAV_CMD_NAV_TAKEOFF)
    assert cmd.params[6] == 491.0


def _to_prestream(seq: SetupSequencer) -> float:
    """Arm, take off and climb to 2 m; the time the prestream began."""
    t = _to_climb(seq)
    while seq.phase == Phase.CLIMB and t < 10:
        t += 1 / 30
        seq.step(_obs(t, heartbeat_time=math.floor(t) + 0.001, custom_mode=px4.AUTO_TAKEOFF, altitude_m=2.0,
                      landed_state=IN_AIR, landed_state_time=t))
    assert seq.phase == Phase.PRESTREAM
    return t


def test_the_prestream_is_timed_by_the_frames_it_answers_not_the_wall_clock() -> None:
    """A lockstep simulation running 4 times faster or 4 times slower than real time: OFFBOARD
    is asked for on the same frame, once the frames' capture times cover 1.2 s."""
    asked_on = []
    for wall_per_frame in (1 / 120, 4 / 30):
        seq = _seq(prestream_s=1.2)
        t = _to_prestream(seq)
        t_in = t
        frames = 0
        while frames < 60:
            t += wall_per_frame
            frames += 1
            stamp_us = 100_000_000 + frames * 1_000_000 // 30  # the sensor's clock, unrelated to ours
            acts = seq.step(_obs(t, custom_mode=px4.AUTO_LOITER, altitude_m=2.0, stream_s=stamp_us / 1e6))
            if _sends(acts, MAV_CMD_DO_SET_MODE):
                break
        asked_on.append(frames)
        assert (frames - 1) / 30 >= 1.2 - 1e-4 and (frames - 2) / 30 < 1.2, frames  # 1.2 s after the first frame
        assert abs((t - t_in) - frames * wall_per_frame) < 1e-6  # 0.3 s and 4.9 s of wall clock
    assert asked_on[0] == asked_on[1]


def test_a_prestream_whose_frames_stop_asks_for_offboard_after_its_stall_allowance() -> None:
    from companion.service.setup import PRESTREAM_STALL_S

    seq = _seq(prestream_s=1.2)
    t0 = t = _to_prestream(seq)
    asked = None
    while t < t0 + 10 and asked is None:
        t += 1 / 30
        acts = seq.step(_obs(t, custom_mode=px4.AUTO_LOITER, altitude_m=2.0, stream_s=50.0))  # one frame, no more
        asked = t if _sends(acts, MAV_CMD_DO_SET_MODE) else None
    assert asked is not None and 1.2 + PRESTREAM_STALL_S <= asked - t0 < 1.2 + PRESTREAM_STALL_S + 0.1


def _prestream_until_offboard(seq: SetupSequencer, **kw) -> tuple[list, list[Finish], list[ReadParam]]:
    """From the prestream, frames 1/30 s apart for up to 10 s: the OFFBOARD requests, the
    finish (if any) and the parameter reads, each observation with ``kw``."""
    t0 = t = _to_prestream(seq)
    asked, fin, reads = [], [], []
    while t < t0 + 10 and not asked and not fin:
        t += 1 / 30
        acts = seq.step(_obs(t, custom_mode=px4.AUTO_LOITER, altitude_m=2.0, stream_s=t - t0, **kw))
        asked += _sends(acts, MAV_CMD_DO_SET_MODE)
        fin += [a for a in acts if isinstance(a, Finish)]
        reads += [a for a in acts if isinstance(a, ReadParam)]
    return asked, fin, reads


def test_a_mission_reads_nav_acc_rad_before_offboard_and_waits_for_it() -> None:
    seq = _seq(goal_source="mission")
    reads = [a for a in seq.step(_obs(0.0, mission_checked=False)) if isinstance(a, ReadParam)]
    assert reads == [ReadParam("NAV_ACC_RAD")]  # from the first step, while the mission downloads
    asked, fin, reads = _prestream_until_offboard(seq)  # never answered
    assert not asked and fin and fin[0].outcome == "rejected"
    assert "NAV_ACC_RAD not answered after 5 reads" in fin[0].reason and "mission.acceptance_radius_m" in fin[0].reason
    asked, fin, _ = _prestream_until_offboard(_seq(goal_source="mission"), acceptance_param_m=10.0)
    assert asked and not fin  # PX4's default, known: OFFBOARD after the prestream
    for bad in (0.0, -1.0, math.nan, math.inf):
        asked, fin, _ = _prestream_until_offboard(_seq(goal_source="mission"), acceptance_param_m=bad)
        assert not asked and fin[0].outcome == "rejected" and "NAV_ACC_RAD from the autopilot is" in fin[0].reason


def test_nav_acc_rad_is_not_read_for_a_fixed_goal_or_a_configured_radius() -> None:
    for kw in ({}, {"goal_source": "mission", "acceptance_radius_m": 1.5}):
        asked, fin, reads = _prestream_until_offboard(_seq(**kw))
        assert asked and not fin and not [r for r in reads if r.name == "NAV_ACC_RAD"], kw
