"""The large world and its missions (simulator/world/large_world.py)."""

from __future__ import annotations

import math

import numpy as np
import pytest

from companion.core.leg_goal import NAV_ACC_RAD_M
from simulator.world.errors import ScenarioError
from simulator.world.large_world import (
    LARGE_PRESETS,
    LargeWorldConfig,
    leg_time_budget_s,
    resolve_large,
    sample_large_layout,
    sample_mission,
)
from simulator.world.scenarios import PRESETS


@pytest.mark.parametrize("name,base", [("large-a", "a"), ("large-d", "d")])
def test_densities_are_the_arena_configurations(name: str, base: str) -> None:
    cfg = LARGE_PRESETS[name]
    b = PRESETS[base]
    area, arena_area = (2 * cfg.half_m) ** 2, (2 * b.arena.core_half_m) ** 2
    assert cfg.half_m == 30.0 and area == 3600.0
    assert abs(cfg.n_static / area - b.n_static / arena_area) <= 0.5 / area + 1e-12
    assert abs(cfg.n_dynamic / area - b.n_dynamic / arena_area) <= 0.5 / area + 1e-12
    m = sample_mission(cfg, 0, 0, "test")
    assert len(m.obstacles) == cfg.n_static + cfg.n_dynamic
    assert int(m.obstacles.dynamic.sum()) == cfg.n_dynamic
    speeds = np.hypot(*m.obstacles.velocities_m_s[m.obstacles.dynamic].T)
    assert speeds.max() <= b.dynamic_speed_max_m_s + 1e-12
    r = m.obstacles.radii_m
    assert r.min() >= b.radius_min_m and r.max() <= b.radius_max_m
    assert np.all(np.abs(m.obstacles.centres_m) <= cfg.half_m - r[:, None] + 1e-12)
    # the same LiDAR, physics and band: only the core region and the (absent) fence differ
    a = cfg.arena
    assert (a.altitude_band_min_m, a.altitude_band_max_m) == (b.arena.altitude_band_min_m, b.arena.altitude_band_max_m)
    assert a.fence_half_m >= 1e4


def test_missions_are_fixed_by_seed_and_splits_differ() -> None:
    cfg = LARGE_PRESETS["large-a"]
    m1, m2 = sample_mission(cfg, 1, 5, "test"), sample_mission(cfg, 1, 5, "test")
    np.testing.assert_array_equal(m1.items_enu_m, m2.items_enu_m)
    np.testing.assert_array_equal(m1.obstacles.centres_m, m2.obstacles.centres_m)
    np.testing.assert_array_equal(m1.obstacles.velocities_m_s, m2.obstacles.velocities_m_s)
    other = sample_mission(cfg, 1, 6, "test")
    assert not np.array_equal(other.items_enu_m, m1.items_enu_m)
    # the static layout belongs to the instance: the same under every mission seed
    n_s = cfg.n_static
    np.testing.assert_array_equal(other.obstacles.centres_m[:n_s], m1.obstacles.centres_m[:n_s])
    train = sample_mission(cfg, 1, 5, "train")
    assert not np.array_equal(train.obstacles.centres_m[:n_s], m1.obstacles.centres_m[:n_s])
    assert not np.array_equal(sample_large_layout(cfg, 2, "test").centres_m, sample_large_layout(cfg, 1, "test").centres_m)


@pytest.mark.parametrize("name", sorted(LARGE_PRESETS))
def test_legs_are_15_to_30_m_with_clear_endpoints_inside_the_geofence(name: str) -> None:
    cfg = LARGE_PRESETS[name]
    layout = sample_large_layout(cfg, 0, "test")
    for seed in range(8):
        m = sample_mission(cfg, 0, seed, "test")
        assert m.items_enu_m.shape == (3, 3)
        assert np.all((m.leg_lengths_m >= 15.0 - 1e-9) & (m.leg_lengths_m <= 30.0 + 1e-9))
        assert m.straight_line_m == pytest.approx(float(m.leg_lengths_m.sum()))
        np.testing.assert_array_equal(m.home_enu_m, np.zeros(3))
        np.testing.assert_allclose(m.start_enu_m[:2], 0.0)
        assert 1.9 <= m.start_enu_m[2] <= 2.1
        first = m.items_enu_m[0]
        assert m.start_yaw_enu_rad == pytest.approx(math.atan2(first[1], first[0]))
        for q in np.vstack([m.start_enu_m[None], m.items_enu_m]):
            assert math.hypot(q[0], q[1]) < m.geofence_m
            assert np.all(np.abs(q[:2]) <= cfg.half_m - cfg.edge_margin_m)
            d = np.hypot(*(layout.centres_m - q[:2]).T)
            assert np.all(d >= layout.radii_m + cfg.base.arena.endpoint_clearance_m)
            dyn = m.obstacles.dynamic
            d = np.hypot(*(m.obstacles.centres_m[dyn] - q[:2]).T)
            assert np.all(d >= m.obstacles.radii_m[dyn] + cfg.base.arena.endpoint_clearance_m)
        np.testing.assert_allclose(m.items_enu_m[:, 2], cfg.base.arena.goal_altitude_m)


def test_leg_time_budget_is_the_arenas_time_per_metre() -> None:
    assert leg_time_budget_s(7.0) == pytest.approx(1000 / 30)
    assert leg_time_budget_s(30.0) == pytest.approx(30.0 * 1000 / 30 / 7.0)


def test_acceptance_radius_is_uav_sims_nav_acc_rad() -> None:
    from simulator.px4.params import PARAMS

    assert next(p.default for p in PARAMS if p.name == "NAV_ACC_RAD") == NAV_ACC_RAD_M


def test_bad_configs_name_the_field() -> None:
    with pytest.raises(ScenarioError, match="large-x"):
        resolve_large("large-x")
    with pytest.raises(ValueError, match="density_of"):
        LargeWorldConfig(name="x", density_of="zz")
    with pytest.raises(ValueError, match="leg_min_m"):
        LargeWorldConfig(name="x", density_of="a", leg_min_m=40, leg_max_m=30)
    with pytest.raises(ValueError, match="geofence_m"):
        LargeWorldConfig(name="x", density_of="a", geofence_m=20)
