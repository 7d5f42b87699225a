"""Frames (docs/design.md §2): ENU↔NED, yaw conventions, quaternion yaw and the heading frame."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

from companion.core import frames

finite = st.floats(min_value=-100.0, max_value=100.0, allow_nan=False, allow_infinity=False)
vectors = st.tuples(finite, finite, finite).map(np.array)
yaws = st.floats(min_value=-4.0 * math.pi, max_value=4.0 * math.pi, allow_nan=False)


def angle_diff(a: float, b: float) -> float:
    """Smallest absolute difference of two angles, radians."""
    return abs((a - b + math.pi) % (2.0 * math.pi) - math.pi)


# ---------------------------------------------------------------- ENU <-> NED vectors


def test_enu_to_ned_swaps_x_y_and_negates_z() -> None:
    # (x, y, z) -> (y, x, -z): (1, 2, 3) -> (2, 1, -3)
    np.testing.assert_array_equal(frames.enu_to_ned(np.array([1.0, 2.0, 3.0])), [2.0, 1.0, -3.0])
    # 1 m east, 2 m up in ENU is 1 m east (NED y) and 2 m "down" = -2 (NED z)
    np.testing.assert_array_equal(frames.enu_to_ned([1.0, 0.0, 2.0]), [0.0, 1.0, -2.0])


def test_ned_to_enu_examples() -> None:
    # 3 m north, 4 m east, 5 m down -> ENU (4 east, 3 north, -5 up)
    np.testing.assert_array_equal(frames.ned_to_enu([3.0, 4.0, 5.0]), [4.0, 3.0, -5.0])


def test_enu_ned_on_batches() -> None:
    v = np.arange(12, dtype=np.float64).reshape(4, 3)
    out = frames.enu_to_ned(v)
    assert out.shape == (4, 3)
    np.testing.assert_array_equal(out[:, 0], v[:, 1])
    np.testing.assert_array_equal(out[:, 1], v[:, 0])
    np.testing.assert_array_equal(out[:, 2], -v[:, 2])


def test_enu_to_ned_does_not_modify_input() -> None:
    v = np.array([1.0, 2.0, 3.0])
    frames.enu_to_ned(v)
    np.testing.assert_array_equal(v, [1.0, 2.0, 3.0])


@given(vectors)
def test_enu_ned_round_trip_is_exact(v: np.ndarray) -> None:
    # the map only permutes and negates, so the round trip is bit-exact
    np.testing.assert_array_equal(frames.ned_to_enu(frames.enu_to_ned(v)), v)
    np.testing.assert_array_equal(frames.enu_to_ned(frames.ned_to_enu(v)), v)


# ---------------------------------------------------------------- yaw conventions


@pytest.mark.parametrize(
    ("yaw_enu", "yaw_ned"),
    [
        (math.pi / 2.0, 0.0),  # facing north: ENU pi/2 (CCW from east) <-> NED 0
        (0.0, math.pi / 2.0),  # facing east: ENU 0 <-> NED pi/2 (CW from north)
        (math.pi, -math.pi / 2.0),  # facing west: ENU pi <-> NED -pi/2 (= 3pi/2)
        (-math.pi / 2.0, math.pi),  # facing south: ENU -pi/2 <-> NED pi (wrapped: -pi)
        (math.pi / 4.0, math.pi / 4.0),  # north-east: pi/2 - pi/4 = pi/4
    ],
)
def test_yaw_enu_ned_examples(yaw_enu: float, yaw_ned: float) -> None:
    assert angle_diff(frames.yaw_enu_to_ned(yaw_enu), yaw_ned) < 1e-12
    assert angle_diff(frames.yaw_ned_to_enu(yaw_ned), yaw_enu) < 1e-12


def test_yaw_is_wrapped_to_minus_pi_pi() -> None:
    # south: pi/2 - (-pi/2) = pi, which wraps to -pi in [-pi, pi)
    assert frames.yaw_enu_to_ned(-math.pi / 2.0) == pytest.approx(-math.pi)
    # 10 rad wraps: pi/2 - 10 = -8.429 -> +2pi = -2.146
    assert frames.yaw_enu_to_ned(10.0) == pytest.approx(math.pi / 2.0 - 10.0 + 2.0 * math.pi)


@given(yaws)
def test_yaw_round_trip(yaw: float) -> None:
    ned = frames.yaw_enu_to_ned(yaw)
    assert -math.pi <= ned < math.pi
    assert angle_diff(frames.yaw_ned_to_enu(ned), yaw) < 1e-12
    assert angle_diff(frames.yaw_enu_to_ned(frames.yaw_ned_to_enu(yaw)), yaw) < 1e-12


def test_wrap_angle() -> None:
    # (a + pi) mod 2pi - pi maps pi to -pi, 3pi/2 to -pi/2
    np.testing.assert_allclose(
        frames.wrap_angle(np.array([0.0, math.pi, 1.5 * math.pi, -1.5 * math.pi, 7.0])),
        [0.0, -math.pi, -0.5 * math.pi, 0.5 * math.pi, 7.0 - 2.0 * math.pi],
        atol=1e-12,
    )


# ---------------------------------------------------------------- quaternions


def test_quat_to_yaw_identity_is_zero() -> None:
    assert frames.quat_to_yaw((0.0, 0.0, 0.0, 1.0)) == 0.0


@pytest.mark.parametrize("yaw", [math.pi / 2.0, -math.pi / 3.0, 0.25, 3.0])
def test_quat_to_yaw_pure_yaw(yaw: float) -> None:
    # rotation about z by psi: (x, y, z, w) = (0, 0, sin(psi/2), cos(psi/2))
    q = (0.0, 0.0, math.sin(yaw / 2.0), math.cos(yaw / 2.0))
    assert frames.quat_to_yaw(q) == pytest.approx(yaw, abs=1e-12)


def test_quat_to_yaw_half_turn() -> None:
    # (0, 0, 1, 0): atan2(2*(0*1 + 0), 1 - 2*(0 + 1)) = atan2(0, -1) = pi
    assert frames.quat_to_yaw((0.0, 0.0, 1.0, 0.0)) == pytest.approx(math.pi)


def test_quat_to_yaw_ignores_roll() -> None:
    # q = q_z(psi) * q_x(phi), half angles a = psi/2, b = phi/2:
    #   w = ca*cb, x = ca*sb, y = sa*sb, z = sa*cb
    #   2(wz + xy) = 2 ca sa (cb^2 + sb^2) = sin(psi); 1 - 2(y^2 + z^2) = 1 - 2 sa^2 = cos(psi)
    psi, phi = math.pi / 3.0, 0.4
    ca, sa = math.cos(psi / 2.0), math.sin(psi / 2.0)
    cb, sb = math.cos(phi / 2.0), math.sin(phi / 2.0)
    q = np.array([ca * sb, sa * sb, sa * cb, ca * cb])
    assert frames.quat_to_yaw(q) == pytest.approx(psi, abs=1e-12)


# ---------------------------------------------------------------- heading frame (NED)


def test_ned_to_heading_facing_east() -> None:
    yaw = math.pi / 2.0  # facing east in NED
    # north is on the left of an east-facing vehicle: (0, +1, 0)
    np.testing.assert_allclose(frames.ned_to_heading([1.0, 0.0, 0.0], yaw), [0, 1, 0], atol=1e-15)
    # east is straight ahead
    np.testing.assert_allclose(frames.ned_to_heading([0.0, 1.0, 0.0], yaw), [1, 0, 0], atol=1e-15)
    # NED down (+z) is heading-frame up -1
    np.testing.assert_allclose(frames.ned_to_heading([0.0, 0.0, 1.0], yaw), [0, 0, -1], atol=1e-15)


def test_ned_to_heading_other_yaws() -> None:
    # yaw 0 (north): NED (n, e, d) = (2, 3, 4) -> forward 2, left -3 (east is right), up -4
    np.testing.assert_allclose(frames.ned_to_heading([2.0, 3.0, 4.0], 0.0), [2, -3, -4], atol=1e-15)
    # yaw pi (south): north is behind; east is on the left
    np.testing.assert_allclose(frames.ned_to_heading([1.0, 0.0, 0.0], math.pi), [-1, 0, 0], atol=1e-15)
    np.testing.assert_allclose(frames.ned_to_heading([0.0, 1.0, 0.0], math.pi), [0, 1, 0], atol=1e-15)
    # yaw pi/4 (north-east): north = forward cos45 and left sin45
    s = math.sqrt(0.5)
    np.testing.assert_allclose(frames.ned_to_heading([1.0, 0.0, 0.0], math.pi / 4), [s, s, 0], atol=1e-15)


def test_heading_to_ned_facing_east() -> None:
    # an east-facing vehicle commanding "left" flies north
    np.testing.assert_allclose(frames.heading_to_ned([0.0, 1.0, 0.0], math.pi / 2), [1, 0, 0], atol=1e-15)
    # "forward 0.5, up 0.2" -> east 0.5, NED z -0.2
    np.testing.assert_allclose(
        frames.heading_to_ned([0.5, 0.0, 0.2], math.pi / 2), [0, 0.5, -0.2], atol=1e-15
    )


def test_heading_on_batches() -> None:
    v = np.array([[1.0, 0.0, 0.0], [0.0, 1.0, 0.0]])
    np.testing.assert_allclose(frames.ned_to_heading(v, math.pi / 2), [[0, 1, 0], [1, 0, 0]], atol=1e-15)


@given(vectors, yaws)
def test_ned_heading_round_trip(v: np.ndarray, yaw: float) -> None:
    np.testing.assert_allclose(frames.heading_to_ned(frames.ned_to_heading(v, yaw), yaw), v, atol=1e-12)
    np.testing.assert_allclose(frames.ned_to_heading(frames.heading_to_ned(v, yaw), yaw), v, atol=1e-12)


@given(vectors, yaws)
def test_ned_to_heading_preserves_norm(v: np.ndarray, yaw: float) -> None:
    out = frames.ned_to_heading(v, yaw)
    assert np.linalg.norm(out) == pytest.approx(np.linalg.norm(v), abs=1e-12)


# ---------------------------------------------------------------- heading frame (ENU)


def test_enu_to_heading_examples() -> None:
    # facing east (ENU yaw 0): north (ENU y) is on the left
    np.testing.assert_allclose(frames.enu_to_heading([0.0, 1.0, 0.0], 0.0), [0, 1, 0], atol=1e-15)
    # facing north (ENU yaw pi/2): east is on the right (left = -1), up stays up
    np.testing.assert_allclose(frames.enu_to_heading([1.0, 0.0, 2.0], math.pi / 2), [0, -1, 2], atol=1e-15)
    # facing north: north is ahead
    np.testing.assert_allclose(frames.enu_to_heading([0.0, 1.0, 0.0], math.pi / 2), [1, 0, 0], atol=1e-15)


def test_heading_to_enu_examples() -> None:
    # facing north (yaw pi/2): forward is +y (north), left is -x (west)
    np.testing.assert_allclose(frames.heading_to_enu([1.0, 0.0, 0.0], math.pi / 2), [0, 1, 0], atol=1e-15)
    np.testing.assert_allclose(frames.heading_to_enu([0.0, 1.0, 0.3], math.pi / 2), [-1, 0, 0.3], atol=1e-15)


@given(vectors, yaws)
def test_enu_heading_round_trip(v: np.ndarray, yaw: float) -> None:
    np.testing.assert_allclose(frames.heading_to_enu(frames.enu_to_heading(v, yaw), yaw), v, atol=1e-12)
    np.testing.assert_allclose(frames.enu_to_heading(frames.heading_to_enu(v, yaw), yaw), v, atol=1e-12)


@given(vectors, yaws)
def test_enu_heading_of_horizontal_vectors_is_the_3d_rotation(v: np.ndarray, yaw: float) -> None:
    # the planar planners (rrt-dwa) rotate (2,) and (n, 2) vectors with the same functions
    for to in (frames.enu_to_heading, frames.heading_to_enu):
        assert np.array_equal(to(v[:2], yaw), to(np.array([v[0], v[1], 0.0]), yaw)[:2])
        batch = np.stack([v[:2], v[1::-1]])
        assert np.array_equal(to(batch, yaw), np.stack([to(b, yaw) for b in batch]))


@given(vectors, yaws)
def test_enu_and_ned_paths_agree_on_the_heading_frame(v: np.ndarray, yaw_enu: float) -> None:
    # the simulator (ENU) and the service (NED) must see the same heading-frame vector
    via_enu = frames.enu_to_heading(v, yaw_enu)
    via_ned = frames.ned_to_heading(frames.enu_to_ned(v), frames.yaw_enu_to_ned(yaw_enu))
    np.testing.assert_allclose(via_enu, via_ned, rtol=0.0, atol=1e-12)


@given(vectors, yaws)
def test_heading_to_enu_and_ned_paths_agree(v: np.ndarray, yaw_enu: float) -> None:
    via_enu = frames.heading_to_enu(v, yaw_enu)
    via_ned = frames.ned_to_enu(frames.heading_to_ned(v, frames.yaw_enu_to_ned(yaw_enu)))
    np.testing.assert_allclose(via_enu, via_ned, rtol=0.0, atol=1e-12)


def test_quat_to_matrix_is_the_rotation_the_quaternion_names() -> None:
    # 90° about z takes body x to world y and body y to world -x
    q = (0.0, 0.0, math.sin(math.pi / 4.0), math.cos(math.pi / 4.0))
    r = np.array(frames.quat_to_matrix(*q)).reshape(3, 3)
    assert r @ np.array([1.0, 0.0, 0.0]) == pytest.approx([0.0, 1.0, 0.0], abs=1e-12)
    assert r @ np.array([0.0, 1.0, 0.0]) == pytest.approx([-1.0, 0.0, 0.0], abs=1e-12)
    rng = np.random.default_rng(3)
    for _ in range(50):  # any unit quaternion: orthonormal, determinant 1, q and -q the same
        quat = rng.normal(size=4)
        quat /= np.linalg.norm(quat)
        r = np.array(frames.quat_to_matrix(*quat)).reshape(3, 3)
        assert r @ r.T == pytest.approx(np.eye(3), abs=1e-12)
        assert np.linalg.det(r) == pytest.approx(1.0, abs=1e-12)
        assert frames.quat_to_matrix(*(-quat)) == pytest.approx(frames.quat_to_matrix(*quat), abs=1e-15)
