"""``--goal mission``'s mission step (companion/service/mission.py, MissionLegs)."""

from __future__ import annotations

import math

import numpy as np
import pytest

from companion.core.leg_goal import LEG_GOAL
from companion.core.mission import Waypoint
from companion.service.mission import MissionLegs

WPS = (Waypoint(0, (20.0, 0.0, -2.0)), Waypoint(1, (20.0, 25.0, -2.0)), Waypoint(2, (0.0, 25.0, -2.0), 1.0))


def test_the_policy_gets_the_leg_goal_and_faces_it() -> None:
    legs = MissionLegs()
    s = legs.step(WPS, 0, 1, np.array([0.0, 0.0, -2.0]), 0.0, 0.3)
    np.testing.assert_allclose(s.goal_ned_m, (LEG_GOAL.lookahead_m, 0, -2))
    assert s.yaw_ned_rad == pytest.approx(0.0) and not s.reached
    s = legs.step(WPS, 0, 1, np.array([10.0, 1.0, -2.0]), 1.0, 0.0)
    np.testing.assert_allclose(s.goal_ned_m, (16.0, 0, -2))
    assert s.yaw_ned_rad == pytest.approx(math.atan2(-1.0, 6.0))


def test_an_item_is_reached_at_its_acceptance_radius_and_the_next_leg_starts_from_it() -> None:
    legs = MissionLegs()
    legs.step(WPS, 0, 1, np.array([0.0, 0.0, -2.0]), 0.0, 0.0)
    assert not legs.step(WPS, 0, 1, np.array([19.65, 0.0, -2.0]), 30.0, 0.0).reached  # 0.35 m > NAV_ACC_RAD
    assert legs.step(WPS, 0, 1, np.array([19.75, 0.1, -2.1]), 31.0, 0.0).reached
    # the next leg runs from item 0 (not from the vehicle): its carrot lies on the line x = 20
    s = legs.step(WPS, 1, 1, np.array([19.75, 0.1, -2.1]), 31.1, 0.0)
    np.testing.assert_allclose(s.goal_ned_m[:2], (20.0, 0.1 + LEG_GOAL.lookahead_m), atol=1e-9)
    assert s.yaw_ned_rad == pytest.approx(math.atan2(LEG_GOAL.lookahead_m, 0.25), abs=1e-6)
    # an item's own acceptance radius (param2) wins over NAV_ACC_RAD
    legs.step(WPS, 2, 1, np.array([20.0, 25.0, -2.0]), 80.0, 0.0)
    assert legs.step(WPS, 2, 1, np.array([0.8, 25.0, -2.0]), 120.0, 0.0).reached


def test_a_changed_mission_starts_its_leg_from_the_vehicle_and_a_close_goal_keeps_the_yaw() -> None:
    legs = MissionLegs()
    legs.step(WPS, 0, 1, np.array([0.0, 0.0, -2.0]), 0.0, 0.0)
    s = legs.step(WPS, 1, 2, np.array([5.0, 5.0, -2.0]), 1.0, 0.0)  # version 2: from where the vehicle is
    d = np.array([15.0, 20.0]) / 25.0
    np.testing.assert_allclose(s.goal_ned_m[:2], np.array([5.0, 5.0]) + d * LEG_GOAL.lookahead_m, atol=1e-9)
    near = legs.step(WPS, 1, 2, np.array([19.9, 24.6, -2.0]), 50.0, 1.23)
    assert near.yaw_ned_rad == pytest.approx(1.23)  # within 1 m of its goal: the yaw is held
