"""Analytic LiDAR: exact against a numpy reference, and against PyBullet's rayTestBatch."""

from __future__ import annotations

import math

import numpy as np
import pytest

from companion.core.spec import LIDAR
from simulator.world.lidar import AnalyticLidar, numpy_scan, pybullet_scan
from simulator.world.obstacles import ObstacleField
from simulator.world.scenarios import PRESETS, sample_episode, sample_layout
from simulator.world.world import World


def _scene(name: str = "c", seed: int = 3) -> ObstacleField:
    cfg = PRESETS[name]
    return sample_episode(cfg, sample_layout(cfg, 0), 0, seed).obstacles


def test_single_cylinder_straight_ahead_hand_value() -> None:
    field = ObstacleField(np.array([[2.0, 0.0]]), np.zeros((1, 2)), np.array([0.25]), np.array([False]))
    r = AnalyticLidar().scan(np.array([0.0, 0.0, 2.0]), 0.0, field)
    mid = LIDAR.middle_layer
    # ray 0 (forward, level) hits the near face at x = 2 - 0.25
    assert r[mid, 0] == pytest.approx(1.75, abs=1e-12)
    # the -15° layer ray 0: horizontal distance 1.75 → slant 1.75 / cos 15°
    assert r[0, 0] == pytest.approx(1.75 / math.cos(math.radians(15)), abs=1e-12)
    # backwards: the fence at x = -5 is 5 m away = max range
    assert r[mid, 108] == pytest.approx(5.0)


def test_yaw_rotates_the_scan() -> None:
    field = ObstacleField(np.array([[0.0, 2.0]]), np.zeros((1, 2)), np.array([0.25]), np.array([False]))
    lidar = AnalyticLidar()
    facing_east = lidar.scan(np.array([0.0, 0.0, 2.0]), 0.0, field)
    facing_north = lidar.scan(np.array([0.0, 0.0, 2.0]), math.pi / 2, field)
    mid = LIDAR.middle_layer
    # the cylinder is north: 90° to the left (ray 54) when facing east, dead ahead facing north
    assert facing_east[mid, 54] == pytest.approx(1.75)
    assert facing_north[mid, 0] == pytest.approx(1.75)


def test_ground_returns_only_downward_beyond_range() -> None:
    lidar = AnalyticLidar()
    r = lidar.scan(np.array([0.0, 0.0, 1.0]), 0.0, ObstacleField.empty())
    # -15° layer from 1 m up hits the ground at 1 / sin 15° = 3.86 m
    assert r[0, 0] == pytest.approx(1.0 / math.sin(math.radians(15)), abs=1e-9)
    assert np.all(r[2:] == 5.0)


def test_analytic_matches_numpy_reference_exactly() -> None:
    field = _scene()
    lidar = AnalyticLidar()
    rng = np.random.default_rng(0)
    for _ in range(40):
        o = np.array([rng.uniform(-4.5, 4.5), rng.uniform(-4.5, 4.5), rng.uniform(1.5, 2.5)])
        if field.contact(o, 0.0) >= 0:
            continue
        yaw = rng.uniform(-math.pi, math.pi)
        np.testing.assert_allclose(lidar.scan(o, yaw, field), numpy_scan(o, yaw, field), atol=1e-9)


def test_analytic_within_1cm_of_raytestbatch_at_p99() -> None:
    field = _scene("c", 5)
    world = World(mirror_obstacles=True)
    try:
        world.set_obstacles(field)
        lidar = AnalyticLidar()
        errors = []
        rng = np.random.default_rng(1)
        for _ in range(6):
            o = np.array([rng.uniform(-3.5, 3.5), rng.uniform(-3.5, 3.5), rng.uniform(1.8, 2.2)])
            if field.contact(o, 0.1) >= 0:
                continue
            yaw = rng.uniform(-math.pi, math.pi)
            errors.append(np.abs(lidar.scan(o, yaw, field) - pybullet_scan(world.client, o, yaw)).ravel())
        err = np.concatenate(errors)
        assert err.size >= 3 * LIDAR.n_layers * LIDAR.rays_per_layer
        assert np.percentile(err, 99) < 0.01
    finally:
        world.close()


def test_inside_a_cylinder_reads_min_range() -> None:
    field = ObstacleField(np.array([[0.0, 0.0]]), np.zeros((1, 2)), np.array([0.3]), np.array([False]))
    r = AnalyticLidar().scan(np.array([0.1, 0.0, 2.0]), 0.0, field)
    assert np.all(r == LIDAR.min_range_m)
