"""Observation (docs/design.md §6.1, §6.2): the six aux features, window membership and the builder.

Sector k's centre azimuth is 5k + 5/3 degrees (its middle ray, ray 3k + 1), so:
- goal cone ±15° around 0°: sectors 69, 70, 71, 0, 1, 2 (centres -13.3 … 11.7);
- left window 30°–90°: sectors 6 … 17 (31.7 … 86.7); right window -90°…-30°: 54 … 65.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from companion.core.lidar import pool_sectors
from companion.core.observation import AUX_NAMES, AuxFeatures, ObservationBuilder

MID = 2  # middle layer (pitch 0)
AHEAD = np.array([3.0, 0.0, 0.0])  # goal 3 m straight ahead


def open_pooled() -> np.ndarray:
    return np.full((5, 72), 5.0)


def aux(pooled: np.ndarray, goal: np.ndarray) -> dict[str, float]:
    values = AuxFeatures().compute(pooled, goal)
    assert values.shape == (6,)
    return dict(zip(AUX_NAMES, values.tolist(), strict=True))


# ---------------------------------------------------------------- windows


def test_window_cone_around_forward() -> None:
    w = AuxFeatures().window(math.radians(-15.0), math.radians(15.0))
    # k from ceil((-15 - 5/3)/5) = -3 to floor((15 - 5/3)/5) = 2, wrapped mod 72
    assert w == [69, 70, 71, 0, 1, 2]


def test_window_left_and_right() -> None:
    f = AuxFeatures()
    assert f.window(math.radians(30.0), math.radians(90.0)) == list(range(6, 18))
    assert f.window(math.radians(-90.0), math.radians(-30.0)) == list(range(54, 66))


def test_window_bounds_on_sector_centres_are_included() -> None:
    # [5/3, 155/3] deg = centres of sectors 0 and 10: both bounds included
    f = AuxFeatures()
    assert f.window(math.radians(5.0 / 3.0), math.radians(155.0 / 3.0)) == list(range(11))
    # just inside both bounds excludes them
    assert f.window(math.radians(5.0 / 3.0 + 1e-6), math.radians(155.0 / 3.0 - 1e-6)) == list(range(1, 10))


def test_goal_cone_with_bounds_on_centres_via_compute() -> None:
    # goal at 50/3 deg (centre of sector 3): cone [5/3, 95/3] = sectors 0..6 inclusive
    pooled = open_pooled()
    pooled[MID, 0] = 0.6  # lower bound: included
    pooled[MID, 71] = 0.4  # -10/3 deg: outside the cone
    az = math.radians(50.0 / 3.0)
    assert aux(pooled, np.array([2.0 * math.cos(az), 2.0 * math.sin(az), 0.0]))[
        "goal_clearance"
    ] == pytest.approx(0.6 / 5.0)
    pooled[MID, 6] = 0.55  # upper bound (95/3 deg): included
    assert aux(pooled, np.array([2.0 * math.cos(az), 2.0 * math.sin(az), 0.0]))[
        "goal_clearance"
    ] == pytest.approx(0.55 / 5.0)


# ---------------------------------------------------------------- aux features


def test_open_space_goal_ahead() -> None:
    # every range 5 m -> 5/5 = 1; not blocked (5 >= min(3, 1)); goal level -> pitch 0
    assert list(AuxFeatures().compute(open_pooled(), AHEAD)) == [1.0, 1.0, 1.0, 1.0, 0.0, 0.0]


def test_obstacle_in_goal_cone() -> None:
    pooled = open_pooled()
    pooled[MID, 2] = 0.8  # 11.7 deg: in the cone
    pooled[MID, 3] = 0.3  # 16.7 deg: outside the cone and below the left window (31.7)
    pooled[MID, 68] = 0.2  # -18.3 deg: outside the cone and the right window
    pooled[1, 0] = 0.1  # layer -7.5 deg: neither middle nor vertical layer
    m = aux(pooled, AHEAD)
    assert m["goal_clearance"] == pytest.approx(0.8 / 5.0)  # 0.16
    assert m["left_clearance"] == 1.0
    assert m["right_clearance"] == 1.0
    assert m["vertical_clearance"] == 1.0
    assert m["goal_blocked"] == 1.0  # 0.8 < min(3, 1) = 1


def test_cone_edges_minus_side() -> None:
    pooled = open_pooled()
    pooled[MID, 69] = 0.9  # -13.3 deg: in the cone
    assert aux(pooled, AHEAD)["goal_clearance"] == pytest.approx(0.18)


def test_obstacle_at_60_deg_left_from_raw_scan() -> None:
    scan = np.full((5, 216), 5.0)
    scan[MID, 36] = 1.2  # ray 36 = 36 * 5/3 = 60 deg -> sector 12 (centre 61.7 deg)
    pooled = pool_sectors(scan)
    assert pooled[MID, 12] == 1.2
    m = aux(pooled, AHEAD)
    assert m["left_clearance"] == pytest.approx(1.2 / 5.0)  # 0.24
    assert m["right_clearance"] == 1.0
    assert m["goal_clearance"] == 1.0
    assert m["goal_blocked"] == 0.0


def test_obstacle_at_60_deg_right_from_raw_scan() -> None:
    scan = np.full((5, 216), 5.0)
    scan[MID, 180] = 2.0  # ray 180 = 300 deg = -60 deg -> sector 60 (centre -58.3 deg)
    m = aux(pool_sectors(scan), AHEAD)
    assert m["right_clearance"] == pytest.approx(2.0 / 5.0)  # 0.4
    assert m["left_clearance"] == 1.0


def test_side_window_edges() -> None:
    pooled = open_pooled()
    pooled[MID, 5] = 0.1  # 26.7 deg: below 30, not left
    pooled[MID, 18] = 0.1  # 91.7 deg: above 90, not left
    pooled[MID, 53] = 0.1  # -93.3 deg: not right
    pooled[MID, 66] = 0.1  # -28.3 deg: not right
    m = aux(pooled, AHEAD)
    assert m["left_clearance"] == 1.0 and m["right_clearance"] == 1.0
    pooled[MID, 6] = 0.7  # 31.7 deg: left
    pooled[MID, 65] = 0.6  # -33.3 deg: right
    m = aux(pooled, AHEAD)
    assert m["left_clearance"] == pytest.approx(0.14)
    assert m["right_clearance"] == pytest.approx(0.12)


def test_goal_to_the_left_rotates_all_windows() -> None:
    # goal at +90 deg: cone [75, 105] -> sectors 15..20; left [120, 180] -> 24..35;
    # right [0, 60] -> 0..11, so an obstacle straight ahead is on the goal's right
    pooled = open_pooled()
    pooled[MID, 0] = 0.9  # 1.7 deg: right window
    pooled[MID, 15] = 0.7  # 76.7 deg: cone
    pooled[MID, 30] = 1.5  # 151.7 deg: left window
    pooled[MID, 23] = 0.2  # 116.7 deg: between cone and left window -> ignored
    m = aux(pooled, np.array([0.0, 2.0, 0.0]))
    assert m["goal_clearance"] == pytest.approx(0.14)
    assert m["right_clearance"] == pytest.approx(0.18)
    assert m["left_clearance"] == pytest.approx(0.3)
    assert m["goal_blocked"] == 1.0  # 0.7 < min(2, 1)
    assert m["goal_pitch_error"] == 0.0


def test_vertical_clearance_uses_outer_layers_in_the_cone() -> None:
    pooled = open_pooled()
    pooled[0, 1] = 1.5  # -15 deg layer, 6.7 deg: counts
    pooled[4, 70] = 1.1  # +15 deg layer, -8.3 deg: counts
    pooled[4, 3] = 0.1  # +15 deg layer, 16.7 deg: outside the cone
    pooled[1, 0] = 0.2  # -7.5 deg layer: not a vertical layer
    pooled[3, 0] = 0.3  # +7.5 deg layer: not a vertical layer
    m = aux(pooled, AHEAD)
    assert m["vertical_clearance"] == pytest.approx(1.1 / 5.0)  # min(1.5, 1.1) / 5
    assert m["goal_clearance"] == 1.0  # middle layer open
    assert m["goal_blocked"] == 0.0


@pytest.mark.parametrize(
    ("clearance", "goal_x", "blocked"),
    [
        (0.8, 3.0, 1.0),  # 0.8 < min(3, 1) = 1
        (1.0, 3.0, 0.0),  # 1.0 < 1.0 is false
        (0.8, 0.6, 0.0),  # 0.8 < min(0.6, 1) = 0.6 is false: the goal is in front of it
        (0.5, 0.6, 1.0),  # 0.5 < 0.6
        (0.6, 0.6, 0.0),  # equal is not blocked
    ],
)
def test_goal_blocked_distance_rule(clearance: float, goal_x: float, blocked: float) -> None:
    pooled = open_pooled()
    pooled[MID, 0] = clearance
    assert aux(pooled, np.array([goal_x, 0.0, 0.0]))["goal_blocked"] == blocked


@pytest.mark.parametrize(
    ("goal", "expected"),
    [
        ((3.0, 0.0, 3.0), 0.5),  # elevation pi/4 -> 0.25 pi / 0.5 pi
        ((1.0, 1.0, math.sqrt(2.0)), 0.5),  # horizontal sqrt(2), up sqrt(2): pi/4
        ((0.0, 0.0, -2.0), -1.0),  # straight down: -pi/2
        ((math.sqrt(3.0), 0.0, 1.0), 1.0 / 3.0),  # atan(1/sqrt 3) = pi/6
        ((2.0, -1.0, 0.0), 0.0),
    ],
)
def test_goal_pitch_error(goal: tuple[float, float, float], expected: float) -> None:
    assert aux(open_pooled(), np.array(goal))["goal_pitch_error"] == pytest.approx(expected, abs=1e-12)


# ---------------------------------------------------------------- builder


def test_builder_shapes_and_dtypes() -> None:
    obs = ObservationBuilder().build(open_pooled(), AHEAD, np.zeros(3))
    assert obs.lidar.shape == (2, 5, 72) and obs.lidar.dtype == np.float32
    assert obs.state.shape == (15,) and obs.state.dtype == np.float32
    single = ObservationBuilder(frame_stack=False).build(open_pooled(), AHEAD, np.zeros(3))
    assert single.lidar.shape == (1, 5, 72) and single.lidar.dtype == np.float32
    assert set(obs.as_dict()) == {"lidar", "state"}


def test_first_frame_is_duplicated_after_reset() -> None:
    b = ObservationBuilder()
    p = open_pooled()
    p[MID, 4] = 2.0
    obs = b.build(p, AHEAD, np.zeros(3))
    np.testing.assert_array_equal(obs.lidar[0], obs.lidar[1])
    assert obs.lidar[0, MID, 4] == np.float32(0.4)  # 2 / 5
    b.commit(p, np.array([0.1, 0.2, 0.3]))
    b.reset()
    q = open_pooled()
    obs = b.build(q, AHEAD, np.zeros(3))
    np.testing.assert_array_equal(obs.lidar[1], np.ones((5, 72), dtype=np.float32))  # not p
    np.testing.assert_array_equal(obs.state[6:9], np.zeros(3, dtype=np.float32))
    assert b.previous_pooled_m is None


def test_previous_frame_and_action_appear_after_commit() -> None:
    b = ObservationBuilder()
    p1 = open_pooled()
    p1[MID, 0] = 1.0
    p2 = open_pooled()
    p2[MID, 0] = 0.5
    b.build(p1, AHEAD, np.zeros(3))
    a1 = np.array([0.5, -0.25, 1.0])
    b.commit(p1, a1)
    obs = b.build(p2, AHEAD, np.zeros(3))
    assert obs.lidar[0, MID, 0] == np.float32(0.1)  # current: 0.5 / 5
    assert obs.lidar[1, MID, 0] == np.float32(0.2)  # previous: 1.0 / 5
    np.testing.assert_array_equal(obs.state[6:9], a1.astype(np.float32))


def test_build_does_not_advance_and_commit_copies() -> None:
    b = ObservationBuilder()
    p1 = open_pooled()
    a1 = np.array([0.1, 0.2, 0.3])
    b.commit(p1, a1)
    p1[MID, 0] = 0.05  # mutate after commit: the stored frame must not change
    a1[0] = 0.9
    p2 = open_pooled()
    first = b.build(p2, AHEAD, np.zeros(3))
    second = b.build(p2, AHEAD, np.zeros(3))
    np.testing.assert_array_equal(first.lidar, second.lidar)
    np.testing.assert_array_equal(first.state, second.state)
    assert first.lidar[1, MID, 0] == np.float32(1.0)
    np.testing.assert_array_equal(first.state[6:9], np.array([0.1, 0.2, 0.3], dtype=np.float32))


def test_state_layout() -> None:
    b = ObservationBuilder()
    pooled = open_pooled()
    pooled[MID, 67] = 0.8  # -23.3 deg
    pooled[MID, 0] = 0.3  # 1.7 deg: outside this goal's cone
    goal = np.array([2.0, -1.0, 0.5])
    vel = np.array([0.3, 0.0, -0.06])
    b.commit(open_pooled(), np.array([0.2, -0.4, 0.6]))
    s = b.build(pooled, goal, vel).state
    # goal / 5 = (0.4, -0.2, 0.1); v / 0.6 = (0.5, 0, -0.1); previous action; aux
    np.testing.assert_allclose(s[0:3], [0.4, -0.2, 0.1], rtol=1e-6)
    np.testing.assert_allclose(s[3:6], [0.5, 0.0, -0.1], rtol=1e-6)
    np.testing.assert_array_equal(s[6:9], np.array([0.2, -0.4, 0.6], dtype=np.float32))
    np.testing.assert_array_equal(s[9:15], AuxFeatures().compute(pooled, goal).astype(np.float32))
    # goal azimuth atan2(-1, 2) = -26.6 deg: cone [-41.6, -11.6] = sectors 64..69, so
    # sector 67 counts (0.8 / 5) and sector 0 does not
    assert s[9] == np.float32(0.16)
    assert s[13] == 1.0  # 0.8 < min(2.29, 1)
    # sector 0 (1.7 deg) lies 28.3 deg left of the goal: below the 30 deg left window
    assert s[10] == 1.0


def test_lidar_is_clipped_to_unit_range() -> None:
    pooled = open_pooled()
    pooled[0, 0] = 6.0  # above max range -> 1.0
    pooled[0, 1] = -0.1  # impossible, but clipped to 0
    obs = ObservationBuilder().build(pooled, AHEAD, np.zeros(3))
    assert obs.lidar[0, 0, 0] == 1.0 and obs.lidar[0, 0, 1] == 0.0
