"""Action mapping and goal guidance (docs/design.md §6.3, §6.4), heading frame throughout."""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from companion.core.spec import ACTION, ActionParams


@njit(cache=True, nogil=True)
def clip_unit(x: float) -> float:  # pragma: no cover - compiled
    """One action component clipped to [-1, 1]; NaN becomes 0 (no motion on this axis)."""
    if x != x:
        return 0.0
    return -1.0 if x < -1.0 else (1.0 if x > 1.0 else x)


@njit(cache=True, nogil=True)
def unit_to_velocity(ax: float, ay: float, az: float, v_max: float,
                     vertical_scale: float) -> tuple[float, float, float]:  # pragma: no cover - compiled
    """ṽ of an action already in [-1, 1]^3 (see :func:`action_to_velocity`), m/s."""
    vx, vy, vz = v_max * ax, v_max * ay, v_max * vertical_scale * az
    speed = math.sqrt(vx * vx + vy * vy + vz * vz)
    if speed > v_max:
        k = v_max / speed
        vx, vy, vz = vx * k, vy * k, vz * k
    return vx, vy, vz


def clip_action(action: np.ndarray) -> np.ndarray:
    """Clip a raw policy output to [-1, 1]^3; NaN becomes 0 (no motion)."""
    ax, ay, az = np.asarray(action, dtype=np.float64).reshape(3).tolist()
    return np.array([clip_unit(ax), clip_unit(ay), clip_unit(az)])


def action_to_velocity(action: np.ndarray, params: ActionParams = ACTION) -> np.ndarray:
    """ṽ = v_max·(a_x, a_y, s_z·a_z), scaled down to v_max if longer. Returns m/s (3,)."""
    return clipped_to_velocity(clip_action(action), params)


def clipped_to_velocity(action: np.ndarray, params: ActionParams = ACTION) -> np.ndarray:
    """:func:`action_to_velocity` of an action already in [-1, 1]^3 (no second clip)."""
    ax, ay, az = action.tolist()
    return np.array(unit_to_velocity(ax, ay, az, params.v_max_m_s, params.vertical_scale))


def guidance_velocity(goal_rel_m: np.ndarray, params: ActionParams = ACTION) -> np.ndarray:
    """v_g = k_g·v_max·p_rel / (‖p_rel‖ + ε_g), m/s (3,)."""
    g = np.asarray(goal_rel_m, dtype=np.float64)
    e = g / (math.sqrt(float(g @ g)) + params.guidance_eps_m)
    return params.guidance_gain * params.v_max_m_s * e


def fuse_guidance(
    policy_velocity_m_s: np.ndarray,
    goal_rel_m: np.ndarray,
    beta: float,
    params: ActionParams = ACTION,
) -> np.ndarray:
    """v⁰ = β·v_π + (1 − β)·v_g. With β = 1 (test and flight) v⁰ is v_π exactly."""
    if not 0.0 <= beta <= 1.0:
        raise ValueError(f"guidance beta must lie in [0, 1], got {beta}")
    v_pi = np.asarray(policy_velocity_m_s, dtype=np.float64)
    if beta == 1.0:
        return v_pi.copy()
    return beta * v_pi + (1.0 - beta) * guidance_velocity(goal_rel_m, params)
