"""Outgoing MAVLink telemetry: message builders and a simulation-time rate scheduler.

Default rates are PX4's onboard-link rates (docs/design.md §11); SET_MESSAGE_INTERVAL changes
them per message. Socket-free: :meth:`Telemetry.due` returns the messages whose time has
come, the I/O shell packs and sends them.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from companion.core import frames
from companion.core.mavlink import mavlink2
from simulator.px4.autopilot import Autopilot
from simulator.px4.modes import heartbeat_base_mode

MSG = mavlink2
# Sensors a healthy PX4 quad reports as present, enabled and healthy in SYS_STATUS.
SENSORS = (MSG.MAV_SYS_STATUS_SENSOR_3D_GYRO | MSG.MAV_SYS_STATUS_SENSOR_3D_ACCEL
           | MSG.MAV_SYS_STATUS_SENSOR_3D_MAG | MSG.MAV_SYS_STATUS_SENSOR_ABSOLUTE_PRESSURE
           | MSG.MAV_SYS_STATUS_SENSOR_GPS | MSG.MAV_SYS_STATUS_SENSOR_ANGULAR_RATE_CONTROL
           | MSG.MAV_SYS_STATUS_SENSOR_ATTITUDE_STABILIZATION | MSG.MAV_SYS_STATUS_SENSOR_YAW_POSITION
           | MSG.MAV_SYS_STATUS_SENSOR_Z_ALTITUDE_CONTROL | MSG.MAV_SYS_STATUS_SENSOR_XY_POSITION_CONTROL
           | MSG.MAV_SYS_STATUS_SENSOR_MOTOR_OUTPUTS | MSG.MAV_SYS_STATUS_AHRS | MSG.MAV_SYS_STATUS_SENSOR_BATTERY)
PREARM = MSG.MAV_SYS_STATUS_PREARM_CHECK
CAPABILITIES = (MSG.MAV_PROTOCOL_CAPABILITY_COMMAND_INT | MSG.MAV_PROTOCOL_CAPABILITY_PARAM_ENCODE_BYTEWISE
                | MSG.MAV_PROTOCOL_CAPABILITY_SET_POSITION_TARGET_LOCAL_NED | MSG.MAV_PROTOCOL_CAPABILITY_MAVLINK2
                | MSG.MAV_PROTOCOL_CAPABILITY_MISSION_INT)
FLIGHT_SW_VERSION = (1 << 24) | (15 << 16) | (0 << 8) | 255  # reported as PX4 1.15.0 release
MAX_RATE_HZ = 240.0  # one message per physics tick at most

DEFAULT_RATES_HZ: dict[int, float] = {
    MSG.MAVLINK_MSG_ID_HEARTBEAT: 1.0,
    MSG.MAVLINK_MSG_ID_SYS_STATUS: 5.0,
    MSG.MAVLINK_MSG_ID_EXTENDED_SYS_STATE: 5.0,
    MSG.MAVLINK_MSG_ID_ATTITUDE: 100.0,
    MSG.MAVLINK_MSG_ID_GLOBAL_POSITION_INT: 50.0,
    MSG.MAVLINK_MSG_ID_LOCAL_POSITION_NED: 30.0,
    MSG.MAVLINK_MSG_ID_POSITION_TARGET_LOCAL_NED: 10.0,
    MSG.MAVLINK_MSG_ID_GPS_RAW_INT: 5.0,
    MSG.MAVLINK_MSG_ID_HOME_POSITION: 0.5,
    MSG.MAVLINK_MSG_ID_GPS_GLOBAL_ORIGIN: 0.0,
    MSG.MAVLINK_MSG_ID_AUTOPILOT_VERSION: 0.0,
    MSG.MAVLINK_MSG_ID_MISSION_CURRENT: 1.0,
    MSG.MAVLINK_MSG_ID_BATTERY_STATUS: 0.5,  # mavlink_main.cpp, Onboard and Normal modes
}


def stream_ids() -> dict[str, int]:
    """Telemetry stream name -> MAVLink message id."""
    return {MSG.mavlink_map[i].msgname: i for i in DEFAULT_RATES_HZ}


@dataclass(frozen=True)
class GeoOrigin:
    """Geodetic position of the local NED origin (arena centre, on the ground)."""

    lat_deg: float = 47.397742
    lon_deg: float = 8.545594
    alt_amsl_m: float = 488.0

    def to_global(self, ned_m: np.ndarray) -> tuple[float, float, float]:
        return frames.ned_to_geodetic(ned_m, self.lat_deg, self.lon_deg, self.alt_amsl_m)


def _deg_e7(deg: float) -> int:
    return round(deg * 1e7)


def _ms(now_s: float) -> int:
    """``time_boot_ms`` of simulation time ``now_s``: the tick's millisecond, as the LiDAR frame of
    the same tick has it (``stamp_us // 1000``), not one less where ``tick / 240`` rounds down."""
    return int(now_s * 1000.0 + 1e-6) & 0xFFFFFFFF


class Telemetry:
    """Builds the autopilot's messages from its state and schedules them by sim time."""

    def __init__(self, autopilot: Autopilot, origin: GeoOrigin = GeoOrigin(),
                 rates_hz: dict[str, float] | None = None, mission=None) -> None:
        self.ap = autopilot
        self.origin = origin
        self.mission = mission
        self._builders = {
            MSG.MAVLINK_MSG_ID_HEARTBEAT: self.heartbeat,
            MSG.MAVLINK_MSG_ID_SYS_STATUS: self.sys_status,
            MSG.MAVLINK_MSG_ID_EXTENDED_SYS_STATE: self.extended_sys_state,
            MSG.MAVLINK_MSG_ID_ATTITUDE: self.attitude,
            MSG.MAVLINK_MSG_ID_GLOBAL_POSITION_INT: self.global_position_int,
            MSG.MAVLINK_MSG_ID_LOCAL_POSITION_NED: self.local_position_ned,
            MSG.MAVLINK_MSG_ID_POSITION_TARGET_LOCAL_NED: self.position_target_local_ned,
            MSG.MAVLINK_MSG_ID_GPS_RAW_INT: self.gps_raw_int,
            MSG.MAVLINK_MSG_ID_HOME_POSITION: self.home_position,
            MSG.MAVLINK_MSG_ID_GPS_GLOBAL_ORIGIN: self.gps_global_origin,
            MSG.MAVLINK_MSG_ID_AUTOPILOT_VERSION: self.autopilot_version,
            MSG.MAVLINK_MSG_ID_MISSION_CURRENT: self.mission_current,
            MSG.MAVLINK_MSG_ID_BATTERY_STATUS: self.battery_status,
        }
        self._rates = dict(DEFAULT_RATES_HZ)
        ids = stream_ids()
        for name, hz in (rates_hz or {}).items():
            self._rates[ids[name]] = min(float(hz), MAX_RATE_HZ)
        self._next_due = {m: 0.0 for m in self._rates}
        self._earliest = 0.0  # the soonest next_due of any enabled stream
        self._detached: set[int] = set()  # streams someone else schedules (their rate still reported)

    def detach(self, msg_id: int) -> None:
        """Leave ``msg_id`` out of :meth:`due`; its caller sends it on its own clock."""
        self._detached.add(msg_id)

    # -- rates ----------------------------------------------------------------------
    def supports(self, msg_id: int) -> bool:
        return msg_id in self._builders

    def set_interval(self, msg_id: int, interval_us: float, now_s: float) -> bool:
        """MAV_CMD_SET_MESSAGE_INTERVAL: -1 stops, 0 restores the default, > 0 sets the period."""
        if msg_id not in self._builders or not math.isfinite(interval_us):
            return False
        if interval_us == -1:
            rate = 0.0
        elif interval_us == 0:
            rate = DEFAULT_RATES_HZ[msg_id]
        elif interval_us > 0:
            rate = min(MAX_RATE_HZ, 1e6 / interval_us)
        else:
            return False
        self._rates[msg_id] = rate
        self._next_due[msg_id] = now_s
        self._earliest = min(self._earliest, now_s)
        return True

    def interval_us(self, msg_id: int) -> int:
        """MESSAGE_INTERVAL's value: -1 not streamed, 0 not available, else the period."""
        if msg_id not in self._builders:
            return 0
        rate = self._rates[msg_id]
        return -1 if rate <= 0 else round(1e6 / rate)

    def build(self, msg_id: int, now_s: float):
        builder = self._builders.get(msg_id)
        return None if builder is None else builder(now_s)

    def due(self, now_s: float) -> list:
        """Messages whose period has elapsed at ``now_s`` (each at most once per call)."""
        if now_s + 1e-9 < self._earliest:
            return []
        out = []
        for msg_id, rate in self._rates.items():
            if rate <= 0 or now_s + 1e-9 < self._next_due[msg_id] or msg_id in self._detached:
                continue
            period = 1.0 / rate
            nxt = self._next_due[msg_id] + period
            self._next_due[msg_id] = nxt if nxt > now_s else now_s + period
            out.append(self._builders[msg_id](now_s))
        self._earliest = min((t for m, t in self._next_due.items() if self._rates[m] > 0), default=math.inf)
        return out

    # -- builders -------------------------------------------------------------------
    def heartbeat(self, now_s: float = 0.0):
        ap = self.ap
        base = heartbeat_base_mode(ap.mode, ap.armed)
        # HEARTBEAT.hpp: armed is ACTIVE, or CRITICAL while a failsafe acts; disarmed STANDBY
        status = (MSG.MAV_STATE_CRITICAL if ap.failsafe_active else MSG.MAV_STATE_ACTIVE) if ap.armed \
            else MSG.MAV_STATE_STANDBY
        return MSG.MAVLink_heartbeat_message(MSG.MAV_TYPE_QUADROTOR, MSG.MAV_AUTOPILOT_PX4, base,
                                             ap.mode, status, 3)

    def sys_status(self, now_s: float = 0.0):
        present = SENSORS | PREARM
        healthy = SENSORS | (PREARM if self.ap.prearm_failure() is None else 0)
        b = self.ap.battery
        return MSG.MAVLink_sys_status_message(present, healthy, healthy, 200, round(b.voltage_v * 1000.0),
                                              round(b.current_a * 100.0), round(b.remaining * 100.0),
                                              0, 0, 0, 0, 0, 0, 0, 0, 0)

    def battery_status(self, now_s: float = 0.0):
        return self.ap.battery.message()

    def extended_sys_state(self, now_s: float = 0.0):
        return MSG.MAVLink_extended_sys_state_message(MSG.MAV_VTOL_STATE_UNDEFINED, int(self.ap.landed_state))

    def attitude(self, now_s: float):
        s = self.ap.sample
        p, q, r = s.rates_frd_rad_s
        return MSG.MAVLink_attitude_message(_ms(now_s), s.roll_rad, s.pitch_rad, s.yaw_ned_rad, p, q, r)

    def global_position_int(self, now_s: float):
        s = self.ap.sample
        lat, lon, alt = self.origin.to_global(s.position_ned_m)
        v = np.clip(np.rint(s.velocity_ned_m_s * 100.0), -32767, 32767).astype(int)
        hdg = round(math.degrees(s.yaw_ned_rad) * 100.0) % 36000
        return MSG.MAVLink_global_position_int_message(
            _ms(now_s), _deg_e7(lat), _deg_e7(lon), round(alt * 1000.0),
            round((-float(s.position_ned_m[2]) + float(self.ap.home_ned_m[2])) * 1000.0),
            int(v[0]), int(v[1]), int(v[2]), hdg)

    def local_position_ned(self, now_s: float):
        s = self.ap.sample
        x, y, z = (float(c) for c in s.position_ned_m)
        vx, vy, vz = (float(c) for c in s.velocity_ned_m_s)
        return MSG.MAVLink_local_position_ned_message(_ms(now_s), x, y, z, vx, vy, vz)

    def position_target_local_ned(self, now_s: float):
        ap = self.ap
        pos, vel = ap.target_position_ned_m, ap.target_velocity_ned_m_s
        mask = 0x1C0 | 0x800  # accelerations and yaw rate ignored; velocity and yaw used
        for i in range(3):
            if math.isnan(pos[i]):
                mask |= 1 << i
        x, y, z = (0.0 if math.isnan(c) else float(c) for c in pos)
        return MSG.MAVLink_position_target_local_ned_message(
            _ms(now_s), MSG.MAV_FRAME_LOCAL_NED, mask, x, y, z, float(vel[0]), float(vel[1]), float(vel[2]),
            0.0, 0.0, 0.0, float(ap.yaw_ref_ned_rad), 0.0)

    def gps_raw_int(self, now_s: float):
        s = self.ap.sample
        lat, lon, alt = self.origin.to_global(s.position_ned_m)
        speed = math.hypot(float(s.velocity_ned_m_s[0]), float(s.velocity_ned_m_s[1]))
        cog = round(math.degrees(math.atan2(s.velocity_ned_m_s[1], s.velocity_ned_m_s[0])) * 100) % 36000 \
            if speed > 0.05 else 65535
        return MSG.MAVLink_gps_raw_int_message(
            int(now_s * 1e6), MSG.GPS_FIX_TYPE_3D_FIX, _deg_e7(lat), _deg_e7(lon), round(alt * 1000.0),
            80, 120, round(speed * 100), cog, 12, round(alt * 1000.0), 500, 800, 200, 0, 0)

    def home_position(self, now_s: float = 0.0):
        home = self.ap.home_ned_m
        lat, lon, alt = self.origin.to_global(home)
        x, y, z = (float(c) for c in home)
        return MSG.MAVLink_home_position_message(_deg_e7(lat), _deg_e7(lon), round(alt * 1000.0), x, y, z,
                                                 [1.0, 0.0, 0.0, 0.0], 0.0, 0.0, 0.0, int(now_s * 1e6))

    def mission_current(self, now_s: float = 0.0):
        if self.mission is None:
            return MSG.MAVLink_mission_current_message(0, 0, MSG.MISSION_STATE_NO_MISSION, 0)
        return self.mission.mission_current()

    def gps_global_origin(self, now_s: float = 0.0):
        o = self.origin
        return MSG.MAVLink_gps_global_origin_message(_deg_e7(o.lat_deg), _deg_e7(o.lon_deg),
                                                     round(o.alt_amsl_m * 1000.0), int(now_s * 1e6))

    def autopilot_version(self, now_s: float = 0.0):
        custom = b"uavsim\x00\x00"
        return MSG.MAVLink_autopilot_version_message(CAPABILITIES, FLIGHT_SW_VERSION, 0, 0, 0, custom, custom,
                                                     custom, 0, 0, 1, bytes(18))

    def statustext(self, severity: int, text: str):
        return MSG.MAVLink_statustext_message(severity, text[:50].encode(), 0, 0)
