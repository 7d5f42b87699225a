"""The scripted baselines: geometry of their pieces, and each one reaches the goal on ``empty``."""

from __future__ import annotations

import itertools
import math

import numpy as np
import pytest

from companion.core.spec import LIDAR, OBSERVATION
from policies.baselines.apf import AdaptiveApfPolicy
from policies.baselines.common import SECTOR_XY, obstacle_points_xy, planar_ranges_m
from policies.baselines.rrt_dwa import RrtDwaPolicy, _segment_clear, rrt_path
from policies.evaluation.methods import make_policy
from policies.evaluation.rollout import run_episode
from simulator.world.env import UAVNavEnv


def _obs(goal_rel_m=(3.0, 0.0, 0.0), ranges_m: np.ndarray | None = None, v=(0.0, 0.0, 0.0)) -> dict:
    lidar = np.ones((2, LIDAR.n_layers, LIDAR.sectors_per_layer), np.float32)
    if ranges_m is not None:
        lidar[:, :, :] = (np.asarray(ranges_m) / LIDAR.max_range_m)[None, None, :]
    state = np.zeros(OBSERVATION.state_dim, np.float32)
    state[0:3] = np.asarray(goal_rel_m) / OBSERVATION.goal_scale_m
    state[3:6] = np.asarray(v) / OBSERVATION.velocity_scale_m_s
    return {"lidar": lidar, "state": state}


def _wall_ahead(distance_m: float, half_width_deg: float = 30.0) -> np.ndarray:
    r = np.full(LIDAR.sectors_per_layer, LIDAR.max_range_m)
    az = np.degrees(LIDAR.sector_azimuths_rad())
    ahead = np.minimum(az, 360.0 - az) <= half_width_deg
    r[ahead] = distance_m
    return r


def test_obstacle_points_are_the_returning_sectors_in_the_heading_frame() -> None:
    r = _wall_ahead(1.0)
    obs = _obs(ranges_m=r)
    np.testing.assert_allclose(planar_ranges_m(obs), r, rtol=1e-6)
    pts = obstacle_points_xy(obs)
    assert len(pts) == int((r < LIDAR.max_range_m).sum())
    np.testing.assert_allclose(np.linalg.norm(pts, axis=1), 1.0, rtol=1e-6)
    assert np.all(pts[:, 0] > 0.8)
    np.testing.assert_allclose(np.linalg.norm(SECTOR_XY, axis=1), 1.0)


def test_apf_free_space_flies_at_the_goal_and_repulsion_points_away() -> None:
    apf = AdaptiveApfPolicy()
    a = apf.act(_obs(goal_rel_m=(0.0, 3.0, 0.0)))
    np.testing.assert_allclose(a[:2], [0.0, 1.0], atol=1e-9)
    # an obstacle on the right (azimuth -90 deg) pushes left, toward +y
    r = np.full(LIDAR.sectors_per_layer, LIDAR.max_range_m)
    az = np.degrees(LIDAR.sector_azimuths_rad())
    r[np.abs(az - 270.0) < 15.0] = 0.4
    _, rep, _ = apf.field(_obs(goal_rel_m=(3.0, 0.0, 0.0), ranges_m=r))
    assert rep[1] > 0.0 and abs(rep[0]) < 1e-6 + abs(rep[1])


def test_apf_escapes_the_local_minimum_in_front_of_a_wall() -> None:
    apf = AdaptiveApfPolicy()
    obs = _obs(goal_rel_m=(3.0, 0.0, 0.0), ranges_m=_wall_ahead(0.5))
    a1 = apf.act(obs)
    a2 = apf.act(obs)
    # without the vortex term the symmetric field would point straight back; it turns sideways
    assert abs(a1[1]) > 0.3
    assert np.sign(a1[1]) == np.sign(a2[1])  # the side is held, no dithering


def test_segment_clear_and_rrt_path_avoid_the_circles() -> None:
    centres = np.array([[0.0, 0.0]])
    radii = np.array([1.0])
    assert not _segment_clear(np.array([-2.0, 0.0]), np.array([2.0, 0.0]), centres, radii)
    assert _segment_clear(np.array([-2.0, 1.5]), np.array([2.0, 1.5]), centres, radii)
    path = rrt_path(np.array([-3.0, 0.0]), np.array([3.0, 0.0]), centres, radii, 4.0,
                    np.random.default_rng(0))
    assert path is not None
    np.testing.assert_allclose(path[0], [-3.0, 0.0])
    np.testing.assert_allclose(path[-1], [3.0, 0.0])
    for a, b in itertools.pairwise(path):
        assert _segment_clear(a, b, centres, radii)
    # nothing in the way: the straight segment
    assert len(rrt_path(np.array([-3.0, 2.0]), np.array([3.0, 2.0]), centres, radii, 4.0,
                        np.random.default_rng(0))) == 2


def test_dwa_stops_when_every_velocity_passes_too_close() -> None:
    planner = RrtDwaPolicy()
    ring = np.stack([np.cos(np.linspace(0, 2 * math.pi, 72, endpoint=False)),
                     np.sin(np.linspace(0, 2 * math.pi, 72, endpoint=False))], axis=1) * 0.15
    np.testing.assert_allclose(planner.dwa(np.array([3.0, 0.0]), np.zeros(2), ring), [0.0, 0.0])
    v = planner.dwa(np.array([3.0, 0.0]), np.array([0.5, 0.0]), np.zeros((0, 2)))
    assert v[0] > 0.5 and abs(v[1]) < 1e-9


@pytest.mark.parametrize("name", ["goal-shield", "apf", "rrt-dwa", "ego-planner", "cost-to-go"])
def test_each_baseline_reaches_the_goal_on_empty(name: str) -> None:
    env = UAVNavEnv(scenario="empty", split="test")
    try:
        results = [run_episode(env, make_policy(name), 0, seed) for seed in (0, 1)]
    finally:
        env.close()
    assert [r.outcome for r in results] == ["goal", "goal"], results
    assert all(r.method == name for r in results)


def test_rrt_dwa_plans_around_the_static_cylinders_of_the_episode() -> None:
    env = UAVNavEnv(scenario="a", split="test")
    try:
        env.reset(options={"instance": 0, "episode_seed": 3})
        planner = RrtDwaPolicy()
        planner.begin_episode(env.episode)
        ep = env.episode
        static = ~ep.obstacles.dynamic
        centres, radii = ep.obstacles.centres_m[static], ep.obstacles.radii_m[static]
        pts = [np.asarray(ep.start_enu_m[:2]), *planner.waypoints_enu]
        np.testing.assert_allclose(pts[-1], ep.goal_enu_m[:2])
        for a, b in itertools.pairwise(pts):
            assert _segment_clear(a, b, centres, radii + planner.inflation_m - 1e-6)
    finally:
        env.close()


def test_ego_cost_gradient_matches_finite_differences() -> None:
    from policies.baselines.ego import _cost_grad

    rng = np.random.default_rng(3)
    q = np.cumsum(rng.normal(0.15, 0.1, (9, 2)), axis=0)
    pts = q[4] + rng.normal(0.0, 0.3, (12, 2))  # some points inside the clearance
    goal = np.array([1.2, 0.3])
    args = (pts, goal, 0.35, 0.6, 0.45, 0.2, 400.0, 2.0, 0.5)
    cost, grad = _cost_grad(q.copy(), *args)
    assert cost > 0.0 and not grad[:3].any()  # Q0..Q2 are fixed by the state
    h = 1e-6
    for i in range(3, 9):
        for k in range(2):
            qp, qm = q.copy(), q.copy()
            qp[i, k] += h
            qm[i, k] -= h
            fd = (_cost_grad(qp, *args)[0] - _cost_grad(qm, *args)[0]) / (2 * h)
            assert grad[i, k] == pytest.approx(fd, rel=1e-4, abs=1e-5)


def test_ego_plans_around_a_wall_ahead() -> None:
    """A wall across the way: the local target turns to a clear side and the optimised
    polygon keeps the clearance from every wall point."""
    from policies.baselines.ego import EgoPlannerPolicy

    planner = EgoPlannerPolicy()
    lidar = np.ones((2, LIDAR.n_layers, LIDAR.sectors_per_layer), np.float32)
    az = LIDAR.sector_azimuths_rad()
    ahead = np.abs(np.angle(np.exp(1j * az))) < np.radians(30)  # sectors within ±30° of forward
    lidar[:, :, ahead] = (0.9 / np.cos(az[ahead])) / LIDAR.max_range_m  # a wall 0.9 m ahead
    state = np.zeros(15, np.float32)
    state[0] = 5.0 / OBSERVATION.goal_scale_m  # the goal 5 m behind it
    q, _ = planner.plan({"lidar": lidar, "state": state})
    wall = obstacle_points_xy({"lidar": lidar, "state": state}, max_range_m=planner.sense_m)
    dist = np.linalg.norm(q[3:, None, :] - wall[None, :, :], axis=-1)
    assert dist.min() > 0.8 * planner.clearance_m
    assert abs(q[-1, 1]) > 0.3  # it goes round, not through
    a = planner.act({"lidar": lidar, "state": state})
    assert abs(a[1]) > 0.2


# ---------------------------------------------------------------- cost-to-go (privileged teacher)


def test_cost_to_go_on_uniform_cost_is_the_octile_distance() -> None:
    from policies.baselines.cost_to_go import cost_to_go

    n = 21
    g = cost_to_go(np.ones((n, n)), 10, 10, -1, -1)  # (-1, -1): never stop early
    i, j = np.meshgrid(np.arange(n), np.arange(n), indexing="ij")
    dx, dy = np.abs(i - 10), np.abs(j - 10)
    octile = np.maximum(dx, dy) + (math.sqrt(2.0) - 1.0) * np.minimum(dx, dy)
    np.testing.assert_allclose(g, octile, atol=1e-12)


def test_cost_to_go_stops_early_without_changing_the_cells_a_descent_visits() -> None:
    from policies.baselines.cost_to_go import _descend, cost_to_go

    rng = np.random.default_rng(5)
    cost = 1.0 + rng.exponential(2.0, (41, 41))
    full = cost_to_go(cost, 3, 5, -1, -1)
    early = cost_to_go(cost, 3, 5, 35, 30)
    settled = early <= early[35, 30]
    np.testing.assert_array_equal(early[settled], full[settled])
    assert _descend(early, 35, 30, 400) == _descend(full, 35, 30, 400) == (3, 5)


def _episode_with(centres, velocities, radii, start=(-3.5, 0.0), goal=(3.5, 0.0)):
    from simulator.world.obstacles import ObstacleField
    from simulator.world.scenarios import Episode

    n = len(radii)
    field = ObstacleField(np.asarray(centres, float).reshape(n, 2), np.asarray(velocities, float).reshape(n, 2),
                          np.asarray(radii, float), np.asarray([np.any(v) for v in velocities], bool))
    return Episode("test", 0, 0, np.array([*start, 2.0]), np.array([*goal, 2.0]), 0.0, field)


def test_cost_to_go_goes_around_a_cylinder_on_the_straight_line() -> None:
    from policies.baselines.cost_to_go import CostToGoExpert

    expert = CostToGoExpert()
    expert.begin_episode(_episode_with([[-2.5, 0.0]], [[0.0, 0.0]], [0.3]))
    pos = np.array([-3.5, 0.0])
    target = expert.plan_enu(pos)
    assert abs(target[1]) > 0.1  # leaves the line that runs through the cylinder
    # with the cylinder gone, straight at the goal
    expert.begin_episode(_episode_with(np.zeros((0, 2)), np.zeros((0, 2)), np.zeros(0)))
    target = expert.plan_enu(pos)
    assert target[0] > pos[0] + 0.4 and abs(target[1]) < 1e-9


def test_cost_to_go_leaves_room_for_where_a_moving_cylinder_will_be() -> None:
    from policies.baselines.cost_to_go import CostToGoExpert

    expert = CostToGoExpert()
    # a cylinder 1.2 m ahead, 0.1 m above the line: standing still, the way round below is
    # the shorter; moving down at 0.35 m/s, the capsule it sweeps over the 1.5 s horizon
    # reaches 0.43 m below the line, and the plan passes behind it (above)
    expert.begin_episode(_episode_with([[-2.3, 0.1]], [[0.0, -0.35]], [0.25]))
    assert expert.plan_enu(np.array([-3.5, 0.0]))[1] > 0.1
    expert.begin_episode(_episode_with([[-2.3, 0.1]], [[0.0, 0.0]], [0.25]))
    assert expert.plan_enu(np.array([-3.5, 0.0]))[1] < -0.1


def test_cost_to_go_refuses_to_act_without_its_episode() -> None:
    from policies.baselines.cost_to_go import CostToGoExpert

    with pytest.raises(RuntimeError, match="begin_episode"):
        CostToGoExpert().act(_obs())
