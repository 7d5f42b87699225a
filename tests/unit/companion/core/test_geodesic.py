"""The detour term of the progress reward (companion/core/geodesic.py) and the env's use of it."""

from __future__ import annotations

import math

import numpy as np
import pytest

from companion.core.geodesic import DetourField
from companion.core.spec import REWARD

KW = {"fence_half_m": 5.0, "clearance_m": REWARD.detour_clearance_m, "blocked_cost": REWARD.detour_blocked_cost,
      "cell_m": REWARD.detour_cell_m}


def test_the_16_neighbour_search_on_a_clear_grid_is_the_lattice_distance() -> None:
    from companion.core.geodesic import cost_to_go, lattice_distance

    g = cost_to_go(np.ones((41, 41)), 13, 22, -1, -1, neighbours=16)
    assert np.abs(g - lattice_distance(41, 13, 22)).max() < 1e-9
    i, j = np.meshgrid(np.arange(41) - 13, np.arange(41) - 22, indexing="ij")
    euclid = np.hypot(i, j)
    far = euclid > 10
    assert np.all(g[far] >= euclid[far] - 1e-9) and np.all(g[far] <= 1.0275 * euclid[far])
    with pytest.raises(ValueError, match="neighbours"):
        cost_to_go(np.ones((5, 5)), 0, 0, -1, -1, neighbours=4)


def test_no_cylinders_no_detour_anywhere() -> None:
    field = DetourField(np.zeros((0, 2)), np.zeros(0), np.array([0.3, -3.5]), **KW)
    inner = field.grid_m[10:-10, 10:-10]  # away from the fence's blocked band
    assert inner.max() == pytest.approx(0.0, abs=1e-9)
    rng = np.random.default_rng(0)
    for xy in rng.uniform(-4.0, 4.0, (50, 2)):
        assert field.detour_m(xy) == pytest.approx(0.0, abs=1e-9)


def test_a_cylinder_on_the_straight_line_costs_the_way_around_it() -> None:
    goal = np.array([0.0, -3.0])
    field = DetourField(np.array([[0.0, 0.0]]), np.array([0.5]), goal, **KW)
    start = np.array([0.0, 3.0])
    detour = field.detour_m(start)
    # the way around a disc of radius R = 0.5 + clearance, tangent to tangent: 2·sqrt(9 - R²) + R·(π - 2·acos(R/3))
    r = 0.5 + KW["clearance_m"]
    around = 2.0 * math.sqrt(9.0 - r * r) + r * (math.pi - 2.0 * math.acos(r / 3.0))
    # the grid's way is no shorter than that, and longer by at most the 16-neighbour metric's 2.7 %
    # over the whole way (the straight line it is measured against runs along a grid axis), plus a cell
    assert around - 6.0 - 0.01 <= detour <= 1.0275 * around - 6.0 + KW["cell_m"]
    # a point off to the side with a clear line to the goal has none
    assert field.detour_m(np.array([2.5, 0.0])) == pytest.approx(0.0, abs=1e-9)


def test_a_gap_narrower_than_twice_the_clearance_is_closed_a_wider_one_open() -> None:
    goal = np.array([0.0, -3.0])
    start = np.array([0.0, 3.0])
    c = KW["clearance_m"]
    for gap, closed in ((1.6 * c, True), (2.8 * c, False)):
        half = 0.3 + gap / 2.0  # two cylinders of radius 0.3 either side of x = 0, gap wide
        wall = np.array([[-half, 0.0], [half, 0.0]] + [[s * (half + 0.6 * k), 0.0] for s in (-1, 1) for k in range(1, 7)])
        field = DetourField(wall, np.full(len(wall), 0.3), goal, **KW)
        detour = field.detour_m(start)
        if closed:
            assert detour > 1.0, gap
        else:
            assert detour == pytest.approx(0.0, abs=0.05), gap


def test_the_detour_is_continuous_between_cell_centres() -> None:
    field = DetourField(np.array([[0.0, 0.0]]), np.array([0.5]), np.array([0.0, -3.0]), **KW)
    ys = np.linspace(0.9, 3.0, 400)
    values = np.array([field.detour_m(np.array([0.05, y])) for y in ys])
    assert np.all(np.isfinite(values)) and values.min() >= 0.0
    step = np.abs(np.diff(values)).max()
    assert step < 0.05  # 400 points over 2.1 m: no jump where the bilinear weights change cells


@pytest.mark.parametrize("field,value", [("cell_m", 0.0), ("clearance_m", float("nan")),
                                         ("blocked_cost", -1.0), ("fence_half_m", float("inf"))])
def test_bad_parameters_name_the_field(field: str, value: float) -> None:
    kw = dict(KW, **{field: value})
    with pytest.raises(ValueError, match=rf"detour\.{field}"):
        DetourField(np.zeros((0, 2)), np.zeros(0), np.zeros(2), **kw)
    with pytest.raises(ValueError, match=r"detour\.goal_xy_m"):
        DetourField(np.zeros((0, 2)), np.zeros(0), np.array([np.nan, 0.0]), **KW)


def test_the_env_pays_progress_on_distance_plus_detour_and_it_telescopes() -> None:
    """Flown into b's instance-1 cluster (the test layout the from-scratch actors stall in), the
    progress terms sum to k_p × the fall of (distance + detour) with detour_progress, and of the
    distance alone without it, episode start to end."""
    from simulator.world.env import UAVNavEnv

    totals = {}
    for detour in (False, True):
        env = UAVNavEnv(scenario="b", instance=1, split="test", detour_progress=detour, reward_terms_in_info=True)
        env.reset(options={"episode_seed": 3})
        start = env.core.last.goal_distance_m + env.detour_m()
        if detour:
            assert env.detour_m() > 0.5  # the way round that cluster is longer than the line
        else:
            assert env.detour_m() == 0.0
        paid = 0.0
        for _ in range(90):
            _, _, term, trunc, info = env.step(np.array([0.0, 1.0, 0.0]))
            paid += info["reward_terms"]["progress"]
            if term or trunc:
                break
        end = env.core.last.goal_distance_m + env.detour_m()
        assert paid == pytest.approx(REWARD.progress_gain * (start - end), rel=1e-6, abs=1e-6)
        totals[detour] = paid
        env.close()
    assert totals[True] != pytest.approx(totals[False])
