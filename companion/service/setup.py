"""The setup phases before offboard, as a sequencer: observations in, the next actions out.

    [wait_disarmed →] [arm → takeoff → climb] | wait_airborne → prestream → offboard

No I/O and no clock of its own: :meth:`SetupSequencer.step` takes an :class:`Observation`
(what the link knows, each fact with the time it was received) and returns actions for the
control loop to carry out (:class:`SendCommand`, :class:`ReadParam`, :class:`StartOffboard`,
:class:`Finish`). The rules are PX4's (PX4-Autopilot ``src/modules/commander/Commander.cpp``,
``handle_command``):

* ARM is ACKed ACCEPTED only once armed (``arm()`` ran; TEMPORARILY_REJECTED when denied), so
  the ACK, or a HEARTBEAT received after the command with the armed bit, means armed.
* NAV_TAKEOFF is ACKed when the mode changes to AUTO.TAKEOFF; the takeoff completes later.
  It has completed when the vehicle reports it at altitude: LOCAL_POSITION_NED at or above
  :data:`TAKEOFF_DONE_FRACTION` of the takeoff altitude, and after that a HEARTBEAT showing
  AUTO.LOITER or an EXTENDED_SYS_STATE showing IN_AIR (``streams/EXTENDED_SYS_STATE.hpp``
  reports TAKEOFF while the takeoff setpoint is current). A heartbeat from before the climb
  never counts: PX4 sends them at 1 Hz, and the last one before the takeoff shows the
  pre-takeoff mode.
* DO_SET_MODE is ACKed ACCEPTED when the transition happened, TEMPORARILY_REJECTED when denied
  (OFFBOARD without a setpoint stream).
* OFFBOARD is asked for after ``mission.prestream_s`` of setpoints, one per LiDAR frame, timed by
  the frames' capture times (the stream's own clock, which the autopilot's matches: the wall
  clock on a vehicle, simulation time in a lockstep simulation), by the wall clock until a frame
  has come, and at most :data:`PRESTREAM_STALL_S` late by it.

With ``--goal mission`` the first ARM waits for the first mission download (at most
``mission.wait_mission_s``), and a mission the companion refuses (an item not finite or outside
the geofence) ends the flight in any phase before OFFBOARD with outcome ``refused`` (exit 2),
so a vehicle on the ground never arms for it. Its waypoints are reached within the autopilot's
NAV_ACC_RAD, as PX4's own missions are (``mission_block.cpp``, ``is_mission_item_reached``;
an item's own radius, param 2, where it has one), unless ``mission.acceptance_radius_m`` is
set: the parameter is read from the start of the setup, and OFFBOARD is not asked for until it
is known (a vehicle that never answers it ends the flight, ``rejected``).

Every command is re-sent at ``pace_s`` (the link's ``command_timeout_s``), ``max_tries`` times
without an answer, never every tick (:class:`~companion.service.pacing.CommandTries`).
"""

from __future__ import annotations

import logging
import math
from collections.abc import Mapping
from dataclasses import dataclass, field
from enum import StrEnum

from companion.core import px4
from companion.service.config import MissionConfig
from companion.service.pacing import CommandTries, Verdict

log = logging.getLogger(__name__)

MAV_CMD_NAV_TAKEOFF = 22
MAV_CMD_DO_SET_MODE = 176
MAV_CMD_COMPONENT_ARM_DISARM = 400
MAV_MODE_FLAG_CUSTOM_MODE_ENABLED = 1
MAV_LANDED_STATE_IN_AIR = 2
MAV_LANDED_STATE_TAKEOFF = 3

#: the takeoff has completed at this fraction of its altitude (and PX4 says so after it)
TAKEOFF_DONE_FRACTION = 0.9
#: a parameter (MIS_TAKEOFF_ALT, NAV_ACC_RAD) read this many times (pace_s apart) before the
#: setup gives up on it
PARAM_TRIES = 5
#: with --takeoff-alt, how long the takeoff waits for HOME_POSITION (NAV_TAKEOFF's param 7 is
#: AMSL): uav-sim sends it every 2 s, as PX4's stream sets do (0.5 Hz, mavlink_main.cpp
#: configure_streams_to_default); after that the autopilot's MIS_TAKEOFF_ALT applies
HOME_WAIT_S = 3.0
ARM_REFUSALS = 15      # pre-arm checks may take a while to pass: ~15 s at a 1 s pace
OFFBOARD_REFUSALS = 10  # the setpoint stream may not be seen yet
CLIMB_LIMIT_S = 60.0
#: the prestream asks for OFFBOARD anyway this long (wall clock) after its prestream_s when the
#: frames' clock has not covered prestream_s (a stalled sensor: the autopilot judges the stream)
PRESTREAM_STALL_S = 5.0


class Phase(StrEnum):
    CONNECT = "connect"
    WAIT_DISARMED = "wait_disarmed"
    ARM = "arm"
    TAKEOFF = "takeoff"
    CLIMB = "climb"
    WAIT_AIRBORNE = "wait_airborne"
    PRESTREAM = "prestream"
    OFFBOARD = "offboard"
    DONE = "done"


@dataclass(frozen=True)
class Observation:
    """What the companion knows, each item with the ``time.monotonic()`` it was received."""

    now: float
    heartbeat_time: float = -math.inf
    custom_mode: int = 0
    armed: bool = False
    landed_state: int = 0
    landed_state_time: float = -math.inf
    altitude_m: float = 0.0  # -z of LOCAL_POSITION_NED
    position_time: float = -math.inf
    #: the latest COMMAND_ACK per command: (MAV_RESULT, received)
    acks: Mapping[int, tuple[int, float]] = field(default_factory=dict)
    #: MIS_TAKEOFF_ALT as read from the autopilot, None until answered
    takeoff_alt_param_m: float | None = None
    #: NAV_ACC_RAD as read from the autopilot, None until answered
    acceptance_param_m: float | None = None
    #: HOME_POSITION altitude AMSL, None until received
    home_amsl_m: float | None = None
    #: --goal mission: None when waypoints are there (or no mission is flown), else why not
    mission_wait: str | None = None
    #: --goal mission: why the autopilot's mission is refused (None: it is not)
    mission_refused: str | None = None
    #: --goal mission: a download has completed or failed (True when no mission is flown)
    mission_checked: bool = True
    #: the capture time (s) of the latest LiDAR frame answered, so of the setpoint stream (one
    #: setpoint per frame) on its own clock; None before the first frame
    stream_s: float | None = None


@dataclass(frozen=True)
class SendCommand:
    command: int
    params: tuple[float, ...]
    what: str
    confirmation: int = 0


@dataclass(frozen=True)
class ReadParam:
    name: str


@dataclass(frozen=True)
class StartOffboard:
    pass


@dataclass(frozen=True)
class Finish:
    outcome: str
    reason: str


Action = SendCommand | ReadParam | StartOffboard | Finish


def set_mode_params(mode: int) -> tuple[float, float, float]:
    main, sub = px4.split_custom_mode(mode)
    return float(MAV_MODE_FLAG_CUSTOM_MODE_ENABLED), float(main), float(sub)


class SetupSequencer:
    """Drives one flight from connection to OFFBOARD (see the module docstring)."""

    def __init__(self, mission: MissionConfig, pace_s: float = 1.0, max_tries: int = 3,
                 after_flight: bool = False) -> None:
        self.m = mission
        self.pace_s, self.max_tries = pace_s, max_tries
        self.phase = Phase.CONNECT
        self.phase_t = -math.inf
        self._first_phase = Phase.WAIT_DISARMED if after_flight else (
            Phase.ARM if mission.takeoff else Phase.WAIT_AIRBORNE)
        self._cmd: CommandTries | None = None
        self._reads: dict[str, list[float]] = {}  # parameter -> [reads sent, when the last was]
        self.ground_alt_m = 0.0
        self.target_alt_m: float | None = None
        self._requested_alt_m: float | None = None  # --takeoff-alt as sent (None: not sent)
        self._reached_t: float | None = None
        self._takeoff_hb_t: float | None = None  # a heartbeat after the command showed AUTO.TAKEOFF
        self._stream_t0: float | None = None  # the phase's first frame's capture time (s)
        #: altitude above the takeoff point when OFFBOARD was first asked for (None: not yet)
        self.offboard_request_alt_m: float | None = None
        #: the mission's acceptance radius (m): mission.acceptance_radius_m, or NAV_ACC_RAD once read
        #: and checked before OFFBOARD is asked for (None until then)
        self.acceptance_m: float | None = mission.acceptance_radius_m
        #: what each phase does on a step (CONNECT, OFFBOARD and DONE: nothing)
        self._steps = {Phase.WAIT_DISARMED: self._step_wait_disarmed, Phase.ARM: self._step_arm,
                       Phase.TAKEOFF: self._step_takeoff, Phase.CLIMB: self._step_climb,
                       Phase.WAIT_AIRBORNE: self._step_wait_airborne, Phase.PRESTREAM: self._step_prestream}

    # -- bookkeeping ------------------------------------------------------------------
    def _enter(self, phase: Phase, now: float) -> None:
        log.info("event=phase from=%s to=%s", self.phase.value, phase.value)
        self.phase, self.phase_t, self._cmd = phase, now, None
        self._stream_t0 = None

    def _command(self, o: Observation, command: int, params: tuple[float, ...], what: str, effect: bool,
                 refusals: int) -> tuple[Verdict, list[Action]]:
        if self._cmd is None:
            self._cmd = CommandTries(what, self.pace_s, self.max_tries, refusals)
        c = self._cmd
        v = c.step(o.now, o.acks.get(command), effect)
        if v == Verdict.SEND:
            if c.tries > 1:
                log.info("event=command_resend what=%r try=%d", what, c.tries)
            return v, [SendCommand(command, params, what, c.confirmation)]
        return v, []

    def _after_first_send(self, t: float) -> bool:
        return self._cmd is not None and self._cmd.first_sent is not None and t > self._cmd.first_sent

    def _refused(self, what: str, v: Verdict) -> Finish:
        c = self._cmd
        if v == Verdict.REFUSED:
            return Finish("rejected", f"{what} refused (MAV_RESULT {c.last_result}, {c.refusals} times)")
        return Finish("rejected", f"no answer to {what} after {c.tries} tries {c.pace_s:g} s apart")

    @property
    def reads_acceptance(self) -> bool:
        """The mission's acceptance radius comes from the autopilot's NAV_ACC_RAD."""
        return self.m.goal_source == "mission" and self.m.acceptance_radius_m is None

    def _param_read(self, name: str, known: bool, o: Observation) -> list[Action]:
        tries, sent = self._reads.setdefault(name, [0, -math.inf])
        if known or tries >= PARAM_TRIES or o.now - sent < self.pace_s:
            return []
        self._reads[name] = [tries + 1, o.now]
        return [ReadParam(name)]

    def _param_given_up(self, name: str, o: Observation) -> bool:
        """``PARAM_TRIES`` reads of ``name`` sent and the last one's pace gone by unanswered."""
        tries, sent = self._reads.get(name, (0, -math.inf))
        return tries >= PARAM_TRIES and o.now - sent >= self.pace_s

    def _target_alt(self, o: Observation) -> float | None:
        """PX4 climbs to max(the requested altitude, MIS_TAKEOFF_ALT) above the takeoff point."""
        known = [a for a in (self._requested_alt_m, o.takeoff_alt_param_m) if a is not None]
        return max(known) if known else None

    # -- the step -----------------------------------------------------------------------
    def step(self, o: Observation) -> list[Action]:
        """The actions for one observation: what every phase checks (a refused mission ends the
        flight before OFFBOARD; MIS_TAKEOFF_ALT is read while arming, taking off and climbing,
        NAV_ACC_RAD in every phase before OFFBOARD when the mission's radius is the autopilot's),
        then the current phase's own step."""
        if self.phase == Phase.CONNECT:
            self._enter(self._first_phase, o.now)
        in_phase = o.now - self.phase_t
        out: list[Action] = []
        if o.mission_refused is not None and self.phase not in (Phase.OFFBOARD, Phase.DONE):
            return [Finish("refused", f"{o.mission_refused}; not flown")]
        if self.phase in (Phase.ARM, Phase.TAKEOFF, Phase.CLIMB):
            out += self._param_read("MIS_TAKEOFF_ALT", o.takeoff_alt_param_m is not None, o)
        if self.reads_acceptance and self.phase not in (Phase.OFFBOARD, Phase.DONE):
            out += self._param_read("NAV_ACC_RAD", o.acceptance_param_m is not None, o)
        step = self._steps.get(self.phase)
        if step is not None:
            out += step(o, in_phase)
        return out

    def _step_wait_disarmed(self, o: Observation, in_phase: float) -> list[Action]:
        if o.heartbeat_time > self.phase_t and not o.armed:
            self._enter(Phase.ARM if self.m.takeoff else Phase.WAIT_AIRBORNE, o.now)
        elif in_phase > self.m.wait_disarmed_s:
            return [Finish("rejected", f"vehicle still armed {self.m.wait_disarmed_s:.0f} s after the last flight")]
        return []

    def _step_arm(self, o: Observation, in_phase: float) -> list[Action]:
        if not o.mission_checked and in_phase < self.m.wait_mission_s and self._cmd is None:
            return []  # the mission's first download decides whether there is anything to arm for
        armed_seen = o.armed and self._after_first_send(o.heartbeat_time)
        v, out = self._command(o, MAV_CMD_COMPONENT_ARM_DISARM, (1.0,), "arm", armed_seen, ARM_REFUSALS)
        if v == Verdict.ACCEPTED:
            self.ground_alt_m = o.altitude_m if math.isfinite(o.position_time) else 0.0
            self._enter(Phase.TAKEOFF, o.now)
        elif v in (Verdict.REFUSED, Verdict.NO_ANSWER):
            out.append(self._refused("arm", v))
        return out

    def _step_wait_airborne(self, o: Observation, in_phase: float) -> list[Action]:
        airborne = o.armed and o.landed_state == MAV_LANDED_STATE_IN_AIR
        if airborne or (o.armed and o.custom_mode in (px4.AUTO_LOITER, px4.POSCTL, px4.OFFBOARD)):
            self._enter(Phase.PRESTREAM, o.now)
        elif in_phase > self.m.wait_offboard_s:
            return [Finish("rejected", "vehicle not armed and airborne; use --takeoff")]
        return []

    def _step_takeoff(self, o: Observation, in_phase: float) -> list[Action]:
        alt = self.m.takeoff_altitude_m
        # PX4's param 7 is AMSL; NaN: MIS_TAKEOFF_ALT above home
        p7 = alt + o.home_amsl_m if alt is not None and o.home_amsl_m is not None else math.nan
        if self._cmd is None and alt is not None and o.home_amsl_m is None \
                and o.now - self.phase_t < HOME_WAIT_S:
            return []  # param 7 is AMSL: wait (bounded) for HOME_POSITION before sending the takeoff
        if self._cmd is None:
            self._requested_alt_m = alt if math.isfinite(p7) else None
            if alt is not None and not math.isfinite(p7):
                log.warning("event=takeoff_altitude_dropped requested_m=%.2f reason=no_home_position "
                            "(the autopilot climbs to MIS_TAKEOFF_ALT)", alt)
        effect = (o.custom_mode == px4.AUTO_TAKEOFF and self._after_first_send(o.heartbeat_time)) or (
            o.landed_state == MAV_LANDED_STATE_TAKEOFF and self._after_first_send(o.landed_state_time))
        v, out = self._command(o, MAV_CMD_NAV_TAKEOFF, (0.0, 0.0, 0.0, math.nan, math.nan, math.nan, p7),
                               "takeoff", effect, 0)
        if v == Verdict.ACCEPTED:
            self._enter(Phase.CLIMB, o.now)
        elif v in (Verdict.REFUSED, Verdict.NO_ANSWER):
            out.append(self._refused("takeoff", v))
        return out

    def _step_climb(self, o: Observation, in_phase: float) -> list[Action]:
        if o.custom_mode == px4.AUTO_TAKEOFF and o.heartbeat_time > self.phase_t and self._takeoff_hb_t is None:
            self._takeoff_hb_t = o.heartbeat_time
        if self._takeoff_hb_t is not None and o.heartbeat_time > self._takeoff_hb_t and \
                o.custom_mode not in (px4.AUTO_TAKEOFF, px4.AUTO_LOITER):
            return [Finish("yielded", f"vehicle left the takeoff (now {px4.mode_name(o.custom_mode)}); "
                                      "not commanding")]
        target = self._target_alt(o)
        if target is None:
            if self._param_given_up("MIS_TAKEOFF_ALT", o):
                return [Finish("rejected", f"takeoff altitude unknown: MIS_TAKEOFF_ALT not answered after "
                                           f"{PARAM_TRIES} reads; pass --takeoff-alt")]
            return []
        self.target_alt_m = target
        above = o.altitude_m - self.ground_alt_m
        if self._reached_t is None and above >= TAKEOFF_DONE_FRACTION * target:
            self._reached_t = o.position_time
            log.info("event=takeoff_altitude_reached alt_m=%.2f target_m=%.2f", above, target)
        if self._reached_t is not None:
            loiter = o.custom_mode == px4.AUTO_LOITER and o.heartbeat_time > self._reached_t
            in_air = o.landed_state == MAV_LANDED_STATE_IN_AIR and o.landed_state_time > self._reached_t
            if loiter or in_air:
                log.info("event=takeoff_complete alt_m=%.2f target_m=%.2f by=%s", above, target,
                         "heartbeat" if loiter else "extended_sys_state")
                self._enter(Phase.PRESTREAM, o.now)
                return []
        if in_phase > CLIMB_LIMIT_S:
            return [Finish("rejected", f"takeoff did not complete within {CLIMB_LIMIT_S:.0f} s "
                                       f"(at {above:.2f} m of {target:.2f} m)")]
        return []

    def _streamed_s(self, o: Observation, in_phase: float) -> float:
        """How long setpoints have streamed in this phase: on the frames' clock (one setpoint
        answers each frame) from the phase's first frame, as the autopilot counts them on its own
        clock; by the wall clock until a frame has come."""
        if o.stream_s is None:
            return in_phase
        if self._stream_t0 is None or o.stream_s < self._stream_t0:  # the first frame, or a restart
            self._stream_t0 = o.stream_s
        return o.stream_s - self._stream_t0

    def _step_prestream(self, o: Observation, in_phase: float) -> list[Action]:
        streamed = self._streamed_s(o, in_phase)
        if streamed < self.m.prestream_s and in_phase < self.m.prestream_s + PRESTREAM_STALL_S:
            return []
        if o.mission_wait is not None:
            if in_phase > self.m.prestream_s + self.m.wait_mission_s:
                return [Finish("rejected", f"no mission waypoints after {self.m.wait_mission_s:.0f} s: "
                                           f"{o.mission_wait}")]
            return []
        if self.reads_acceptance and self.acceptance_m is None:
            radius = o.acceptance_param_m
            if radius is None:
                if self._param_given_up("NAV_ACC_RAD", o):
                    return [Finish("rejected", f"mission acceptance radius unknown: NAV_ACC_RAD not answered "
                                               f"after {PARAM_TRIES} reads; set mission.acceptance_radius_m")]
                return []
            if not (math.isfinite(radius) and radius > 0):
                return [Finish("rejected", f"NAV_ACC_RAD from the autopilot is {radius:g}, not a radius; "
                                           "set mission.acceptance_radius_m")]
            self.acceptance_m = radius
        if self.offboard_request_alt_m is None:
            self.offboard_request_alt_m = o.altitude_m - self.ground_alt_m
            log.info("event=offboard_request alt_m=%.2f target_m=%s", self.offboard_request_alt_m,
                     "none" if self.target_alt_m is None else f"{self.target_alt_m:.2f}")
        effect = o.custom_mode == px4.OFFBOARD and self._after_first_send(o.heartbeat_time)
        v, out = self._command(o, MAV_CMD_DO_SET_MODE, set_mode_params(px4.OFFBOARD), "set mode OFFBOARD",
                               effect, OFFBOARD_REFUSALS)
        if v == Verdict.ACCEPTED:
            self._enter(Phase.OFFBOARD, o.now)
            out.append(StartOffboard())
        elif v in (Verdict.REFUSED, Verdict.NO_ANSWER):
            out.append(self._refused("OFFBOARD", v))
        return out
