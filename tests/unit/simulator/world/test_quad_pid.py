"""The lean cascaded PID on the PyBullet quad: hover, velocity tracking, yaw hold."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest

from simulator.world.quad import QuadParams, write_urdf
from simulator.world.world import World


@pytest.fixture()
def world():
    w = World()
    yield w
    w.close()


def test_hover_holds_within_2cm(world: World) -> None:
    start = np.array([0.5, -0.3, 2.0])
    world.reset_vehicle(start, 0.7)
    worst = 0.0
    for _ in range(240 * 3):  # 3 s at 240 Hz
        world.step(np.zeros(3), 1)
        worst = max(worst, float(np.linalg.norm(world.snapshot().position_enu_m - start)))
    assert worst < 0.02
    assert world.snapshot().yaw_enu_rad == pytest.approx(0.7, abs=1e-3)


def test_tracks_half_metre_per_second_within_5_percent_after_1s(world: World) -> None:
    world.reset_vehicle(np.array([-3.0, 0.0, 2.0]), 0.0)
    cmd = np.array([0.0, 0.5, 0.0])  # north, perpendicular to the heading
    speeds = []
    for _ in range(240 * 3):
        world.step(cmd, 1)
        speeds.append(world.snapshot().velocity_enu_m_s.copy())
    v = np.array(speeds)
    after = v[240:]  # from t = 1 s on
    assert np.max(np.abs(after[:, 1] - 0.5)) <= 0.05 * 0.5
    assert np.max(np.abs(after[:, 0])) < 0.02  # no cross-track drift
    assert np.max(np.abs(after[:, 2])) < 0.02  # altitude held


def test_yaw_held_while_flying(world: World) -> None:
    world.reset_vehicle(np.array([0.0, 0.0, 2.0]), -1.2)
    for _ in range(120):
        world.step(np.array([0.4, 0.3, 0.05]), 8)
    yaw = world.snapshot().yaw_enu_rad
    assert math.isclose(yaw, -1.2, abs_tol=0.01)


def test_disarmed_quad_falls_and_rests_on_ground(world: World) -> None:
    world.reset_vehicle(np.array([0.0, 0.0, 0.5]), 0.0)
    for _ in range(240):
        world.step(np.zeros(3), 1, thrust_enabled=False)
    z = world.snapshot().position_enu_m[2]
    assert 0.0 < z < 0.05  # half the collision cylinder's height is 0.0125 m


def test_shipped_urdf_matches_params(tmp_path: Path) -> None:
    shipped = Path(__file__).parents[4] / "simulator" / "world" / "assets" / "cf2x_like.urdf"
    fresh = write_urdf(tmp_path / "q.urdf", QuadParams())
    assert shipped.read_text() == fresh.read_text()
    assert 'mass value="0.027"' in shipped.read_text()


def test_motor_limit_follows_thrust_to_weight() -> None:
    q = QuadParams()
    # 4·kf·ω²max = 2.25·m·g
    assert 4 * q.kf * q.max_motor_speed_sq == pytest.approx(2.25 * 0.027 * 9.8)


def test_the_controllers_rotation_is_the_frames_one_compiled() -> None:
    import pybullet as p

    from companion.core.frames import quat_to_matrix
    from simulator.world.quad import quat_matrix

    rng = np.random.default_rng(5)
    for _ in range(20):
        q = rng.normal(size=4)
        q /= np.linalg.norm(q)
        assert quat_matrix(*q) == quat_to_matrix(*q)  # jitted and pure: the same bits
        assert quat_to_matrix(*q) == pytest.approx(p.getMatrixFromQuaternion(q.tolist()), abs=1e-12)
