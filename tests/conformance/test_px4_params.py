"""The parameter protocol as PX4 answers it (src/modules/mavlink/mavlink_parameters.cpp): the
parameters ground stations read at connect exist with PX4's names and types, INT32 values travel
byte-wise, a list starts with _HASH_CHECK, an unknown name or index gets PARAM_ERROR."""

from __future__ import annotations

import struct
import time

import pytest
from pymavlink.dialects.v20 import common as mav

#: read at connect by QGroundControl (mavlink_parameters.cpp keeps these for it), MAVSDK and the companion
CONNECT_PARAMS = {
    "MAV_SYS_ID": mav.MAV_PARAM_TYPE_INT32, "MAV_COMP_ID": mav.MAV_PARAM_TYPE_INT32,
    "SYS_AUTOSTART": mav.MAV_PARAM_TYPE_INT32, "BAT_LOW_THR": mav.MAV_PARAM_TYPE_REAL32,
    "BAT_CRIT_THR": mav.MAV_PARAM_TYPE_REAL32, "BAT_EMERGEN_THR": mav.MAV_PARAM_TYPE_REAL32,
    "CAL_ACC0_ID": mav.MAV_PARAM_TYPE_INT32, "CAL_GYRO0_ID": mav.MAV_PARAM_TYPE_INT32,
    "CAL_MAG0_ID": mav.MAV_PARAM_TYPE_INT32, "SENS_BOARD_ROT": mav.MAV_PARAM_TYPE_INT32,
    "SYS_PARAM_VER": mav.MAV_PARAM_TYPE_INT32, "MAV_0_FORWARD": mav.MAV_PARAM_TYPE_INT32,
    "MAV_1_FORWARD": mav.MAV_PARAM_TYPE_INT32, "MAV_HB_FORW_EN": mav.MAV_PARAM_TYPE_INT32,
    "NAV_ACC_RAD": mav.MAV_PARAM_TYPE_REAL32, "MIS_TAKEOFF_ALT": mav.MAV_PARAM_TYPE_REAL32,
    "COM_OF_LOSS_T": mav.MAV_PARAM_TYPE_REAL32, "COM_OBL_RC_ACT": mav.MAV_PARAM_TYPE_INT32,
}


def _read(client, name: str, timeout_s: float = 2.0):
    client.drain()
    client.send(client.conn.mav.param_request_read_send, 1, 1, name.encode(), -1)
    return client.recv(("PARAM_VALUE", "PARAM_ERROR"), timeout_s,
                       lambda m: m.get_type() == "PARAM_ERROR" or m.param_id == name)


@pytest.mark.parametrize("name", sorted(CONNECT_PARAMS))
def test_connect_parameter_exists_with_px4_type(vehicle, name: str) -> None:
    m = _read(vehicle.client, name)
    assert m is not None and m.get_type() == "PARAM_VALUE", m
    assert m.param_type == CONNECT_PARAMS[name]


#: Return mode (src/modules/navigator/rtl_params.yaml, navigator_params.c): type, PX4's default
RTL_PARAMS = {
    "RTL_RETURN_ALT": (mav.MAV_PARAM_TYPE_REAL32, 60.0), "RTL_DESCEND_ALT": (mav.MAV_PARAM_TYPE_REAL32, 30.0),
    "RTL_LAND_DELAY": (mav.MAV_PARAM_TYPE_REAL32, 0.0), "RTL_MIN_DIST": (mav.MAV_PARAM_TYPE_REAL32, 10.0),
    "RTL_CONE_ANG": (mav.MAV_PARAM_TYPE_INT32, 45), "RTL_TYPE": (mav.MAV_PARAM_TYPE_INT32, 0),
    "NAV_MC_ALT_RAD": (mav.MAV_PARAM_TYPE_REAL32, 0.8),
}


@pytest.mark.parametrize("name", sorted(RTL_PARAMS))
def test_return_mode_parameter_has_px4_type_and_default(vehicle, name: str) -> None:
    m = _read(vehicle.client, name)
    assert m is not None and m.get_type() == "PARAM_VALUE", m
    kind, default = RTL_PARAMS[name]
    assert m.param_type == kind
    if not vehicle.external:  # an airframe may change a real PX4's defaults
        value = struct.unpack("<i", struct.pack("<f", m.param_value))[0] if kind == mav.MAV_PARAM_TYPE_INT32 \
            else m.param_value
        assert value == pytest.approx(default)


def test_int32_values_are_bytewise(vehicle) -> None:
    m = _read(vehicle.client, "MAV_SYS_ID")
    assert struct.unpack("<i", struct.pack("<f", m.param_value))[0] == 1  # the bytes, not the float 1.0
    assert m.param_value != 1.0


def test_unknown_name_gets_param_error_does_not_exist(vehicle) -> None:
    m = _read(vehicle.client, "NO_SUCH_PARAM")
    assert m is not None and m.get_type() == "PARAM_ERROR", m
    assert (m.param_id, m.error) == ("NO_SUCH_PARAM", mav.MAV_PARAM_ERROR_DOES_NOT_EXIST)
    assert (m.target_system, m.target_component) == (255, 190)


def test_unknown_index_gets_param_error(vehicle) -> None:
    c = vehicle.client
    c.drain()
    c.send(c.conn.mav.param_request_read_send, 1, 1, b"", 30000)
    m = c.recv(("PARAM_VALUE", "PARAM_ERROR"), 2.0)
    assert m is not None and m.get_type() == "PARAM_ERROR" and m.param_index == 30000, m


def test_list_starts_with_the_hash_check(vehicle) -> None:
    c = vehicle.client
    c.drain()
    c.send(c.conn.mav.param_request_list_send, 1, 1)
    first = c.recv("PARAM_VALUE", 2.0)
    assert first is not None and first.param_id == "_HASH_CHECK", first
    assert (first.param_index, first.param_type) == (65535, mav.MAV_PARAM_TYPE_UINT32)
    seen = {first.param_id}
    deadline = time.monotonic() + 10.0
    while len(seen) < first.param_count + 1 and time.monotonic() < deadline:
        m = c.recv("PARAM_VALUE", 1.0)
        if m is None:
            break
        seen.add(m.param_id)
    assert set(CONNECT_PARAMS) <= seen


def test_set_of_an_unknown_parameter_gets_param_error(vehicle) -> None:
    c = vehicle.client
    c.drain()
    c.send(c.conn.mav.param_set_send, 1, 1, b"NO_SUCH_PARAM", 1.0, mav.MAV_PARAM_TYPE_REAL32)
    m = c.recv(("PARAM_VALUE", "PARAM_ERROR"), 2.0)
    assert m is not None and m.get_type() == "PARAM_ERROR" and m.error == mav.MAV_PARAM_ERROR_DOES_NOT_EXIST, m


def test_set_with_the_wrong_type_is_not_answered(vehicle) -> None:
    c = vehicle.client
    c.drain()
    c.send(c.conn.mav.param_set_send, 1, 1, b"COM_OF_LOSS_T", 2.0, mav.MAV_PARAM_TYPE_INT32)
    assert c.recv(("PARAM_VALUE", "PARAM_ERROR"), 1.0, lambda m: m.get_type() == "PARAM_ERROR"
                  or m.param_id == "COM_OF_LOSS_T") is None
    m = _read(c, "COM_OF_LOSS_T")
    assert m.param_value != struct.unpack("<f", struct.pack("<i", 2))[0]  # unchanged


def test_requests_for_system_0_are_not_answered(vehicle) -> None:
    c = vehicle.client
    c.drain()
    c.send(c.conn.mav.param_request_read_send, 0, 0, b"MAV_SYS_ID", -1)
    assert c.recv(("PARAM_VALUE", "PARAM_ERROR"), 1.0) is None
