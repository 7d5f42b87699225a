"""The socket-free autopilot state machine, driven by a fake clock and a fake vehicle."""

from __future__ import annotations

import math
from types import SimpleNamespace

import numpy as np
import pytest

from simulator.px4.autopilot import (
    ACCEPTED,
    TEMPORARILY_REJECTED,
    Autopilot,
    ControlOutput,
    VehicleSample,
)
from simulator.px4.modes import (
    AUTO_LAND,
    AUTO_LOITER,
    AUTO_RTL,
    AUTO_TAKEOFF,
    OFFBOARD,
    POSCTL,
    LandedState,
    custom_mode,
)
from simulator.px4.params import ParamStore
from simulator.px4.setpoints import decode_setpoint

DT = 1.0 / 240.0


class FakeVehicle:
    """Tracks the commanded velocity perfectly; falls at 1 m/s without thrust; ground at z = 0."""

    def __init__(self, position_ned=(1.0, -2.0, 0.0), yaw=0.3) -> None:
        self.p = np.array(position_ned, dtype=float)
        self.v = np.zeros(3)
        self.yaw = yaw

    def sample(self) -> VehicleSample:
        return VehicleSample(self.p.copy(), self.v.copy(), 0.0, 0.0, self.yaw)

    def step(self, out: ControlOutput) -> None:
        self.v = np.array(out.velocity_ned_m_s) if out.thrust_enabled else np.array([0.0, 0.0, 1.0])
        self.yaw = out.yaw_ned_rad if out.thrust_enabled else self.yaw
        self.p = self.p + self.v * DT
        if self.p[2] >= 0.0:
            self.p[2], self.v[2] = 0.0, 0.0
            if not out.thrust_enabled:
                self.v[:] = 0.0


class Sim:
    """Autopilot + fake vehicle + fake clock."""

    def __init__(self, **params: float) -> None:
        self.t = 0.0
        self.veh = FakeVehicle()
        self.ap = Autopilot(ParamStore({"MIS_TAKEOFF_ALT": 2.0, **params}), self.veh.sample())
        self.ap.update(0.0, self.veh.sample())

    def run(self, seconds: float, until=None, each=None) -> float:
        """Advance up to ``seconds``; stop early when ``until()`` is true. Returns the sim time."""
        for _ in range(round(seconds / DT)):
            if each is not None:
                each(self.t)
            out = self.ap.update(self.t, self.veh.sample())
            self.veh.step(out)
            self.t += DT
            if until is not None and until():
                break
        self.ap.update(self.t, self.veh.sample())
        return self.t

    def fly_to_altitude(self) -> None:
        assert self.ap.arm(self.t) == ACCEPTED
        assert self.ap.takeoff(self.t, None) == ACCEPTED
        self.run(15.0, until=lambda: self.ap.mode == AUTO_LOITER)
        self.run(2.0)

    def stream(self, vx=0.0, vy=0.0, vz=0.0, mask=0x9C7, yaw=0.0):
        """A callback that offers a velocity setpoint at 20 Hz."""
        last = [-1.0]

        def each(t: float) -> None:
            if t - last[0] >= 0.05 - 1e-9:
                last[0] = t
                msg = SimpleNamespace(time_boot_ms=int(t * 1000), coordinate_frame=1, type_mask=mask,
                                      x=0.0, y=0.0, z=0.0, vx=vx, vy=vy, vz=vz, afx=0.0, afy=0.0, afz=0.0,
                                      yaw=yaw, yaw_rate=0.0)
                sp = decode_setpoint(msg, self.veh.yaw, t)
                assert not hasattr(sp, "kind"), sp
                self.ap.offer_setpoint(sp)

        return each


def texts(ap: Autopilot) -> list[str]:
    return [t for _, t in ap.statustexts]


# ---------------------------------------------------------------- boot, arming


def test_boots_landed_disarmed_in_hold_and_armable() -> None:
    s = Sim()
    assert (s.ap.armed, s.ap.mode, s.ap.landed_state) == (False, AUTO_LOITER, LandedState.ON_GROUND)
    assert s.ap.prearm_failure() is None
    np.testing.assert_allclose(s.ap.home_ned_m, [1.0, -2.0, 0.0])


def test_arm_on_ground_is_accepted_and_idles_the_motors() -> None:
    s = Sim()
    assert s.ap.arm(0.0) == ACCEPTED and s.ap.armed and s.ap.changed
    out = s.ap.update(0.1, s.veh.sample())
    assert not out.thrust_enabled  # armed in Hold on the ground: spinning at idle, not climbing


def test_arm_is_denied_in_the_air_unless_forced() -> None:
    s = Sim()
    s.fly_to_altitude()
    s.ap.disarm(s.t, force=True)
    s.run(0.2)  # falling, still in the air
    assert s.ap.landed_state != LandedState.ON_GROUND
    assert s.ap.arm(s.t) == TEMPORARILY_REJECTED  # Commander.cpp: a refused arm
    assert "Arming denied: not landed" in texts(s.ap)
    assert s.ap.arm(s.t, force=True) == ACCEPTED


def test_disarm_in_air_needs_the_force_magic() -> None:
    s = Sim()
    s.fly_to_altitude()
    assert s.ap.disarm(s.t) == TEMPORARILY_REJECTED and s.ap.armed
    assert s.ap.disarm(s.t, force=True) == ACCEPTED and not s.ap.armed


def test_auto_disarm_ten_seconds_after_arming_without_takeoff() -> None:
    s = Sim()
    s.ap.arm(0.0)
    s.run(9.9)
    assert s.ap.armed
    s.run(0.2)
    assert not s.ap.armed
    assert "Disarmed by auto preflight disarming" in texts(s.ap)  # PX4's reason text


# ---------------------------------------------------------------- takeoff and land


def test_takeoff_denied_when_disarmed() -> None:
    s = Sim()
    assert s.ap.takeoff(0.0, None) == TEMPORARILY_REJECTED
    assert s.ap.mode == AUTO_LOITER


def test_takeoff_climbs_to_mis_takeoff_alt_then_holds() -> None:
    s = Sim()
    s.ap.arm(0.0)
    assert s.ap.takeoff(0.0, None) == ACCEPTED
    assert s.ap.mode == AUTO_TAKEOFF
    s.run(1.0)
    assert s.ap.landed_state == LandedState.TAKEOFF
    s.run(15.0, until=lambda: s.ap.mode == AUTO_LOITER)
    assert s.ap.mode == AUTO_LOITER and s.ap.landed_state == LandedState.IN_AIR
    s.run(3.0)
    assert s.veh.p[2] == pytest.approx(-2.0, abs=0.05)
    np.testing.assert_allclose(s.veh.p[:2], [1.0, -2.0], atol=1e-6)
    assert s.veh.yaw == pytest.approx(0.3)  # takeoff keeps the yaw it had


def test_takeoff_below_the_minimum_uses_the_minimum_like_px4() -> None:
    s = Sim()
    s.ap.arm(0.0)
    assert s.ap.takeoff(0.0, 0.5) == ACCEPTED
    assert s.ap.hold_ned_m[2] == pytest.approx(-2.0)
    assert "Using minimum takeoff altitude: 2.00 m" in texts(s.ap)
    assert s.ap.takeoff(0.0, 3.0) == ACCEPTED and s.ap.hold_ned_m[2] == pytest.approx(-3.0)


def test_land_touches_down_then_disarms_two_seconds_later() -> None:
    s = Sim()
    s.fly_to_altitude()
    assert s.ap.land(s.t) == ACCEPTED and s.ap.mode == AUTO_LAND
    s.run(0.5)
    assert s.ap.landed_state == LandedState.LANDING
    t_down = s.run(20.0, until=lambda: s.ap.on_ground)
    assert s.ap.armed
    s.run(1.8)
    assert s.ap.armed
    s.run(0.4)
    assert not s.ap.armed and s.t - t_down == pytest.approx(2.0, abs=0.25)
    assert "Landing at current position" in texts(s.ap) and "Disarmed by landing" in texts(s.ap)


def test_rtl_returns_home_and_lands() -> None:
    s = Sim()
    s.fly_to_altitude()
    s.veh.p[:2] += [1.0, 1.0]  # pushed away from home
    assert s.ap.return_to_launch(s.t) == ACCEPTED and s.ap.mode == AUTO_RTL
    s.run(30.0, until=lambda: not s.ap.armed)
    np.testing.assert_allclose(s.veh.p[:2], [1.0, -2.0], atol=0.25)
    assert s.ap.on_ground and not s.ap.armed
    said = texts(s.ap)
    assert said.index("Returning to launch") < said.index("RTL: land at destination") < said.index("Disarmed by landing")


def test_land_and_rtl_are_not_armable_modes() -> None:
    s = Sim()
    s.ap.set_mode(0.0, AUTO_LAND)
    assert s.ap.arm(0.0) == TEMPORARILY_REJECTED


# ---------------------------------------------------------------- modes and offboard


def test_modes_uav_sim_cannot_fly_are_temporarily_rejected() -> None:
    s = Sim()
    assert s.ap.set_mode(0.0, custom_mode(5)) == TEMPORARILY_REJECTED  # ACRO (no RC)
    assert s.ap.set_mode(0.0, custom_mode(1)) == TEMPORARILY_REJECTED  # MANUAL
    assert s.ap.set_mode(0.0, POSCTL) == ACCEPTED and s.ap.mode == POSCTL


def test_offboard_refused_without_a_stream() -> None:
    s = Sim()
    assert s.ap.set_mode(0.0, OFFBOARD) == TEMPORARILY_REJECTED
    assert s.ap.mode == AUTO_LOITER
    assert "Switching to Offboard is currently not available" in texts(s.ap)


def test_offboard_needs_one_second_of_stream_faster_than_2_hz() -> None:
    s = Sim()
    s.run(0.5, each=s.stream())
    assert s.ap.set_mode(s.t, OFFBOARD) == TEMPORARILY_REJECTED  # only 0.5 s
    s.run(0.6, each=s.stream())
    assert s.ap.set_mode(s.t, OFFBOARD) == ACCEPTED


def test_offboard_refused_with_a_1_hz_stream() -> None:
    s = Sim()
    for k in range(4):
        s.run(1.0)
        msg = SimpleNamespace(time_boot_ms=k, coordinate_frame=1, type_mask=0x9C7, x=0, y=0, z=0, vx=0.0,
                              vy=0.0, vz=0.0, afx=0, afy=0, afz=0, yaw=0.0, yaw_rate=0)
        s.ap.offer_setpoint(decode_setpoint(msg, 0.0, s.t))
    assert s.ap.set_mode(s.t, OFFBOARD) == TEMPORARILY_REJECTED


def test_offboard_velocity_moves_the_vehicle_and_holds_yaw_when_ignored() -> None:
    s = Sim()
    s.fly_to_altitude()
    s.run(1.2, each=s.stream(mask=0xDC7))  # velocity only, yaw ignored
    assert s.ap.set_mode(s.t, OFFBOARD) == ACCEPTED
    p0 = s.veh.p.copy()
    s.run(2.0, each=s.stream(vx=0.5, mask=0xDC7))
    np.testing.assert_allclose(s.veh.p - p0, [1.0, 0.0, 0.0], atol=0.03)
    assert s.veh.yaw == pytest.approx(0.3)


def test_offboard_velocity_is_clipped_to_mpc_limits() -> None:
    s = Sim(MPC_XY_VEL_MAX=0.5)
    s.fly_to_altitude()
    s.run(1.2, each=s.stream())
    s.ap.set_mode(s.t, OFFBOARD)
    s.run(0.2, each=s.stream(vx=3.0, vy=4.0))
    np.testing.assert_allclose(s.ap.target_velocity_ned_m_s[:2], [0.3, 0.4], atol=1e-9)


def test_offboard_loss_fails_over_to_hold_after_com_of_loss_t() -> None:
    s = Sim()
    s.fly_to_altitude()
    s.run(1.2, each=s.stream())
    s.ap.set_mode(s.t, OFFBOARD)
    s.run(0.5, each=s.stream(vx=0.2))
    last = s.ap.stream.last_s
    t_switch = s.run(3.0, until=lambda: s.ap.mode != OFFBOARD)
    assert s.ap.mode == AUTO_LOITER and s.ap.failsafe_active
    assert t_switch - last == pytest.approx(1.0, abs=2 * DT)
    assert any("offboard signal lost" in t for t in texts(s.ap))


@pytest.mark.parametrize(("action", "mode"), [(3, AUTO_RTL), (4, AUTO_LAND), (5, AUTO_LOITER), (0, AUTO_LOITER)])
def test_offboard_loss_action_follows_com_obl_rc_act(action: int, mode: int) -> None:
    s = Sim(COM_OBL_RC_ACT=action, COM_OF_LOSS_T=0.5)
    s.fly_to_altitude()
    s.run(1.2, each=s.stream())
    s.ap.set_mode(s.t, OFFBOARD)
    s.run(0.8)
    assert s.ap.mode == mode


def test_collision_hold_leaves_offboard() -> None:
    s = Sim()
    s.fly_to_altitude()
    s.run(1.2, each=s.stream())
    s.ap.set_mode(s.t, OFFBOARD)
    s.ap.hold_after_crash(s.t, "obstacle")
    assert s.ap.mode == AUTO_LOITER
    assert "Collision (obstacle): holding position" in texts(s.ap)


def test_position_setpoint_is_flown_with_a_p_loop() -> None:
    s = Sim()
    s.fly_to_altitude()
    target = s.veh.p + np.array([0.5, -0.5, 0.0])

    def each(t: float) -> None:
        msg = SimpleNamespace(time_boot_ms=0, coordinate_frame=1, type_mask=0xDF8, x=target[0], y=target[1],
                              z=target[2], vx=math.nan, vy=math.nan, vz=math.nan, afx=0, afy=0, afz=0,
                              yaw=0, yaw_rate=0)
        s.ap.offer_setpoint(decode_setpoint(msg, s.veh.yaw, t))

    s.run(1.2, each=each)
    s.ap.set_mode(s.t, OFFBOARD)
    s.run(8.0, each=each)
    np.testing.assert_allclose(s.veh.p, target, atol=0.02)
