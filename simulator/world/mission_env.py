"""``MissionEnv``: ``UAVNav-v0`` flying a whole mission in a large world.

The world, the LiDAR, the physics, the decision core and the altitude band are the env's; what
changes is the goal. A mission (:func:`simulator.world.large_world.sample_mission`) is flown leg
by leg: each decision the policy is given the leg's intermediate goal
(:class:`companion.core.leg_goal.LegGoal`, the rule the companion's ``--goal mission`` uses; with
``leg_goal=False`` the item itself, for planners that make their own sub-goals), an item counts
as reached at its acceptance radius (:func:`companion.core.leg_goal.item_reached`, uav-sim's
NAV_ACC_RAD), and the next leg starts at once, from that item to the next.

A mission ends on its last item (``goal``), on a collision (obstacle, ground, leaving the
altitude band), on leaving the geofence around home (``geofence``), or when a leg runs past its
time limit (``timeout``, :func:`simulator.world.large_world.leg_time_budget_s`): the rule of
:func:`simulator.world.mission_episode.mission_outcome`, which uav-sim's missions are scored by too.
The final ``info`` has ``outcome``, ``legs`` (one row per leg begun: outcome, length, path, time),
``legs_completed``, ``path_length_m`` and ``straight_line_m`` (the legs' lengths summed). Every
step's ``info`` has ``leg``, the index of the leg being flown (a planner re-plans when it
changes). The reward is the base env's, toward the goal the policy is given.
"""

from __future__ import annotations

import math
from collections import deque
from typing import Any

import gymnasium as gym
import numpy as np

from companion.core import frames
from companion.core.errors import ConfigError
from companion.core.leg_goal import LEG_GOAL, NAV_ACC_RAD_M, LegGoal, LegGoalParams, item_reached, yaw_toward
from simulator.world.env import UAVNavEnv
from simulator.world.large_world import (
    LargeWorldConfig,
    Mission,
    leg_time_budget_s,
    resolve_large,
    sample_mission,
)
from simulator.world.mission_episode import mission_outcome
from simulator.world.perturb import LidarPerturbation

YAW_MODES = ("goal", "leg", "hold")


class MissionEnv(UAVNavEnv):
    """Fly a large world's missions (see the module docstring); ``reset(options={"instance": i,
    "mission_seed": k})`` replays one mission exactly."""

    def __init__(self, render_mode: str | None = None, *, scenario: str | LargeWorldConfig = "large-a",
                 instance: int = 0, leg_goal: bool = True, leg_goal_params: LegGoalParams = LEG_GOAL,
                 acceptance_radius_m: float = NAV_ACC_RAD_M, yaw_mode: str = "goal", **kwargs: Any) -> None:
        self.large = resolve_large(scenario)
        if not (isinstance(instance, int) and instance >= 0):
            raise ConfigError(f"env.instance: a mission needs a layout instance >= 0, got {instance!r}")
        if not (math.isfinite(acceptance_radius_m) and acceptance_radius_m > 0):
            raise ConfigError(f"env.acceptance_radius_m: must be positive, got {acceptance_radius_m!r}")
        for k in ("lidar_invalid", "response_spread", "max_steps"):
            if kwargs.get(k):
                raise ConfigError(f"env.{k}: not supported in a mission")
        super().__init__(render_mode, scenario=self.large.scenario(), instance=instance,
                         max_steps=10**9, **kwargs)
        self.use_leg_goal = leg_goal
        self.leg_goal_params = leg_goal_params
        self.acceptance_radius_m = float(acceptance_radius_m)
        if yaw_mode not in YAW_MODES:
            raise ConfigError(f"env.yaw_mode: one of {', '.join(YAW_MODES)}, got {yaw_mode!r}")
        self.yaw_mode = yaw_mode
        self.mission: Mission | None = None
        self.leg = 0
        self.legs: list[dict[str, Any]] = []
        self._leg_goal: LegGoal | None = None

    # -- the mission ------------------------------------------------------------------
    def reset(self, *, seed: int | None = None, options: dict[str, Any] | None = None):
        gym.Env.reset(self, seed=seed)
        options = options or {}
        instance = int(options.get("instance", self._instance))
        mseed = int(options["mission_seed"]) if "mission_seed" in options else int(self.np_random.integers(2**31 - 1))
        m = self.mission = sample_mission(self.large, instance, mseed, self.config.split)
        self.world.set_obstacles(m.obstacles)
        self.world.reset_vehicle(m.start_enu_m, m.start_yaw_enu_rad)
        arena = self.large.arena
        self._band = (arena.altitude_band_min_m, arena.altitude_band_max_m)
        self._goal_radius = -1.0  # the base env never ends on its goal: the legs do
        self._reset_counters()
        self.core.reset()
        self._prev_action = np.zeros(3)
        self._noise_rng = LidarPerturbation.rng(mseed, instance)
        self._pending = deque([np.zeros(3)] * self._delay_ticks)
        self.legs = []
        self._position = m.start_enu_m.copy()
        self._leg_step_m = 0.0
        self._begin_leg(0, m.start_enu_m)
        obs = self._observe()
        return obs, {"scenario": m.scenario, "instance": instance, "mission_seed": mseed, "leg": 0}

    def _begin_leg(self, leg: int, start_enu_m: np.ndarray) -> None:
        m = self.mission
        self.leg = leg
        if leg >= len(m.items_enu_m):
            self._leg_goal = None
            return
        item = m.items_enu_m[leg]
        self._leg_goal = LegGoal(start_enu_m, item, self.leg_goal_params)
        yaw = self.world.yaw_ref_enu_rad
        if self.yaw_mode == "leg" and leg > 0:
            yaw = math.atan2(item[1] - start_enu_m[1], item[0] - start_enu_m[0])
            self.world.yaw_ref_enu_rad = yaw
        self._leg_t0 = self.world.time_s
        self._leg_path0 = self.path_length_m + self._leg_step_m
        self._leg_budget_s = leg_time_budget_s(self._leg_goal.length_m)
        self.episode = m.leg_episode(leg, self.world.snapshot().position_enu_m, yaw)

    def _end_leg(self, outcome: str, last_step_m: float = 0.0) -> None:
        """Record the leg; ``last_step_m``: the step that reached it, not yet in ``path_length_m``."""
        path = self.path_length_m + last_step_m
        self.legs.append({"leg": self.leg, "outcome": outcome, "length_m": self._leg_goal.length_m,
                          "path_length_m": path - self._leg_path0,
                          "time_s": self.world.time_s - self._leg_t0,
                          "stall_advances": self._leg_goal.stall_advances})

    def _observe(self, force: bool = False) -> dict[str, np.ndarray] | None:
        m = self.mission
        if m is not None and self._leg_goal is not None:
            pos = self.world.snapshot().position_enu_m
            item = m.items_enu_m[self.leg]
            if item_reached(pos, item, self.acceptance_radius_m):
                # the base env adds this step to path_length_m after observing: count it to this leg
                self._leg_step_m = float(np.linalg.norm(pos - self._position))
                self._end_leg("goal", self._leg_step_m)
                self._begin_leg(self.leg + 1, item)
                self._leg_step_m = 0.0
            if self._leg_goal is not None:
                goal = self._leg_goal.update(pos, self.world.time_s) if self.use_leg_goal else self._leg_goal.end_m
                self._goal_ned = frames.enu_to_ned(goal)
                if self.yaw_mode == "goal":
                    self.world.yaw_ref_enu_rad = yaw_toward(pos, goal, self.world.yaw_ref_enu_rad)
        return super()._observe(force)

    @property
    def goal_enu_m(self) -> np.ndarray:
        """The goal the policy was last given, ENU metres."""
        return frames.ned_to_enu(self._goal_ned)

    def step(self, action: np.ndarray):
        obs, reward, terminated, _truncated, info = super().step(action)
        m = self.mission
        # the base env ends only on a collision here
        outcome = mission_outcome("collision" if terminated else None, self._leg_goal is None,
                                  math.hypot(*(self._position[:2] - m.home_enu_m[:2])), m.geofence_m,
                                  self.world.time_s - self._leg_t0, self._leg_budget_s)
        if outcome == "geofence":
            info["collision_kind"] = None
        info["leg"] = self.leg
        if outcome is None:
            return obs, reward, False, False, info
        if outcome != "goal":
            self._end_leg(outcome)
        self.outcome = outcome
        info.update(
            outcome=outcome,
            is_success=outcome == "goal",
            legs=list(self.legs),
            legs_completed=sum(r["outcome"] == "goal" for r in self.legs),
            path_length_m=self.path_length_m,
            straight_line_m=m.straight_line_m,
            steps=self.steps,
            shield_activations=self.shield_activations,
            shield_correction_total=self.shield_correction_total,
        )
        info.setdefault("collision_kind", None)
        return obs, reward, outcome != "timeout", outcome == "timeout", info
