"""The scored mission: one rule for ``MissionEnv``'s steps and for a ``uav-sim`` run of a large world.

A mission (:class:`simulator.world.large_world.Mission`) is flown leg by leg. After every decision
the leg's item is tested at its acceptance radius (:func:`companion.core.leg_goal.item_reached`,
NAV_ACC_RAD) and, once reached, the next leg begins there and then; then :func:`mission_outcome`
says whether the mission ends: a collision (obstacle, ground, leaving the altitude band) first,
then the last item reached (``goal``), then leaving the geofence around home (``geofence``, PX4's
GF_MAX_HOR_DIST), then the leg running past its time limit (``timeout``,
:func:`simulator.world.large_world.leg_time_budget_s`).

:class:`MissionTracker` is :class:`simulator.world.episode.EpisodeTracker` for a mission inside
``uav-sim``: it starts when the vehicle is first in OFFBOARD and airborne, as an arena episode
does, and its summary (the outcome JSON) has one row per leg begun, as ``MissionEnv``'s final
``info``.
"""

from __future__ import annotations

import logging
import math
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from companion.core.leg_goal import NAV_ACC_RAD_M, item_reached
from simulator.world.episode import EpisodeTracker
from simulator.world.large_world import Mission, leg_time_budget_s

log = logging.getLogger(__name__)

__all__ = ["MissionTracker", "mission_outcome"]


def mission_outcome(hit: str | None, done: bool, home_distance_m: float, geofence_m: float,
                    leg_elapsed_s: float, leg_budget_s: float) -> str | None:
    """How a mission ends after a decision, or None while it goes on: a collision (``hit``, its
    kind) first, then ``goal`` (``done``: the last item reached), then ``geofence`` (horizontally
    farther than ``geofence_m`` from home), then ``timeout`` (the leg past its time limit)."""
    if hit is not None:
        return "collision"
    if done:
        return "goal"
    if home_distance_m > geofence_m:
        return "geofence"
    if leg_elapsed_s > leg_budget_s:
        return "timeout"
    return None


@dataclass
class MissionTracker(EpisodeTracker):
    """A mission's decisions, path, legs and outcome inside a ``uav-sim`` run (``episode``: the
    :class:`~simulator.world.large_world.Mission`). Legs are scored as ``MissionEnv`` scores them:
    leg 0 from the mission's start above home, each later leg from the item before it."""

    acceptance_m: float = NAV_ACC_RAD_M
    #: the fence around home (m; math.inf: none); None: the mission's own (uav-sim passes GF_MAX_HOR_DIST)
    geofence_m: float | None = None
    leg: int = 0
    legs: list[dict[str, Any]] = field(default_factory=list)
    _leg_t0: float = 0.0
    _leg_path0: float = 0.0

    @property
    def mission(self) -> Mission:
        return self.episode

    def begin(self, position_enu_m: np.ndarray, sim_s: float) -> None:
        super().begin(position_enu_m, sim_s)
        if self.running:
            self._leg_t0, self._leg_path0 = sim_s, 0.0

    def _fence_m(self) -> float:
        return self.mission.geofence_m if self.geofence_m is None else self.geofence_m

    def goal_distance_m(self, position_enu_m: np.ndarray) -> float | None:
        """Distance to the item being flown to (the last one once the mission is done)."""
        items = self.mission.items_enu_m
        return float(np.linalg.norm(items[min(self.leg, len(items) - 1)] - np.asarray(position_enu_m)))

    def _end_leg(self, outcome: str, sim_s: float) -> None:
        self.legs.append({"leg": self.leg, "outcome": outcome,
                          "length_m": float(self.mission.leg_lengths_m[self.leg]),
                          "path_length_m": self.path_length_m - self._leg_path0, "time_s": sim_s - self._leg_t0})

    def after_decision(self, position_enu_m: np.ndarray, hit: str | None, sim_s: float) -> str | None:
        """Account one decision: the path, an item reached (the next leg begins), the outcome."""
        if not self.running:
            return None
        m = self.mission
        pos = np.asarray(position_enu_m, dtype=np.float64)
        self.decisions += 1
        self.path_length_m += float(np.linalg.norm(pos - self._last_pos))
        self._last_pos = pos
        n = len(m.items_enu_m)
        if self.leg < n and item_reached(pos, m.items_enu_m[self.leg], self.acceptance_m):
            log.info("event=mission_leg_reached leg=%d t=%.3f path_m=%.3f", self.leg, sim_s,
                     self.path_length_m - self._leg_path0)
            self._end_leg("goal", sim_s)
            self.leg += 1
            self._leg_t0, self._leg_path0 = sim_s, self.path_length_m
        done = self.leg >= n
        budget = leg_time_budget_s(float(m.leg_lengths_m[min(self.leg, n - 1)]))
        outcome = mission_outcome(hit, done, math.hypot(*(pos[:2] - m.home_enu_m[:2])), self._fence_m(),
                                  sim_s - self._leg_t0, budget)
        if outcome is not None:
            if outcome != "goal":
                self._end_leg(outcome, sim_s)
            self.collision_kind = hit if outcome == "collision" else None
            self.outcome = outcome
            self.state = "ended"
            self.ended_sim_s = sim_s
            log.info("event=episode_end outcome=%s kind=%s legs=%d/%d decisions=%d path_m=%.3f", outcome,
                     self.collision_kind, self.legs_completed, n, self.decisions, self.path_length_m)
        return outcome

    @property
    def legs_completed(self) -> int:
        return sum(r["outcome"] == "goal" for r in self.legs)

    def announcement(self) -> str:
        """The STATUSTEXT line (≤ 50 characters): ``Episode <outcome>[ (kind)]: k/n legs ...``."""
        kind = f" ({self.collision_kind})" if self.collision_kind else ""
        return (f"Episode {self.outcome}{kind}: {self.legs_completed}/{len(self.mission.items_enu_m)} legs "
                f"{self.path_length_m:.1f} m {self.decisions / self.decision_hz:.0f} s")[:50]

    def _identity(self) -> dict[str, Any]:
        """The mission's fields of the summary: which mission, its items and how each leg ended."""
        m, fence = self.mission, self._fence_m()
        return {"scenario": m.scenario, "instance": m.instance, "episode_seed": m.seed, "mission_seed": m.seed,
                "start_enu_m": m.start_enu_m.tolist(), "items_enu_m": m.items_enu_m.tolist(),
                "geofence_m": fence if math.isfinite(fence) else None, "legs": [dict(r) for r in self.legs],
                "legs_completed": self.legs_completed, "legs_total": len(m.items_enu_m), "leg": self.leg,
                "straight_line_m": m.straight_line_m}
