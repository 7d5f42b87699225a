"""Observation builder (SPEC §6): o_t = [L_t, L_{t−1}, goal_rel, v, a_{t−1}, m_t].

``lidar`` is (frames, layers, sectors) = pooled ranges / max_range, current frame first;
``state`` is (15,) = [goal_rel / goal_scale_m (3), v / v_max (3), a_{t−1} (3), m_t (6)],
heading frame throughout.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from companion.core.spec import LIDAR, OBSERVATION, LidarGeometry, ObservationSpec

AUX_NAMES = (
    "goal_clearance",
    "left_clearance",
    "right_clearance",
    "vertical_clearance",
    "goal_blocked",
    "goal_pitch_error",
)


@dataclass(frozen=True)
class Observation:
    """``lidar`` float32 (frames, layers, sectors) in [0, 1]; ``state`` float32 (15,)."""

    lidar: np.ndarray
    state: np.ndarray

    def as_dict(self) -> dict[str, np.ndarray]:
        return {"lidar": self.lidar, "state": self.state}


class AuxFeatures:
    """The six auxiliary navigation features m_t (SPEC §6).

    - goal_clearance: min middle-layer range within ±15° of the goal azimuth.
    - left / right clearance: min middle-layer range 30°–90° to the left / right of it.
    - vertical_clearance: min over the ±15° layers within ±15° of the goal azimuth.
    - goal_blocked: 1.0 if goal_clearance < min(goal distance, 1.0 m), else 0.0.
    - goal_pitch_error: elevation angle of the goal vector / (π/2).

    Ranges are divided by max_range. A sector belongs to a window when its centre
    azimuth lies inside it, bounds included (to 1e-9 of a sector).
    """

    def __init__(self, geometry: LidarGeometry = LIDAR, spec: ObservationSpec = OBSERVATION):
        self.geometry = geometry
        self.spec = spec
        self._n = geometry.sectors_per_layer
        self._step = 2.0 * math.pi / self._n
        self._c0 = float(geometry.sector_azimuths_rad()[0])
        self._cone = math.radians(spec.goal_cone_deg)
        self._side_lo = math.radians(spec.side_min_deg)
        self._side_hi = math.radians(spec.side_max_deg)

    def window(self, lo_rad: float, hi_rad: float) -> list[int]:
        """Indices of the sectors whose centre azimuth lies in [lo, hi] (radians, CCW)."""
        k0 = math.ceil((lo_rad - self._c0) / self._step - 1e-9)
        k1 = math.floor((hi_rad - self._c0) / self._step + 1e-9)
        return [k % self._n for k in range(k0, k1 + 1)]

    def compute(self, sector_ranges_m: np.ndarray, goal_rel_m: np.ndarray) -> np.ndarray:
        """m_t (6,) float64 from pooled ranges (layers, sectors) and the goal vector."""
        gx, gy, gz = np.asarray(goal_rel_m, dtype=np.float64).reshape(3).tolist()
        return np.array(self.values(np.asarray(sector_ranges_m, dtype=np.float64), gx, gy, gz))

    def values(self, sector_ranges_m: np.ndarray, gx: float, gy: float, gz: float) -> list[float]:
        """:meth:`compute` as six Python floats, from float64 ranges (layers, sectors) and the
        goal's heading-frame components (the observation builder's fast path)."""
        g = self.geometry
        s = self.spec
        rows = sector_ranges_m.tolist()  # one conversion; the windows index Python lists
        az = math.atan2(gy, gx)
        mid = rows[g.middle_layer]
        cone = self.window(az - self._cone, az + self._cone)
        left = self.window(az + self._side_lo, az + self._side_hi)
        right = self.window(az - self._side_hi, az - self._side_lo)
        goal_clear = min([mid[k] for k in cone])
        left_clear = min([mid[k] for k in left])
        right_clear = min([mid[k] for k in right])
        vertical = min([rows[layer][k] for layer in s.vertical_layers for k in cone])
        distance = math.sqrt(gx * gx + gy * gy + gz * gz)
        blocked = 1.0 if goal_clear < min(distance, s.blocked_distance_m) else 0.0
        pitch_err = math.atan2(gz, math.hypot(gx, gy)) / (math.pi / 2.0)
        scale = g.max_range_m
        return [goal_clear / scale, left_clear / scale, right_clear / scale, vertical / scale,
                blocked, pitch_err]


class ObservationBuilder:
    """Keeps the previous pooled frame and action; builds o_t one decision at a time.

    Call :meth:`reset` at episode start (or when offboard starts); the first frame is
    stacked with itself. With ``frame_stack=False`` only the current frame is returned
    (lidar shape (1, layers, sectors)), for the ablation.
    """

    def __init__(
        self,
        frame_stack: bool = True,
        geometry: LidarGeometry = LIDAR,
        spec: ObservationSpec = OBSERVATION,
    ) -> None:
        self.frame_stack = frame_stack
        self.geometry = geometry
        self.spec = spec
        self.aux = AuxFeatures(geometry, spec)
        self._prev_pooled: np.ndarray | None = None
        self._prev_action = np.zeros(3)

    @property
    def n_frames(self) -> int:
        return 2 if self.frame_stack else 1

    @property
    def previous_pooled_m(self) -> np.ndarray | None:
        """The pooled frame of the previous decision (metres), or None after reset."""
        return self._prev_pooled

    def reset(self) -> None:
        self._prev_pooled = None
        self._prev_action = np.zeros(3)

    def forget_frame(self) -> None:
        """Drop the stored previous frame (after a long sensor gap); the next build
        stacks the current frame with itself. The previous action is kept."""
        self._prev_pooled = None

    def build(
        self,
        pooled_m: np.ndarray,
        goal_rel_m: np.ndarray,
        velocity_m_s: np.ndarray,
    ) -> Observation:
        """o_t from pooled ranges (layers, sectors, metres) and heading-frame vectors.

        Does not advance the stored frame; call :meth:`commit` with the action taken.
        """
        pooled = np.asarray(pooled_m, dtype=np.float64)
        prev = pooled if self._prev_pooled is None else self._prev_pooled
        inv = 1.0 / self.geometry.max_range_m
        lidar = np.empty((self.n_frames, *pooled.shape), dtype=np.float64)
        np.multiply(pooled, inv, out=lidar[0])
        if self.frame_stack:
            np.multiply(prev, inv, out=lidar[1])
        lidar.clip(0.0, 1.0, out=lidar)  # the method skips np.clip's dispatch layer
        # Python floats: the same IEEE float64 divisions as on arrays, without a dozen tiny
        # numpy calls; the float64 -> float32 rounding happens once, as before
        gx, gy, gz = np.asarray(goal_rel_m, dtype=np.float64).reshape(3).tolist()
        vx, vy, vz = np.asarray(velocity_m_s, dtype=np.float64).reshape(3).tolist()
        gs = self.spec.goal_scale_m
        vs = self.spec.velocity_scale_m_s
        state = [gx / gs, gy / gs, gz / gs, vx / vs, vy / vs, vz / vs, *self._prev_action.tolist(),
                 *self.aux.values(pooled, gx, gy, gz)]
        if len(state) != self.spec.state_dim:
            raise ValueError(f"state has {len(state)} values, spec says {self.spec.state_dim}")
        return Observation(lidar=lidar.astype(np.float32), state=np.array(state, dtype=np.float32))

    def commit(self, pooled_m: np.ndarray, action: np.ndarray) -> None:
        """Remember this decision's frame and (clipped) action for the next one."""
        self._prev_pooled = np.array(pooled_m, dtype=np.float64, copy=True)
        self._prev_action = np.asarray(action, dtype=np.float64).reshape(3).copy()
