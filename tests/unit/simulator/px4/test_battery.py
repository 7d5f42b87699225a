"""The simulated pack drains with the motors, and BATTERY_STATUS carries it as PX4 fills the message."""

from __future__ import annotations

from companion.core.mavlink import mavlink2 as mav
from simulator.px4.battery import Battery
from simulator.px4.params import ParamStore


def test_drains_while_the_motors_run_and_warns_at_px4s_thresholds() -> None:
    b = Battery(ParamStore({"BAT1_CAPACITY": 100.0}))
    b.update(0.0, False)
    b.update(60.0, False)
    idle = b.remaining
    assert 0.98 < idle < 1.0
    b.update(60.0 + 3600 * 0.80 * 100 / 3500, True)  # 80 % of 100 mAh at the hover current
    assert b.remaining < 0.2 and b.charge_state() == mav.MAV_BATTERY_CHARGE_STATE_OK
    b.update(b._last_s + 3600 * 0.1 * 100 / 3500, True)
    assert b.charge_state() in (mav.MAV_BATTERY_CHARGE_STATE_LOW, mav.MAV_BATTERY_CHARGE_STATE_CRITICAL)
    assert b.voltage_v < 4.05


def test_message_fields_as_px4() -> None:
    b = Battery(ParamStore({"BAT1_N_CELLS": 3}))
    m = b.message()
    assert (m.id, m.battery_function, m.type) == (0, mav.MAV_BATTERY_FUNCTION_ALL, mav.MAV_BATTERY_TYPE_LIPO)
    assert m.voltages[:3] == [4050] * 3 and m.voltages[3:] == [0xFFFF] * 7 and m.voltages_ext == [0] * 4
    assert (m.energy_consumed, m.temperature, m.time_remaining) == (-1, 0x7FFF, 0)
    assert m.battery_remaining == 100
