"""``--goal mission`` in the control loop (:class:`Companion` with :class:`MissionFollower`), against
the scripted vehicle and LiDAR of test_companion: the policy is given the leg goal, never farther
than the training goals, the vehicle is commanded to face it, each item is reported reached
(MISSION_ITEM_REACHED) before the next is made current, and the last one ends the flight."""

from __future__ import annotations

import math

import numpy as np

from companion.core import px4
from companion.core.leg_goal import LEG_GOAL
from companion.core.mission import Waypoint
from companion.service.config import CompanionConfig
from companion.service.control import Companion
from companion.service.mission import MissionSnapshot

from .test_companion import Lidar, Vehicle

WPS = (Waypoint(0, (12.0, 0.0, -2.0)), Waypoint(1, (12.0, 3.0, -2.0)))


class YawVehicle(Vehicle):
    """The scripted vehicle, also keeping the yaw of every setpoint."""

    def __init__(self) -> None:
        super().__init__()
        self.yaws: list[float] = []

    def send_velocity(self, v, yaw: float, time_boot_ms: int) -> None:
        self.yaws.append(float(yaw))
        super().send_velocity(v, yaw, time_boot_ms)


class FakeMission:
    """The mission client's surface: a fixed mission; what the follower sends is recorded, and a
    MISSION_SET_CURRENT shows in the vehicle's MISSION_CURRENT as the autopilot's answer would."""

    def __init__(self, vehicle: Vehicle) -> None:
        self.vehicle = vehicle
        self.sent: list[tuple[str, int]] = []

    def start(self) -> None:
        pass

    def close(self) -> None:
        pass

    def snapshot(self) -> MissionSnapshot:
        return MissionSnapshot(1, WPS, checked=True)

    def set_current(self, seq: int) -> None:
        self.sent.append(("MISSION_SET_CURRENT", seq))
        self.vehicle.state.mission_current = (seq, len(WPS))

    def item_reached(self, seq: int) -> None:
        self.sent.append(("MISSION_ITEM_REACHED", seq))


class GoalPilot:
    """Flies straight at the goal it is given (the observation's heading-frame goal vector) and
    keeps every goal distance it saw."""

    name, frames = "pilot", 2

    def __init__(self) -> None:
        self.goal_distances: list[float] = []

    def reset(self) -> None:
        pass

    def act(self, obs: dict[str, np.ndarray]) -> np.ndarray:
        g = obs["state"][:3] * 5.0  # goal_rel / goal_scale_m
        self.goal_distances.append(float(np.linalg.norm(g)))
        n = float(np.linalg.norm(g[:2]))
        a = np.zeros(3)
        if n > 1e-9:
            a[:2] = g[:2] / n
        return a


def test_the_mission_is_flown_leg_by_leg_with_the_leg_goal_and_the_mission_protocol() -> None:
    vehicle, pilot = YawVehicle(), GoalPilot()
    vehicle.state.mission_current = (0, len(WPS))
    cfg = CompanionConfig.load(overrides={"mission": {"goal_source": "mission", "prestream_s": 1.0,
                                                      "geofence_radius_m": 20.0},
                                          "link": {"command_timeout_s": 0.1}})
    comp = Companion(cfg, vehicle, Lidar(), pilot)  # type: ignore[arg-type]
    comp.mission = comp.follow.client = FakeMission(vehicle)  # type: ignore[assignment]
    r = comp.run()
    assert (r.outcome, r.exit_code) == ("goal", 0) and "mission complete (2 waypoints); hold" in r.reason
    assert comp.mission.sent == [("MISSION_ITEM_REACHED", 0), ("MISSION_SET_CURRENT", 1),
                                 ("MISSION_ITEM_REACHED", 1)]
    assert vehicle.modes_asked() == [px4.OFFBOARD, px4.AUTO_LOITER]
    # the 12 m leg: the policy is first given the carrot lookahead_m ahead, never a goal beyond 7 m
    assert abs(pilot.goal_distances[0] - LEG_GOAL.lookahead_m) < 1e-6
    assert max(pilot.goal_distances) <= LEG_GOAL.max_goal_distance_m + 1e-6
    # facing the goal: north along the first leg, then east along the second
    flown = [y for y, (_v, mode) in zip(vehicle.yaws, vehicle.setpoints, strict=True) if mode == px4.OFFBOARD]
    assert abs(flown[0]) < 1e-6 and abs(flown[-1] - math.pi / 2) < 0.2
    np.testing.assert_allclose(vehicle.state.position_ned_m[:2], WPS[1].ned_m[:2], atol=0.35)


def test_the_simulators_mission_goal_reports_the_item_being_flown_reached_once() -> None:
    vehicle, pilot = YawVehicle(), GoalPilot()
    vehicle.state.mission_current = (0, len(WPS))
    cfg = CompanionConfig.load(overrides={"mission": {"goal_source": "mission", "prestream_s": 1.0,
                                                      "geofence_radius_m": 20.0},
                                          "link": {"command_timeout_s": 0.1}})
    comp = Companion(cfg, vehicle, Lidar(), pilot)  # type: ignore[arg-type]
    mission = comp.mission = comp.follow.client = FakeMission(vehicle)  # type: ignore[assignment]

    def announce(v: Vehicle) -> None:  # uav-sim scores item 1 (on its true position) a little before us
        if ("MISSION_SET_CURRENT", 1) in mission.sent and not v.state.statustext_count \
                and np.linalg.norm(v.state.position_ned_m[:2] - WPS[1].ned_m[:2]) < 1.0:
            v.statustext("Episode goal: 2/2 legs 15.0 m 20 s")

    vehicle.on_setpoint = announce
    r = comp.run()
    assert (r.outcome, r.exit_code) == ("goal", 0) and "Episode goal" in r.reason
    assert mission.sent == [("MISSION_ITEM_REACHED", 0), ("MISSION_SET_CURRENT", 1), ("MISSION_ITEM_REACHED", 1)]


def test_waypoints_are_reached_within_the_autopilots_nav_acc_rad() -> None:
    """Without mission.acceptance_radius_m the radius is NAV_ACC_RAD as the vehicle answers it
    (2 m here): item 0 is reported reached about 2 m short of it, where 0.3 m would not."""
    for answer, configured, lo, hi in ((2.0, None, 1.5, 2.0), (2.0, 0.5, 0.0, 0.5)):
        vehicle, pilot = YawVehicle(), GoalPilot()
        vehicle.answers["NAV_ACC_RAD"] = answer
        vehicle.state.mission_current = (0, len(WPS))
        cfg = CompanionConfig.load(overrides={"mission": {"goal_source": "mission", "prestream_s": 1.0,
                                                          "geofence_radius_m": 20.0,
                                                          "acceptance_radius_m": configured},
                                              "link": {"command_timeout_s": 0.1}})
        comp = Companion(cfg, vehicle, Lidar(), pilot)  # type: ignore[arg-type]
        mission = comp.mission = comp.follow.client = FakeMission(vehicle)  # type: ignore[assignment]
        at: list[float] = []
        mission.item_reached = lambda seq, m=mission, v=vehicle, at=at: (  # type: ignore[method-assign]
            at.append(float(np.linalg.norm(v.state.position_ned_m - np.array(WPS[seq].ned_m)))),
            m.sent.append(("MISSION_ITEM_REACHED", seq)))
        r = comp.run()
        assert (r.outcome, r.exit_code) == ("goal", 0), r.reason
        assert lo < at[0] <= hi, (answer, configured, at)
