"""Observation builder (docs/design.md §6.1): o_t = [L_t, L_{t−1}, goal_rel, v, a_{t−1}, m_t].

``lidar`` is (frames, layers, sectors) = pooled ranges / max_range, current frame first;
``state`` is (15,) = [goal_rel / goal_scale_m (3), v / v_max (3), a_{t−1} (3), m_t (6)],
heading frame throughout.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numba import njit

from companion.core.spec import LIDAR, OBSERVATION, LidarGeometry, ObservationSpec

AUX_NAMES = (
    "goal_clearance",
    "left_clearance",
    "right_clearance",
    "vertical_clearance",
    "goal_blocked",
    "goal_pitch_error",
)


@dataclass(slots=True)  # per decision: a frozen dataclass costs ~2 us to build
class Observation:
    """``lidar`` float32 (frames, layers, sectors) in [0, 1]; ``state`` float32 (15,)."""

    lidar: np.ndarray
    state: np.ndarray

    def as_dict(self) -> dict[str, np.ndarray]:
        return {"lidar": self.lidar, "state": self.state}


class AuxFeatures:
    """The six auxiliary navigation features m_t (docs/design.md §6.2).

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
        #: the layers of vertical_clearance, as the kernels take them
        self.vertical = np.array(spec.vertical_layers, dtype=np.int64)
        #: :func:`_aux`'s float parameters, in the order of :data:`_AUX_PARAMS`
        self.params = np.array([self._c0, self._step, self._cone, self._side_lo, self._side_hi,
                                spec.blocked_distance_m, geometry.max_range_m])

    def window(self, lo_rad: float, hi_rad: float) -> list[int]:
        """Indices of the sectors whose centre azimuth lies in [lo, hi] (radians, CCW)."""
        k0, k1 = self._bounds(lo_rad, hi_rad)
        return [k % self._n for k in range(k0, k1 + 1)]

    def _bounds(self, lo_rad: float, hi_rad: float) -> tuple[int, int]:
        """First and last (unwrapped) sector index of :meth:`window`."""
        return _bounds(lo_rad, hi_rad, self._c0, self._step)

    def compute(self, sector_ranges_m: np.ndarray, goal_rel_m: np.ndarray) -> np.ndarray:
        """m_t (6,) float64 from pooled ranges (layers, sectors) and the goal vector."""
        gx, gy, gz = np.asarray(goal_rel_m, dtype=np.float64).reshape(3).tolist()
        return np.array(self.values(np.ascontiguousarray(sector_ranges_m, dtype=np.float64), gx, gy, gz))

    def values(self, sector_ranges_m: np.ndarray, gx: float, gy: float, gz: float) -> list[float]:
        """:meth:`compute` as six Python floats, from C-contiguous float64 ranges
        (layers, sectors) and the goal's heading-frame components."""
        return list(_aux(sector_ranges_m, gx, gy, gz, self.geometry.middle_layer, self.vertical, self.params))


# Numba kernels (compiled once, cached on disk): the windows' minima and the frame stack were
# ~40 us of list building and small numpy calls a decision in Python. The builder makes one
# call (_build): 6 us instead of 11 for the same bits, measured against the Python assembly of
# the state it replaced; every extra numba call and argument is Python dispatch, and on the
# companion the decision runs with caches the actor step has just emptied.
@njit(cache=True, nogil=True)
def _window_min(row: np.ndarray, k0: int, k1: int) -> float:  # pragma: no cover - compiled
    n = row.shape[0]
    m = np.inf
    for k in range(k0, k1 + 1):
        m = min(m, row[k % n])
    return m


@njit(cache=True, nogil=True)
def _window_mins(pooled: np.ndarray, mid: int, vertical: np.ndarray, c0: int, c1: int, l0: int, l1: int,
                 r0: int, r1: int) -> tuple[float, float, float, float]:  # pragma: no cover - compiled
    v = np.inf
    for layer in vertical:
        v = min(v, _window_min(pooled[layer], c0, c1))
    return (_window_min(pooled[mid], c0, c1), _window_min(pooled[mid], l0, l1),
            _window_min(pooled[mid], r0, r1), v)


@njit(cache=True, nogil=True)
def _bounds(lo_rad: float, hi_rad: float, c0: float, step: float) -> tuple[int, int]:  # pragma: no cover
    """First and last (unwrapped) index of the sectors whose centre azimuth (``c0 + k·step``)
    lies in [lo, hi], bounds included to 1e-9 of a sector."""
    return math.ceil((lo_rad - c0) / step - 1e-9), math.floor((hi_rad - c0) / step + 1e-9)


#: the float parameters of :func:`_aux`, one array (a numba call pays per argument)
_AUX_PARAMS = ("sector0_azimuth_rad", "sector_step_rad", "goal_cone_rad", "side_min_rad", "side_max_rad",
               "blocked_distance_m", "max_range_m")


@njit(cache=True, nogil=True)
def _aux(pooled: np.ndarray, gx: float, gy: float, gz: float, mid: int, vertical: np.ndarray,
         p: np.ndarray) -> tuple[float, float, float, float, float, float]:  # pragma: no cover - compiled
    """m_t (see :class:`AuxFeatures`) from pooled ranges (layers, sectors), the goal vector and
    the parameters ``p`` (:data:`_AUX_PARAMS`)."""
    c0, step, cone, side_lo, side_hi, blocked_m, scale = p[0], p[1], p[2], p[3], p[4], p[5], p[6]
    az = math.atan2(gy, gx)
    c_lo, c_hi = _bounds(az - cone, az + cone, c0, step)
    l_lo, l_hi = _bounds(az + side_lo, az + side_hi, c0, step)
    r_lo, r_hi = _bounds(az - side_hi, az - side_lo, c0, step)
    goal_clear, left_clear, right_clear, vertical_clear = _window_mins(
        pooled, mid, vertical, c_lo, c_hi, l_lo, l_hi, r_lo, r_hi)
    distance = math.sqrt(gx * gx + gy * gy + gz * gz)
    blocked = 1.0 if goal_clear < min(distance, blocked_m) else 0.0
    pitch_err = math.atan2(gz, math.hypot(gx, gy)) / (math.pi / 2.0)
    return (goal_clear / scale, left_clear / scale, right_clear / scale, vertical_clear / scale,
            blocked, pitch_err)


@njit(cache=True, nogil=True)
def _build(pooled: np.ndarray, prev: np.ndarray, goal: np.ndarray, velocity: np.ndarray,
           prev_action: np.ndarray, mid: int, vertical: np.ndarray, p: np.ndarray,
           lidar: np.ndarray, state: np.ndarray) -> None:  # pragma: no cover - compiled
    """o_t in one call, into ``lidar`` (frames, layers, sectors) and ``state`` (15,), float32:
    the frame stack and the 15 state values, each computed in float64 and rounded once to
    float32 (numpy's order of operations, so the same bits). ``p`` is :data:`_AUX_PARAMS` then
    1 / max range, the goal scale and the velocity scale."""
    gx, gy, gz = goal[0], goal[1], goal[2]
    inv, goal_scale, velocity_scale = p[7], p[8], p[9]
    aux = _aux(pooled, gx, gy, gz, mid, vertical, p)
    state[0], state[1], state[2] = gx / goal_scale, gy / goal_scale, gz / goal_scale
    state[3], state[4], state[5] = velocity[0] / velocity_scale, velocity[1] / velocity_scale, velocity[2] / velocity_scale
    state[6], state[7], state[8] = prev_action[0], prev_action[1], prev_action[2]
    for i in range(6):
        state[9 + i] = aux[i]
    _stack(pooled, prev, inv, lidar)


@njit(cache=True, nogil=True)
def _stack(pooled: np.ndarray, prev: np.ndarray, inv: float, out: np.ndarray) -> None:  # pragma: no cover
    """``out`` (frames, layers, sectors) float32 = clip(range * inv, 0, 1), current frame first;
    the product and the clip in float64, then one rounding to float32, as numpy did it."""
    frames, layers, sectors = out.shape
    for f in range(frames):
        src = pooled if f == 0 else prev
        for i in range(layers):
            for j in range(sectors):
                x = src[i, j] * inv
                out[f, i, j] = 0.0 if x < 0.0 else (1.0 if x > 1.0 else x)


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
        if spec.state_dim != 15:
            raise ValueError(f"the builder makes 15 state values, spec says {spec.state_dim}")
        self.aux = AuxFeatures(geometry, spec)
        self._params = np.concatenate([self.aux.params, [1.0 / geometry.max_range_m, spec.goal_scale_m,
                                                         spec.velocity_scale_m_s]])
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
        pooled = np.ascontiguousarray(pooled_m, dtype=np.float64)
        prev = pooled if self._prev_pooled is None else self._prev_pooled
        goal = np.ascontiguousarray(goal_rel_m, dtype=np.float64).reshape(3)
        velocity = np.ascontiguousarray(velocity_m_s, dtype=np.float64).reshape(3)
        lidar = np.empty((self.n_frames, *pooled.shape), dtype=np.float32)
        state = np.empty(15, dtype=np.float32)
        _build(pooled, prev, goal, velocity, self._prev_action, self.geometry.middle_layer, self.aux.vertical,
               self._params, lidar, state)
        return Observation(lidar=lidar, state=state)

    def commit(self, pooled_m: np.ndarray, action: np.ndarray) -> None:
        """Remember this decision's frame and (clipped) action for the next one."""
        self._prev_pooled = np.array(pooled_m, dtype=np.float64, copy=True)
        self._prev_action = np.asarray(action, dtype=np.float64).reshape(3).copy()
