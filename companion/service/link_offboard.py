"""The link's offboard stream: velocity setpoints and OBSTACLE_DISTANCE out, every frame.

SET_POSITION_TARGET_LOCAL_NED is packed by :class:`~companion.core.setpoint_wire.SetpointPacker`
(pymavlink's bytes, a fifth of its time) under the connection's send lock, and through
pymavlink when the link signs or speaks MAVLink 1.
"""

from __future__ import annotations

import numpy as np

from companion.core import px4
from companion.core.mavlink import mavlink2
from companion.core.obstacle_distance import ObstacleDistance
from companion.core.setpoint_wire import SetpointPacker
from companion.service.link_connection import LinkConnection
from companion.service.link_telemetry import Telemetry


class OffboardStream:
    """Setpoints to the autopilot that ``telemetry`` has found, through ``connection``."""

    def __init__(self, connection: LinkConnection, telemetry: Telemetry) -> None:
        self.connection = connection
        self.telemetry = telemetry
        self._setpoints = SetpointPacker(connection.conn)

    def send_velocity(self, velocity_ned_m_s: np.ndarray, yaw_ned_rad: float, time_boot_ms: int) -> None:
        """SET_POSITION_TARGET_LOCAL_NED, LOCAL_NED frame, velocity + yaw (type_mask 0x9C7)."""
        vn, ve, vd = (float(v) for v in velocity_ned_m_s)
        t_ms = int(time_boot_ms) & 0xFFFFFFFF
        target, comp = self.telemetry.target()
        with self.connection.sending() as mav:
            frame = self._setpoints.pack(t_ms, target, comp, vn, ve, vd, float(yaw_ned_rad))
            if frame is None:
                mav.set_position_target_local_ned_send(
                    t_ms, target, comp, mavlink2.MAV_FRAME_LOCAL_NED, px4.TYPE_MASK_VELOCITY_YAW,
                    0.0, 0.0, 0.0, vn, ve, vd, 0.0, 0.0, 0.0, float(yaw_ned_rad), 0.0)
                return
            self.connection.write(frame)
            self._setpoints.sent(frame)

    def send_obstacle_distance(self, od: ObstacleDistance, time_usec: int) -> None:
        """OBSTACLE_DISTANCE (330) with the extension fields (increment_f, angle_offset, frame)."""
        self.connection.send("obstacle_distance", int(time_usec), od.sensor_type,
                             [int(v) for v in od.distances_cm], od.increment_deg, od.min_distance_cm,
                             od.max_distance_cm, float(od.increment_f_deg), float(od.angle_offset_deg), od.frame)
