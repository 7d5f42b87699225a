"""uav-sim's battery: a LiPo pack that drains while the motors run, reported as PX4 reports one.

The pack follows the BAT1_* / BAT_*_THR parameters (cells, full and empty cell voltage,
capacity, warning thresholds); the charge falls with the current drawn (``HOVER_A`` while the
motors run, ``IDLE_A`` otherwise) and the voltage is linear in the remaining charge. The
message is built as PX4-Autopilot ``src/modules/mavlink/streams/BATTERY_STATUS.hpp`` builds
it: id = battery index - 1 (0), MAV_BATTERY_FUNCTION_ALL, MAV_BATTERY_TYPE_LIPO, per-cell
voltages in mV with the unused cells UINT16_MAX (extension cells 0), current in cA, consumed
mAh, energy -1 (not known), temperature INT16_MAX (not known), time remaining 0 (not known),
charge state from the warning level.
"""

from __future__ import annotations

from companion.core.mavlink import mavlink2
from simulator.px4.params import ParamStore

MSG = mavlink2
HOVER_A = 3.5  # a 27 g quad hovering on a 1S pack
IDLE_A = 0.1
UINT16_MAX = 0xFFFF
INT16_MAX = 0x7FFF


class Battery:
    """Charge state integrated over simulation time."""

    def __init__(self, params: ParamStore) -> None:
        self.params = params
        self.discharged_mah = 0.0
        self.current_a = IDLE_A
        self._last_s: float | None = None

    def update(self, now_s: float, motors_on: bool) -> None:
        self.current_a = HOVER_A if motors_on else IDLE_A
        if self._last_s is not None and now_s > self._last_s:
            self.discharged_mah += self.current_a * (now_s - self._last_s) / 3.6
        self._last_s = now_s

    @property
    def remaining(self) -> float:
        capacity = self.params["BAT1_CAPACITY"]
        return 1.0 if capacity <= 0 else max(0.0, 1.0 - self.discharged_mah / capacity)

    @property
    def cells(self) -> int:
        return max(1, int(self.params["BAT1_N_CELLS"]))

    @property
    def cell_voltage_v(self) -> float:
        p = self.params
        return p["BAT1_V_EMPTY"] + (p["BAT1_V_CHARGED"] - p["BAT1_V_EMPTY"]) * self.remaining

    @property
    def voltage_v(self) -> float:
        return self.cell_voltage_v * self.cells

    def charge_state(self) -> int:
        p, r = self.params, self.remaining
        if r < p["BAT_EMERGEN_THR"]:
            return MSG.MAV_BATTERY_CHARGE_STATE_EMERGENCY
        if r < p["BAT_CRIT_THR"]:
            return MSG.MAV_BATTERY_CHARGE_STATE_CRITICAL
        if r < p["BAT_LOW_THR"]:
            return MSG.MAV_BATTERY_CHARGE_STATE_LOW
        return MSG.MAV_BATTERY_CHARGE_STATE_OK

    def message(self):
        n = min(self.cells, 14)
        mv = round(self.cell_voltage_v * 1000.0)
        voltages = [mv if i < n else UINT16_MAX for i in range(10)]
        ext = [mv if 10 + i < n else 0 for i in range(4)]
        return MSG.MAVLink_battery_status_message(
            0, MSG.MAV_BATTERY_FUNCTION_ALL, MSG.MAV_BATTERY_TYPE_LIPO, INT16_MAX, voltages,
            round(self.current_a * 100.0), round(self.discharged_mah), -1, round(self.remaining * 100.0), 0,
            self.charge_state(), ext, MSG.MAV_BATTERY_MODE_UNKNOWN, 0)
