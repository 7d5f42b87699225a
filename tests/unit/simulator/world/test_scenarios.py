"""Scenario presets, deterministic sampling, clearances and config errors."""

from __future__ import annotations

import numpy as np
import pytest

from companion.core.errors import ConfigError
from simulator.world.errors import ScenarioError
from simulator.world.scenarios import PRESETS, resolve, sample_episode, sample_layout, scenario_from_dict


@pytest.mark.parametrize(
    ("name", "n_static", "n_dynamic", "speed"),
    [("a", 6, 18, 0.15), ("b", 25, 8, 0.15), ("c", 16, 17, 0.15), ("d", 8, 25, 0.35),
     ("d-std", 8, 25, 0.15), ("empty", 0, 0, 0.15)],
)
def test_paper_configurations(name: str, n_static: int, n_dynamic: int, speed: float) -> None:
    cfg = PRESETS[name]
    assert (cfg.n_static, cfg.n_dynamic, cfg.dynamic_speed_max_m_s) == (n_static, n_dynamic, speed)
    ep = sample_episode(cfg, sample_layout(cfg, 1), 1, 42)
    f = ep.obstacles
    assert len(f) == n_static + n_dynamic
    assert int(f.dynamic.sum()) == n_dynamic
    assert np.all((f.radii_m >= 0.2) & (f.radii_m <= 0.3))
    assert np.all(np.abs(f.centres_m) + f.radii_m[:, None] <= 4.0)
    assert np.all(np.hypot(*f.velocities_m_s.T) <= speed + 1e-12)
    if not len(f):
        return
    # no overlaps at spawn
    d = np.hypot(*(f.centres_m[:, None] - f.centres_m[None]).transpose(2, 0, 1))
    gap = d - (f.radii_m[:, None] + f.radii_m[None])
    np.fill_diagonal(gap, np.inf)
    assert gap.min() >= 0.0
    # ≥ 0.8 m clear of start and goal (surface to point)
    for p in (ep.start_enu_m[:2], ep.goal_enu_m[:2]):
        if len(f):
            assert np.min(np.hypot(*(f.centres_m - p).T) - f.radii_m) >= 0.8
    # start on one side, goal opposite, 7 m apart along the rotated axis
    s, g = ep.start_enu_m, ep.goal_enu_m
    assert 1.9 <= s[2] <= 2.1 and g[2] == 2.0
    axis = np.array([np.cos(ep.start_yaw_enu_rad), np.sin(ep.start_yaw_enu_rad)])
    assert float((g[:2] - s[:2]) @ axis) == pytest.approx(7.0)


def test_deterministic_from_seeds_and_layout_fixed_by_instance() -> None:
    cfg = PRESETS["c"]
    a1 = sample_episode(cfg, sample_layout(cfg, 2), 2, 9)
    a2 = sample_episode(cfg, sample_layout(cfg, 2), 2, 9)
    np.testing.assert_array_equal(a1.obstacles.centres_m, a2.obstacles.centres_m)
    np.testing.assert_array_equal(a1.start_enu_m, a2.start_enu_m)
    other_episode = sample_episode(cfg, sample_layout(cfg, 2), 2, 10)
    n_s = cfg.n_static
    # same instance: same static layout, different dynamic obstacles
    np.testing.assert_array_equal(a1.obstacles.centres_m[:n_s], other_episode.obstacles.centres_m[:n_s])
    assert not np.array_equal(a1.obstacles.centres_m[n_s:], other_episode.obstacles.centres_m[n_s:])
    other_instance = sample_layout(cfg, 3)
    assert not np.array_equal(other_instance.centres_m, sample_layout(cfg, 2).centres_m)


def test_train_and_test_splits_differ() -> None:
    cfg = PRESETS["b"]
    train = sample_layout(cfg, 0, "train")
    test = sample_layout(cfg, 0, "test")
    assert not np.array_equal(train.centres_m, test.centres_m)


def test_curriculum_stage_one_has_one_fixed_layout() -> None:
    cfg = PRESETS["curriculum-1"]
    assert cfg.n_dynamic == 0
    np.testing.assert_array_equal(sample_layout(cfg, 0).centres_m, sample_layout(cfg, 77).centres_m)


def test_unknown_scenario_names_the_field() -> None:
    with pytest.raises(ScenarioError, match=r"scenario: unknown scenario 'zz'"):
        resolve("zz")


def test_bad_custom_scenario_names_the_field() -> None:
    with pytest.raises(ScenarioError, match=r"scenario\.radius_min_m"):
        scenario_from_dict({"name": "x", "n_static": 3, "n_dynamic": 0, "radius_min_m": -0.1})
    with pytest.raises(ConfigError, match=r"scenario\.colour: unknown key"):
        scenario_from_dict({"name": "x", "n_static": 3, "n_dynamic": 0, "colour": "red"})
    with pytest.raises(ScenarioError, match="radius_min_m exceeds radius_max_m"):
        scenario_from_dict({"name": "x", "n_static": 1, "n_dynamic": 0, "radius_min_m": 0.3,
                            "radius_max_m": 0.2})
