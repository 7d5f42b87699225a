"""One decision, as both the env and the flight service run it.

``observe`` turns a raw scan and vehicle state into o_t; ``command`` turns the policy's
action into the shielded heading-frame velocity and remembers (L_t, a_t) for o_{t+1}.
Keeping this sequence in one class is what makes training and flight agree bit for bit
on the same recorded inputs.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numba import njit

from companion.core import action as action_mod
from companion.core.lidar import pool_sectors_finite
from companion.core.observation import Observation, ObservationBuilder
from companion.core.shield import CORRECTION_EPS, Shield, project
from companion.core.spec import (
    ACTION,
    LIDAR,
    OBSERVATION,
    SHIELD,
    ActionParams,
    LidarGeometry,
    ObservationSpec,
    ShieldParams,
)
from companion.core.types import VehicleState, VelocityCommand


@dataclass(slots=True)  # per decision: a frozen dataclass costs ~2 us to build
class DecisionInput:
    """What :meth:`DecisionCore.observe` derived, kept for the command and the reward."""

    pooled_m: np.ndarray  # (layers, sectors)
    goal_rel_m: np.ndarray  # (3,) heading frame
    velocity_m_s: np.ndarray  # (3,) heading frame
    goal_distance_m: float


class DecisionCore:
    """Observation → action → shielded velocity, for one vehicle."""

    def __init__(
        self,
        frame_stack: bool = True,
        shield: bool = True,
        geometry: LidarGeometry = LIDAR,
        spec: ObservationSpec = OBSERVATION,
        action_params: ActionParams = ACTION,
        shield_params: ShieldParams = SHIELD,
    ) -> None:
        self.geometry = geometry
        self.action_params = action_params
        self.builder = ObservationBuilder(frame_stack, geometry, spec)
        self.shield = Shield(geometry, shield_params) if shield else None
        self._params = np.array([action_params.v_max_m_s, action_params.vertical_scale,
                                 shield_params.base_distance_m, shield_params.speed_gain_s,
                                 shield_params.projection_gain, shield_params.repulsion, CORRECTION_EPS])
        self._closing = shield and shield_params.closing_horizon_s > 0.0
        self._prev_pooled: np.ndarray | None = None  # the shield's previous frame (closing horizon)
        self.last: DecisionInput | None = None

    def reset(self) -> None:
        self.builder.reset()
        self.last = None
        self._prev_pooled = None

    def _shield_ranges(self) -> np.ndarray:
        """The ranges the shield sees: this decision's, shortened by the closing horizon when it is
        on and a previous decision's frame exists (the first decision of an episode has no rate)."""
        pooled = self.last.pooled_m.reshape(-1)
        if not self._closing:
            return pooled
        prev, self._prev_pooled = self._prev_pooled, pooled.copy()
        return pooled if prev is None else self.shield.ranges_ahead(pooled, prev)

    def observe(self, ranges_m: np.ndarray, state: VehicleState, goal_ned_m: np.ndarray) -> Observation:
        """o_t from a sanitised scan (layers, rays, metres, heading frame) and the state.

        Raises ValueError on a non-finite range: a NaN would silently switch the shield
        off for its sector. Callers fill invalid rays first (:func:`~companion.core.lidar.fill_invalid`).
        """
        pooled, finite = pool_sectors_finite(ranges_m, self.geometry)
        if not finite:
            raise ValueError("scan holds non-finite ranges; fill invalid rays before observe()")
        goal_rel = state.goal_rel_heading(goal_ned_m)
        vel = state.velocity_heading()
        self.last = DecisionInput(pooled, goal_rel, vel, math.sqrt(float(goal_rel @ goal_rel)))
        return self.builder.build(pooled, goal_rel, vel)

    def command(self, action: np.ndarray, guidance_beta: float = 1.0) -> tuple[np.ndarray, VelocityCommand]:
        """Map, fuse, shield. Returns (clipped action, command in the heading frame)."""
        if self.last is None:
            raise RuntimeError("command() called before observe()")
        if guidance_beta == 1.0 and self.shield is not None:  # flight, test, late training: one call
            a, v0, v = np.empty(3), np.empty(3), np.empty(3)
            total, count = _command(np.asarray(action, dtype=np.float64).reshape(3),
                                    self._shield_ranges(), self.shield.directions, self._params, a, v0, v)
            self.builder.commit(self.last.pooled_m, a)
            return a, VelocityCommand(v, v0, total, count)
        a = action_mod.clip_action(action)
        v_pi = action_mod.clipped_to_velocity(a, self.action_params)
        v0 = action_mod.fuse_guidance(v_pi, self.last.goal_rel_m, guidance_beta, self.action_params)
        if self.shield is None:
            cmd = VelocityCommand(v0, v0.copy(), 0.0, 0)
        else:
            res = self.shield.apply(v0, self._shield_ranges())  # already shortened: no previous frame
            cmd = VelocityCommand(res.velocity_m_s, v0, res.correction_m_s, res.sectors)
        self.builder.commit(self.last.pooled_m, a)
        return a, cmd


@njit(cache=True, nogil=True)
def _command(action: np.ndarray, pooled: np.ndarray, directions: np.ndarray, p: np.ndarray,
             a: np.ndarray, v0: np.ndarray, v: np.ndarray) -> tuple[float, int]:  # pragma: no cover
    """:meth:`DecisionCore.command` at β = 1 with the shield, in one call (the same kernels as
    its Python path: clip, map, project; ``p`` = v_max, vertical scale, D0, k_v, α, repulsion, ε): the
    clipped action, v⁰ and the shielded velocity into ``a``, ``v0``, ``v``; returns (M_sh,
    corrections). Arrays out, scalars back: see the note above :func:`companion.core.lidar._fill`."""
    for i in range(3):
        a[i] = action_mod.clip_unit(action[i])
    v0[0], v0[1], v0[2] = action_mod.unit_to_velocity(a[0], a[1], a[2], p[0], p[1])
    total, count, _last = project(v0, pooled, directions, p[2], p[3], p[4], p[5], p[6], v)
    return total, count
