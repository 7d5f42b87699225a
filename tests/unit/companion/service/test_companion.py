"""The control loop (:class:`Companion`) through ``run()``, against a scripted vehicle and LiDAR:
a flight to the goal ending in Hold, every frame answered, the pilot's takeover honoured, the
watchdogs (stale LiDAR → zero velocity then Hold; a lost link), an unusable scan, the
simulator's end-of-episode STATUSTEXT, a refused OFFBOARD."""

from __future__ import annotations

import dataclasses
import time
from collections import deque

import numpy as np

from companion.core import px4, wire
from companion.service.config import CompanionConfig
from companion.service.control import Companion, FlightResult
from companion.service.lidar_source import LidarStats, ReceivedFrame
from companion.service.link import AutopilotState
from companion.service.setup import MAV_CMD_COMPONENT_ARM_DISARM, MAV_CMD_DO_SET_MODE, MAV_CMD_NAV_TAKEOFF

MAV_LANDED_STATE_IN_AIR = 2


class Vehicle:
    """Enough of :class:`~companion.service.link.MavlinkLink` for the loop: an armed, airborne
    vehicle in POSCTL whose heartbeats and state stay current while ``heartbeats`` and
    ``telemetry`` are on. DO_SET_MODE switches the mode and is acknowledged at once (refused
    with TEMPORARILY_REJECTED while ``refuse_offboard``); in OFFBOARD each velocity setpoint
    moves the vehicle by a tenth of a second's worth. ``on_setpoint`` runs after each."""

    def __init__(self) -> None:
        now = time.monotonic()
        self.state = AutopilotState(sysid=1, compid=1, autopilot=12, heartbeat_time=now, custom_mode=px4.POSCTL,
                                    armed=True, landed_state=MAV_LANDED_STATE_IN_AIR, landed_state_time=now,
                                    position_ned_m=np.array([0.0, 0.0, -2.0]), attitude_time=now,
                                    position_time=now, last_rx_time=now)
        self.params: dict = {}
        #: what PARAM_REQUEST_READ gets: the value lands in ``params`` as the link's receive thread puts it
        self.answers: dict[str, float] = {"NAV_ACC_RAD": 0.3}
        self.heartbeats = self.telemetry = True
        self.refuse_offboard = False
        self.commands: list[tuple[int, tuple]] = []
        self.setpoints: list[tuple[np.ndarray, int]] = []  # (velocity NED, custom mode when sent)
        self.obstacle_distances = 0
        self.on_setpoint = None
        self._acks: dict[int, tuple[int, float]] = {}
        self.caught_up = 0  # catch_up calls: one per frame

    def wait_heartbeat(self, timeout_s: float) -> AutopilotState:
        return self.snapshot()

    def catch_up(self) -> int:
        self.caught_up += 1
        return 0

    def snapshot(self) -> AutopilotState:
        now, st = time.monotonic(), self.state
        if self.heartbeats:
            st.heartbeat_time = st.last_rx_time = now
        if self.telemetry:
            st.attitude_time = st.position_time = now
        return dataclasses.replace(st, position_ned_m=st.position_ned_m.copy(),
                                   statustext=deque(st.statustext, maxlen=64))

    def acks(self) -> dict[int, tuple[int, float]]:
        return dict(self._acks)

    def send_command(self, command: int, params: tuple, confirmation: int = 0) -> None:
        self.commands.append((command, tuple(params)))
        result = 0
        if command == MAV_CMD_DO_SET_MODE:
            mode = px4.custom_mode(int(params[1]), int(params[2]))
            if mode == px4.OFFBOARD and self.refuse_offboard:
                result = 1
            else:
                self.state.custom_mode = mode
        self._acks[command] = (result, time.monotonic())

    def request_param(self, name: str) -> None:
        if name in self.answers:
            self.params[name] = (self.answers[name], time.monotonic())

    def send_velocity(self, v, yaw: float, time_boot_ms: int) -> None:
        v = np.asarray(v, dtype=np.float64)
        self.setpoints.append((v, self.state.custom_mode))
        if self.state.custom_mode == px4.OFFBOARD:
            self.state.position_ned_m = self.state.position_ned_m + 0.1 * v
        if self.on_setpoint is not None:
            self.on_setpoint(self)

    def send_obstacle_distance(self, od, time_usec: int) -> None:
        self.obstacle_distances += 1

    def modes_asked(self) -> list[int]:
        return [px4.custom_mode(int(p[1]), int(p[2])) for c, p in self.commands if c == MAV_CMD_DO_SET_MODE]

    def statustext(self, text: str) -> None:
        self.state.statustext.append((time.monotonic(), 6, text))
        self.state.statustext_count += 1


class Lidar:
    """Open-space scans every 10 ms while ``on``; ``invalid`` marks every ray of the next scan
    invalid."""

    def __init__(self) -> None:
        self.stats = LidarStats()
        self.on = True
        self.invalid = False
        self.sent = 0

    def poll(self, timeout_s: float) -> ReceivedFrame | None:
        time.sleep(0.01)
        if not self.on:
            return None
        self.sent += 1
        ranges = np.full((5, 216), np.nan if self.invalid else 5.0)
        self.invalid = False
        frame = wire.decode(wire.encode(ranges, self.sent, self.sent * 33_333, 0.0))
        return ReceivedFrame(frame, time.monotonic(), 1)

    def close(self) -> None:
        pass


class Forward:
    """Flies straight ahead (north at yaw 0) at full speed."""

    name, frames = "forward", 2

    def __init__(self) -> None:
        self.resets = 0

    def reset(self) -> None:
        self.resets += 1

    def act(self, obs: dict[str, np.ndarray]) -> np.ndarray:
        return np.array([1.0, 0.0, 0.0])


class Rows:
    def __init__(self) -> None:
        self.rows: list[dict] = []

    def write(self, **row) -> None:
        self.rows.append(row)


def _fly(vehicle: Vehicle, lidar: Lidar | None = None, policy: Forward | None = None, rows: Rows | None = None,
         **overrides) -> FlightResult:
    cfg = CompanionConfig.load(overrides={"mission": {"goal_ned_m": (2.0, 0.0, -2.0), "prestream_s": 1.0},
                                          "link": {"command_timeout_s": 0.1}, **overrides})
    comp = Companion(cfg, vehicle, lidar or Lidar(), policy or Forward(), decisions=rows)  # type: ignore[arg-type]
    return comp.run()


def test_a_flight_to_the_goal_ends_in_hold_with_every_frame_answered() -> None:
    vehicle, lidar, policy, rows = Vehicle(), Lidar(), Forward(), Rows()
    r = _fly(vehicle, lidar, policy, rows)
    assert (r.outcome, r.exit_code) == ("goal", 0) and r.decisions > 0
    assert vehicle.modes_asked() == [px4.OFFBOARD, px4.AUTO_LOITER]
    assert policy.resets == 1  # the recurrent state cleared when offboard started
    # one setpoint per frame in every phase, but for the frame on which the goal was seen
    assert len(vehicle.setpoints) == lidar.sent - 1
    before = [v for v, mode in vehicle.setpoints if mode != px4.OFFBOARD]
    assert before and all(not v.any() for v in before)  # zero velocity before offboard
    flown = [v for v, _mode in vehicle.setpoints if v.any()]
    assert len(flown) == r.decisions and all(v[0] > 0.5 and abs(v[1]) < 1e-9 for v in flown)  # north, to the goal
    assert vehicle.state.position_ned_m[0] > 2.0 - 0.3
    assert len(rows.rows) == r.decisions and {row["watchdog"] for row in rows.rows} == {"ok"}
    assert vehicle.obstacle_distances > 0 and r.stats["obstacle_distance_sent"] == vehicle.obstacle_distances


def test_the_pilot_taking_the_vehicle_out_of_offboard_ends_the_commanding() -> None:
    vehicle = Vehicle()

    def take_over(v: Vehicle) -> None:
        if sum(mode == px4.OFFBOARD for _v, mode in v.setpoints) == 5:
            v.state.custom_mode = px4.POSCTL

    vehicle.on_setpoint = take_over
    r = _fly(vehicle, mission={"goal_ned_m": (6.0, 0.0, -2.0), "prestream_s": 1.0})
    assert r.outcome == "yielded" and "POSCTL" in r.reason and r.exit_code == 5
    assert vehicle.modes_asked() == [px4.OFFBOARD]  # never switched back, no Hold asked for


def test_stale_lidar_gets_zero_velocity_then_hold() -> None:
    vehicle, lidar, rows = Vehicle(), Lidar(), Rows()

    def lidar_stops(v: Vehicle) -> None:
        if sum(mode == px4.OFFBOARD for _v, mode in v.setpoints) == 5:
            lidar.on = False

    vehicle.on_setpoint = lidar_stops
    r = _fly(vehicle, lidar, rows=rows, mission={"goal_ned_m": (6.0, 0.0, -2.0), "prestream_s": 1.0})
    assert r.outcome == "lidar_lost" and r.exit_code == 6
    assert vehicle.modes_asked()[-1] == px4.AUTO_LOITER
    after = [v for v, mode in vehicle.setpoints[lidar.sent:]]
    assert after and all(not v.any() for v in after)  # zero velocity while the LiDAR is stale
    assert r.stats["zero_setpoints"] >= len(after)


def test_a_lost_link_ends_the_flight() -> None:
    vehicle = Vehicle()

    def link_dies(v: Vehicle) -> None:
        if sum(mode == px4.OFFBOARD for _v, mode in v.setpoints) == 5:
            v.heartbeats = v.telemetry = False

    vehicle.on_setpoint = link_dies
    r = _fly(vehicle, mission={"goal_ned_m": (6.0, 0.0, -2.0), "prestream_s": 1.0},
             watchdog={"heartbeat_lost_s": 0.3})
    assert r.outcome in ("link_lost", "state_lost") and r.exit_code in (6, 7)


def test_an_unusable_scan_is_answered_with_zero_velocity_and_logged_invalid() -> None:
    vehicle, lidar, rows = Vehicle(), Lidar(), Rows()

    def bad_scan(v: Vehicle) -> None:
        if sum(mode == px4.OFFBOARD for _v, mode in v.setpoints) == 3:
            lidar.invalid = True

    vehicle.on_setpoint = bad_scan
    r = _fly(vehicle, lidar, rows=rows)
    assert r.outcome == "goal"
    invalid = [row for row in rows.rows if row["watchdog"] == "invalid"]
    assert len(invalid) == 1 and invalid[0]["action"] is None and invalid[0]["invalid_rays"] == 5 * 216
    assert r.stats["unusable_frames"] == 1 and r.stats["invalid_rays"] == 5 * 216


def test_the_simulators_end_of_episode_ends_the_flight() -> None:
    vehicle = Vehicle()

    def collide(v: Vehicle) -> None:
        if sum(mode == px4.OFFBOARD for _v, mode in v.setpoints) == 3 and not v.state.statustext_count:
            v.statustext("Episode collision: obstacle 4")

    vehicle.on_setpoint = collide
    r = _fly(vehicle, mission={"goal_ned_m": (6.0, 0.0, -2.0), "prestream_s": 1.0})
    assert (r.outcome, r.exit_code) == ("collision", 3) and "obstacle 4" in r.reason


def test_a_refused_offboard_is_rejected_after_its_tries() -> None:
    vehicle = Vehicle()
    vehicle.refuse_offboard = True
    r = _fly(vehicle)
    assert (r.outcome, r.exit_code) == ("rejected", 8) and "OFFBOARD refused" in r.reason
    assert r.decisions == 0 and all(not v.any() for v, _mode in vehicle.setpoints)


class GappyLidar(Lidar):
    """A frame on every third poll only (a lockstep simulator between its frames)."""

    def __init__(self) -> None:
        super().__init__()
        self.polls = 0
        self.last_stamp_us: int | None = None

    def poll(self, timeout_s: float) -> ReceivedFrame | None:
        self.polls += 1
        if self.polls % 3:
            time.sleep(0.01)
            return None
        rf = super().poll(timeout_s)
        self.last_stamp_us = None if rf is None else rf.frame.stamp_us
        return rf


def test_setup_commands_go_out_on_a_frame_before_its_answer() -> None:
    """A lockstep simulator reads its link in order and goes on when a frame is answered: each
    command the setup sends is decided on a frame (never between frames) and precedes that
    frame's answer, so the simulator handles it at that frame whatever the wall clock did."""
    lidar, sent = GappyLidar(), []

    class Recording(Vehicle):
        """Acknowledges at once (the ack is there at the next tick, frame or not); climbs 2 m on
        the takeoff and reports itself in the air."""

        def send_command(self, command: int, params: tuple, confirmation: int = 0) -> None:
            sent.append(("command", command, lidar.last_stamp_us))
            super().send_command(command, params, confirmation)
            if command == MAV_CMD_NAV_TAKEOFF:
                self.state.position_ned_m = self.state.position_ned_m + np.array([0.0, 0.0, -2.0])

        def send_velocity(self, v, yaw: float, time_boot_ms: int) -> None:
            sent.append(("setpoint", time_boot_ms, None))
            super().send_velocity(v, yaw, time_boot_ms)

        def snapshot(self) -> AutopilotState:
            self.state.landed_state_time = time.monotonic()
            return super().snapshot()

    vehicle = Recording()
    vehicle.params["MIS_TAKEOFF_ALT"] = (2.0, 0.0)
    r = _fly(vehicle, lidar, mission={"goal_ned_m": (2.0, 0.0, -4.0), "prestream_s": 1.0, "takeoff": True})
    assert r.outcome == "goal" and vehicle.caught_up >= lidar.sent - 1  # the link caught up on each frame
    commands = [i for i, s in enumerate(sent) if s[0] == "command"]
    assert [sent[i][1] for i in commands] == [MAV_CMD_COMPONENT_ARM_DISARM, MAV_CMD_NAV_TAKEOFF, MAV_CMD_DO_SET_MODE,
                                              MAV_CMD_DO_SET_MODE]  # the last: Hold at the goal
    for i in commands[:3]:
        stamp_us = sent[i][2]
        assert stamp_us is not None and sent[i + 1] == ("setpoint", stamp_us // 1000, None), sent[i - 1:i + 2]


def test_the_companion_decides_with_the_configured_shield() -> None:
    cfg = CompanionConfig.load(overrides={"mission": {"goal_ned_m": (2.0, 0.0, -2.0)},
                                          "policy": {"shield_closing_horizon_s": 0.5, "shield_repulsion": 0.25}})
    comp = Companion(cfg, Vehicle(), Lidar(), Forward())  # type: ignore[arg-type]
    assert comp.core.shield.params == cfg.policy.shield_params()
    assert (comp.core.shield.params.closing_horizon_s, comp.core.shield.params.repulsion) == (0.5, 0.25)


def test_unset_the_companion_decides_with_the_shield_the_weights_were_trained_with() -> None:
    class Trained(Forward):
        metadata = {"config": {"shield_closing_horizon_s": 0.25, "shield_repulsion": 1.0}}  # noqa: RUF012

    cfg = CompanionConfig.load(overrides={"mission": {"goal_ned_m": (2.0, 0.0, -2.0)}})
    comp = Companion(cfg, Vehicle(), Lidar(), Trained())  # type: ignore[arg-type]
    assert (comp.core.shield.params.closing_horizon_s, comp.core.shield.params.repulsion) == (0.25, 1.0)
