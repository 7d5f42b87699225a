"""The goal the policy sees on a long mission leg (pure; the env's missions and the companion's
``--goal mission`` share it).

The policy is trained in an 8 m arena: every episode starts 7.0–9.2 m from its goal, so it has
never seen a goal farther than that. A mission leg is tens of metres. Along a leg from ``start``
to ``end`` the policy is given an intermediate goal instead:

* the **carrot**: the point of the leg ``lookahead_m`` beyond the vehicle's projection on it.
  It only ever moves forward along the leg (a detour that takes the vehicle sideways or back
  does not pull it back), and it stops at ``end``;
* **stall advance**: when the vehicle has not closed on the carrot by ``stall_progress_m``
  within ``stall_s`` (an obstacle on the leg sits between them), the carrot moves on by
  ``stall_advance_m``, so the policy is given a point past the obstruction to go round it to;
* the goal handed to the policy is the carrot, or, when the carrot is more than
  ``max_goal_distance_m`` from the vehicle (after a long detour), the point that far from the
  vehicle toward it: never farther than the training distribution's goals.

Once the carrot reaches ``end`` the goal is the mission item itself, accepted by the caller at
the item's acceptance radius (PX4's NAV_ACC_RAD, or the item's own), as PX4 accepts it.

Positions are 3-vectors in any one Cartesian frame (the env uses ENU, the companion NED);
times in seconds of any clock that does not jump back.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

__all__ = ["LEG_GOAL", "MIN_VERTICAL_ACCEPT_M", "NAV_ACC_RAD_M", "LegGoal", "LegGoalParams", "item_reached", "yaw_toward"]

#: uav-sim's NAV_ACC_RAD: PX4's mission acceptance radius (10 m in PX4) scaled to the arena (docs/px4.md)
NAV_ACC_RAD_M = 0.3
#: uav-sim's floor under the vertical acceptance, which otherwise equals the horizontal one
MIN_VERTICAL_ACCEPT_M = 0.15


@dataclass(frozen=True)
class LegGoalParams:
    """The rule's parameters (docs/design.md, "Long mission legs")."""

    lookahead_m: float = 6.0
    """carrot distance ahead of the vehicle's projection on the leg"""
    max_goal_distance_m: float = 7.0
    """the farthest goal the policy is given: the nearest any training episode starts from its goal"""
    stall_s: float = 4.0
    """how long the vehicle may fail to close on the carrot before the carrot moves on"""
    stall_progress_m: float = 0.3
    """closing on the carrot by less than this within ``stall_s`` counts as a stall"""
    stall_advance_m: float = 2.0
    """how far the carrot moves on after a stall"""

    def __post_init__(self) -> None:
        for name in ("lookahead_m", "max_goal_distance_m", "stall_s", "stall_progress_m", "stall_advance_m"):
            v = getattr(self, name)
            if not (isinstance(v, (int, float)) and math.isfinite(v) and v > 0):
                raise ValueError(f"leg goal {name} must be a positive finite number, got {v!r}")


LEG_GOAL = LegGoalParams()


def _vec(name: str, v: np.ndarray | tuple[float, float, float] | list[float]) -> np.ndarray:
    a = np.asarray(v, dtype=np.float64).reshape(-1)
    if a.shape != (3,) or not np.all(np.isfinite(a)):
        raise ValueError(f"leg goal: {name} must be 3 finite numbers, got {v!r}")
    return a


def item_reached(position_m: np.ndarray, item_m: np.ndarray, radius_m: float = NAV_ACC_RAD_M) -> bool:
    """PX4's test, as uav-sim's AUTO.MISSION makes it: horizontally within ``radius_m``, vertically
    within ``max(radius_m, MIN_VERTICAL_ACCEPT_M)`` (either frame: z up or down)."""
    p, q = _vec("position", position_m), _vec("item", item_m)
    return bool(math.hypot(p[0] - q[0], p[1] - q[1]) < radius_m
                and abs(p[2] - q[2]) < max(radius_m, MIN_VERTICAL_ACCEPT_M))


#: nearer than this to its goal the vehicle keeps its yaw (the bearing is ill-defined there)
YAW_HOLD_WITHIN_M = 1.0


def yaw_toward(position_m: np.ndarray, goal_m: np.ndarray, current_rad: float, z_up: bool = True) -> float:
    """The yaw that faces ``goal_m`` from ``position_m`` (PX4's MIS_YAWMODE 0, "towards waypoint"),
    or ``current_rad`` within YAW_HOLD_WITHIN_M of it. ENU yaw (from east, counter-clockwise) with
    ``z_up``, NED yaw (from north, clockwise) otherwise: ``atan2`` of the frame's own y over x."""
    dx, dy = float(goal_m[0] - position_m[0]), float(goal_m[1] - position_m[1])
    if math.hypot(dx, dy) < YAW_HOLD_WITHIN_M:
        return float(current_rad)
    return math.atan2(dy, dx)


class LegGoal:
    """The intermediate goal along one leg; call :meth:`update` once per decision."""

    def __init__(self, start_m: np.ndarray | tuple[float, float, float],
                 end_m: np.ndarray | tuple[float, float, float], params: LegGoalParams = LEG_GOAL) -> None:
        self.start_m = _vec("start", start_m)
        self.end_m = _vec("end", end_m)
        self.params = params
        d = self.end_m - self.start_m
        self.length_m = float(np.linalg.norm(d))
        self._dir = d / self.length_m if self.length_m > 0 else np.zeros(3)
        self._carrot_along_m = 0.0
        self._stall_since_s: float | None = None
        self._stall_best_m = math.inf
        self.stall_advances = 0

    @property
    def carrot_m(self) -> np.ndarray:
        """The carrot: the point of the leg the policy is steered to."""
        return self.start_m + self._dir * self._carrot_along_m

    @property
    def final(self) -> bool:
        """True once the carrot is the leg's end (the mission item itself)."""
        return self._carrot_along_m >= self.length_m

    def along_m(self, position_m: np.ndarray) -> float:
        """The vehicle's projection on the leg, metres from its start, within [0, length]."""
        t = float(np.dot(_vec("position", position_m) - self.start_m, self._dir))
        return min(max(t, 0.0), self.length_m)

    def update(self, position_m: np.ndarray | tuple[float, float, float], t_s: float) -> np.ndarray:
        """The goal for the policy at vehicle position ``position_m`` and time ``t_s``."""
        p = _vec("position", position_m)
        if not math.isfinite(t_s):
            raise ValueError(f"leg goal: time must be finite, got {t_s!r}")
        prm = self.params
        forward = min(self.along_m(p) + prm.lookahead_m, self.length_m)
        if forward > self._carrot_along_m:
            self._carrot_along_m = forward
            self._stall_since_s, self._stall_best_m = None, math.inf
        dist = float(np.linalg.norm(self.carrot_m - p))
        if not self.final:
            if self._stall_since_s is None or dist < self._stall_best_m - prm.stall_progress_m:
                self._stall_since_s, self._stall_best_m = t_s, dist
            elif t_s - self._stall_since_s >= prm.stall_s:
                self._carrot_along_m = min(self._carrot_along_m + prm.stall_advance_m, self.length_m)
                self.stall_advances += 1
                self._stall_since_s, self._stall_best_m = None, math.inf
                dist = float(np.linalg.norm(self.carrot_m - p))
        carrot = self.carrot_m
        if dist > prm.max_goal_distance_m:
            return p + (carrot - p) * (prm.max_goal_distance_m / dist)
        return carrot
