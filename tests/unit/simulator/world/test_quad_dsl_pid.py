"""gym-pybullet-drones' DSLPIDControl on the PyBullet quad (``World(controller="dsl-pid")``): hover,
its published response, motor bounds, NaN-free flight, and the World's decision stepping."""

from __future__ import annotations

import math

import numpy as np
import pytest

from simulator.world.dsl_pid import DSLPID, DSLPIDGains
from simulator.world.quad import PIDGains
from simulator.world.response import GPD_REFERENCE, measure
from simulator.world.world import World


@pytest.fixture()
def world():
    w = World(controller="dsl-pid")
    yield w
    w.close()


def test_hover_holds_within_2cm(world: World) -> None:
    start = np.array([0.5, -0.3, 2.0])
    world.reset_vehicle(start, 0.7)
    worst = 0.0
    for _ in range(240 * 3):
        world.step(np.zeros(3), 1)
        worst = max(worst, float(np.linalg.norm(world.snapshot().position_enu_m - start)))
    assert worst < 0.02
    assert world.snapshot().yaw_enu_rad == pytest.approx(0.7, abs=1e-3)


def test_yaw_at_pi_is_held_across_the_wrap() -> None:
    """A heading at ±π flies as a heading at 0 does (the Euler-rate difference is wrapped)."""
    worst = []
    for yaw0 in (0.0, math.pi):
        w = World(controller="dsl-pid")
        w.reset_vehicle(np.array([0.0, 0.0, 2.0]), yaw0)
        dev = 0.0
        for _ in range(60):
            w.step(frames_rotate(np.array([0.3, -0.2, 0.05]), yaw0), 8)
            dev = max(dev, abs(math.remainder(w.snapshot().yaw_enu_rad - yaw0, 2 * math.pi)))
        assert np.all(np.isfinite(w.snapshot().velocity_enu_m_s))
        w.close()
        worst.append(dev)
    assert worst[1] == pytest.approx(worst[0], abs=1e-6)
    assert worst[1] < 0.02


def frames_rotate(v: np.ndarray, yaw: float) -> np.ndarray:
    c, s = math.cos(yaw), math.sin(yaw)
    return np.array([c * v[0] - s * v[1], s * v[0] + c * v[1], v[2]])


def test_response_matches_gym_pybullet_drones_at_240hz() -> None:
    """Within a tick or two, 2 % of speed and 1.5 degrees of the reference measurement of
    DSLPIDControl (gym-pybullet-drones 90b178a, VEL action at 240 Hz)."""
    got = measure("dsl-pid", "tick")
    ref = GPD_REFERENCE["gpd-240hz"]
    assert got["step_t50_s"] == pytest.approx(ref["step_t50_s"], abs=2.5 / 240)
    assert got["step_t90_s"] == pytest.approx(ref["step_t90_s"], abs=2.5 / 240)
    assert got["step_overshoot_pct"] == pytest.approx(ref["step_overshoot_pct"], abs=2.0)
    assert got["reversal_forward_m"] == pytest.approx(ref["reversal_forward_m"], abs=0.01)
    assert got["reversal_min_velocity_m_s"] == pytest.approx(ref["reversal_min_velocity_m_s"], abs=0.03)
    assert got["reversal_max_tilt_deg"] == pytest.approx(ref["reversal_max_tilt_deg"], abs=1.5)
    assert got["vertical_t90_s"] == pytest.approx(ref["vertical_t90_s"], abs=2.5 / 240)


def test_motor_commands_stay_within_the_pwm_limits_and_finite() -> None:
    ctrl = DSLPID()
    lo, hi = DSLPIDGains().rpm_range()
    rng = np.random.default_rng(3)
    for _ in range(2000):
        q = rng.normal(size=4)
        q /= np.linalg.norm(q)
        rpm = ctrl.motor_rpm(rng.uniform(-5, 5, 3), q, rng.uniform(-4, 4, 3), rng.uniform(-5, 5, 3),
                             rng.uniform(-2, 2, 3), float(rng.uniform(-math.pi, math.pi)))
        assert all(lo - 1e-9 <= r <= hi + 1e-9 for r in rpm), rpm
        assert np.all(np.isfinite(ctrl._integ))
    # the PWM range is the cf2x's thrust-to-weight: 4·kf·rpm_max² ≈ 2.25 m·g
    q = ctrl.params
    assert 4 * q.kf * hi**2 == pytest.approx(q.thrust_to_weight * q.hover_thrust_n, rel=0.01)


def test_random_flight_is_nan_free_and_tilt_bounded(world: World) -> None:
    world.reset_vehicle(np.array([0.0, 0.0, 2.0]), -0.4)
    rng = np.random.default_rng(0)
    worst_tilt = 0.0
    for _ in range(150):  # 5 s of 30 Hz decisions within the env's speed range
        world.step(rng.uniform(-0.6, 0.6, 3) * [1, 1, 0.3], 8)
        s = world.snapshot()
        assert np.all(np.isfinite(s.position_enu_m)) and np.all(np.isfinite(s.velocity_enu_m_s))
        qx, qy = s.quaternion_xyzw[:2]
        worst_tilt = max(worst_tilt, math.degrees(math.acos(1 - 2 * (qx * qx + qy * qy))))
    assert worst_tilt < 60.0
    assert 1.0 < world.snapshot().position_enu_m[2] < 3.0


def test_decision_step_equals_eight_ticks_bit_for_bit() -> None:
    a, b = World(controller="dsl-pid"), World(controller="dsl-pid")
    try:
        for w in (a, b):
            w.reset_vehicle(np.array([0.2, 0.1, 2.0]), 0.3)
        rng = np.random.default_rng(1)
        for _ in range(40):
            v = rng.uniform(-0.6, 0.6, 3)
            a.step(v, 8)
            for _ in range(8):
                b.step(v, 1)
            sa, sb = a.snapshot(), b.snapshot()
            np.testing.assert_array_equal(sa.position_enu_m, sb.position_enu_m)
            np.testing.assert_array_equal(sa.quaternion_xyzw, sb.quaternion_xyzw)
    finally:
        a.close()
        b.close()


def test_control_at_30hz_holds_the_motors_for_a_decision() -> None:
    ctrl = DSLPID(gains=DSLPIDGains(ticks_per_control=8))
    rng = np.random.default_rng(2)
    # small velocity errors keep the torques inside their ±3200 PWM clip, so each state differs
    outs = [ctrl.control((0.0, 0.0, 2.0), (0.0, 0.0, 0.0, 1.0), rng.uniform(-0.01, 0.01, 3), (0.0, 0.0, 0.0),
                         np.zeros(3), 0.0) for _ in range(16)]
    assert len(set(outs[:8])) == 1 and len(set(outs[8:])) == 1
    assert outs[0] != outs[8]


def test_reset_clears_the_controller_state(world: World) -> None:
    world.reset_vehicle(np.array([0.0, 0.0, 2.0]), 0.0)
    world.step(np.array([0.5, 0.0, 0.1]), 24)
    assert np.any(world.pid._integ != 0.0)
    world.reset_vehicle(np.array([0.0, 0.0, 2.0]), 0.0)
    assert np.all(world.pid._integ == 0.0)


def test_controller_and_gains_are_checked() -> None:
    with pytest.raises(ValueError, match="controller"):
        World(controller="bogus")  # type: ignore[arg-type]
    with pytest.raises(ValueError, match="DSLPIDGains"):
        World(controller="dsl-pid", gains=PIDGains())
    with pytest.raises(ValueError, match="ticks_per_control"):
        DSLPID(gains=DSLPIDGains(ticks_per_control=0))
