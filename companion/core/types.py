"""Small frozen types exchanged between the core and its I/O shells."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from companion.core import frames


@dataclass(frozen=True)
class VehicleState:
    """Vehicle state in the MAVLink local frame.

    ``position_ned_m`` and ``velocity_ned_m_s`` are (3,) float64 in local NED (origin at
    the arena centre on the ground); ``yaw_ned_rad`` is clockwise from north.
    """

    position_ned_m: np.ndarray
    velocity_ned_m_s: np.ndarray
    yaw_ned_rad: float
    time_s: float = 0.0

    def goal_rel_heading(self, goal_ned_m: np.ndarray) -> np.ndarray:
        """Goal minus position, in the heading frame (forward, left, up), metres."""
        rel = np.asarray(goal_ned_m, dtype=np.float64) - self.position_ned_m
        return frames.ned_to_heading(rel, self.yaw_ned_rad)

    def velocity_heading(self) -> np.ndarray:
        """Velocity in the heading frame, m/s."""
        return frames.ned_to_heading(self.velocity_ned_m_s, self.yaw_ned_rad)


@dataclass(slots=True)  # per decision: a frozen dataclass costs ~2 us to build
class VelocityCommand:
    """A velocity setpoint in the heading frame plus the shield's bookkeeping.

    ``velocity_heading_m_s`` (3,) is what the controller should track;
    ``candidate_heading_m_s`` is the pre-shield velocity; ``shield_correction_m_s`` is
    M_sh = sum of the norms of the removed components; ``shield_sectors`` counts the
    sectors that corrected.
    """

    velocity_heading_m_s: np.ndarray
    candidate_heading_m_s: np.ndarray
    shield_correction_m_s: float = 0.0
    shield_sectors: int = 0

    def velocity_ned_m_s(self, yaw_ned_rad: float) -> np.ndarray:
        return frames.heading_to_ned(self.velocity_heading_m_s, yaw_ned_rad)
