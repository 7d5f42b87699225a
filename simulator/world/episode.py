"""The scored episode inside a uav-sim run, kept to the in-process env's rules.

The vehicle spawns on the ground below the scenario start; the obstacles stand still
until it is first in OFFBOARD and airborne, at a decision boundary. From then on every
30 Hz decision is one env step: the obstacles move, leaving the 1.5–2.5 m band is a
collision, the goal radius is 0.3 m, and 1000 decisions end it as a timeout. Free
flight (``--scenario empty``) has no episode.
"""

from __future__ import annotations

import json
import logging
import os
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Literal

import numpy as np

from simulator.world.scenarios import ArenaConfig, Episode

log = logging.getLogger(__name__)

Outcome = Literal["goal", "collision", "timeout"]


def episode_outcome(hit: str | None, goal_distance_m: float, goal_radius_m: float, decisions: int,
                    max_decisions: int) -> Outcome | None:
    """How an episode ends after a decision — the one scoring rule of ``UAVNav-v0`` and of a
    ``uav-sim`` episode: a collision (``hit``, its kind) first, then the goal (closer than its
    radius), then the time limit; None while it goes on."""
    if hit is not None:
        return "collision"
    if goal_distance_m < goal_radius_m:
        return "goal"
    if decisions >= max_decisions:
        return "timeout"
    return None


@dataclass
class EpisodeTracker:
    """Counts decisions, path and outcome; ``episode`` None means free flight."""

    episode: Episode | None
    arena: ArenaConfig
    max_decisions: int = 1000
    decision_hz: int = 30
    state: str = "waiting"  # waiting → running → ended
    decisions: int = 0
    path_length_m: float = 0.0
    outcome: str | None = None
    collision_kind: str | None = None
    started_sim_s: float | None = None
    ended_sim_s: float | None = None
    _last_pos: np.ndarray | None = None
    extra: dict[str, Any] = field(default_factory=dict)

    @property
    def running(self) -> bool:
        return self.state == "running"

    @property
    def altitude_band(self) -> tuple[float, float] | None:
        a = self.arena
        return (a.altitude_band_min_m, a.altitude_band_max_m) if self.running else None

    def begin(self, position_enu_m: np.ndarray, sim_s: float) -> None:
        if self.episode is None or self.state != "waiting":
            return
        self.state = "running"
        self.started_sim_s = sim_s
        self._last_pos = np.array(position_enu_m, dtype=np.float64)
        log.info("event=episode_start t=%.3f position_enu=%s", sim_s, np.round(position_enu_m, 3).tolist())

    def goal_distance_m(self, position_enu_m: np.ndarray) -> float | None:
        if self.episode is None:
            return None
        return float(np.linalg.norm(self.episode.goal_enu_m - np.asarray(position_enu_m)))

    def after_decision(self, position_enu_m: np.ndarray, hit: str | None, sim_s: float) -> str | None:
        """Account one decision (env step order: collision, goal, timeout). Returns the outcome."""
        if not self.running:
            return None
        pos = np.asarray(position_enu_m, dtype=np.float64)
        self.decisions += 1
        self.path_length_m += float(np.linalg.norm(pos - self._last_pos))
        self._last_pos = pos
        outcome = episode_outcome(hit, self.goal_distance_m(pos), self.arena.goal_radius_m, self.decisions,
                                  self.max_decisions)
        if outcome is not None:
            self.collision_kind = hit
            self.outcome = outcome
            self.state = "ended"
            self.ended_sim_s = sim_s
            log.info("event=episode_end outcome=%s kind=%s decisions=%d path_m=%.3f", outcome,
                     self.collision_kind, self.decisions, self.path_length_m)
        return outcome

    def announcement(self) -> str:
        """The STATUSTEXT line (≤ 50 characters)."""
        kind = f" ({self.collision_kind})" if self.collision_kind else ""
        return f"Episode {self.outcome}{kind}: {self.path_length_m:.2f} m {self.decisions / self.decision_hz:.1f} s"[:50]

    def _identity(self) -> dict[str, Any]:
        """The summary's fields that say which episode this was."""
        ep = self.episode
        if ep is None:
            return {"scenario": "empty", "free_flight": True}
        return {"scenario": ep.scenario, "instance": ep.instance, "episode_seed": ep.seed,
                "start_enu_m": ep.start_enu_m.tolist(), "goal_enu_m": ep.goal_enu_m.tolist()}

    def summary(self, final_position_enu_m: np.ndarray | None = None) -> dict[str, Any]:
        out: dict[str, Any] = {
            "outcome": self.outcome if self.outcome is not None else "aborted",
            "collision_kind": self.collision_kind,
            "episode_started": self.state != "waiting",
            "decisions": self.decisions,
            "episode_time_s": self.decisions / self.decision_hz,
            "path_length_m": self.path_length_m,
            # the shield runs in the companion; the simulator cannot tell whether it acted
            "shield_free": None,
        }
        out.update(self._identity())
        if final_position_enu_m is not None:
            out["final_position_enu_m"] = np.asarray(final_position_enu_m).tolist()
            out["goal_distance_m"] = self.goal_distance_m(final_position_enu_m)
        out.update(self.extra)
        return out


def write_outcome(path: Path, summary: dict[str, Any]) -> None:
    """Write atomically (temp file + rename), so a reader never sees half a file."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_suffix(path.suffix + ".tmp")
    try:
        tmp.write_text(json.dumps(summary, indent=2, sort_keys=True) + "\n")
        os.replace(tmp, path)
    except OSError:
        tmp.unlink(missing_ok=True)  # nothing half-written left beside the target
        raise
