"""Fixed geometry and coefficients of the method (docs/design.md §5–§8).

Everything the observation, action mapping, shield and reward depend on lives here
as frozen dataclasses, so that the env, the service and the weights' metadata agree
on one definition. ``OBSERVATION.version`` is written into shipped weights and
checked when they are loaded.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True)
class LidarGeometry:
    """A 5-layer 360° LiDAR in the heading frame (x forward, y left, z up).

    Ray ``j`` of a layer points at azimuth ``j * 360 / rays_per_layer`` degrees,
    counter-clockwise from forward; layer ``i`` is pitched ``layer_pitch_deg[i]``.
    """

    layer_pitch_deg: tuple[float, ...] = (-15.0, -7.5, 0.0, 7.5, 15.0)
    rays_per_layer: int = 216
    sectors_per_layer: int = 72
    min_range_m: float = 0.05
    max_range_m: float = 5.0

    @property
    def n_layers(self) -> int:
        return len(self.layer_pitch_deg)

    @property
    def rays_per_sector(self) -> int:
        return self.rays_per_layer // self.sectors_per_layer

    @property
    def middle_layer(self) -> int:
        return self.layer_pitch_deg.index(0.0)

    @property
    def azimuth_step_rad(self) -> float:
        return 2.0 * math.pi / self.rays_per_layer

    def ray_azimuths_rad(self) -> np.ndarray:
        """Azimuth of each ray, shape (rays_per_layer,), radians CCW from forward."""
        return np.arange(self.rays_per_layer, dtype=np.float64) * self.azimuth_step_rad

    def sector_azimuths_rad(self) -> np.ndarray:
        """Centre azimuth of each sector (its middle ray), shape (sectors_per_layer,)."""
        k = self.rays_per_sector
        centre_ray = np.arange(self.sectors_per_layer, dtype=np.float64) * k + (k - 1) / 2.0
        return centre_ray * self.azimuth_step_rad

    def layer_pitches_rad(self) -> np.ndarray:
        return np.deg2rad(np.asarray(self.layer_pitch_deg, dtype=np.float64))


@dataclass(frozen=True)
class ObservationSpec:
    """Observation layout: ``lidar`` (frames, 5, 72) in [0, 1] and ``state`` (15,).

    ``state`` = [goal_rel (3) / goal_scale_m, velocity (3) / v_max, previous action (3),
    aux (6)], all in the heading frame. The aux features are defined in
    :func:`companion.core.observation.aux_features`.
    """

    version: str = "obs-v1"
    frames: int = 2
    state_dim: int = 15
    goal_scale_m: float = 5.0
    velocity_scale_m_s: float = 0.6
    goal_cone_deg: float = 15.0
    side_min_deg: float = 30.0
    side_max_deg: float = 90.0
    blocked_distance_m: float = 1.0
    vertical_layers: tuple[int, ...] = (0, 4)


@dataclass(frozen=True)
class ActionParams:
    """Action → velocity mapping and goal guidance (docs/design.md §6.3, §6.4)."""

    v_max_m_s: float = 0.6
    vertical_scale: float = 0.3
    guidance_gain: float = 0.45
    guidance_eps_m: float = 1e-6


@dataclass(frozen=True)
class ShieldParams:
    """Velocity-projection shield (docs/design.md §7)."""

    base_distance_m: float = 0.16
    speed_gain_s: float = 0.12
    projection_gain: float = 1.8
    #: not the paper's: each sector's range is shortened by this horizon × the rate at which it
    #: closed since the previous decision, so an obstacle moving in, or a vehicle still carrying
    #: speed toward it, is met as where it will be (0: off, the paper's shield; docs/design.md §7)
    closing_horizon_s: float = 0.0
    #: a closing rate above this (m/s) is a sector's nearest return changing hands, not motion
    closing_limit_m_s: float = 2.0
    #: not the paper's: inside D, q_max = repulsion × α × (l − D) < 0, so the shield pushes the
    #: vehicle out instead of only stopping its approach (0: off, the paper's shield)
    repulsion: float = 0.0
    #: the time between decisions the closing rate is measured over
    decision_period_s: float = 1.0 / 30.0

    def __post_init__(self) -> None:
        for name in ("base_distance_m", "speed_gain_s", "projection_gain", "closing_horizon_s", "repulsion"):
            value = getattr(self, name)
            if not (math.isfinite(value) and value >= 0.0):
                raise ValueError(f"shield.{name}: must be finite and >= 0, got {value!r}")
        for name in ("closing_limit_m_s", "decision_period_s"):
            value = getattr(self, name)
            if not (math.isfinite(value) and value > 0.0):
                raise ValueError(f"shield.{name}: must be finite and > 0, got {value!r}")

    @property
    def paper(self) -> bool:
        """True when neither extension is on: the paper's shield, bit for bit."""
        return self.closing_horizon_s == 0.0 and self.repulsion == 0.0


@dataclass(frozen=True)
class RewardParams:
    """Reward coefficients (docs/design.md §8, the paper's §3.7)."""

    progress_gain: float = 120.0
    obstacle_gain: float = 0.8
    obstacle_distance_m: float = 0.7
    prediction_horizon_s: float = 0.45
    obstacle_eps: float = 0.05
    stability_gain: float = 0.12
    stability_vertical_weight: float = 1.2
    shield_gain: float = 0.35
    action_change_gain: float = 0.08
    action_reverse_gain: float = 0.06
    action_dead_zone: float = 0.05
    action_eps: float = 1e-8
    time_penalty: float = 0.1
    hover_penalty: float = 0.1
    near_goal_m: float = 0.45
    hover_speed_m_s: float = 0.12
    goal_reward: float = 200.0
    collision_reward: float = -150.0
    #: not the paper's: −altitude_gain·|Δz| / altitude_scale_m per decision, Δz the goal's height
    #: above the vehicle (0: off, the paper's reward; docs/training.md, "The vertical channel")
    altitude_gain: float = 0.0
    altitude_scale_m: float = 0.5
    #: not the paper's: vertical_progress_gain·(|Δz_{t−1}| − |Δz_t|) per decision, the progress term
    #: on the height error alone (0: off; docs/training.md, "Vertical progress")
    vertical_progress_gain: float = 0.0
    #: not the paper's, training-only: with UAVNav-v0 ``detour_progress`` the progress term differences
    #: the distance plus the detour around the static cylinders (:mod:`companion.core.geodesic`),
    #: whose way keeps this far from them: the shield's safety distance at v_max, so a gap the shield
    #: lets through only below full speed counts as closed (docs/training.md, "A detour the reward pays for")
    detour_clearance_m: float = ShieldParams.base_distance_m + ShieldParams.speed_gain_s * ActionParams.v_max_m_s
    #: a grid cell closer than that costs 1 + this per metre (finite: steep, but with an answer inside)
    detour_blocked_cost: float = 10.0
    detour_cell_m: float = 0.05
    decision_period_s: float = 1.0 / 30.0


LIDAR = LidarGeometry()
OBSERVATION = ObservationSpec()
ACTION = ActionParams()
SHIELD = ShieldParams()
REWARD = RewardParams()
