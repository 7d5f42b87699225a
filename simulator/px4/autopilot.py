"""The PX4-like flight state machine: arming, modes, landed state, failsafes, position loops.

Socket-free and clock-free: every call takes ``now_s`` (simulation time), so tests drive
it with a fake clock and a fake vehicle. :meth:`Autopilot.update` runs once per physics
tick and returns the velocity the PID should track (PX4's position controller reduced
to P loops on position → velocity, clipped to MPC_* limits). Command methods return the
MAV_RESULT PX4's commander gives (PX4-Autopilot src/modules/commander/Commander.cpp: a
refused arm, disarm or mode change is TEMPORARILY_REJECTED) and leave STATUSTEXTs in
:attr:`Autopilot.statustexts`.
"""

from __future__ import annotations

import logging
import math
from dataclasses import dataclass

import numpy as np

from simulator.px4.battery import Battery
from simulator.px4.modes import (
    AUTO_LAND,
    AUTO_LOITER,
    AUTO_MISSION,
    AUTO_RTL,
    AUTO_TAKEOFF,
    FLYABLE_MODES,
    OFFBOARD,
    POSCTL,
    LandedState,
    mode_name,
)
from simulator.px4.params import ParamStore
from simulator.px4.rtl import RtlNavigator
from simulator.px4.setpoints import Setpoint, SetpointStream

log = logging.getLogger(__name__)

ACCEPTED, TEMPORARILY_REJECTED, DENIED, UNSUPPORTED, FAILED = 0, 1, 2, 3, 4
FORCE_MAGIC = 21196  # MAV_CMD_COMPONENT_ARM_DISARM param2: force
SEV_CRITICAL, SEV_WARNING, SEV_NOTICE, SEV_INFO = 2, 4, 5, 6

LIFTOFF_M = 0.10  # above this the vehicle is airborne
TOUCHDOWN_M = 0.05  # below this, slow and not climbing, it has landed
TOUCHDOWN_HOLD_S = 0.2
TAKEOFF_DONE_M = 0.10  # AUTO.TAKEOFF hands over to AUTO.LOITER this close to the target
LAND_CRAWL_BELOW_M = 1.0


@dataclass(frozen=True)
class VehicleSample:
    """What the estimator reports (truth here): local NED, FRD body, radians."""

    position_ned_m: np.ndarray
    velocity_ned_m_s: np.ndarray
    roll_rad: float
    pitch_rad: float
    yaw_ned_rad: float
    rates_frd_rad_s: tuple[float, float, float] = (0.0, 0.0, 0.0)

    @property
    def altitude_m(self) -> float:
        """Height above the ground (NED z is 0 on the ground)."""
        return -float(self.position_ned_m[2])


@dataclass(frozen=True)
class ControlOutput:
    """For the PID: velocity (NED, m/s) and yaw (NED, rad) to hold; thrust off = motors idle."""

    velocity_ned_m_s: np.ndarray
    yaw_ned_rad: float
    thrust_enabled: bool
    reset_controller: bool = False


class Autopilot:
    """One vehicle's flight logic (see module docstring)."""

    def __init__(self, params: ParamStore, spawn: VehicleSample, start_mode: int = AUTO_LOITER) -> None:
        self.params = params
        self.home_ned_m = np.array(spawn.position_ned_m, dtype=np.float64)
        self.home_ned_m[2] = 0.0
        self.sample = spawn
        self.mode = start_mode
        self.armed = False
        self.landed_state = LandedState.ON_GROUND
        self.stream = SetpointStream()
        self.setpoint: Setpoint | None = None
        self.hold_ned_m = self.home_ned_m.copy()
        self.yaw_ref_ned_rad = spawn.yaw_ned_rad
        self.target_position_ned_m = np.full(3, math.nan)
        self.target_velocity_ned_m_s = np.zeros(3)
        self.statustexts: list[tuple[int, str]] = []
        self.changed = False  # mode or arming changed since the loop last looked
        self.offboard_entries = 0
        self.failsafe_active = False
        self._armed_at_s = 0.0
        self._landed_at_s = 0.0
        self._flew_since_arm = False
        self._touchdown_since_s: float | None = None
        self.rtl = RtlNavigator()  # AUTO.RTL's phases (simulator/px4/rtl.py)
        self.home_amsl_m = 0.0  # home's altitude above mean sea level (the loop sets the origin's)
        self._thrust_on = False
        self._last_update_s: float | None = None
        self.cruise_speed_m_s: float | None = None  # DO_CHANGE_SPEED; None: MPC_XY_CRUISE
        self.battery = Battery(params)
        self.mission_runner = None  # simulator.px4.mission_runner.MissionRunner when a mission server exists

    # -- small helpers ----------------------------------------------------------------
    def _say(self, severity: int, text: str) -> None:
        self.statustexts.append((severity, text[:50]))
        log.info("event=statustext severity=%d text=%r", severity, text[:50])

    say = _say

    def change_speed(self, speed_m_s: float) -> None:
        """MAV_CMD_DO_CHANGE_SPEED param2 (navigator_main.cpp): > 0 sets the cruise speed of the
        auto modes, anything else restores MPC_XY_CRUISE."""
        ok = isinstance(speed_m_s, int | float) and math.isfinite(speed_m_s) and speed_m_s > 0
        self.cruise_speed_m_s = float(speed_m_s) if ok else None
        log.info("event=change_speed cruise_m_s=%s", self.cruise_speed_m_s)

    def cruise_speed(self) -> float:
        """The auto modes' horizontal speed: DO_CHANGE_SPEED's, else MPC_XY_CRUISE."""
        return self.params["MPC_XY_CRUISE"] if self.cruise_speed_m_s is None else self.cruise_speed_m_s

    def _enter(self, mode: int, now_s: float, why: str = "") -> None:
        if mode == self.mode:
            return
        log.info("event=mode_change from=%s to=%s why=%s t=%.3f", mode_name(self.mode), mode_name(mode),
                 why or "command", now_s)
        self.mode = mode
        self.changed = True
        s = self.sample
        if mode in (AUTO_LOITER, POSCTL, AUTO_LAND):
            self.hold_ned_m = np.array(s.position_ned_m, dtype=np.float64)
            self.yaw_ref_ned_rad = s.yaw_ned_rad
        if mode == OFFBOARD:
            self.offboard_entries += 1
            self.yaw_ref_ned_rad = s.yaw_ned_rad  # held unless the setpoints carry yaw
            self.failsafe_active = False
        self._say(SEV_INFO, f"Flight mode: {mode_name(mode)}")
        if mode == AUTO_RTL:
            self.rtl.begin(self, now_s)
        if mode == AUTO_MISSION and self.mission_runner is not None:
            self.mission_runner.begin(self)

    @property
    def on_ground(self) -> bool:
        return self.landed_state == LandedState.ON_GROUND

    def prearm_failure(self) -> str | None:
        """Why arming would be refused now, or None when it would be accepted."""
        if not self.on_ground:
            return "not landed"
        if float(np.linalg.norm(self.sample.velocity_ned_m_s)) > 0.3:
            return "vehicle moving"
        if self.mode in (AUTO_LAND, AUTO_RTL):
            return f"not in an armable mode ({mode_name(self.mode)})"
        if self.mode == OFFBOARD and self.stream.age_s(self._now()) > self.params["COM_OF_LOSS_T"]:
            return "no offboard signal"
        return None

    def _now(self) -> float:
        return self._last_update_s if self._last_update_s is not None else 0.0

    # -- commands ---------------------------------------------------------------------
    def arm(self, now_s: float, force: bool = False, reason: str = "external command") -> int:
        """Arm; ``force`` skips the pre-arm checks (PX4 never skips them for a MAVLink command)."""
        if self.armed:
            return ACCEPTED
        why = None if force else self.prearm_failure()
        if why is not None:
            self._say(SEV_CRITICAL, f"Arming denied: {why}")
            return TEMPORARILY_REJECTED
        self.armed = True
        self.changed = True
        self._armed_at_s = now_s
        self._flew_since_arm = not self.on_ground
        self._say(SEV_INFO, f"Armed by {reason}")
        return ACCEPTED

    def disarm(self, now_s: float, force: bool = False, why: str = "external command") -> int:
        """Disarm; ``why`` is PX4's disarm reason as its STATUSTEXT names it (Commander.cpp
        arm_disarm_reason_str: "external command", "landing", "auto preflight disarming",
        "failsafe")."""
        if not self.armed:
            return ACCEPTED
        if not force and not self.on_ground:
            self._say(SEV_CRITICAL, "Disarming denied: not landed")
            return TEMPORARILY_REJECTED
        self.armed = False
        self.changed = True
        log.info("event=disarmed why=%s t=%.3f", why, now_s)
        self._say(SEV_INFO, f"Disarmed by {why}")
        return ACCEPTED

    def takeoff(self, now_s: float, altitude_m: float | None) -> int:
        """MAV_CMD_NAV_TAKEOFF; ``altitude_m`` above the ground (None: MIS_TAKEOFF_ALT).

        As PX4: the target is never below the current altitude + MIS_TAKEOFF_ALT.
        """
        if not self.armed:
            self._say(SEV_CRITICAL, "Takeoff denied: disarmed")
            return TEMPORARILY_REJECTED
        minimum = self.sample.altitude_m + self.params["MIS_TAKEOFF_ALT"]
        target = minimum if altitude_m is None else float(altitude_m)
        if target < minimum:
            if target < minimum - 0.1:
                self._say(SEV_WARNING, f"Using minimum takeoff altitude: {self.params['MIS_TAKEOFF_ALT']:.2f} m")
            target = minimum
        self._begin_takeoff(now_s, target)
        return ACCEPTED

    def _begin_takeoff(self, now_s: float, altitude_m: float) -> None:
        p = self.sample.position_ned_m
        self._enter(AUTO_TAKEOFF, now_s)
        self.hold_ned_m = np.array([p[0], p[1], -altitude_m])
        self.yaw_ref_ned_rad = self.sample.yaw_ned_rad

    def land(self, now_s: float) -> int:
        if self.mode != AUTO_LAND:
            self._say(SEV_INFO, "Landing at current position")  # Commander.cpp, VEHICLE_CMD_NAV_LAND
        self._enter(AUTO_LAND, now_s)
        return ACCEPTED

    def return_to_launch(self, now_s: float) -> int:
        if self.mode != AUTO_RTL:
            self._say(SEV_INFO, "Returning to launch")  # Commander.cpp, VEHICLE_CMD_NAV_RETURN_TO_LAUNCH
        self._enter(AUTO_RTL, now_s)
        return ACCEPTED

    def set_mode(self, now_s: float, mode: int) -> int:
        if mode not in FLYABLE_MODES:
            self._say(SEV_CRITICAL, f"Switching to {mode_name(mode)} is currently not possible")
            return TEMPORARILY_REJECTED
        if mode == self.mode:
            return ACCEPTED
        if mode == AUTO_MISSION and (self.mission_runner is None or not self.mission_runner.has_mission()):
            self._say(SEV_CRITICAL, "Switching to Mission is currently not possible: no mission")
            return TEMPORARILY_REJECTED
        if mode == OFFBOARD and not self.stream.ready(now_s):
            self._say(SEV_CRITICAL, "Switching to Offboard is currently not available")
            log.info("event=offboard_refused stream_age_s=%.3f count=%d", self.stream.age_s(now_s), self.stream.count)
            return TEMPORARILY_REJECTED
        if mode == AUTO_TAKEOFF:
            self._begin_takeoff(now_s, self.sample.altitude_m + self.params["MIS_TAKEOFF_ALT"])
            return ACCEPTED
        self._enter(mode, now_s)
        return ACCEPTED

    def offer_setpoint(self, setpoint: Setpoint) -> None:
        """A valid SET_POSITION_TARGET_LOCAL_NED arrived (in any mode)."""
        self.setpoint = setpoint
        self.stream.note(setpoint.received_s)

    def hold_after_crash(self, now_s: float, what: str) -> None:
        """The episode ended in a collision: stop following the companion, hold here."""
        self._say(SEV_CRITICAL, f"Collision ({what}): holding position")
        if self.mode != AUTO_LOITER:
            self._enter(AUTO_LOITER, now_s, why=f"collision_{what}")

    def hold_after_geofence(self, now_s: float) -> None:
        """The vehicle left a large world's geofence: hold here, PX4's default GF_ACTION 2 (Hold
        mode; PX4-Autopilot src/modules/navigator/geofence_params.c)."""
        self._say(SEV_CRITICAL, "Geofence exceeded: holding position")
        if self.mode != AUTO_LOITER:
            self._enter(AUTO_LOITER, now_s, why="geofence")

    # -- the tick ---------------------------------------------------------------------
    def observe(self, sample: VehicleSample) -> None:
        """The vehicle's state after a physics tick: what the telemetry of that tick reports
        (LOCAL_POSITION_NED, ATTITUDE, ... carry the tick's own state, as PX4's carry the latest
        estimate with its own timestamp: PX4-Autopilot
        ``src/modules/mavlink/streams/LOCAL_POSITION_NED.hpp``, ``time_boot_ms = lpos.timestamp``
        of the newest ``vehicle_local_position``) and what commands handled before the next
        :meth:`update` see."""
        self.sample = sample

    def update(self, now_s: float, sample: VehicleSample) -> ControlOutput:
        dt = 0.0 if self._last_update_s is None else max(0.0, now_s - self._last_update_s)
        self._last_update_s = now_s
        self.sample = sample
        self._update_landed(now_s, sample)
        self._check_offboard_loss(now_s)
        self._check_auto_disarm(now_s)
        out = self._control(dt, sample)
        reset = out.thrust_enabled and not self._thrust_on
        self._thrust_on = out.thrust_enabled
        self.battery.update(now_s, out.thrust_enabled)
        if reset:
            out = ControlOutput(out.velocity_ned_m_s, out.yaw_ned_rad, True, True)
        return out

    def _update_landed(self, now_s: float, s: VehicleSample) -> None:
        alt = s.altitude_m
        if self.on_ground:
            if alt > LIFTOFF_M:
                self._flew_since_arm = self._flew_since_arm or self.armed
                self.landed_state = LandedState.IN_AIR
                self._touchdown_since_s = None
        else:
            climbing = self._thrust_on and self.target_velocity_ned_m_s[2] < -0.05
            if alt < TOUCHDOWN_M and abs(float(s.velocity_ned_m_s[2])) < 0.15 and not climbing:
                if self._touchdown_since_s is None:
                    self._touchdown_since_s = now_s
                if now_s - self._touchdown_since_s >= TOUCHDOWN_HOLD_S:
                    self.landed_state = LandedState.ON_GROUND
                    self._landed_at_s = now_s
                    log.info("event=landed t=%.3f", now_s)
                    if self.mode == AUTO_TAKEOFF:
                        self._enter(AUTO_LOITER, now_s, why="landed")
                    elif self.mode == AUTO_RTL:
                        self.rtl.landed(self, now_s)
                    return
            else:
                self._touchdown_since_s = None
        if not self.on_ground:
            if self.mode == AUTO_TAKEOFF:
                self.landed_state = LandedState.TAKEOFF
            elif (self.mode == AUTO_LAND or (self.mode == AUTO_RTL and self.rtl.landing)
                  or (self.mode == AUTO_MISSION and self.mission_runner is not None and self.mission_runner.landing)):
                self.landed_state = LandedState.LANDING
            else:
                self.landed_state = LandedState.IN_AIR
        if self.mode == AUTO_TAKEOFF and self.armed and abs(alt + self.hold_ned_m[2]) < TAKEOFF_DONE_M:
            target = self.hold_ned_m.copy()
            self._enter(AUTO_LOITER, now_s, why="takeoff_done")
            self.hold_ned_m = target  # hold the takeoff point, not where the handover happened

    def _check_offboard_loss(self, now_s: float) -> None:
        if self.mode != OFFBOARD or self.stream.age_s(now_s) <= self.params["COM_OF_LOSS_T"]:
            return
        action = int(self.params["COM_OBL_RC_ACT"])
        self.failsafe_active = True
        log.warning("event=offboard_lost age_s=%.3f action=%d t=%.3f", self.stream.age_s(now_s), action, now_s)
        if action == 3:
            self._say(SEV_CRITICAL, "Failsafe: offboard signal lost, Return")
            self._enter(AUTO_RTL, now_s, why="offboard_lost")
        elif action == 4:
            self._say(SEV_CRITICAL, "Failsafe: offboard signal lost, Land")
            self._enter(AUTO_LAND, now_s, why="offboard_lost")
        elif action in (6, 7):
            self._say(SEV_CRITICAL, "Failsafe: offboard signal lost, disarming")
            self._enter(AUTO_LOITER, now_s, why="offboard_lost")
            self.disarm(now_s, force=True, why="failsafe")
        else:  # 0-2 need RC, which this vehicle has none of: PX4 falls back to Hold
            self._say(SEV_CRITICAL, "Failsafe: offboard signal lost, Hold")
            self._enter(AUTO_LOITER, now_s, why="offboard_lost")

    def _check_auto_disarm(self, now_s: float) -> None:
        if not self.armed or not self.on_ground:
            return
        if self._flew_since_arm:
            limit, since, why = self.params["COM_DISARM_LAND"], self._landed_at_s, "landing"
        else:
            limit, since, why = self.params["COM_DISARM_PRFLT"], self._armed_at_s, "auto preflight disarming"
        if limit > 0 and now_s - since >= limit:
            self.disarm(now_s, why=why)

    # -- position loops -----------------------------------------------------------------
    # Plain floats: this runs 240 times a simulated second and numpy's per-call cost dominates.
    def _toward(self, target_ned, s: VehicleSample) -> list[float]:
        """P loop on position; NaN target axes give 0."""
        kxy, kz = self.params["MPC_XY_P"], self.params["MPC_Z_P"]
        x, y, z = s.position_ned_m.tolist()
        tx, ty, tz = (float(c) for c in target_ned)
        return [0.0 if tx != tx else kxy * (tx - x), 0.0 if ty != ty else kxy * (ty - y),
                0.0 if tz != tz else kz * (tz - z)]

    @staticmethod
    def _limit(v: list[float], xy_max: float, up_max: float, down_max: float) -> list[float]:
        h = math.hypot(v[0], v[1])
        if h > xy_max > 0:
            v[0] *= xy_max / h
            v[1] *= xy_max / h
        v[2] = min(max(v[2], -up_max), down_max)
        return v

    def _control(self, dt: float, s: VehicleSample) -> ControlOutput:
        p = self.params
        xy_max, up, down = p["MPC_XY_VEL_MAX"], p["MPC_Z_VEL_MAX_UP"], p["MPC_Z_VEL_MAX_DN"]
        nan = math.nan
        mode = self.mode
        if mode == OFFBOARD and self.setpoint is not None:
            sp = self.setpoint
            target_pos = sp.position_ned_m
            pv = self._toward(target_pos, s)
            v = [pv[i] + (0.0 if c != c else c) for i, c in enumerate(sp.velocity_ned_m_s.tolist())]
            if sp.yaw_ned_rad is not None:
                self.yaw_ref_ned_rad = sp.yaw_ned_rad
            elif sp.yaw_rate_rad_s is not None:
                self.yaw_ref_ned_rad = math.remainder(self.yaw_ref_ned_rad + sp.yaw_rate_rad_s * dt, 2 * math.pi)
        elif mode == AUTO_MISSION and self.mission_runner is not None:
            target_pos = self.mission_runner.target(self._now(), self)
            v = self._toward(target_pos, s)
            xy_max = min(xy_max, self.cruise_speed())
            if target_pos[2] != target_pos[2]:  # a NAV_LAND item: descend as AUTO.LAND does
                v[2] = p["MPC_LAND_SPEED"] if s.altitude_m > LAND_CRAWL_BELOW_M else p["MPC_LAND_CRWL"]
                down = max(down, v[2])
        elif mode == AUTO_TAKEOFF:
            target_pos = self.hold_ned_m
            v = self._toward(target_pos, s)
            up = min(up, p["MPC_TKO_SPEED"])
        elif mode == AUTO_LAND:
            target_pos = (self.hold_ned_m[0], self.hold_ned_m[1], nan)
            v = self._toward(target_pos, s)
            v[2] = p["MPC_LAND_SPEED"] if s.altitude_m > LAND_CRAWL_BELOW_M else p["MPC_LAND_CRWL"]
            down = max(down, v[2])
        elif mode == AUTO_RTL:
            target_pos = self.rtl.target(self._now(), self)
            v = self._toward(target_pos, s)
            xy_max = min(xy_max, self.cruise_speed())
            if target_pos[2] != target_pos[2]:  # the land item at home: descend as AUTO.LAND does
                v[2] = p["MPC_LAND_SPEED"] if s.altitude_m > LAND_CRAWL_BELOW_M else p["MPC_LAND_CRWL"]
                down = max(down, v[2])
        else:  # AUTO.LOITER, POSCTL, and OFFBOARD before any setpoint
            target_pos = self.hold_ned_m
            v = self._toward(target_pos, s)
        v = self._limit(v, xy_max, up, down)
        self.target_position_ned_m = target_pos
        self.target_velocity_ned_m_s = v
        thrust = self.armed and (not self.on_ground or v[2] < -0.05)
        return ControlOutput(np.array(v) if thrust else np.zeros(3), self.yaw_ref_ned_rad, thrust)
