"""AUTO.RTL as PX4's navigator flies a multicopter home (src/modules/navigator/rtl.cpp,
rtl_direct.cpp, rtl_params.yaml): climb to the return altitude, fly home at it, descend to
RTL_DESCEND_ALT, hold RTL_LAND_DELAY seconds (a negative delay: for ever, "completed,
loitering"), land at home and disarm after COM_DISARM_LAND. The mode stays AUTO.RTL throughout;
EXTENDED_SYS_STATE says IN_AIR until the land item and LANDING on it
(src/modules/mavlink/streams/EXTENDED_SYS_STATE.hpp).

The parameters are set with PARAM_SET first, the same on uav-sim and on PX4 SITL: no return
cone (RTL_CONE_ANG 0, so the return altitude is RTL_RETURN_ALT), and acceptance radii small
enough that each phase shows in an 8 m arena (NAV_ACC_RAD, NAV_MC_ALT_RAD). The old values are
put back at the end. PX4's main branch says "Return: ..." where 1.15 says "RTL: ..."; both are
accepted."""

from __future__ import annotations

import contextlib
import math
import struct
import time

import pytest
from pymavlink.dialects.v20 import common as mav

pytestmark = pytest.mark.slow
AUTO_RTL = 0x05040000
OFFBOARD = 0x00060000
ACC_RAD_M = 0.3
ALT_RAD_M = 0.3
RETURN_ALT_M = 3.5
DESCEND_ALT_M = 1.0
LAND_DELAY_S = 3.0
AWAY_M_S = 0.5  # north, for AWAY_S in OFFBOARD before the RTL
AWAY_S = 3.0
RTL_PREFIXES = ("RTL: ", "Return: ")
INT32 = {"RTL_CONE_ANG"}


def _wire(name: str, value: float) -> tuple[float, int]:
    if name in INT32:
        return struct.unpack("<f", struct.pack("<i", int(value)))[0], mav.MAV_PARAM_TYPE_INT32
    return float(value), mav.MAV_PARAM_TYPE_REAL32


def _value(m) -> float:
    if m.param_type == mav.MAV_PARAM_TYPE_INT32:
        return float(struct.unpack("<i", struct.pack("<f", m.param_value))[0])
    return float(m.param_value)


def _read(c, name: str) -> float:
    c.drain()
    c.send(c.conn.mav.param_request_read_send, 1, 1, name.encode(), -1)
    m = c.recv("PARAM_VALUE", 3.0, lambda m: m.param_id == name)
    assert m is not None, f"{name} not answered"
    return _value(m)


def _set(c, name: str, value: float) -> None:
    wire, kind = _wire(name, value)
    for _ in range(3):
        c.drain()
        c.send(c.conn.mav.param_set_send, 1, 1, name.encode(), wire, kind)
        m = c.recv("PARAM_VALUE", 2.0, lambda m: m.param_id == name)
        if m is not None:
            assert _value(m) == pytest.approx(value, abs=1e-4), (name, _value(m))
            return
    raise AssertionError(f"PARAM_SET {name} not answered")


@pytest.fixture
def rtl_params(start_target):
    """A target with ``params`` set (restored afterwards): ``rtl_params(**values)`` → Target."""
    made = []

    def setup(**values: float):
        t = start_target()
        old = {name: _read(t.client, name) for name in values}
        made.append((t, old))
        for name, value in values.items():
            _set(t.client, name, value)
        return t

    yield setup
    for t, old in made:
        for name, value in old.items():
            with contextlib.suppress(AssertionError):  # the test's own failure is the one to report
                _set(t.client, name, value)


def _says(texts: list[str], what: str) -> int:
    """Index of the first STATUSTEXT that is ``what`` after an RTL prefix (or ``what`` itself)."""
    for i, t in enumerate(texts):
        if t == what or any(t.startswith(p + what) for p in RTL_PREFIXES):
            return i
    raise AssertionError(f"no {what!r} in {texts}")


def _fly_rtl(c, until_text: str, timeout_s: float) -> list[tuple[float, object]]:
    """Read everything after the RTL command until a STATUSTEXT containing ``until_text``."""
    seen = []
    deadline = time.monotonic() + timeout_s
    found = False
    while time.monotonic() < deadline:
        m = c.recv(("LOCAL_POSITION_NED", "EXTENDED_SYS_STATE", "HEARTBEAT", "STATUSTEXT"), 0.5)
        if m is None:
            continue
        if m.get_type() == "HEARTBEAT" and (m.get_srcSystem(), m.get_srcComponent()) != (1, 1):
            continue
        seen.append((time.monotonic(), m))
        if m.get_type() == "STATUSTEXT" and until_text in m.text and not found:
            found = True
            deadline = min(deadline, time.monotonic() + 1.5)  # and the heartbeat after it (1 Hz)
    if found:
        return seen
    raise AssertionError(f"no {until_text!r} within {timeout_s} s: {c.statustexts}")


@pytest.mark.ci
def test_rtl_climbs_returns_descends_holds_lands_and_disarms(rtl_params) -> None:
    t = rtl_params(RTL_CONE_ANG=0, RTL_RETURN_ALT=RETURN_ALT_M, RTL_DESCEND_ALT=DESCEND_ALT_M,
                   RTL_LAND_DELAY=LAND_DELAY_S, NAV_ACC_RAD=ACC_RAD_M, NAV_MC_ALT_RAD=ALT_RAD_M)
    c = t.client
    home = c.position()
    assert home is not None
    c.arm_and_take_off()
    c.start_stream(vn=AWAY_M_S)
    c.pump(1.5)
    ack, _ = c.set_mode(OFFBOARD)
    assert ack is not None and ack.result == mav.MAV_RESULT_ACCEPTED, ack
    c.pump(AWAY_S)
    start = c.position()
    d0 = math.hypot(start.x - home.x, start.y - home.y)
    assert d0 > 1.0 and -start.z < RETURN_ALT_M - 0.5, (d0, start.z)
    c.statustexts.clear()
    ack, _ = c.command(mav.MAV_CMD_NAV_RETURN_TO_LAUNCH)
    c.stop_stream()
    assert ack is not None and ack.result == mav.MAV_RESULT_ACCEPTED, ack
    seen = _fly_rtl(c, "Disarmed by landing", 60.0)

    # the texts, in PX4's order
    said = c.statustexts
    order = [_says(said, w) for w in ("Returning to launch", "start return at", "land at destination",
                                      "Disarmed by landing")]
    assert order == sorted(order), said
    assert not any("completed, loitering" in s for s in said), said
    t_land = next(ts for ts, m in seen if m.get_type() == "STATUSTEXT" and "land at destination" in m.text)

    # AUTO.RTL from the first heartbeat after the command to the end; disarmed at the end
    beats = [m for _ts, m in seen if m.get_type() == "HEARTBEAT"]
    assert beats and all(b.custom_mode == AUTO_RTL for b in beats[1:]), [hex(b.custom_mode) for b in beats]
    assert not beats[-1].base_mode & mav.MAV_MODE_FLAG_SAFETY_ARMED

    # the track: climb over the start, return at altitude, descend over home, hold, land
    track = [(ts, m.x - home.x, m.y - home.y, -m.z) for ts, m in seen if m.get_type() == "LOCAL_POSITION_NED"]
    halfway = next(p for p in track if math.hypot(p[1], p[2]) < 0.5 * d0)
    assert halfway[3] > RETURN_ALT_M - ALT_RAD_M - 0.15, ("returned before the climb", halfway)
    top = max(p[3] for p in track)
    assert top == pytest.approx(RETURN_ALT_M, abs=0.3)
    at_home = next(p for p in track if math.hypot(p[1], p[2]) < ACC_RAD_M + 0.1)
    assert at_home[3] > RETURN_ALT_M - ALT_RAD_M - 0.15, ("descended before reaching home", at_home)
    t_hold = next(p[0] for p in track if p[0] > at_home[0] and abs(p[3] - DESCEND_ALT_M) <= ALT_RAD_M)
    assert t_land - t_hold == pytest.approx(LAND_DELAY_S, abs=0.6), "the hold at RTL_DESCEND_ALT"
    holding = [p for p in track if t_hold <= p[0] <= t_land]
    assert all(abs(p[3] - DESCEND_ALT_M) < ALT_RAD_M + 0.1 and math.hypot(p[1], p[2]) < 0.3 for p in holding)
    end = track[-1]
    assert math.hypot(end[1], end[2]) < 0.3 and end[3] < 0.1, ("not landed at home", end)

    # EXTENDED_SYS_STATE: IN_AIR until the land item, LANDING on it, ON_GROUND at the end
    states = [(ts, m.landed_state) for ts, m in seen if m.get_type() == "EXTENDED_SYS_STATE"]
    assert {s for ts, s in states if ts < t_land - 0.3} == {mav.MAV_LANDED_STATE_IN_AIR}, states
    assert mav.MAV_LANDED_STATE_LANDING in {s for ts, s in states if ts > t_land}
    assert states[-1][1] == mav.MAV_LANDED_STATE_ON_GROUND


def test_a_negative_land_delay_loiters_at_the_descend_altitude(rtl_params) -> None:
    descend_m = 1.5
    t = rtl_params(RTL_CONE_ANG=0, RTL_RETURN_ALT=RETURN_ALT_M, RTL_DESCEND_ALT=descend_m,
                   RTL_LAND_DELAY=-1.0, NAV_ACC_RAD=ACC_RAD_M, NAV_MC_ALT_RAD=ALT_RAD_M)
    c = t.client
    c.arm_and_take_off()
    c.statustexts.clear()
    ack, _ = c.command(mav.MAV_CMD_NAV_RETURN_TO_LAUNCH)
    assert ack is not None and ack.result == mav.MAV_RESULT_ACCEPTED, ack
    _fly_rtl(c, "completed, loitering", 40.0)
    c.pump(2.0)  # settle onto the loiter altitude
    watch_until = time.monotonic() + 5.0
    while time.monotonic() < watch_until:
        m = c.recv(("LOCAL_POSITION_NED", "EXTENDED_SYS_STATE", "HEARTBEAT"), 1.0)
        if m is None:
            continue
        if m.get_type() == "LOCAL_POSITION_NED":
            assert abs(-m.z - descend_m) < ALT_RAD_M, m
        elif m.get_type() == "EXTENDED_SYS_STATE":
            assert m.landed_state == mav.MAV_LANDED_STATE_IN_AIR, m
        elif (m.get_srcSystem(), m.get_srcComponent()) == (1, 1):
            assert m.custom_mode == AUTO_RTL and m.base_mode & mav.MAV_MODE_FLAG_SAFETY_ARMED, m
    assert not any("land at destination" in s for s in c.statustexts), c.statustexts
    ack, _ = c.command(mav.MAV_CMD_NAV_LAND)  # leave the vehicle landed and disarmed
    assert ack is not None and ack.result == mav.MAV_RESULT_ACCEPTED, ack
    assert c.recv("STATUSTEXT", 30.0, lambda m: "Disarmed by landing" in m.text) is not None
