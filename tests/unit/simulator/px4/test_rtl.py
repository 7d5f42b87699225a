"""AUTO.RTL's phases (simulator/px4/rtl.py) as PX4's navigator flies them (rtl.cpp, rtl_direct.cpp),
driven through the autopilot with the fake vehicle and clock of test_autopilot."""

from __future__ import annotations

import math
from types import SimpleNamespace

import numpy as np
import pytest
from pymavlink.dialects.v20 import common as mav

from simulator.px4.autopilot import ACCEPTED
from simulator.px4.mavlink_params import ParamProtocol
from simulator.px4.modes import AUTO_RTL, LandedState
from simulator.px4.params import ParamStore, encode_value
from simulator.px4.rtl import RtlPhase, return_altitude

from .test_autopilot import Sim, texts

HOME_XY = np.array([1.0, -2.0])


def _params(**values: float) -> ParamStore:
    return ParamStore(values)


# ---------------------------------------------------------------- the return altitude (RTL::computeReturnAltitude)


def test_px4_defaults() -> None:
    p = ParamStore()
    assert (p["RTL_RETURN_ALT"], p["RTL_DESCEND_ALT"], p["RTL_LAND_DELAY"]) == (60.0, 30.0, 0.0)
    assert (p["RTL_MIN_DIST"], p["RTL_CONE_ANG"], p["RTL_TYPE"], p["NAV_MC_ALT_RAD"]) == (10.0, 45, 0, 0.8)


def test_no_cone_returns_at_rtl_return_alt_or_higher() -> None:
    p = _params(RTL_CONE_ANG=0, RTL_RETURN_ALT=3.0)
    assert return_altitude(p, 50.0, 1.0) == 3.0
    assert return_altitude(p, 0.1, 1.0) == 3.0
    assert return_altitude(p, 5.0, 4.5) == 4.5  # never below the current altitude


def test_cone_near_home() -> None:
    p = _params(RTL_CONE_ANG=45, RTL_RETURN_ALT=60.0, RTL_MIN_DIST=10.0, NAV_ACC_RAD=0.3)
    assert return_altitude(p, 4.0, 2.0) == pytest.approx(4.0)  # distance / tan(45 deg)
    assert return_altitude(p, 1.0, 2.0) == pytest.approx(2.0)  # the cone is lower: stays at its altitude
    assert return_altitude(p, 0.4, 0.2) == pytest.approx(0.6)  # at least 2 NAV_ACC_RAD outside NAV_ACC_RAD
    assert return_altitude(p, 0.2, 0.1) == pytest.approx(0.4)  # within NAV_ACC_RAD: 2 x the distance
    assert return_altitude(p, 20.0, 2.0) == 60.0  # beyond RTL_MIN_DIST: RTL_RETURN_ALT
    assert return_altitude(p, 20.0, 70.0) == 60.0  # PX4 constrains to RTL_RETURN_ALT from above too
    steep = _params(RTL_CONE_ANG=80, RTL_RETURN_ALT=60.0, NAV_ACC_RAD=0.3)
    assert return_altitude(steep, 4.0, 0.5) == pytest.approx(4.0 / math.tan(math.radians(80)))


# ---------------------------------------------------------------- the phases


def _away_and_low(s: Sim, north_m: float = 2.0) -> None:
    s.fly_to_altitude()  # 2 m over home
    s.veh.p[0] += north_m
    s.ap.update(s.t, s.veh.sample())  # the autopilot sees where it was pushed


def _phases(s: Sim) -> list[RtlPhase]:
    return [ph for _t, ph in s.ap.rtl.phase_log]


def test_phases_in_order_with_a_land_delay() -> None:
    s = Sim(RTL_CONE_ANG=0, RTL_RETURN_ALT=3.0, RTL_DESCEND_ALT=1.0, RTL_LAND_DELAY=2.0)
    _away_and_low(s)
    assert s.ap.return_to_launch(s.t) == ACCEPTED
    states: set[LandedState] = set()
    land_alt = []

    def watch(_t: float) -> None:
        states.add(s.ap.landed_state)
        if s.ap.rtl.phase == RtlPhase.LAND and not land_alt:
            land_alt.append(-s.veh.p[2])
        if s.ap.rtl.phase in (RtlPhase.CLIMB, RtlPhase.RETURN, RtlPhase.DESCEND, RtlPhase.HOLD):
            assert s.ap.landed_state == LandedState.IN_AIR  # LANDING only on the land item
        assert s.ap.mode == AUTO_RTL

    s.run(60.0, until=lambda: not s.ap.armed, each=watch)
    assert _phases(s) == [RtlPhase.CLIMB, RtlPhase.RETURN, RtlPhase.DESCEND, RtlPhase.HOLD,
                          RtlPhase.MOVE_TO_LAND_HOVER, RtlPhase.LAND, RtlPhase.IDLE]
    log = dict((ph, t) for t, ph in s.ap.rtl.phase_log)
    assert log[RtlPhase.MOVE_TO_LAND_HOVER] - log[RtlPhase.HOLD] == pytest.approx(2.0, abs=0.01)
    assert land_alt[0] == pytest.approx(1.0, abs=s.ap.params["NAV_MC_ALT_RAD"])
    assert LandedState.LANDING in states
    np.testing.assert_allclose(s.veh.p[:2], HOME_XY, atol=0.3)
    assert s.ap.on_ground and not s.ap.armed and s.ap.mode == AUTO_RTL
    said = texts(s.ap)
    start = next(t for t in said if t.startswith("RTL: start return at"))
    assert start == "RTL: start return at 3 m (3 m above destination)"  # home AMSL 0 in this harness
    assert said.index("Returning to launch") < said.index(start) < said.index("RTL: land at destination") \
        < said.index("Disarmed by landing")
    assert "RTL: completed, loitering" not in said


def test_the_climb_stays_over_the_start_and_the_return_flies_at_altitude() -> None:
    s = Sim(RTL_CONE_ANG=0, RTL_RETURN_ALT=3.0, RTL_DESCEND_ALT=1.0)
    _away_and_low(s, 2.0)
    s.ap.return_to_launch(s.t)
    track = []
    s.run(40.0, until=lambda: s.ap.rtl.phase == RtlPhase.DESCEND, each=lambda _t: track.append(s.veh.p.copy()))
    track = np.array(track)
    climbing = track[track[:, 2] > -2.2 + 0.01]  # below 2.2 m: still climbing
    assert np.all(np.abs(climbing[:, 0] - (HOME_XY[0] + 2.0)) < 0.05)
    halfway = track[np.argmax(track[:, 0] < HOME_XY[0] + 1.0)]
    assert -halfway[2] > 3.0 - 0.8  # at the return altitude (within NAV_MC_ALT_RAD) by then


def test_negative_land_delay_loiters_at_the_descend_altitude() -> None:
    s = Sim(RTL_CONE_ANG=0, RTL_RETURN_ALT=3.0, RTL_DESCEND_ALT=1.5, RTL_LAND_DELAY=-1.0)
    _away_and_low(s, 1.0)
    s.ap.return_to_launch(s.t)
    s.run(60.0)
    assert s.ap.rtl.phase == RtlPhase.HOLD and s.ap.armed and s.ap.landed_state == LandedState.IN_AIR
    assert -s.veh.p[2] == pytest.approx(1.5, abs=0.05)
    np.testing.assert_allclose(s.veh.p[:2], HOME_XY, atol=0.05)
    assert texts(s.ap).count("RTL: completed, loitering") == 1
    assert "RTL: land at destination" not in texts(s.ap)


def test_descend_alt_above_the_return_altitude_means_no_descent() -> None:
    s = Sim()  # PX4 defaults: 1.41 m from home the cone allows 1.41 m, so it returns at its 2 m
    s.fly_to_altitude()
    s.veh.p[:2] += [1.0, 1.0]
    s.ap.update(s.t, s.veh.sample())
    s.ap.return_to_launch(s.t)
    assert s.ap.rtl.return_alt_m == pytest.approx(2.0, abs=0.05) and s.ap.rtl.loiter_alt_m == s.ap.rtl.return_alt_m
    s.run(30.0, until=lambda: not s.ap.armed)
    assert _phases(s)[0] == RtlPhase.RETURN  # no climb: already at the return altitude
    assert not s.ap.armed and "RTL: land at destination" in texts(s.ap)


def test_rtl_on_the_ground_stays_there() -> None:
    s = Sim()
    s.ap.arm(s.t)
    s.ap.set_mode(s.t, AUTO_RTL)
    s.run(3.0)
    assert _phases(s) == [RtlPhase.IDLE]
    assert s.ap.on_ground and -s.veh.p[2] == 0.0


def test_a_parameter_set_is_honoured_by_the_next_rtl() -> None:
    s = Sim(RTL_CONE_ANG=0, RTL_RETURN_ALT=2.5)
    s.fly_to_altitude()
    proto = ParamProtocol(s.ap.params, lambda sev, text: (sev, text))
    src = SimpleNamespace(system=255, component=190)
    proto.handle(mav.MAVLink_param_set_message(1, 1, b"RTL_RETURN_ALT", 3.5, mav.MAV_PARAM_TYPE_REAL32), src)
    proto.handle(mav.MAVLink_param_set_message(1, 1, b"RTL_LAND_DELAY", -1.0, mav.MAV_PARAM_TYPE_REAL32), src)
    s.ap.return_to_launch(s.t)
    assert s.ap.rtl.return_alt_m == 3.5
    s.run(20.0)
    assert s.ap.rtl.phase == RtlPhase.HOLD and -s.veh.p[2] == pytest.approx(3.5, abs=0.05)


def test_rtl_type_other_than_direct_is_refused_with_a_reason() -> None:
    p = ParamStore()
    proto = ParamProtocol(p, lambda sev, text: ("STATUSTEXT", text))
    src = SimpleNamespace(system=255, component=190)
    out = proto.handle(mav.MAVLink_param_set_message(1, 1, b"RTL_TYPE", encode_value(2, 6), 6), src)
    assert p["RTL_TYPE"] == 0
    assert out[0].msg == ("STATUSTEXT", "RTL_TYPE: only 0 modelled")
    assert out[1].msg.param_id == "RTL_TYPE" and out[1].msg.param_value == encode_value(0, 6)  # the old value
    assert ParamStore().set("RTL_TYPE", 0) is None
    with pytest.raises(ValueError, match="RTL_TYPE"):
        ParamStore({"RTL_TYPE": 1})
