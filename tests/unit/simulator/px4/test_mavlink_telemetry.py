"""Telemetry builders (HEARTBEAT, SYS_STATUS, attitude, global ↔ local) and stream rates."""

from __future__ import annotations

import math

import numpy as np
import pybullet as p
import pytest

from companion.core import frames
from companion.core.mavlink import mavlink2 as mav
from simulator.px4.autopilot import Autopilot, VehicleSample
from simulator.px4.modes import AUTO_LOITER, AUTO_TAKEOFF
from simulator.px4.params import ParamStore
from simulator.px4.telemetry import DEFAULT_RATES_HZ, GeoOrigin, Telemetry


def make(position=(0.0, 0.0, 0.0), velocity=(0.0, 0.0, 0.0), yaw=0.0) -> tuple[Autopilot, Telemetry]:
    s = VehicleSample(np.array(position, float), np.array(velocity, float), 0.0, 0.0, yaw)
    ap = Autopilot(ParamStore({"MIS_TAKEOFF_ALT": 2.0}), s)
    ap.update(0.0, s)
    return ap, Telemetry(ap)


def test_heartbeat_is_a_px4_quadrotor_with_custom_mode() -> None:
    ap, tel = make()
    hb = tel.heartbeat()
    assert (hb.type, hb.autopilot) == (mav.MAV_TYPE_QUADROTOR, mav.MAV_AUTOPILOT_PX4) == (2, 12)
    # PX4's AUTO modes: CUSTOM_MODE | AUTO | GUIDED | STABILIZE (HEARTBEAT.hpp, control_mode.cpp)
    assert hb.base_mode == 1 | 4 | 8 | 16 and hb.custom_mode == AUTO_LOITER == 0x03040000
    assert hb.system_status == mav.MAV_STATE_STANDBY
    ap.arm(0.0)
    ap.takeoff(0.0, None)
    hb = tel.heartbeat()
    assert hb.base_mode == 128 | 1 | 4 | 8 | 16 and hb.custom_mode == AUTO_TAKEOFF == 0x02040000
    assert hb.system_status == mav.MAV_STATE_ACTIVE


def test_heartbeat_base_mode_follows_px4s_control_mode_flags() -> None:
    from simulator.px4.modes import OFFBOARD, POSCTL, heartbeat_base_mode

    assert heartbeat_base_mode(OFFBOARD, True) == 128 | 1 | 16      # velocity setpoints: attitude controlled
    assert heartbeat_base_mode(POSCTL, False) == 1 | 64 | 16        # manual input, stabilised
    assert heartbeat_base_mode(AUTO_TAKEOFF, False) == 1 | 4 | 8 | 16


def test_sys_status_prearm_bit_follows_armability() -> None:
    ap, tel = make()
    need = (mav.MAV_SYS_STATUS_SENSOR_3D_GYRO | mav.MAV_SYS_STATUS_SENSOR_3D_ACCEL | mav.MAV_SYS_STATUS_SENSOR_3D_MAG
            | mav.MAV_SYS_STATUS_SENSOR_GPS)
    s = tel.sys_status()
    for field in (s.onboard_control_sensors_present, s.onboard_control_sensors_enabled,
                  s.onboard_control_sensors_health):
        assert field & need == need
    assert s.onboard_control_sensors_health & 0x10000000
    in_air = VehicleSample(np.array([0.0, 0.0, -2.0]), np.zeros(3), 0.0, 0.0, 0.0)
    ap.update(0.1, in_air)
    s = tel.sys_status()
    assert s.onboard_control_sensors_present & 0x10000000 and not s.onboard_control_sensors_health & 0x10000000


def test_default_rates_are_px4_onboard_rates() -> None:
    _, tel = make()
    counts: dict[str, int] = {}
    for k in range(1, 4 * 240 + 1):
        for m in tel.due(k / 240):
            counts[m.get_type()] = counts.get(m.get_type(), 0) + 1
    expect = {"ATTITUDE": 100, "GLOBAL_POSITION_INT": 50, "LOCAL_POSITION_NED": 30, "POSITION_TARGET_LOCAL_NED": 10,
              "SYS_STATUS": 5, "EXTENDED_SYS_STATE": 5, "HEARTBEAT": 1}
    for name, hz in expect.items():
        assert counts[name] / 4.0 == pytest.approx(hz, rel=0.02, abs=0.5), name
    assert DEFAULT_RATES_HZ[mav.MAVLINK_MSG_ID_ATTITUDE] == 100.0


def test_global_position_is_consistent_with_local() -> None:
    _, tel = make(position=(100.0, -50.0, -2.0), velocity=(0.5, -0.25, 0.1), yaw=math.radians(270))
    g = tel.global_position_int(1.0)
    o = GeoOrigin()
    lat = o.lat_deg + math.degrees(100.0 / 6_371_000.0)
    lon = o.lon_deg + math.degrees(-50.0 / (6_371_000.0 * math.cos(math.radians(o.lat_deg))))
    assert g.lat == round(lat * 1e7) and g.lon == round(lon * 1e7)
    assert g.alt == round((488.0 + 2.0) * 1000) and g.relative_alt == 2000
    assert (g.vx, g.vy, g.vz) == (50, -25, 10) and g.hdg == 27000 and g.time_boot_ms == 1000
    back = frames.geodetic_to_ned(g.lat / 1e7, g.lon / 1e7, g.alt / 1e3, o.lat_deg, o.lon_deg, o.alt_amsl_m)
    np.testing.assert_allclose(back, [100.0, -50.0, -2.0], atol=0.02)
    h = tel.home_position()
    assert h.altitude == 488000 and (h.x, h.y, h.z) == (100.0, -50.0, 0.0)


def test_attitude_conversion_from_pybullet_enu_flu() -> None:
    q = p.getQuaternionFromEuler([0.1, 0.2, 0.7])  # roll right-wing-down, nose down, yaw 0.7 rad CCW from east
    roll, pitch, yaw, _, _, yr = frames.enu_flu_to_ned_frd_attitude(q, (0.0, 0.0, 1.0))
    assert roll == pytest.approx(0.1) and pitch == pytest.approx(-0.2)
    assert yaw == pytest.approx(frames.yaw_enu_to_ned(0.7))
    assert yr == pytest.approx(-math.cos(0.1) * math.cos(0.2), abs=1e-9)  # CCW world spin is a negative FRD yaw rate
    level = frames.enu_flu_to_ned_frd_attitude((0, 0, 0, 1), (0.0, 0.0, 0.0))
    assert level[:3] == pytest.approx((0.0, 0.0, math.pi / 2))  # PyBullet yaw 0 faces east = NED yaw 90°


def test_position_target_reports_what_the_controller_tracks() -> None:
    ap, tel = make()
    ap.arm(0.0)
    ap.takeoff(0.0, None)
    s = VehicleSample(np.zeros(3), np.zeros(3), 0.0, 0.0, 0.0)
    ap.update(0.01, s)
    t = tel.position_target_local_ned(0.01)
    assert t.type_mask & 0b111 == 0 and t.z == pytest.approx(-2.0)
    assert t.vz < 0 and t.coordinate_frame == mav.MAV_FRAME_LOCAL_NED
