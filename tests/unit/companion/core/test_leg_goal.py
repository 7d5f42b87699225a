"""The intermediate goal along a long mission leg (companion/core/leg_goal.py)."""

from __future__ import annotations

import math

import numpy as np
import pytest

from companion.core.leg_goal import LEG_GOAL, LegGoal, LegGoalParams


def test_the_goal_is_lookahead_ahead_on_the_leg_and_never_farther_than_training_goals() -> None:
    leg = LegGoal((0, 0, -2), (30, 0, -2))
    g = leg.update((0, 0, -2), 0.0)
    np.testing.assert_allclose(g, (LEG_GOAL.lookahead_m, 0, -2))
    g = leg.update((10, 0, -2), 1.0)
    np.testing.assert_allclose(g, (10 + LEG_GOAL.lookahead_m, 0, -2))
    assert not leg.final
    # beside the leg (a detour): the carrot stays on the leg, at most max_goal_distance_m away
    g = leg.update((12, 5, -2), 2.0)
    np.testing.assert_allclose(leg.carrot_m, (18, 0, -2))
    assert math.hypot(6, 5) > LEG_GOAL.max_goal_distance_m
    assert np.linalg.norm(g - np.array([12, 5, -2])) == pytest.approx(LEG_GOAL.max_goal_distance_m)
    g = leg.update((12, 20, -2), 3.0)
    assert np.linalg.norm(g - np.array([12, 20, -2])) == pytest.approx(LEG_GOAL.max_goal_distance_m)
    direction = (leg.carrot_m - np.array([12, 20, -2])) / np.linalg.norm(leg.carrot_m - np.array([12, 20, -2]))
    np.testing.assert_allclose((g - np.array([12, 20, -2])) / LEG_GOAL.max_goal_distance_m, direction)


def test_the_carrot_never_moves_back_and_ends_at_the_item() -> None:
    leg = LegGoal((0, 0, 0), (20, 0, 0))
    leg.update((10, 0, 0), 0.0)
    carrot = leg.carrot_m.copy()
    leg.update((2, 0, 0), 0.1)  # pushed back by a detour
    np.testing.assert_allclose(leg.carrot_m, carrot)
    g = leg.update((16, 0, 0), 0.2)
    assert leg.final
    np.testing.assert_allclose(g, (20, 0, 0))  # the mission item itself
    g = leg.update((25, 0, 0), 0.3)  # past the end: still the item
    np.testing.assert_allclose(g, (20, 0, 0))


def test_a_stall_moves_the_carrot_on_past_the_obstruction() -> None:
    p = LegGoalParams(stall_s=2.0, stall_advance_m=2.0, stall_progress_m=0.3)
    leg = LegGoal((0, 0, 0), (30, 0, 0), p)
    stuck = np.array([4.0, 0.0, 0.0])
    t = 0.0
    leg.update(stuck, t)
    first = leg.carrot_m.copy()
    while t < 1.9:  # not long enough
        t += 0.1
        leg.update(stuck + np.array([0, 0.01 * t, 0]), t)
    np.testing.assert_allclose(leg.carrot_m, first)
    while t < 2.05:
        t += 0.1
        leg.update(stuck, t)
    assert leg.stall_advances == 1
    np.testing.assert_allclose(leg.carrot_m, first + np.array([2.0, 0, 0]))


def test_closing_on_the_carrot_is_not_a_stall_even_when_the_projection_stands_still() -> None:
    leg = LegGoal((0, 0, 0), (30, 0, 0), LegGoalParams(stall_s=2.0))
    for i in range(31):  # from 6 m beside the leg straight toward it at 1 m/s: along the leg, 0
        leg.update((0.0, 6.0 - 0.1 * i, 0.0), 0.1 * i)
    assert leg.stall_advances == 0
    np.testing.assert_allclose(leg.carrot_m, (LEG_GOAL.lookahead_m, 0, 0))


def test_no_stall_advance_once_the_carrot_is_the_item() -> None:
    leg = LegGoal((0, 0, 0), (5, 0, 0), LegGoalParams(stall_s=1.0))
    for i in range(100):
        g = leg.update((1, 0, 0), i * 0.1)
    assert leg.final and leg.stall_advances == 0
    np.testing.assert_allclose(g, (5, 0, 0))


def test_a_leg_of_zero_length_is_its_end() -> None:
    leg = LegGoal((3, 4, -2), (3, 4, -2))
    np.testing.assert_allclose(leg.update((0, 0, -2), 0.0), (3, 4, -2))
    assert leg.final


def test_altitude_follows_the_leg() -> None:
    leg = LegGoal((0, 0, -2), (20, 0, -4))
    g = leg.update((0, 0, -2), 0.0)
    np.testing.assert_allclose(g, (6 * 20 / math.hypot(20, 2), 0, -2 - 6 * 2 / math.hypot(20, 2)), atol=1e-9)


@pytest.mark.parametrize("bad", [(math.nan, 0, 0), (0, math.inf, 0), (1, 2)])
def test_bad_positions_are_refused(bad: tuple[float, ...]) -> None:
    with pytest.raises(ValueError, match="position"):
        LegGoal((0, 0, 0), (10, 0, 0)).update(bad, 0.0)
    with pytest.raises(ValueError, match="end"):
        LegGoal((0, 0, 0), bad)


@pytest.mark.parametrize("field", ["lookahead_m", "max_goal_distance_m", "stall_s", "stall_progress_m",
                                   "stall_advance_m"])
@pytest.mark.parametrize("value", [0.0, -1.0, math.nan, math.inf])
def test_bad_parameters_are_refused_by_name(field: str, value: float) -> None:
    with pytest.raises(ValueError, match=field):
        LegGoalParams(**{field: value})


def test_nan_time_is_refused() -> None:
    with pytest.raises(ValueError, match="time"):
        LegGoal((0, 0, 0), (10, 0, 0)).update((0, 0, 0), math.nan)
