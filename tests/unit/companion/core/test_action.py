"""Action mapping and goal guidance (docs/design.md §6.3, §6.4): v_max 0.6 m/s, s_z 0.3, k_g 0.45."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

from companion.core.action import action_to_velocity, clip_action, fuse_guidance, guidance_velocity

EPS_G = 1e-6


def test_clip_action_bounds_and_nan() -> None:
    np.testing.assert_array_equal(clip_action(np.array([2.0, -3.0, np.nan])), [1.0, -1.0, 0.0])
    np.testing.assert_array_equal(clip_action([np.inf, -np.inf, 0.5]), [1.0, -1.0, 0.5])
    np.testing.assert_array_equal(clip_action([0.3, -0.7, 1.0]), [0.3, -0.7, 1.0])


def test_clip_action_does_not_modify_input() -> None:
    a = np.array([np.nan, 5.0, -5.0])
    clip_action(a)
    assert np.isnan(a[0]) and a[1] == 5.0 and a[2] == -5.0


def test_clip_action_rejects_wrong_size() -> None:
    with pytest.raises(ValueError):
        clip_action(np.zeros(4))


def test_mapping_below_v_max() -> None:
    # 0.6 * (0.5, -0.25, 0.3 * 1) = (0.3, -0.15, 0.18); norm sqrt(0.1449) = 0.381 < 0.6
    np.testing.assert_allclose(action_to_velocity([0.5, -0.25, 1.0]), [0.3, -0.15, 0.18], atol=1e-15)


def test_mapping_exactly_v_max_is_kept() -> None:
    np.testing.assert_array_equal(action_to_velocity([1.0, 0.0, 0.0]), [0.6, 0.0, 0.0])
    np.testing.assert_array_equal(action_to_velocity([0.0, -1.0, 0.0]), [0.0, -0.6, 0.0])


def test_mapping_scales_down_diagonal() -> None:
    # (1, 1, 0) -> (0.6, 0.6, 0), norm 0.849 > 0.6 -> 0.6 * (1, 1, 0) / sqrt 2 = (0.4243, 0.4243, 0)
    v = action_to_velocity([1.0, 1.0, 0.0])
    np.testing.assert_allclose(v, 0.6 * np.array([1.0, 1.0, 0.0]) / math.sqrt(2.0), atol=1e-15)
    np.testing.assert_allclose(v, [0.424264, 0.424264, 0.0], atol=1e-6)
    assert np.linalg.norm(v) == pytest.approx(0.6, abs=1e-15)


def test_mapping_scales_down_with_vertical() -> None:
    # (1, 0, 1) -> (0.6, 0, 0.18), norm sqrt(0.36 + 0.0324) = 0.626418 > 0.6
    # -> x 0.6 * 0.6 / 0.626418 = 0.574696, z 0.18 * 0.6 / 0.626418 = 0.172409
    np.testing.assert_allclose(action_to_velocity([1.0, 0.0, 1.0]), [0.574696, 0.0, 0.172409], atol=1e-6)


def test_vertical_alone_is_slow() -> None:
    # a_z = -1 -> 0.6 * 0.3 * -1 = -0.18 m/s
    np.testing.assert_allclose(action_to_velocity([0.0, 0.0, -1.0]), [0.0, 0.0, -0.18], atol=1e-15)


def test_mapping_clips_and_zeroes_nan_first() -> None:
    # (5, nan, 0) -> clipped (1, 0, 0) -> (0.6, 0, 0)
    np.testing.assert_array_equal(action_to_velocity([5.0, np.nan, 0.0]), [0.6, 0.0, 0.0])


@given(st.lists(st.floats(allow_nan=True, allow_infinity=True), min_size=3, max_size=3))
def test_mapping_never_exceeds_v_max(a: list[float]) -> None:
    v = action_to_velocity(np.array(a))
    assert np.all(np.isfinite(v))
    assert np.linalg.norm(v) <= 0.6 + 1e-12
    assert abs(v[2]) <= 0.18 + 1e-12


def test_guidance_velocity() -> None:
    # goal (3, 4, 0): unit (0.6, 0.8, 0); 0.45 * 0.6 = 0.27 -> (0.162, 0.216, 0)
    g = guidance_velocity([3.0, 4.0, 0.0])
    np.testing.assert_allclose(g, 0.27 * np.array([3.0, 4.0, 0.0]) / (5.0 + EPS_G), rtol=1e-15)
    np.testing.assert_allclose(g, [0.162, 0.216, 0.0], rtol=1e-6)


def test_guidance_at_the_goal_is_zero_not_nan() -> None:
    np.testing.assert_array_equal(guidance_velocity(np.zeros(3)), np.zeros(3))


def test_fuse_beta_one_is_an_exact_copy() -> None:
    v_pi = np.array([0.123456789, -0.3, 0.05])
    out = fuse_guidance(v_pi, np.array([1.0, 2.0, 3.0]), 1.0)
    np.testing.assert_array_equal(out, v_pi)
    assert out is not v_pi


def test_fuse_beta_point_three() -> None:
    # v_pi = (0.6, 0, 0); goal (0, 2, 0) -> v_g = 0.27 * (0, 1, 0) (times 2 / (2 + 1e-6))
    # v0 = 0.3 * (0.6, 0, 0) + 0.7 * (0, 0.27, 0) = (0.18, 0.189, 0)
    out = fuse_guidance(np.array([0.6, 0.0, 0.0]), np.array([0.0, 2.0, 0.0]), 0.3)
    np.testing.assert_allclose(out, [0.18, 0.189, 0.0], rtol=1e-6, atol=1e-15)


def test_fuse_beta_zero_is_pure_guidance() -> None:
    goal = np.array([1.0, -1.0, 0.5])
    np.testing.assert_allclose(
        fuse_guidance(np.array([0.6, 0.0, 0.0]), goal, 0.0), guidance_velocity(goal), atol=1e-15
    )


@pytest.mark.parametrize("beta", [-0.1, 1.1, math.nan, math.inf])
def test_fuse_beta_outside_unit_interval_raises(beta: float) -> None:
    with pytest.raises(ValueError, match="beta"):
        fuse_guidance(np.zeros(3), np.ones(3), beta)
