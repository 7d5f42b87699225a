"""Dynamic obstacles: constant velocity, reflection at the core boundary, never outside."""

from __future__ import annotations

import numpy as np
import pytest

from simulator.world.obstacles import ObstacleField


def test_reflects_at_boundary_hand_case() -> None:
    # centre 3.70 m, radius 0.25: the edge reaches 4 m at x = 3.75; moving +0.3 m/s for 1 s
    f = ObstacleField(np.array([[3.70, 0.0]]), np.array([[0.3, 0.0]]), np.array([0.25]), np.array([True]))
    f.advance(1.0)
    # travels 0.05 to the wall, then 0.25 back: 3.75 - 0.25 = 3.50, velocity flipped
    assert f.centres_m[0, 0] == pytest.approx(3.50)
    assert f.velocities_m_s[0, 0] == pytest.approx(-0.3)


def test_static_never_move_and_dynamic_stay_inside() -> None:
    rng = np.random.default_rng(0)
    n = 30
    dyn = np.arange(n) % 2 == 0
    f = ObstacleField(rng.uniform(-3.5, 3.5, (n, 2)), rng.uniform(-0.35, 0.35, (n, 2)),
                      rng.uniform(0.2, 0.3, n), dyn)
    static_before = f.centres_m[~dyn].copy()
    speed_before = np.abs(f.velocities_m_s).copy()
    flipped = np.zeros((n, 2), dtype=bool)
    for _ in range(240 * 60):  # one simulated minute at 240 Hz
        v0 = np.sign(f.velocities_m_s)
        f.advance(1 / 240)
        flipped |= np.sign(f.velocities_m_s) != v0
        assert np.all(np.abs(f.centres_m) + f.radii_m[:, None] <= 4.0 + 1e-12)
    np.testing.assert_array_equal(f.centres_m[~dyn], static_before)
    np.testing.assert_allclose(np.abs(f.velocities_m_s), speed_before)  # speed kept
    assert flipped[dyn].any(axis=1).all()  # every mover bounced at least once
    assert not flipped[~dyn].any()


def test_contact_radius() -> None:
    f = ObstacleField(np.array([[1.0, 1.0]]), np.zeros((1, 2)), np.array([0.25]), np.array([False]))
    assert f.contact(np.array([1.0, 1.30, 2.0]), 0.06) == 0  # 0.30 < 0.31
    assert f.contact(np.array([1.0, 1.32, 2.0]), 0.06) == -1
    assert f.contact(np.array([1.0, 1.0, 4.2]), 0.06) == -1  # above the cylinder


def test_mismatched_arrays_rejected() -> None:
    with pytest.raises(ValueError, match="disagree"):
        ObstacleField(np.zeros((2, 2)), np.zeros((1, 2)), np.zeros(2), np.zeros(2, dtype=bool))
