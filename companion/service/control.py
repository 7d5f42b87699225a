"""The control loop: LiDAR frames in, shielded velocity setpoints out, watchdogs around it.

One thread, driven by LiDAR frames (every frame is answered, in every phase, so a
lockstep simulator never waits on us), with commands issued without blocking. Phases
(run by :class:`companion.service.setup.SetupSequencer`, which judges the vehicle's state as a PX4
client must: from 1 Hz heartbeats received after the command, ACKs, EXTENDED_SYS_STATE and
position):

    connect → [wait_disarmed →] [arm → takeoff → climb] | wait_airborne → prestream → offboard → done

(``wait_disarmed`` starts the second and later of back-to-back flights, ``mission.flights``:
the vehicle must be disarmed — landed, or reset by ``uav-sim --episodes`` — before arming again.)

Graded watchdogs while in offboard (thresholds in :class:`~companion.service.config.WatchdogConfig`,
verdicts in :mod:`companion.service.judge`): LiDAR or state older than 100 ms → zero-velocity
setpoints and a warning; older than 1 s → ask for Hold and stop commanding; no autopilot
HEARTBEAT for 3 s (with the autopilot silent for 1 s, or for 6 s whatever else arrives) → stop
streaming and exit; a heartbeat showing that someone else switched the vehicle out of
OFFBOARD → stop commanding on that tick and never switch back (the pilot wins).
"""

from __future__ import annotations

import logging
import math
import time
import zlib
from dataclasses import dataclass, field

import numpy as np

from companion.core import px4
from companion.core.decide import DecideStep
from companion.core.lidar import pool_sectors
from companion.core.logcount import LogThrottle
from companion.core.mavlink import mavlink2
from companion.core.obstacle_distance import obstacle_distance
from companion.core.pipeline import DecisionCore
from companion.core.policy import Policy
from companion.core.types import VehicleState
from companion.service.config import CompanionConfig
from companion.service.decision_log import DecisionLog
from companion.service.judge import TakeoverJudge, link_lost, staleness
from companion.service.lidar_source import LidarSource, ReceivedFrame
from companion.service.link import AutopilotState, MavlinkLink
from companion.service.mission import MissionClient, MissionFollower
from companion.service.pacing import CommandTries, RateSchedule, Verdict
from companion.service.setup import (
    Finish,
    Observation,
    Phase,
    ReadParam,
    SendCommand,
    SetupSequencer,
    StartOffboard,
)
from policies.runtime.runner import trained_shield

log = logging.getLogger(__name__)

#: how an episode ends in uav-sim's "Episode <outcome>" STATUSTEXT (and the flights that go on);
#: "geofence": a large world's mission left the geofence around home
EPISODE_OUTCOMES = ("goal", "collision", "timeout", "geofence")


#: in the setup phases, while LiDAR frames come (the last one, or the start of the loop, within
#: this many seconds), the sequencer steps on each frame, on the state received before it;
#: between frames only once they have stopped (a sensor not streaming yet). Longer than the
#: first frame takes: the LiDAR source delivers a sender's third frame first (lidar_guard's
#: pin), which uav-sim in lockstep sends after two unanswered frames' timeouts (1 s)
SETUP_FRAME_WAIT_S = 2.0

#: exit codes by outcome; 0 only for the goal; "refused": a mission item the companion will
#: not fly (not finite, outside the geofence), the configuration's exit code
EXIT_CODES = {
    "goal": 0, "error": 1, "refused": 2, "collision": 3, "timeout": 4, "yielded": 5, "lidar_lost": 6,
    "state_lost": 6, "link_lost": 7, "rejected": 8, "geofence": 9,
}


@dataclass
class FlightResult:
    outcome: str
    reason: str
    decisions: int = 0
    flight_s: float = 0.0
    stats: dict = field(default_factory=dict)

    @property
    def exit_code(self) -> int:
        return EXIT_CODES.get(self.outcome, 1)


class Companion:
    """Flies one mission; :meth:`run` returns a :class:`FlightResult`.

    ``t0``: the process's boot time (``time_boot_ms`` of our messages counts from it; pass the
    same one to every flight of a run). ``after_flight``: this flight follows another on the
    same link, so it starts by waiting for the vehicle to be disarmed.
    """

    def __init__(self, config: CompanionConfig, link: MavlinkLink, lidar: LidarSource, policy: Policy,
                 decisions: DecisionLog | None = None, t0: float | None = None,
                 after_flight: bool = False) -> None:
        self.cfg = config
        self.link = link
        self.lidar = lidar
        self.policy = policy
        self.decisions = decisions
        # a policy trained without frame stacking (the ablation) says so with frames == 1
        self.core = DecisionCore(frame_stack=policy.frames == 2, shield=config.policy.shield,
                                 shield_params=config.policy.shield_params(
                                     trained_shield(getattr(policy, "metadata", None))))
        self.step = DecideStep(self.core, policy, max_gap_frames=config.lidar.max_gap_frames)
        goal = config.mission.goal_ned_m
        self.goal_ned = None if goal is None else np.asarray(goal, dtype=np.float64)
        self.t0 = time.monotonic() if t0 is None else t0
        self.setup = SetupSequencer(config.mission, pace_s=config.link.command_timeout_s,
                                    max_tries=config.link.command_retries, after_flight=after_flight)
        # a final command (Hold, Land) in flight: (command, params, its tries)
        self._pending: tuple[int, tuple, CommandTries] | None = None
        self._offboard_t: float | None = None
        self._takeover: TakeoverJudge | None = None
        self._hold_yaw = 0.0
        self._last_frame: ReceivedFrame | None = None
        self._loop_t = -math.inf  # when the control loop started
        self._warned = LogThrottle(1.0)
        self._n_decisions = 0
        self._seen_status = link.snapshot().statustext_count  # earlier flights' texts are not ours
        self.counters = {"zero_setpoints": 0, "invalid_rays": 0, "unusable_frames": 0, "frame_gaps": 0,
                         "stack_resets": 0, "obstacle_distance_sent": 0, "commands_sent": 0}
        self.mission: MissionClient | None = None
        self.follow: MissionFollower | None = None
        if config.mission.goal_source == "mission":
            self.mission = MissionClient(link, refresh_s=config.mission.mission_refresh_s,
                                         fence=config.mission.geofence)
            # its acceptance radius is the setup's (mission.acceptance_radius_m or NAV_ACC_RAD) from OFFBOARD on
            self.follow = MissionFollower(self.mission)
        od = config.obstacle_distance
        self._od_schedule = RateSchedule(1.0 / od.rate_hz) if od.rate_hz > 0 else None

    @property
    def phase(self) -> Phase:
        return self.setup.phase

    # -- helpers --------------------------------------------------------------------
    def _boot_ms(self) -> int:
        return int((time.monotonic() - self.t0) * 1000)

    def _warn(self, key: str, msg: str, *args) -> None:
        if self._warned.ready(key):
            log.warning(msg, *args)

    def _issue(self, command: int, params: tuple, what: str) -> None:
        """Send a final command (Hold, Land), then re-send it at the link's pace until answered."""
        self._pending = (command, params, CommandTries(what, self.cfg.link.command_timeout_s,
                                                       self.cfg.link.command_retries))
        self._poll_pending()

    def _poll_pending(self) -> int | str | None:
        """The pending command's MAV_RESULT, None while waiting, "timeout" when out of tries."""
        if self._pending is None:
            return None
        command, params, tries = self._pending
        verdict = tries.step(time.monotonic(), self.link.acks().get(command), False)
        if verdict is Verdict.SEND:
            self.link.send_command(command, params, tries.confirmation)
            return None
        if verdict is Verdict.WAITING:
            return None
        self._pending = None
        if verdict is Verdict.ACCEPTED:
            return mavlink2.MAV_RESULT_ACCEPTED
        return tries.last_result if verdict is Verdict.REFUSED else "timeout"

    def _set_mode(self, mode: int) -> None:
        main, sub = px4.split_custom_mode(mode)
        self._issue(mavlink2.MAV_CMD_DO_SET_MODE, (mavlink2.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, main, sub),
                    f"set mode {px4.mode_name(mode)}")

    # -- main loop ------------------------------------------------------------------
    def run(self) -> FlightResult:
        try:
            st = self.link.wait_heartbeat(self.cfg.link.heartbeat_timeout_s)
        except Exception as exc:
            return FlightResult("link_lost", str(exc))
        log.info("event=connected sysid=%d compid=%d mode=%s armed=%s", st.sysid, st.compid, st.mode, st.armed)
        if self.mission is not None:
            self.mission.start()
        self._loop_t = time.monotonic()
        while True:
            rf = self.lidar.poll(0.02)
            try:
                result = self._tick(rf)
            except Exception as exc:  # logged once; the watchdog path takes over
                log.exception("event=control_loop_error")
                self._request_hold()
                return self._finish("error", f"control loop error: {exc!r}")
            if result is not None:
                return result

    def _tick(self, rf: ReceivedFrame | None) -> FlightResult | None:
        if rf is not None:  # decide on everything the autopilot sent before this frame
            self.link.catch_up()
        now = time.monotonic()
        st = self.link.snapshot()
        lost = link_lost(now, st.heartbeat_time, st.last_rx_time, self.cfg.watchdog)
        if lost is not None:
            return self._finish("link_lost", lost)
        outcome = self._episode_outcome(st)
        if outcome is not None:
            if outcome[0] == "goal" and self.phase == Phase.OFFBOARD:
                if self.follow is not None:
                    self.follow.report_last()
                self._on_goal()
            return self._finish(*outcome)
        if rf is not None:
            self._last_frame = rf
            if self._od_schedule is not None and self._od_schedule.due(now):
                self._publish_obstacles(rf)
        if self.phase == Phase.OFFBOARD:
            return self._tick_offboard(rf, st, now)
        last_frame_t = self._last_frame.received_s if self._last_frame else self._loop_t
        if rf is None and now - last_frame_t < SETUP_FRAME_WAIT_S:
            return None  # while frames come, the setup steps on each one (after its state), not between
        return self._tick_setup(st, now, rf)

    def _episode_outcome(self, st) -> tuple[str, str] | None:
        """uav-sim announces the end of an episode as STATUSTEXT "Episode <outcome>…: …"
        (a real PX4 never sends it). It ends our flight too: a collision or timeout as such,
        and a goal as if we had seen it (the simulator scores on its true position, which our
        LOCAL_POSITION_NED trails by up to one sample; with ``--exit-after-episode`` that sample
        may never come)."""
        texts = list(st.statustext)
        n_new = min(st.statustext_count - self._seen_status, len(texts))
        new = texts[len(texts) - n_new:] if n_new > 0 else []
        self._seen_status = st.statustext_count
        for _t, _sev, text in new:
            words = text.lower().replace(":", " ").split()
            if len(words) >= 2 and words[0] == "episode" and words[1] in EPISODE_OUTCOMES:
                return words[1], f"autopilot reported: {text}"
        return None

    # -- setup phases ---------------------------------------------------------------
    def _observe(self, st: AutopilotState, now: float) -> Observation:
        alt = self.link.params.get("MIS_TAKEOFF_ALT")
        acc = self.link.params.get("NAV_ACC_RAD")
        wait = refused = None
        checked = True
        if self.mission is not None:
            snap = self.mission.snapshot()
            refused, checked = snap.refused, snap.checked
            if not snap.waypoints:
                wait = snap.error or ("; ".join(snap.notes) if snap.notes else "the mission is empty")
        return Observation(now=now, heartbeat_time=st.heartbeat_time, custom_mode=st.custom_mode, armed=st.armed,
                           landed_state=st.landed_state, landed_state_time=st.landed_state_time,
                           altitude_m=-float(st.position_ned_m[2]), position_time=st.position_time,
                           acks=self.link.acks(), takeoff_alt_param_m=None if alt is None else float(alt[0]),
                           acceptance_param_m=None if acc is None else float(acc[0]),
                           home_amsl_m=None if st.home is None else float(st.home[2]), mission_wait=wait,
                           mission_refused=refused, mission_checked=checked,
                           stream_s=None if self._last_frame is None else self._last_frame.frame.stamp_us / 1e6)

    def _tick_setup(self, st: AutopilotState, now: float, rf: ReceivedFrame | None) -> FlightResult | None:
        """Carry out what the setup sequencer asks for (companion/service/setup.py), then answer
        the frame (every frame, in every phase, so a lockstep simulator never waits on us) with
        zero velocity: after the commands this frame's state called for, so that a simulator
        reading its link in order has them before the answer that lets its time go on."""
        result = None
        for action in self.setup.step(self._observe(st, now)):
            if isinstance(action, SendCommand):
                self.counters["commands_sent"] += 1
                log.info("event=command what=%r confirmation=%d", action.what, action.confirmation)
                self.link.send_command(action.command, action.params, action.confirmation)
            elif isinstance(action, ReadParam):
                self.link.request_param(action.name)
            elif isinstance(action, StartOffboard):
                self._start_offboard(st, now)
            elif isinstance(action, Finish):
                result = action
                break
        if rf is not None:
            self.link.send_velocity(np.zeros(3), st.yaw_ned_rad, rf.frame.stamp_us // 1000)
        return None if result is None else self._finish(result.outcome, result.reason)

    def _start_offboard(self, st: AutopilotState, now: float) -> None:
        self._offboard_t = now
        if self.follow is not None and self.setup.acceptance_m is not None:  # the setup checked it
            self.follow.legs.acceptance_m = self.setup.acceptance_m
            log.info("event=mission_acceptance radius_m=%.3f source=%s", self.setup.acceptance_m,
                     "NAV_ACC_RAD" if self.setup.reads_acceptance else "mission.acceptance_radius_m")
        self._takeover = TakeoverJudge(now)
        self._hold_yaw = st.yaw_ned_rad
        self.step.reset()
        log.info("event=offboard_started yaw_ned_rad=%.3f goal_ned=%s", self._hold_yaw,
                 None if self.goal_ned is None else self.goal_ned.tolist())

    # -- offboard ---------------------------------------------------------------------
    def _tick_offboard(self, rf: ReceivedFrame | None, st: AutopilotState, now: float) -> FlightResult | None:
        m = self.cfg.mission
        if self._pending is not None:
            self._poll_pending()
        # judged on heartbeats that cannot predate the switch (companion/service/judge.py): the first
        # one showing another mode ends the commanding on this tick
        if self._takeover.left_offboard(st.heartbeat_time, st.custom_mode):
            return self._finish("yielded", f"vehicle left OFFBOARD (now {st.mode}); not commanding")
        lidar_age = now - (self._last_frame.received_s if self._last_frame else -math.inf)
        state_age = now - min(st.attitude_time, st.position_time)
        verdict = staleness(lidar_age, state_age, now - st.heartbeat_time, self.cfg.watchdog)
        if verdict.action == "hold":
            self._request_hold()
            return self._finish(verdict.outcome, verdict.reason)
        if self.mission is not None:
            done = self._mission_step(st, now, rf)
            if done is not None:
                return done
        elif self.goal_ned is not None and np.linalg.norm(self.goal_ned - st.position_ned_m) < m.goal_radius_m:
            self._on_goal()
            return self._finish("goal", f"goal reached; {m.on_goal}")
        if m.max_flight_s is not None and now - self._offboard_t > m.max_flight_s:
            self._request_hold()
            return self._finish("timeout", f"no goal after {m.max_flight_s:.1f} s; asked for Hold")
        stale = verdict.action == "zero"
        if rf is None:
            if stale:
                self._warn("stale", "event=watchdog_zero lidar_age_s=%.3f state_age_s=%.3f", lidar_age, state_age)
                self._send_zero(self._boot_ms(), self._hold_yaw)
            return None
        if stale:
            self._warn("stale", "event=watchdog_zero lidar_age_s=%.3f state_age_s=%.3f", lidar_age, state_age)
            self._send_zero(rf.frame.stamp_us // 1000, self._hold_yaw)
            self._log_decision(rf, st, "stale")
            return None
        self._decide(rf, st)
        return None

    def _mission_step(self, st, now: float, rf: ReceivedFrame | None = None) -> FlightResult | None:
        """Pick the waypoint to fly (companion/service/mission.py, MissionFollower); on each frame,
        the leg goal and the yaw facing it for this decision, the item reached and the next one
        made current; finish after the last one. The leg goal's clock is the frames' capture time
        (uav-sim's simulation time), so its stall rule runs as in the env."""
        m = self.cfg.mission
        snap = self.mission.snapshot()
        if snap.refused is not None:  # none of its items becomes a goal: hold where we are
            self._request_hold()
            return self._finish("refused", f"{snap.refused}; asked for Hold")
        wps = snap.waypoints
        if not wps:
            return None  # keep the last goal (or hover) until a mission arrives
        self.follow.select(wps, snap.version, st.mission_current[0] if st.mission_current else None, now)
        if rf is None:
            return None  # the goal moves with the decisions, one per frame
        step = self.follow.decide(wps, st.position_ned_m, rf.frame.stamp_us / 1e6, self._hold_yaw, now)
        if step is not None:
            self.goal_ned, self._hold_yaw = step.goal_ned_m, step.yaw_ned_rad
            return None
        wp = wps[-1]
        if wp.land or m.on_goal == "land":
            self._issue(mavlink2.MAV_CMD_NAV_LAND, (0, 0, 0, math.nan, math.nan, math.nan, math.nan), "land")
            return self._finish("goal", f"mission complete ({len(wps)} waypoints); land")
        self._request_hold()
        return self._finish("goal", f"mission complete ({len(wps)} waypoints); hold")

    def _decide(self, rf: ReceivedFrame, st) -> None:
        """The decide step (companion/core/decide.py) on one frame: a setpoint, or zero velocity
        for a scan not flown on (over core.lidar.MAX_INVALID_FRACTION of its rays invalid)."""
        frame = rf.frame
        state = VehicleState(st.position_ned_m, st.velocity_ned_m_s, frame.yaw_ned_rad)
        goal = self.goal_ned if self.goal_ned is not None else st.position_ned_m
        d = self.step.decide(frame.ranges_m, state, goal, rf.gap)
        n_bad = d.invalid_rays
        if n_bad:
            self.counters["invalid_rays"] += n_bad
        if not d.usable:
            self.counters["unusable_frames"] += 1
            self._warn("invalid", "event=lidar_unusable invalid_rays=%d of %d", n_bad, frame.ranges_m.size)
            self._send_zero(frame.stamp_us // 1000, self._hold_yaw)
            self._log_decision(rf, st, "invalid", invalid_rays=n_bad)
            return
        if rf.gap > 1:
            self.counters["frame_gaps"] += 1
            self.counters["stack_resets"] += d.stack_reset
            self._warn("gap", "event=lidar_gap frames_lost=%d", rf.gap - 1)
        cmd = d.command
        self.link.send_velocity(d.velocity_ned_m_s, self._hold_yaw, frame.stamp_us // 1000)
        self._n_decisions += 1
        self._log_decision(rf, st, "ok", action=d.action, velocity_ned_m_s=d.velocity_ned_m_s,
                           shield_correction_m_s=cmd.shield_correction_m_s, shield_sectors=cmd.shield_sectors,
                           invalid_rays=n_bad)

    def _log_decision(self, rf: ReceivedFrame, st: AutopilotState, watchdog: str, *,
                      action: np.ndarray | None = None, velocity_ned_m_s: np.ndarray | list[float] | None = None,
                      shield_correction_m_s: float = 0.0, shield_sectors: int = 0, invalid_rays: int = 0) -> None:
        """One decisions-log row per frame answered in OFFBOARD: a policy decision ("ok"), or a
        watchdog's zero-velocity answer ("stale" state or LiDAR, an "invalid" scan; action null).
        The row names the decision's inputs exactly: the scan's CRC-32, the LOCAL_POSITION_NED
        sample (its ``time_boot_ms``, position and velocity, unrounded) and the goal."""
        if self.decisions is None:
            return
        frame = rf.frame
        goal = self.goal_ned if self.goal_ned is not None else st.position_ned_m
        self.decisions.write(t_s=time.monotonic() - self.t0, seq=frame.sequence, stamp_us=frame.stamp_us,
                             action=action,
                             velocity_ned_m_s=[0.0, 0.0, 0.0] if velocity_ned_m_s is None else velocity_ned_m_s,
                             shield_correction_m_s=shield_correction_m_s, shield_sectors=shield_sectors,
                             latency_ms=(time.monotonic() - rf.received_s) * 1e3, watchdog=watchdog,
                             invalid_rays=invalid_rays, gap=rf.gap,
                             scan_crc32=zlib.crc32(np.ascontiguousarray(frame.ranges_m).tobytes()),
                             yaw_ned_rad=float(frame.yaw_ned_rad), state_ms=st.position_boot_ms,
                             position_ned_m=st.position_ned_m.tolist(),
                             state_velocity_ned_m_s=st.velocity_ned_m_s.tolist(),
                             goal_ned_m=np.asarray(goal, dtype=np.float64).tolist())

    def _publish_obstacles(self, rf: ReceivedFrame) -> None:
        """OBSTACLE_DISTANCE from this frame's middle layer (invalid rays count as unknown)."""
        frame = rf.frame
        ranges = np.asarray(frame.ranges_or_max(), dtype=np.float64)
        pooled = pool_sectors(ranges)
        od = obstacle_distance(pooled, frame.yaw_ned_rad, self.cfg.obstacle_distance.frame)
        self.link.send_obstacle_distance(od, frame.stamp_us)
        self.counters["obstacle_distance_sent"] += 1

    def _send_zero(self, time_boot_ms: int, yaw_ned_rad: float) -> None:
        self.counters["zero_setpoints"] += self.phase == Phase.OFFBOARD
        self.link.send_velocity(np.zeros(3), yaw_ned_rad, time_boot_ms)

    def _on_goal(self) -> None:
        """What ``mission.on_goal`` asks for at the goal: Land or Hold."""
        if self.cfg.mission.on_goal == "land":
            self._issue(mavlink2.MAV_CMD_NAV_LAND, (0, 0, 0, math.nan, math.nan, math.nan, math.nan), "land")
        else:
            self._request_hold()

    def _request_hold(self) -> None:
        try:
            self._set_mode(px4.AUTO_LOITER)
        except OSError as exc:
            log.error("event=hold_request_failed error=%s", exc)

    def _finish(self, outcome: str, reason: str) -> FlightResult:
        # the moment of the decision, before any wait for an ack (a dead link acks nothing)
        log.info("event=stopping outcome=%s reason=%r", outcome, reason)
        if self.mission is not None:
            self.mission.close()
        # a Hold or Land we just asked for: see it acknowledged (we no longer command)
        deadline = time.monotonic() + self.cfg.link.command_timeout_s * self.cfg.link.command_retries
        while self._pending is not None and time.monotonic() < deadline:
            r = self._poll_pending()
            if r is not None:
                log.info("event=final_command what=%r result=%s", "hold/land", r)
            time.sleep(0.01)
        flight = 0.0 if self._offboard_t is None else time.monotonic() - self._offboard_t
        log.info("event=finished outcome=%s reason=%r decisions=%d flight_s=%.1f counters=%s lidar=%s",
                 outcome, reason, self._n_decisions, flight, self.counters, self.lidar.stats)
        self.setup.phase = Phase.DONE
        link_stats = {"signature_rejects": int(getattr(self.link, "signature_rejects", 0)),
                      "unsigned_heartbeats": int(getattr(self.link, "unsigned_heartbeats", 0)),
                      "foreign_datagrams": int(getattr(getattr(self.link, "udp_peer", None),
                                                       "foreign_datagrams", 0)),
                      "signing": bool(getattr(self.link, "signing", False))}
        setup = {"offboard_request_alt_m": self.setup.offboard_request_alt_m,
                 "takeoff_target_alt_m": self.setup.target_alt_m}
        return FlightResult(outcome, reason, self._n_decisions, flight,
                            {**self.counters, **vars(self.lidar.stats), **link_stats, **setup})
