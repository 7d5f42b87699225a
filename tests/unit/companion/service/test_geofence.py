"""Goals and mission items: finite and inside the geofence, or refused (exit 2) before anything
arms; a mission refused in flight never becomes a goal (Hold, exit 2)."""

from __future__ import annotations

import math

import pytest

from companion.core import px4
from companion.core.errors import ConfigError
from companion.core.mission import (
    FRAME_GLOBAL_RELATIVE_ALT_INT,
    FRAME_LOCAL_NED,
    NAV_LAND,
    NAV_WAYPOINT,
    Home,
    MissionItem,
    refusal,
    waypoints,
)
from companion.service.config import CompanionConfig, MissionConfig
from companion.service.control import EXIT_CODES, Companion
from companion.service.mission import MissionClient, MissionSnapshot
from companion.service.setup import (
    MAV_CMD_COMPONENT_ARM_DISARM,
    Finish,
    Observation,
    SetupSequencer,
)

from .test_companion import Lidar, Vehicle
from .test_companion_mission import FakeMission

FENCE = MissionConfig().geofence
HOME = Home(47.397742, 8.545594, 488.0, (0.0, 0.0, 0.0))


def _local(seq: int, n: float, e: float, d: float, command: int = NAV_WAYPOINT) -> MissionItem:
    return MissionItem(seq, FRAME_LOCAL_NED, command, 0, 0, 0, 0, round(n * 1e4), round(e * 1e4), d)


def test_default_fence_covers_the_arena_and_nothing_far() -> None:
    assert (FENCE.radius_m, FENCE.min_alt_m, FENCE.max_alt_m) == (7.5, 0.5, 4.0)
    for ok in ((4.5, 0, -2), (5.0, 5.0, -2.0), (-3.5, 3.0, -0.5), (0, 0, -4)):  # corners of the 10 m square
        assert FENCE.check(ok) is None, ok
    for bad, words in (((math.nan, 0, -2), "not finite"), ((math.inf, 0, -2), "not finite"),
                       ((1e9, 0, -2), "geofence_radius_m"), ((6, 6, -2), "geofence_radius_m"),
                       ((1, 1, 2), "geofence_min_alt_m"), ((1, 1, -9), "geofence_max_alt_m")):
        why = FENCE.check(bad)
        assert why is not None and words in why, (bad, why)


@pytest.mark.parametrize("goal", [(math.nan, 0.0, -2.0), (math.inf, 0.0, -2.0), (1e9, 0.0, -2.0), (0.0, 0.0, 1.0)])
def test_config_refuses_a_goal_outside_the_fence(goal: tuple[float, float, float]) -> None:
    with pytest.raises(ConfigError, match="goal_ned_m"):
        CompanionConfig.load(overrides={"mission": {"goal_ned_m": goal}})


def test_the_reach_is_a_setting() -> None:
    cfg = CompanionConfig.load(overrides={"mission": {"goal_ned_m": (40.0, 0.0, -10.0), "geofence_radius_m": 60.0,
                                                      "geofence_max_alt_m": 20.0}})
    assert cfg.mission.goal_ned_m == (40.0, 0.0, -10.0)
    for bad in ({"geofence_radius_m": math.inf}, {"geofence_radius_m": 0.0},
                {"geofence_min_alt_m": 5.0, "geofence_max_alt_m": 4.0}):
        with pytest.raises(ConfigError, match="geofence"):
            CompanionConfig.load(overrides={"mission": bad})


@pytest.mark.parametrize(("section", "field"), [("watchdog", "lidar_hold_s"), ("watchdog", "state_hold_s"),
                                                ("watchdog", "heartbeat_lost_s"), ("link", "command_timeout_s"),
                                                ("mission", "wait_mission_s"), ("obstacle_distance", "rate_hz")])
@pytest.mark.parametrize("value", [math.inf, math.nan, 1e300])
def test_no_threshold_is_switched_off_by_an_infinite_value(section: str, field: str, value: float) -> None:
    with pytest.raises(ConfigError, match=rf"companion\.{section}\.{field}"):
        CompanionConfig.load(overrides={section: {field: value}})


def test_mission_refusal_names_the_item() -> None:
    good = [_local(0, 2, 0, -2), _local(1, 2, 2, -2)]
    assert refusal(good, waypoints(good, HOME)[0], HOME, FENCE) is None
    far = [_local(0, 2, 0, -2), _local(1, 200, 0, -2)]
    why = refusal(far, waypoints(far, HOME)[0], HOME, FENCE)
    assert why is not None and why.startswith("mission item 1:") and "geofence_radius_m" in why
    nan_alt = [_local(0, 2, 0, -2), _local(1, 2, 2, math.nan)]
    assert "item 1" in refusal(nan_alt, waypoints(nan_alt, HOME)[0], HOME, FENCE) and \
        "not finite" in refusal(nan_alt, waypoints(nan_alt, HOME)[0], HOME, FENCE)
    # a global item 1 km north of home, 2 m up
    far_global = [MissionItem(0, FRAME_GLOBAL_RELATIVE_ALT_INT, NAV_WAYPOINT, 0, 0, 0, 0,
                              round((HOME.lat_deg + 0.009) * 1e7), round(HOME.lon_deg * 1e7), 2.0)]
    assert "mission item 0" in refusal(far_global, waypoints(far_global, HOME)[0], HOME, FENCE)
    # NAV_LAND with NaN position lands at the last waypoint: not a refusal
    land_here = [_local(0, 2, 0, -2), MissionItem(1, FRAME_LOCAL_NED, NAV_LAND, 0, 0, 0, 0, 0, 0, math.nan)]
    assert refusal(land_here, waypoints(land_here, HOME)[0], HOME, FENCE) is None


def test_the_mission_client_publishes_a_refused_mission_without_waypoints() -> None:
    client = MissionClient(link=None, fence=FENCE)  # type: ignore[arg-type]  # publish needs no link
    client.publish([_local(0, 2, 0, -2)], None)
    first = client.snapshot()
    assert len(first.waypoints) == 1 and first.refused is None and first.checked
    client.publish([_local(0, 2, 0, -2), _local(1, 1e6, 0, -2)], None)
    refused = client.snapshot()
    assert refused.waypoints == () and "mission item 1" in refused.refused and refused.version == first.version + 1
    client.publish([_local(0, -1, -1, -2)], None)  # a good upload after it is flown again
    again = client.snapshot()
    assert again.refused is None and again.waypoints[0].ned_m == (-1.0, -1.0, -2.0)


def test_the_sequencer_never_arms_for_a_refused_mission() -> None:
    seq = SetupSequencer(MissionConfig(takeoff=True, goal_source="mission"), pace_s=1.0, max_tries=3)
    base = {"heartbeat_time": 0.0, "custom_mode": px4.AUTO_LOITER, "takeoff_alt_param_m": 2.0,
            "acceptance_param_m": 0.3}
    acts = seq.step(Observation(now=0.0, mission_checked=False, **base))
    assert not acts  # the first ARM waits for the first download
    acts = seq.step(Observation(now=0.1, mission_checked=True, mission_refused="mission item 1: far", **base))
    assert acts == [Finish("refused", "mission item 1: far; not flown")]
    assert EXIT_CODES["refused"] == 2
    seq = SetupSequencer(MissionConfig(takeoff=True, goal_source="mission"), pace_s=1.0, max_tries=3)
    seq.step(Observation(now=0.0, mission_checked=False, **base))
    acts = seq.step(Observation(now=0.2, mission_checked=True, **base))
    assert [a.command for a in acts if hasattr(a, "command")] == [MAV_CMD_COMPONENT_ARM_DISARM]


class _RefusedInFlight(FakeMission):
    """The mission client's surface: a good mission until the vehicle has flown
    ``good_setpoints`` OFFBOARD setpoints toward it, then a re-upload refused (an item 1,000 km
    out) as MissionClient.publish makes it."""

    good_setpoints = 5

    def snapshot(self) -> MissionSnapshot:
        flown = sum(mode == px4.OFFBOARD for _v, mode in self.vehicle.setpoints)
        if flown < self.good_setpoints:
            return super().snapshot()
        return MissionSnapshot(2, (), (), None, "mission item 0: (1e+06, 0, -2) is far", True)


def test_a_mission_refused_in_flight_holds_and_never_becomes_the_goal() -> None:
    vehicle = Vehicle()
    vehicle.state.mission_current = (0, 2)
    cfg = CompanionConfig.load(overrides={"mission": {"goal_source": "mission", "prestream_s": 1.0,
                                                      "geofence_radius_m": 20.0},
                                          "link": {"command_timeout_s": 0.1},
                                          "policy": {"name": "goal-shield"}})
    from policies.baselines.goal_shield import GoalShieldPolicy

    comp = Companion(cfg, vehicle, Lidar(), GoalShieldPolicy())  # type: ignore[arg-type]
    mission = comp.mission = comp.follow.client = _RefusedInFlight(vehicle)  # type: ignore[assignment]
    r = comp.run()
    assert (r.outcome, r.exit_code) == ("refused", 2) and "mission item 0" in r.reason
    assert EXIT_CODES["refused"] == 2
    assert vehicle.modes_asked() == [px4.OFFBOARD, px4.AUTO_LOITER]  # Hold asked for on the refusal
    flown = [v for v, mode in vehicle.setpoints if mode == px4.OFFBOARD]
    # no setpoint toward anything after the refusal: the flight ends on the snapshot that shows it
    assert len(flown) == mission.good_setpoints
    assert not any(name == "MISSION_ITEM_REACHED" for name, _seq in mission.sent)
