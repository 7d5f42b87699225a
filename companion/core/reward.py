"""Reward terms (docs/design.md §8, the paper's §3.7), each a pure function.

Signs are included: every penalty returns a value ≤ 0.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from companion.core.spec import REWARD, RewardParams


def progress(prev_distance_m: float, distance_m: float, p: RewardParams = REWARD) -> float:
    """r_prog = k_p·(d_{t−1} − d_t)."""
    return p.progress_gain * (prev_distance_m - distance_m)


def effective_clearance_m(
    sector_ranges_m: np.ndarray, prev_sector_ranges_m: np.ndarray, p: RewardParams = REWARD
) -> float:
    """c_t = min_j min(l_j, l_j + min(l̇_j, 0)·τ) with l̇ = (l_t − l_{t−1}) / Δt."""
    l = np.asarray(sector_ranges_m, dtype=np.float64)
    lp = np.asarray(prev_sector_ranges_m, dtype=np.float64)
    # l + min(l̇, 0)·τ with l̇ = Δl/Δt, i.e. l + min(Δl, 0)·(τ/Δt); it is ≤ l sector by sector
    closing = np.minimum(l - lp, 0.0)
    closing *= p.prediction_horizon_s / p.decision_period_s
    closing += l
    return float(closing.min())


def obstacle(clearance_m: float, p: RewardParams = REWARD) -> float:
    """r_obs = k_o·log(clip(c_t / D_obs, ε_s, 1))."""
    ratio = min(max(clearance_m / p.obstacle_distance_m, p.obstacle_eps), 1.0)
    return p.obstacle_gain * math.log(ratio)


def stability(velocity_m_s: np.ndarray, prev_velocity_m_s: np.ndarray, p: RewardParams = REWARD) -> float:
    """r_stab = −k_s·(‖Δv_xy‖ + w_z·|Δv_z|)."""
    vx, vy, vz = np.asarray(velocity_m_s, dtype=np.float64).reshape(3).tolist()
    px, py, pz = np.asarray(prev_velocity_m_s, dtype=np.float64).reshape(3).tolist()
    return -p.stability_gain * (math.hypot(vx - px, vy - py) + p.stability_vertical_weight * abs(vz - pz))


def shield(correction_m_s: float, p: RewardParams = REWARD) -> float:
    """r_shield = −k_sh·M_sh."""
    return -p.shield_gain * correction_m_s


def action_smoothness(action: np.ndarray, prev_action: np.ndarray, p: RewardParams = REWARD) -> float:
    """r_act = −(k_Δa·max(0, ‖Δa‖ − δ_a) + k_rev·max(0, −cos(a_t, a_{t−1})))."""
    a = np.asarray(action, dtype=np.float64).reshape(3).tolist()
    b = np.asarray(prev_action, dtype=np.float64).reshape(3).tolist()
    jump = max(0.0, math.dist(a, b) - p.action_dead_zone)
    dot = a[0] * b[0] + a[1] * b[1] + a[2] * b[2]
    cos = dot / (math.hypot(*a) * math.hypot(*b) + p.action_eps)
    return -(p.action_change_gain * jump + p.action_reverse_gain * max(0.0, -cos))


def time_and_stagnation(distance_m: float, speed_m_s: float, p: RewardParams = REWARD) -> float:
    """r_time = −k_time − (k_hover if d > D_near and ‖v‖ < v_hover)."""
    hover = p.hover_penalty if (distance_m > p.near_goal_m and speed_m_s < p.hover_speed_m_s) else 0.0
    return -p.time_penalty - hover


def altitude(goal_vertical_m: float, p: RewardParams = REWARD) -> float:
    """r_alt = −k_alt·|Δz| / s_alt (not in the paper; k_alt = 0 by default): Δz the goal's height
    above the vehicle, s_alt the altitude band's half-width."""
    return -p.altitude_gain * abs(goal_vertical_m) / p.altitude_scale_m


def vertical_progress(prev_goal_vertical_m: float, goal_vertical_m: float, p: RewardParams = REWARD) -> float:
    """r_vz = k_vz·(|Δz_{t−1}| − |Δz_t|) (not in the paper; k_vz = 0 by default): progress on the goal's
    height above the vehicle alone. A difference of the potential −k_vz·|Δz|, so it credits the
    decisions that move the height within the ~0.4 s the vertical response takes, where a penalty on
    |Δz| itself pays the same total spread over every later decision."""
    return p.vertical_progress_gain * (abs(prev_goal_vertical_m) - abs(goal_vertical_m))


def terminal(outcome: str | None, p: RewardParams = REWARD) -> float:
    """+R_goal on "goal", R_col (negative) on "collision", else 0."""
    if outcome == "goal":
        return p.goal_reward
    if outcome == "collision":
        return p.collision_reward
    return 0.0


@dataclass(frozen=True)
class RewardTerms:
    progress: float
    obstacle: float
    stability: float
    shield: float
    action: float
    time: float
    terminal: float
    altitude: float = 0.0
    vertical_progress: float = 0.0

    @property
    def total(self) -> float:
        return (
            self.progress + self.obstacle + self.stability + self.shield + self.action
            + self.time + self.terminal + self.altitude + self.vertical_progress
        )

    def as_dict(self) -> dict[str, float]:
        return {
            "progress": self.progress,
            "obstacle": self.obstacle,
            "stability": self.stability,
            "shield": self.shield,
            "action": self.action,
            "time": self.time,
            "terminal": self.terminal,
            "altitude": self.altitude,
            "vertical_progress": self.vertical_progress,
        }


def step_reward(
    *,
    prev_distance_m: float,
    distance_m: float,
    sector_ranges_m: np.ndarray,
    prev_sector_ranges_m: np.ndarray,
    velocity_m_s: np.ndarray,
    prev_velocity_m_s: np.ndarray,
    shield_correction_m_s: float,
    action: np.ndarray,
    prev_action: np.ndarray,
    outcome: str | None,
    goal_vertical_m: float = 0.0,
    prev_goal_vertical_m: float = 0.0,
    detour_m: float = 0.0,
    prev_detour_m: float = 0.0,
    p: RewardParams = REWARD,
) -> RewardTerms:
    """All terms of one decision step. ``detour_m`` / ``prev_detour_m`` (0 unless the env's
    ``detour_progress`` is on) lengthen the distance the progress term differences by the detour
    around the static cylinders (:mod:`companion.core.geodesic`); the near-goal hover test keeps
    the straight-line distance."""
    speed = math.hypot(*np.asarray(velocity_m_s, dtype=np.float64).reshape(3).tolist())
    return RewardTerms(
        progress=progress(prev_distance_m + prev_detour_m, distance_m + detour_m, p),
        obstacle=obstacle(effective_clearance_m(sector_ranges_m, prev_sector_ranges_m, p), p),
        stability=stability(velocity_m_s, prev_velocity_m_s, p),
        shield=shield(shield_correction_m_s, p),
        action=action_smoothness(action, prev_action, p),
        time=time_and_stagnation(distance_m, speed, p),
        terminal=terminal(outcome, p),
        altitude=altitude(goal_vertical_m, p) if p.altitude_gain else 0.0,
        vertical_progress=(vertical_progress(prev_goal_vertical_m, goal_vertical_m, p)
                           if p.vertical_progress_gain else 0.0),
    )
