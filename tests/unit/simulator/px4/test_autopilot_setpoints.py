"""Offboard setpoint validation (type_mask, frames, non-finite fields), the stream check,
PX4 mode decoding and the parameter store."""

from __future__ import annotations

import math
from types import SimpleNamespace

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

from simulator.px4.modes import (
    AUTO_LOITER,
    AUTO_MISSION,
    AUTO_TAKEOFF,
    NO_MODE_REQUESTED,
    OFFBOARD,
    POSCTL,
    mode_from_set_mode,
)
from simulator.px4.params import (
    MAV_PARAM_TYPE_INT32,
    MAV_PARAM_TYPE_REAL32,
    ParamStore,
    decode_value,
    encode_value,
)
from simulator.px4.setpoints import Rejected, Setpoint, SetpointStream, decode_setpoint


def msg(mask=0x9C7, frame=1, **kw):
    fields = dict(time_boot_ms=1234, coordinate_frame=frame, type_mask=mask, x=0.0, y=0.0, z=0.0, vx=0.0, vy=0.0,
                  vz=0.0, afx=0.0, afy=0.0, afz=0.0, yaw=0.0, yaw_rate=0.0)
    fields.update(kw)
    return SimpleNamespace(**fields)


def test_mavsdk_velocity_mask_uses_velocity_and_yaw_only() -> None:
    sp = decode_setpoint(msg(0x9C7, vx=0.5, vy=-0.1, vz=0.2, yaw=1.0, x=99.0), 0.0, 3.0)
    assert isinstance(sp, Setpoint)
    np.testing.assert_array_equal(sp.velocity_ned_m_s, [0.5, -0.1, 0.2])
    assert np.isnan(sp.position_ned_m).all()  # x=99 is ignored
    assert sp.yaw_ned_rad == 1.0 and sp.yaw_rate_rad_s is None
    assert (sp.time_boot_ms, sp.received_s) == (1234, 3.0)


def test_nan_in_an_ignored_field_is_fine_but_not_in_a_used_one() -> None:
    assert isinstance(decode_setpoint(msg(0x9C7, x=math.nan, afx=math.inf, yaw_rate=math.nan), 0.0, 0.0), Setpoint)
    for field in ("vx", "vy", "vz", "yaw"):
        r = decode_setpoint(msg(0x9C7, **{field: math.nan}), 0.0, 0.0)
        assert isinstance(r, Rejected) and r.kind == "non_finite"
    r = decode_setpoint(msg(0xDF8, x=math.inf), 0.0, 0.0)
    assert isinstance(r, Rejected) and r.kind == "non_finite"


@pytest.mark.parametrize(
    ("kw", "kind"),
    [
        (dict(frame=7), "frame"),  # LOCAL_OFFSET_NED
        (dict(frame=0), "frame"),  # GLOBAL
        (dict(mask=0x9C7 | 512), "force"),
        (dict(mask=0xC3F), "no_position_or_velocity"),  # acceleration only
        (dict(mask=0xDFF), "no_position_or_velocity"),  # all ignored
        (dict(mask=0x9F8, frame=8), "body_position"),
    ],
)
def test_refused_setpoints(kw, kind) -> None:
    r = decode_setpoint(msg(**kw), 0.0, 0.0)
    assert isinstance(r, Rejected) and r.kind == kind


def test_body_ned_velocity_is_rotated_by_the_current_yaw() -> None:
    # facing east (yaw pi/2): 1 m/s forward is 1 m/s east; 1 m/s right is 1 m/s south
    sp = decode_setpoint(msg(0xDC7, frame=8, vx=1.0), math.pi / 2, 0.0)
    np.testing.assert_allclose(sp.velocity_ned_m_s, [0.0, 1.0, 0.0], atol=1e-12)
    sp = decode_setpoint(msg(0xDC7, frame=8, vy=1.0, vz=0.3), math.pi / 2, 0.0)
    np.testing.assert_allclose(sp.velocity_ned_m_s, [-1.0, 0.0, 0.3], atol=1e-12)


def test_per_axis_mix_velocity_xy_position_z() -> None:
    mask = 0b1101_1110_0011  # x, y position ignored; vz ignored; accel, yaw, yaw rate ignored
    sp = decode_setpoint(msg(mask, vx=0.2, vy=0.1, z=-2.0), 0.0, 0.0)
    np.testing.assert_array_equal(sp.position_ned_m[:2], [np.nan, np.nan])
    assert sp.position_ned_m[2] == -2.0
    np.testing.assert_array_equal(sp.velocity_ned_m_s[:2], [0.2, 0.1])
    assert np.isnan(sp.velocity_ned_m_s[2])


@given(st.integers(0, 0xFFFF), st.lists(st.floats(allow_nan=True, allow_infinity=True), min_size=11, max_size=11),
       st.sampled_from([0, 1, 7, 8, 9, 255]))
def test_decode_never_raises_and_accepted_setpoints_are_finite_where_used(mask, values, frame) -> None:
    names = ("x", "y", "z", "vx", "vy", "vz", "afx", "afy", "afz", "yaw", "yaw_rate")
    r = decode_setpoint(msg(mask, frame=frame, **dict(zip(names, values, strict=True))), 0.3, 0.0)
    if isinstance(r, Setpoint):
        used = ~np.isnan(r.position_ned_m) | ~np.isnan(r.velocity_ned_m_s)
        assert used.any()
        assert np.isfinite(r.position_ned_m[~np.isnan(r.position_ned_m)]).all()
        assert np.isfinite(r.velocity_ned_m_s[~np.isnan(r.velocity_ned_m_s)]).all()


def test_stream_ready_after_one_second_and_restarts_after_a_gap() -> None:
    s = SetpointStream()
    assert not s.ready(0.0) and s.age_s(0.0) == math.inf
    for k in range(21):
        s.note(k * 0.05)
    assert s.ready(1.0)
    assert not s.ready(1.6)  # 0.6 s since the last one
    s.note(2.0)  # after a 1 s gap: a new stream
    assert s.started_s == 2.0 and not s.ready(2.0)


def test_mode_from_set_mode() -> None:
    assert mode_from_set_mode(1, 6, 0) == OFFBOARD
    assert mode_from_set_mode(129, 4, 3) == AUTO_LOITER  # armed flag alongside is fine
    assert mode_from_set_mode(1, 4, 2) == AUTO_TAKEOFF
    assert mode_from_set_mode(1, 4, 0) == AUTO_MISSION  # AUTO without sub mode: Commander.cpp picks Mission
    assert mode_from_set_mode(1, 4, 99) is None  # unsupported auto mode: TEMPORARILY_REJECTED
    assert mode_from_set_mode(1, 3, 7) == POSCTL  # sub mode only matters for AUTO
    assert mode_from_set_mode(0, 6, 0) == NO_MODE_REQUESTED  # no flag at all: nothing requested
    assert mode_from_set_mode(4, 0, 0) == AUTO_MISSION  # base-mode AUTO flag
    assert mode_from_set_mode(64 | 8, 0, 0) == POSCTL  # MANUAL_INPUT + GUIDED
    assert mode_from_set_mode(math.nan, 6, 0) is None
    assert mode_from_set_mode(1, 300, 0) is None


def test_int_params_travel_bytewise_like_px4() -> None:
    wire = encode_value(5, MAV_PARAM_TYPE_INT32)
    assert wire != 5.0 and decode_value(wire, MAV_PARAM_TYPE_INT32) == 5
    assert encode_value(1.5, MAV_PARAM_TYPE_REAL32) == 1.5
    big = 1310988
    assert decode_value(encode_value(big, MAV_PARAM_TYPE_INT32), MAV_PARAM_TYPE_INT32) == big


def test_param_store_checks_bounds_types_and_read_only() -> None:
    p = ParamStore()
    assert p["COM_OF_LOSS_T"] == 1.0 and p["MIS_TAKEOFF_ALT"] == 2.5
    assert p.set("MPC_XY_VEL_MAX", 0.8) is None and p["MPC_XY_VEL_MAX"] == 0.8
    assert "outside" in p.set("MPC_XY_VEL_MAX", -1.0)
    assert p.set("COM_OBL_RC_ACT", 2.5) == "not an integer"
    assert p.set("MIS_TAKEOFF_ALT", math.nan) == "not finite"
    assert p.set("SYS_HITL", 1) == "read-only"
    assert p.set("NOPE", 1.0) == "unknown parameter"
    assert p["MPC_XY_VEL_MAX"] == 0.8
    with pytest.raises(ValueError, match="MPC_Z_P"):
        ParamStore({"MPC_Z_P": 99.0})
