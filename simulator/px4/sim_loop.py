"""The uav-sim main loop: physics tick by tick, MAVLink in and out, LiDAR at 30 Hz, pacing.

One iteration is one 240 Hz physics tick: read input, run the autopilot, step the world,
send the telemetry that is due. Every 8th tick is a decision boundary: the episode is
scored and a LiDAR frame goes out. Real-time mode paces ticks to the wall clock
(``speed`` × real time, waiting on the sockets so input is handled at once); lockstep
mode runs unpaced and, at each boundary, waits for the setpoint whose ``time_boot_ms``
equals the frame's ``stamp_us // 1000`` (or ``lockstep_timeout_s`` of wall time), and reads
its links only then: input that arrives while the physics steps takes effect at the next
boundary, wherever in the step it arrived. Every autopilot timer runs on simulation time, and
each boundary's telemetry goes out before its frame, so what a companion has received when a
frame arrives is fixed by simulation time. HEARTBEAT is PX4's constant 1 Hz
(PX4-Autopilot src/modules/mavlink/streams/HEARTBEAT.hpp, ``const_rate()``): of real time in
real-time mode; in lockstep of simulation time, as PX4 SITL's clock is the simulation's, with
one more whenever ``HEARTBEAT_FLOOR_S`` of wall time pass without (a run that waits for its
companion, or runs slower than half real time, keeps its link alive).
"""

from __future__ import annotations

import logging
import math
import time
from pathlib import Path
from typing import Any

import numpy as np

from companion.core import frames
from companion.core.errors import ConfigError
from companion.core.logcount import worth_logging
from companion.core.signing import load_signing_key
from companion.core.spec import LIDAR
from simulator.px4.autopilot import Autopilot, ControlOutput, VehicleSample
from simulator.px4.commands import MessageHandler, Outgoing
from simulator.px4.input_rejects import RejectLog
from simulator.px4.lidar_stream import LidarStream
from simulator.px4.mavlink_io import MavlinkLinks
from simulator.px4.mission import MissionServer
from simulator.px4.mission_runner import MissionRunner
from simulator.px4.modes import OFFBOARD
from simulator.px4.params import ParamStore
from simulator.px4.sim_config import SimConfig
from simulator.px4.telemetry import GeoOrigin, Telemetry
from simulator.world.episode import EpisodeTracker, write_outcome
from simulator.world.large_world import LARGE_PRESETS, sample_mission
from simulator.world.lidar import AnalyticLidar
from simulator.world.mission_episode import MissionTracker
from simulator.world.obstacles import ObstacleField
from simulator.world.perturb import LidarPerturbation
from simulator.world.scenarios import resolve, sample_episode, sample_layout
from simulator.world.world import World

log = logging.getLogger(__name__)


def companion_goal(goal_enu_m: np.ndarray) -> str:
    """The episode's goal as ``companion --goal`` takes it (local NED, metres): ``N,E,D``."""
    return ",".join(f"{v + 0.0:.6g}" for v in frames.enu_to_ned(np.asarray(goal_enu_m, dtype=np.float64)))

HEARTBEAT_ID = 0
HEARTBEAT_PERIOD_S = 1.0  # PX4: a constant 1 Hz on every link
HEARTBEAT_FLOOR_S = 2.0  # lockstep: the most wall time between two heartbeats
RESYNC_LAG_S = 0.25  # further behind the wall clock than this: stop catching up, drop the lag
FREE_FLIGHT_YAW_ENU_RAD = float(np.pi / 2)  # facing north
LATENCY_WINDOW = 65_536  # answer latencies kept (~36 min at 30 Hz); the summary's percentiles cover these


class SimRunner:
    """Builds the world, autopilot and links from a :class:`SimConfig` and runs them."""

    def __init__(self, cfg: SimConfig, clock=time.monotonic) -> None:
        self.cfg = cfg
        self.clock = clock
        t = cfg.timing
        self.dt_s = 1.0 / t.physics_hz
        self.substeps = t.physics_hz // t.decision_hz
        e = cfg.episode
        #: a large world (docs/design.md §12): each episode is the mission of its seed, scored leg by leg
        self.large = LARGE_PRESETS.get(e.scenario)
        scen = self.scenario = self.large.scenario() if self.large is not None else resolve(e.scenario)
        arena = scen.arena
        self.episode_index = 0
        self.layout = None if scen.name == "empty" or self.large is not None else sample_layout(scen, e.instance,
                                                                                                  e.split)
        self.world = World(arena=arena, physics_hz=t.physics_hz, gui=cfg.gui, mirror_obstacles=cfg.gui,
                           controller=cfg.controller)
        self.episode, spawn, yaw_enu, takeoff_alt = self._place(e.episode_seed)
        # One throw-away tick loads the jitted physics from numba's cache now, not on the first
        # live tick (~0.4 s, which would delay the first COMMAND_ACK); then start clean.
        self.world.step(np.zeros(3), 1, move_obstacles=False, thrust_enabled=False)
        self.world.reset_vehicle(spawn, yaw_enu)
        fence = {} if self.large is None else {"GF_MAX_HOR_DIST": self.large.geofence_m}
        self.params = ParamStore({"MIS_TAKEOFF_ALT": takeoff_alt, **fence, **cfg.autopilot.params})
        self.sample = self._sample()
        self.ap = Autopilot(self.params, self.sample)
        a = cfg.autopilot
        self.ap.home_amsl_m = a.origin_alt_amsl_m
        self.origin = GeoOrigin(a.origin_lat_deg, a.origin_lon_deg, a.origin_alt_amsl_m)
        self.mission = MissionServer()
        if e.goal_mission and self.episode is None:
            raise ConfigError("episode.goal_mission: scenario 'empty' has no goal")
        if e.goal_mission or self.large is not None:
            self._preload_goal()
        self.mission_runner = MissionRunner(self.mission, self.origin)
        self.ap.mission_runner = self.mission_runner
        self.telemetry = Telemetry(self.ap, self.origin, a.stream_rates_hz, mission=self.mission)
        if not t.lockstep:
            self.telemetry.detach(HEARTBEAT_ID)  # sent by _heartbeat on the wall clock
        self._next_heartbeat_s = -math.inf
        self._heartbeat_wall_s = -math.inf  # when the last heartbeat went out (wall clock)
        self.rejects = RejectLog()
        self.handler = MessageHandler(self.ap, self.params, self.telemetry, self.rejects, a.origin_alt_amsl_m,
                                      on_setpoint=self._on_setpoint, mission=self.mission)
        urls = [("links.mavlink", cfg.links.mavlink)] + ([("links.gcs", cfg.links.gcs)] if cfg.links.gcs else [])
        key = load_signing_key(cfg.links.signing_key, "links.signing_key") if cfg.links.signing_key else None
        self.links = MavlinkLinks(urls, self.rejects, clock, signing_key=key, params=self.params)
        f = cfg.lidar_faults
        self.lidar = LidarStream(cfg.links.lidar_out, AnalyticLidar(LIDAR, arena.fence_half_m, arena.fence_height_m),
                                 LidarPerturbation(f.noise_m, f.dropout, f.invalid), key_file=cfg.links.lidar_key)
        self.lidar.reseed(e.episode_seed, e.instance)
        self.tracker = self._tracker()
        self.tick = 0
        self.stop_reason: str | None = None
        self._pending_ms: int | None = None
        self._answered = False
        self._hit: str | None = None
        self._hit_pos: np.ndarray | None = None
        self.outcomes: list[dict[str, Any]] = []  # one small record per finished episode
        self._reset_at_s: float | None = None
        self.stats: dict[str, Any] = dict(late_ticks=0, resyncs=0, max_lag_ms=0.0, lockstep_answered=0,
                                          lockstep_timeouts=0, lidar_frames=0, handler_errors=0)
        self._late_logged_at = -1e9
        self._wall0 = 0.0
        # wall seconds from sending a LiDAR frame to receiving the setpoint that answers it
        self._frame_sent_s = 0.0
        # a ring of the latest answers: a long run (uav-soak, --episodes 0) must not grow memory
        self.answer_latency_s = np.zeros(LATENCY_WINDOW)
        self._answers = 0

    # -- state ------------------------------------------------------------------------
    def _sample(self) -> VehicleSample:
        snap = self.world.snapshot()
        roll, pitch, yaw, p, q, r = frames.enu_flu_to_ned_frd_attitude(snap.quaternion_xyzw.tolist(),
                                                                        snap.angular_velocity_enu_rad_s.tolist())
        return VehicleSample(frames.enu_to_ned(snap.position_enu_m), frames.enu_to_ned(snap.velocity_enu_m_s),
                             roll, pitch, yaw, (p, q, r))

    def _place(self, episode_seed: int) -> tuple[Any, np.ndarray, float, float]:
        """Sample episode ``episode_seed`` of the run's layout, set its obstacles and put the
        vehicle on the ground below its start: (episode or None, spawn ENU, yaw ENU, takeoff altitude)."""
        scen, e = self.scenario, self.cfg.episode
        if self.large is not None:
            episode = sample_mission(self.large, e.instance, episode_seed, e.split)
            spawn_xy, yaw_enu = episode.start_enu_m[:2], episode.start_yaw_enu_rad
            takeoff_alt, obstacles = float(episode.start_enu_m[2]), episode.obstacles
        elif self.layout is None:
            episode, spawn_xy, yaw_enu = None, np.zeros(2), FREE_FLIGHT_YAW_ENU_RAD
            takeoff_alt, obstacles = scen.arena.goal_altitude_m, ObstacleField.empty()
        else:
            episode = sample_episode(scen, self.layout, e.instance, episode_seed, e.split)
            spawn_xy, yaw_enu = episode.start_enu_m[:2], episode.start_yaw_enu_rad
            takeoff_alt, obstacles = float(episode.start_enu_m[2]), episode.obstacles
        self.world.set_obstacles(obstacles)
        spawn = np.array([spawn_xy[0], spawn_xy[1], self.world.quad.collision_height_m / 2.0])
        self.world.reset_vehicle(spawn, yaw_enu)
        return episode, spawn, float(yaw_enu), takeoff_alt

    def _goals_enu(self) -> np.ndarray:
        """The episode's goal, or a large world's mission items, (n, 3) ENU."""
        ep = self.episode
        return ep.items_enu_m if self.large is not None else ep.goal_enu_m[None, :]

    def _preload_goal(self) -> None:
        self.mission.preload_local([tuple(frames.enu_to_ned(g)) for g in self._goals_enu()])

    def _tracker(self) -> EpisodeTracker:
        e, t = self.cfg.episode, self.cfg.timing
        if self.large is not None:
            fence = float(self.params["GF_MAX_HOR_DIST"])  # PX4: 0 disables the fence
            return MissionTracker(self.episode, self.scenario.arena, decision_hz=t.decision_hz,
                                  acceptance_m=float(self.params["NAV_ACC_RAD"]),
                                  geofence_m=fence if fence > 0 else math.inf)
        return EpisodeTracker(self.episode, self.scenario.arena, e.max_decisions, t.decision_hz)

    def _goal_log(self) -> str:
        """The start-up and reset lines' goal: ``goal_enu`` and ``companion_goal_ned`` (``companion
        --goal``), or a large world's mission items (``mission_ned``, what ``--goal mission`` downloads)."""
        ep = self.episode
        if ep is None:
            return "goal_enu=None companion_goal_ned=None"
        if self.large is not None:
            return "mission_ned=" + ";".join(companion_goal(g) for g in ep.items_enu_m)
        return f"goal_enu={np.round(ep.goal_enu_m, 3).tolist()} companion_goal_ned={companion_goal(ep.goal_enu_m)}"

    def _next_episode(self) -> None:
        """Back-to-back mode: the next seed's episode, the vehicle landed and disarmed at its
        start, a fresh autopilot (modes, failsafes, setpoint stream) and tracker; the mission
        becomes the new goal when ``goal_mission`` is set."""
        e = self.cfg.episode
        self.episode_index += 1
        seed = e.episode_seed + self.episode_index
        self.episode, _spawn, _yaw, takeoff_alt = self._place(seed)
        self.lidar.reseed(seed, e.instance)
        if "MIS_TAKEOFF_ALT" not in self.cfg.autopilot.params:  # as at start: a configured value wins
            self.params.set("MIS_TAKEOFF_ALT", takeoff_alt, force=True)
        self.sample = self._sample()
        self.ap = Autopilot(self.params, self.sample)
        self.ap.home_amsl_m = self.origin.alt_amsl_m
        self.ap.mission_runner = self.mission_runner
        self.mission.state = None
        self.handler.ap = self.telemetry.ap = self.ap
        self.tracker = self._tracker()
        self._hit = self._hit_pos = None
        if e.goal_mission or self.large is not None:
            self._preload_goal()
        log.info("event=episode_reset index=%d seed=%d start_enu=%s %s", self.episode_index, seed,
                 np.round(self.episode.start_enu_m, 3).tolist(), self._goal_log())
        self.links.send(Outgoing(self.telemetry.statustext(6, f"Simulator reset: episode {self.episode_index} "
                                                              f"seed {seed}"), None))
        self._drain_autopilot()

    def _episodes_done(self) -> bool:
        n = self.cfg.episode.episodes
        return n != 0 and len(self.outcomes) >= n

    @property
    def now_s(self) -> float:
        return self.tick * self.dt_s

    def stamp_us(self) -> int:
        return self.tick * 1_000_000 // self.cfg.timing.physics_hz

    # -- input ------------------------------------------------------------------------
    def _on_setpoint(self, time_boot_ms: int) -> None:
        if self._pending_ms is not None and time_boot_ms == self._pending_ms and not self._answered:
            self._answered = True
            self.stats["lockstep_answered"] += 1
            self.answer_latency_s[self._answers % LATENCY_WINDOW] = time.perf_counter() - self._frame_sent_s
            self._answers += 1

    def _heartbeat(self) -> float:
        """Send a HEARTBEAT when one is due on the wall clock (real time: 1 Hz; lockstep, where
        the telemetry sends them on simulation time: after HEARTBEAT_FLOOR_S without one);
        seconds until the next one would be."""
        wall = self.clock()
        if self.cfg.timing.lockstep:
            if wall - self._heartbeat_wall_s >= HEARTBEAT_FLOOR_S:
                self._heartbeat_wall_s = wall
                self.links.send(Outgoing(self.telemetry.heartbeat(self.now_s), None))
            return self._heartbeat_wall_s + HEARTBEAT_FLOOR_S - wall
        if wall >= self._next_heartbeat_s:
            nxt = self._next_heartbeat_s + HEARTBEAT_PERIOD_S
            self._next_heartbeat_s = nxt if nxt > wall else wall + HEARTBEAT_PERIOD_S
            self.links.send(Outgoing(self.telemetry.heartbeat(self.now_s), None))
        return self._next_heartbeat_s - wall

    def _send_telemetry(self) -> None:
        """The streams due at this tick (in lockstep HEARTBEAT among them)."""
        for m in self.telemetry.due(self.now_s):
            if m.get_msgId() == HEARTBEAT_ID:
                self._heartbeat_wall_s = self.clock()
            self.links.send(Outgoing(m, None))

    def _service(self, timeout_s: float) -> None:
        """Handle whatever input arrives within ``timeout_s`` (0: what is there now)."""
        timeout_s = min(timeout_s, self._heartbeat())
        inputs = self.links.poll(timeout_s, self.cfg.links.max_datagrams_per_tick)
        now = self.now_s
        for msg, src in inputs:
            try:
                replies = self.handler.handle(msg, src, now)
            except Exception:  # a handler bug must not stop the vehicle; log (rate-limited) and go on
                self.stats["handler_errors"] += 1
                if worth_logging(self.stats["handler_errors"]):
                    log.exception("event=handler_error type=%s count=%d", msg.get_type(), self.stats["handler_errors"])
                continue
            for r in replies:
                self.links.send(r)
        for r in self.mission.tick(now):
            self.links.send(r)
        self._drain_autopilot()

    def _drain_autopilot(self) -> None:
        for severity, text in self.ap.statustexts:
            self.links.send(Outgoing(self.telemetry.statustext(severity, text), None))
        self.ap.statustexts.clear()
        for item in self.mission_runner.outbox:
            self.links.send(item)
        self.mission_runner.outbox.clear()
        # No heartbeat here: HEARTBEAT is a constant-rate stream (PX4-Autopilot
        # src/modules/mavlink/streams/HEARTBEAT.hpp, const_rate()), a mode or arming change shows
        # in the next one; the telemetry schedule is its only sender.

    def _wait_answer(self) -> None:
        deadline = self.clock() + self.cfg.timing.lockstep_timeout_s
        while not self._answered and self.stop_reason is None:
            remaining = deadline - self.clock()
            if remaining <= 0:
                self.stats["lockstep_timeouts"] += 1
                n = self.stats["lockstep_timeouts"]
                if worth_logging(n):
                    log.warning("event=lockstep_timeout stamp_ms=%s count=%d", self._pending_ms, n)
                break
            self._service(remaining)
        self._pending_ms = None

    # -- output -----------------------------------------------------------------------
    def _apply(self, out: ControlOutput) -> np.ndarray:
        self.world.yaw_ref_enu_rad = frames.yaw_ned_to_enu(out.yaw_ned_rad)
        if out.reset_controller:
            self.world.pid.reset()
        return frames.ned_to_enu(out.velocity_ned_m_s)

    def _frame(self) -> None:
        snap = self.world.snapshot()
        stamp = self.stamp_us()
        self._pending_ms = stamp // 1000
        self._answered = False
        self._frame_sent_s = time.perf_counter()
        self.lidar.send(snap.position_enu_m, snap.yaw_enu_rad, self.world.obstacles, stamp)
        self.stats["lidar_frames"] += 1

    def _boundary(self) -> None:
        now = self.now_s
        pos = self.world.snapshot().position_enu_m
        tr = self.tracker
        if tr.running:
            outcome = tr.after_decision(pos if self._hit_pos is None else self._hit_pos, self._hit, now)
            self._hit = self._hit_pos = None
            if outcome is not None:
                self.links.send(Outgoing(self.telemetry.statustext(2 if outcome == "collision" else 5,
                                                                   tr.announcement()), None))
                if outcome == "collision":
                    self.ap.hold_after_crash(now, tr.collision_kind or "obstacle")
                    self._drain_autopilot()
                elif outcome == "geofence":
                    self.ap.hold_after_geofence(now)
                    self._drain_autopilot()
                s = tr.summary(pos)
                self.outcomes.append({k: s.get(k) for k in ("episode_seed", "outcome", "collision_kind",
                                                            "decisions", "path_length_m")})
                self._write_outcome()
                if self._episodes_done():
                    if self.cfg.episode.exit_after_episode:
                        self.stop_reason = f"episode {outcome}"
                else:
                    self._reset_at_s = now + self.cfg.episode.reset_after_s
        elif tr.state == "waiting" and self.ap.mode == OFFBOARD and not self.ap.on_ground:
            tr.begin(pos, now)
        if self._reset_at_s is not None and now >= self._reset_at_s:
            self._reset_at_s = None
            self._next_episode()
        self._frame()

    def _pace(self, wait: bool) -> None:
        """Count a late tick (more than one physics tick behind the wall clock); if ``wait``,
        wait on the sockets until this tick's wall time."""
        speed = self.cfg.timing.speed
        target = self._wall0 + self.tick * self.dt_s / speed
        lag = self.clock() - target
        if lag > self.dt_s / speed:
            self.stats["late_ticks"] += 1
            self.stats["max_lag_ms"] = max(self.stats["max_lag_ms"], lag * 1e3)
            wall = self.clock()
            if wall - self._late_logged_at > 5.0:
                self._late_logged_at = wall
                log.warning("event=late_tick lag_ms=%.2f late_ticks=%d ticks=%d", lag * 1e3,
                            self.stats["late_ticks"], self.tick)
            if lag > RESYNC_LAG_S:
                self._wall0 += lag
                self.stats["resyncs"] += 1
            return
        while wait and (remaining := target - self.clock()) > 0 and self.stop_reason is None:
            self._service(remaining)

    # -- run --------------------------------------------------------------------------
    def run(self) -> int:
        cfg = self.cfg
        ep = self.episode
        log.info("event=ready mavlink=%s gcs=%s lidar_out=%s scenario=%s lockstep=%s speed=%g start_enu=%s %s",
                 cfg.links.mavlink, cfg.links.gcs, cfg.links.lidar_out, cfg.episode.scenario, cfg.timing.lockstep,
                 cfg.timing.speed, None if ep is None else np.round(ep.start_enu_m, 3).tolist(), self._goal_log())
        if self.lidar.faults is not None:
            log.info("event=lidar_faults %s", " ".join(f"{k}={v:g}" for k, v in self.lidar.faults.as_dict().items()))
        lockstep = cfg.timing.lockstep
        world = self.world
        if not lockstep:  # in lockstep the telemetry's first heartbeat goes out now
            self._heartbeat()  # a udpin peer can only answer once it has heard us
        self._send_telemetry()
        self._frame()
        self._wall0 = self.clock()  # after the first scan: numba's cache load is not a late tick
        try:
            while self.stop_reason is None:
                if not lockstep:
                    self._service(0.0)
                elif self._pending_ms is not None:  # lockstep reads its links at the boundary only
                    self._wait_answer()
                out = self.ap.update(self.now_s, self.sample)
                self._drain_autopilot()
                v_enu = self._apply(out)
                tr = self.tracker  # replaced at each reset in back-to-back mode
                hit = world.step(v_enu, 1, altitude_band=tr.altitude_band, move_obstacles=tr.running,
                                 thrust_enabled=out.thrust_enabled)
                self.tick += 1
                if hit is not None and tr.running and self._hit is None:
                    self._hit, self._hit_pos = hit, world.snapshot().position_enu_m.copy()
                self.sample = self._sample()
                self.ap.observe(self.sample)  # the tick's telemetry carries its own state
                self._send_telemetry()
                if self.tick % self.substeps == 0:
                    self._boundary()
                if not lockstep:
                    self._pace(wait=self.tick % cfg.timing.pace_ticks == 0)
        finally:
            self._finish()
        return 0

    def summary(self) -> dict[str, Any]:
        wall = self.clock() - self._wall0
        s = self.tracker.summary(self.world.snapshot().position_enu_m)
        s["split"] = self.cfg.episode.split
        s["stop_reason"] = self.stop_reason
        s["sim_time_s"] = self.now_s
        s["wall_time_s"] = wall
        s["real_time_factor"] = self.now_s / wall if wall > 0 else None
        s["ticks"] = self.tick
        s["late_tick_fraction"] = self.stats["late_ticks"] / self.tick if self.tick else 0.0
        s["timing"] = dict(self.stats)
        s["input_rejects"] = dict(self.rejects.counts)
        s["setpoints_accepted"] = self.handler.setpoints_accepted
        if self.lidar.faults is not None:
            s["lidar_faults"] = self.lidar.faults.as_dict()
        if self._answers:  # HIL end to end: LiDAR datagram sent → answering setpoint in (latest window)
            lat = self.answer_latency_s[:min(self._answers, LATENCY_WINDOW)] * 1e3
            s["answer_latency_ms"] = {"n": int(lat.size), "answered": self._answers,
                                      "p50": float(np.percentile(lat, 50)),
                                      "p99": float(np.percentile(lat, 99)), "max": float(lat.max())}
        s["mavlink_datagrams_in"] = self.links.datagrams
        s["mavlink_forwarded"] = self.links.forwarded
        if self.cfg.episode.episodes != 1:
            counts: dict[str, int] = {}
            for o in self.outcomes:
                counts[o["outcome"]] = counts.get(o["outcome"], 0) + 1
            s["episodes"] = {"finished": len(self.outcomes), "outcomes": counts, "list": list(self.outcomes)}
        return s

    def _write_outcome(self) -> None:
        path: Path | None = self.cfg.episode.outcome_json
        if path is not None:
            try:
                write_outcome(path, self.summary())
            except OSError as exc:
                log.error("event=outcome_write_failed path=%s error=%s", path, exc)

    def _finish(self) -> None:
        if self.stop_reason is None:
            self.stop_reason = "error"
        summary = self.summary()
        log.info("event=stopped reason=%s outcome=%s sim_s=%.2f wall_s=%.2f rtf=%.2f late_ticks=%d/%d "
                 "lockstep_answered=%d lockstep_timeouts=%d rejects=%s", self.stop_reason, summary["outcome"],
                 summary["sim_time_s"], summary["wall_time_s"], summary["real_time_factor"] or 0.0,
                 self.stats["late_ticks"], self.tick, self.stats["lockstep_answered"],
                 self.stats["lockstep_timeouts"], summary["input_rejects"])
        self._write_outcome()
        self.links.close()
        self.lidar.close()
        self.world.close()
