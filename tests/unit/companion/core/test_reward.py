"""Reward terms (docs/design.md §8): every term against a value worked out by hand."""

from __future__ import annotations

import math
from itertools import pairwise

import numpy as np
import pytest

from companion.core import reward

ABS = 1e-9


def open_ranges() -> np.ndarray:
    return np.full((5, 72), 5.0)


# ---------------------------------------------------------------- progress


@pytest.mark.parametrize(
    ("prev", "now", "expected"),
    [
        (3.0, 2.9, 12.0),  # 120 * 0.1
        (2.0, 2.05, -6.0),  # 120 * -0.05: moving away is penalised
        (1.0, 1.0, 0.0),
    ],
)
def test_progress(prev: float, now: float, expected: float) -> None:
    assert reward.progress(prev, now) == pytest.approx(expected, abs=ABS)


# ---------------------------------------------------------------- obstacle


def test_effective_clearance_static_is_the_minimum_range() -> None:
    l = open_ranges()
    l[2, 10] = 0.6
    l[0, 3] = 0.9
    assert reward.effective_clearance_m(l, l) == pytest.approx(0.6, abs=ABS)


def test_effective_clearance_approaching_sector() -> None:
    # l: 0.82 -> 0.80 in one decision: l̇ = -0.02 / (1/30) = -0.6 m/s
    # predicted = 0.8 + (-0.6) * 0.45 = 0.8 - 0.27 = 0.53
    l, lp = open_ranges(), open_ranges()
    l[2, 5], lp[2, 5] = 0.8, 0.82
    assert reward.effective_clearance_m(l, lp) == pytest.approx(0.53, abs=ABS)


def test_effective_clearance_approaching_beats_a_closer_static_sector() -> None:
    # static 0.5; approaching 0.61 -> 0.60: l̇ = -0.3, predicted 0.6 - 0.135 = 0.465 < 0.5
    l, lp = open_ranges(), open_ranges()
    l[2, 0] = lp[2, 0] = 0.5
    l[1, 40], lp[1, 40] = 0.6, 0.61
    assert reward.effective_clearance_m(l, lp) == pytest.approx(0.465, abs=ABS)


def test_effective_clearance_receding_sector_is_not_credited() -> None:
    # 0.4 -> 0.5: l̇ = +3 m/s, min(l̇, 0) = 0 -> predicted = l = 0.5 (not 0.5 + 1.35)
    l, lp = open_ranges(), open_ranges()
    l[2, 0], lp[2, 0] = 0.5, 0.4
    assert reward.effective_clearance_m(l, lp) == pytest.approx(0.5, abs=ABS)


@pytest.mark.parametrize(
    ("clearance", "expected"),
    [
        (0.35, 0.8 * math.log(0.5)),  # 0.35 / 0.7 = 0.5 -> 0.8 * -0.693147 = -0.554518
        (0.7, 0.0),  # ratio 1
        (2.0, 0.0),  # ratio clipped to 1
        (0.01, 0.8 * math.log(0.05)),  # 0.0143 clipped up to ε = 0.05 -> -2.396586
        (-0.2, 0.8 * math.log(0.05)),  # predicted clearance can go negative: still ε
        (0.035, 0.8 * math.log(0.05)),  # exactly ε: 0.035 / 0.7 = 0.05
    ],
)
def test_obstacle(clearance: float, expected: float) -> None:
    assert reward.obstacle(clearance) == pytest.approx(expected, abs=ABS)


def test_obstacle_hand_numbers() -> None:
    assert reward.obstacle(0.35) == pytest.approx(-0.554518, abs=1e-6)
    assert reward.obstacle(0.0) == pytest.approx(-2.396586, abs=1e-6)


# ---------------------------------------------------------------- stability, shield


def test_stability() -> None:
    # Δv = (0.3, 0.4, 0.1): ‖Δv_xy‖ = 0.5, |Δv_z| = 0.1 -> -0.12 * (0.5 + 1.2 * 0.1) = -0.0744
    assert reward.stability([0.3, 0.4, 0.1], [0.0, 0.0, 0.0]) == pytest.approx(-0.0744, abs=ABS)
    # Δv = (0.1 - 0.4, 0.2 - 0.6, -0.2 - 0) = (-0.3, -0.4, -0.2) -> -0.12 * (0.5 + 0.24) = -0.0888
    assert reward.stability([0.1, 0.2, -0.2], [0.4, 0.6, 0.0]) == pytest.approx(-0.0888, abs=ABS)
    assert reward.stability([0.2, 0.1, 0.0], [0.2, 0.1, 0.0]) == 0.0


def test_shield_penalty() -> None:
    # -0.35 * 0.2 = -0.07
    assert reward.shield(0.2) == pytest.approx(-0.07, abs=ABS)
    assert reward.shield(0.0) == 0.0


# ---------------------------------------------------------------- action smoothness


@pytest.mark.parametrize(
    ("a", "b", "expected"),
    [
        ((0.5, 0.0, 0.0), (0.5, 0.0, 0.0), 0.0),  # no change
        ((0.5, 0.03, 0.0), (0.5, 0.0, 0.0), 0.0),  # ‖Δa‖ = 0.03 inside the 0.05 dead zone
        # Δa = (0, 0.4, 0): -0.08 * (0.4 - 0.05) = -0.028; cos = 0.22 / (√0.34 √0.26) = 0.74 > 0
        ((0.5, 0.3, 0.0), (0.5, -0.1, 0.0), -0.028),
        # full reverse: ‖Δa‖ = 2 -> 0.08 * 1.95 = 0.156; cos = -1 -> 0.06; total -0.216
        ((-1.0, 0.0, 0.0), (1.0, 0.0, 0.0), -0.216),
        # orthogonal: ‖Δa‖ = √2 -> 0.08 * (1.414214 - 0.05) = 0.109137; cos 0 -> no reverse
        ((0.0, 1.0, 0.0), (1.0, 0.0, 0.0), -0.109137),
        # cos = -0.6 -> 0.06 * 0.6 = 0.036; ‖Δa‖ = ‖(-1.6, 0.8, 0)‖ = √3.2 = 1.788854
        #   -> 0.08 * 1.738854 = 0.139108; total -0.175108
        ((-0.6, 0.8, 0.0), (1.0, 0.0, 0.0), -0.175108),
        # first step (a_prev = 0): ‖Δa‖ = 0.5 -> -0.08 * 0.45 = -0.036; cos = 0 / ε = 0
        ((0.5, 0.0, 0.0), (0.0, 0.0, 0.0), -0.036),
    ],
)
def test_action_smoothness(a: tuple[float, ...], b: tuple[float, ...], expected: float) -> None:
    assert reward.action_smoothness(np.array(a), np.array(b)) == pytest.approx(expected, abs=1e-6)


def test_action_reverse_term_alone() -> None:
    # small reversal inside the dead zone: a = (0.01, 0, 0), b = (-0.01, 0, 0): ‖Δa‖ = 0.02 < 0.05
    # cos = -1e-4 / (1e-4 + 1e-8) = -0.9999 -> -0.06 * 0.9999 = -0.059994
    assert reward.action_smoothness(np.array([0.01, 0, 0]), np.array([-0.01, 0, 0])) == pytest.approx(
        -0.06 * 1e-4 / (1e-4 + 1e-8), abs=1e-12
    )


# ---------------------------------------------------------------- time, terminal


@pytest.mark.parametrize(
    ("distance", "speed", "expected"),
    [
        (2.0, 0.05, -0.2),  # far and slow: time + hover
        (2.0, 0.3, -0.1),  # moving
        (0.4, 0.0, -0.1),  # near the goal: hovering is allowed
        (0.45, 0.0, -0.1),  # d > 0.45 is strict
        (2.0, 0.12, -0.1),  # ‖v‖ < 0.12 is strict
    ],
)
def test_time_and_stagnation(distance: float, speed: float, expected: float) -> None:
    assert reward.time_and_stagnation(distance, speed) == pytest.approx(expected, abs=ABS)


@pytest.mark.parametrize(
    ("outcome", "expected"), [("goal", 200.0), ("collision", -150.0), (None, 0.0), ("timeout", 0.0)]
)
def test_terminal(outcome: str | None, expected: float) -> None:
    assert reward.terminal(outcome) == expected


# ---------------------------------------------------------------- whole step


def test_step_reward_every_term_and_total() -> None:
    l, lp = open_ranges(), open_ranges()
    l[2, 0], lp[2, 0] = 0.5, 0.52
    terms = reward.step_reward(
        prev_distance_m=3.0,
        distance_m=2.99,
        sector_ranges_m=l,
        prev_sector_ranges_m=lp,
        velocity_m_s=np.array([0.3, 0.4, 0.1]),
        prev_velocity_m_s=np.zeros(3),
        shield_correction_m_s=0.2,
        action=np.array([0.5, 0.3, 0.0]),
        prev_action=np.array([0.5, -0.1, 0.0]),
        outcome="collision",
    )
    # progress 120 * 0.01 = 1.2
    assert terms.progress == pytest.approx(1.2, abs=ABS)
    # l̇ = -0.02 * 30 = -0.6; c = 0.5 - 0.27 = 0.23; 0.8 * ln(0.23 / 0.7) = 0.8 * -1.113001 = -0.890401
    assert terms.obstacle == pytest.approx(-0.890401, abs=1e-6)
    assert terms.stability == pytest.approx(-0.0744, abs=ABS)
    assert terms.shield == pytest.approx(-0.07, abs=ABS)
    assert terms.action == pytest.approx(-0.028, abs=ABS)
    # ‖v‖ = √0.26 = 0.51 ≥ 0.12: no hover penalty
    assert terms.time == pytest.approx(-0.1, abs=ABS)
    assert terms.terminal == -150.0
    # 1.2 - 0.890401 - 0.0744 - 0.07 - 0.028 - 0.1 - 150 = -149.962801
    assert terms.total == pytest.approx(-149.962801, abs=1e-6)
    assert terms.total == pytest.approx(sum(terms.as_dict().values()), abs=1e-12)
    assert set(terms.as_dict()) == {
        "progress",
        "obstacle",
        "stability",
        "shield",
        "action",
        "time",
        "terminal",
        "altitude",
        "vertical_progress",
    }


def test_step_reward_hover_case() -> None:
    # far (d = 2), slow (‖v‖ = 0.05): time -0.2; nothing else moves, open space, goal not reached
    v = np.array([0.05, 0.0, 0.0])
    terms = reward.step_reward(
        prev_distance_m=2.0,
        distance_m=2.0,
        sector_ranges_m=open_ranges(),
        prev_sector_ranges_m=open_ranges(),
        velocity_m_s=v,
        prev_velocity_m_s=v,
        shield_correction_m_s=0.0,
        action=np.array([0.1, 0.0, 0.0]),
        prev_action=np.array([0.1, 0.0, 0.0]),
        outcome=None,
    )
    assert terms.as_dict() == pytest.approx(
        {
            "progress": 0.0,
            "obstacle": 0.0,
            "stability": 0.0,
            "shield": 0.0,
            "action": 0.0,
            "time": -0.2,
            "terminal": 0.0,
            "altitude": 0.0,
            "vertical_progress": 0.0,
        },
        abs=ABS,
    )
    assert terms.total == pytest.approx(-0.2, abs=ABS)


def test_altitude_term_is_off_by_default_and_linear_in_the_height_error() -> None:
    from dataclasses import replace

    assert reward.altitude(0.3) == 0.0  # the paper's reward has no such term
    p = replace(reward.REWARD, altitude_gain=0.5)
    assert reward.altitude(0.25, p) == pytest.approx(-0.25)  # 0.5 x 0.25 m / 0.5 m
    assert reward.altitude(-0.5, p) == pytest.approx(-0.5)  # below or above the goal alike
    kwargs = dict(prev_distance_m=2.0, distance_m=2.0, sector_ranges_m=open_ranges(),
                  prev_sector_ranges_m=open_ranges(), velocity_m_s=np.zeros(3), prev_velocity_m_s=np.zeros(3),
                  shield_correction_m_s=0.0, action=np.zeros(3), prev_action=np.zeros(3), outcome=None,
                  goal_vertical_m=0.25)
    assert reward.step_reward(**kwargs).altitude == 0.0
    terms = reward.step_reward(**kwargs, p=p)
    assert terms.altitude == pytest.approx(-0.25)
    assert terms.total == pytest.approx(sum(terms.as_dict().values()), abs=1e-12)


def test_vertical_progress_is_off_by_default_and_pays_the_fall_of_the_height_error() -> None:
    from dataclasses import replace

    assert reward.vertical_progress(0.3, 0.2) == 0.0  # the paper's reward has no such term
    p = replace(reward.REWARD, vertical_progress_gain=400.0)
    assert reward.vertical_progress(0.30, 0.29, p) == pytest.approx(4.0)  # 1 cm closer: +400 x 0.01
    assert reward.vertical_progress(-0.30, -0.31, p) == pytest.approx(-4.0)  # below the goal, sinking
    assert reward.vertical_progress(0.01, -0.01, p) == pytest.approx(0.0)  # crossing the goal height
    # a difference of a potential: an episode's sum is k (|dz_0| - |dz_T|) whatever the path
    path = [0.1, 0.25, -0.2, 0.05, 0.4, 0.0]
    total = sum(reward.vertical_progress(a, b, p) for a, b in pairwise(path))
    assert total == pytest.approx(400.0 * (abs(path[0]) - abs(path[-1])))
    kwargs = dict(prev_distance_m=2.0, distance_m=2.0, sector_ranges_m=open_ranges(),
                  prev_sector_ranges_m=open_ranges(), velocity_m_s=np.zeros(3), prev_velocity_m_s=np.zeros(3),
                  shield_correction_m_s=0.0, action=np.zeros(3), prev_action=np.zeros(3), outcome=None,
                  goal_vertical_m=0.20, prev_goal_vertical_m=0.25)
    assert reward.step_reward(**kwargs).vertical_progress == 0.0
    terms = reward.step_reward(**kwargs, p=p)
    assert terms.vertical_progress == pytest.approx(20.0)
    assert terms.altitude == 0.0
    assert terms.total == pytest.approx(sum(terms.as_dict().values()), abs=1e-12)
