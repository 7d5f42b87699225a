"""The large world: 60 m × 60 m without a fence, and the 3-leg missions flown in it.

The paper's arena is 8 m × 8 m inside a fence, every goal 7.0–9.2 m from its start. A mission
flown by a PX4 user has legs of tens of metres in a world with no fence. A *large* scenario
keeps everything else of its arena configuration — the cylinders' radii, the moving ones'
speeds, the LiDAR, the physics, the 1.5–2.5 m altitude band — and scales the obstacle counts
with the area, so the density (obstacles per m²) is the configuration's: ``large-a`` has
configuration a's 6 static + 18 moving cylinders per 64 m² (338 + 1012 in 3600 m²),
``large-d`` configuration d's 8 + 25 at 0.35 m/s (450 + 1406).

Instead of a fence there is a geofence around *home*, the world's centre where the vehicle
starts (PX4's GF_MAX_HOR_DIST: a horizontal distance from home); leaving it ends the mission.
Moving cylinders reflect at the edge of the 60 m square, as the arena's do at its core region.

Seeds work as in :mod:`simulator.world.scenarios`: an *instance* fixes the static layout, the
*mission seed* draws the legs and the moving obstacles, both derived from (split, name,
instance[, seed]) so the splits never share a stream. A mission is ``legs`` legs of
``leg_min_m``–``leg_max_m`` each, from home through waypoints that lie inside the square and
the geofence and at least ``endpoint_clearance_m`` (the arena's 0.8 m) clear of every static
cylinder; the moving cylinders start clear of home and of every waypoint alike.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from functools import lru_cache

import numpy as np
from pydantic import BaseModel, ConfigDict, Field, model_validator

from simulator.world.errors import SamplingError, ScenarioError
from simulator.world.obstacles import ObstacleField
from simulator.world.scenarios import (
    PRESETS,
    ArenaConfig,
    Episode,
    ScenarioConfig,
    Split,
    StaticLayout,
    episode_rng,
    instance_rng,
)

__all__ = ["LARGE_PRESETS", "LargeWorldConfig", "Mission", "leg_time_budget_s", "resolve_large",
           "sample_large_layout", "sample_mission"]

#: the arena's time limit (1000 decisions at 30 Hz) over its nearest start-goal distance: the time a
#: leg is given per metre (docs/design.md, "Long mission legs")
ARENA_TIMEOUT_S = 1000 / 30
ARENA_MIN_GOAL_M = 7.0
_MAX_TRIES = 5000


def leg_time_budget_s(length_m: float) -> float:
    """A leg's time limit: the arena's 33.3 s per 7.0 m (4.76 s per metre, 2.9 × the time at the
    0.6 m/s top speed), so a 15 m leg has 71 s and a 30 m leg 143 s."""
    return ARENA_TIMEOUT_S * float(length_m) / ARENA_MIN_GOAL_M


class LargeWorldConfig(BaseModel):
    """One large scenario: an arena configuration's obstacle density over ``2 half_m`` square."""

    model_config = ConfigDict(frozen=True, extra="forbid")

    name: str = Field(min_length=1)
    density_of: str = Field(description="the arena configuration whose obstacles per m² it has")
    half_m: float = Field(30.0, gt=5.0)
    geofence_m: float = Field(45.0, gt=0, description="horizontal distance from home (PX4's GF_MAX_HOR_DIST)")
    legs: int = Field(3, ge=1, le=20)
    leg_min_m: float = Field(15.0, gt=0)
    leg_max_m: float = Field(30.0, gt=0)
    edge_margin_m: float = Field(1.0, ge=0, description="waypoints keep this far inside the square")

    @model_validator(mode="after")
    def _check(self) -> LargeWorldConfig:
        if self.density_of not in PRESETS:
            raise ValueError(f"density_of: unknown scenario {self.density_of!r}")
        if self.leg_min_m > self.leg_max_m:
            raise ValueError("leg_min_m exceeds leg_max_m")
        if self.geofence_m < math.sqrt(2.0) * (self.half_m - self.edge_margin_m):
            raise ValueError("geofence_m must enclose every waypoint the square allows")
        return self

    @property
    def base(self) -> ScenarioConfig:
        return PRESETS[self.density_of]

    def _scale(self) -> float:
        core = 2.0 * self.base.arena.core_half_m
        return (2.0 * self.half_m) ** 2 / core ** 2

    @property
    def n_static(self) -> int:
        return round(self.base.n_static * self._scale())

    @property
    def n_dynamic(self) -> int:
        return round(self.base.n_dynamic * self._scale())

    @property
    def arena(self) -> ArenaConfig:
        """The base arena with the square as its core region and no fence: the fence is put
        10 km away, where neither the LiDAR (5 m) nor any flight reaches it."""
        return self.base.arena.model_copy(update={"core_half_m": self.half_m, "fence_half_m": 1.0e4})

    def scenario(self) -> ScenarioConfig:
        """The arena-shaped config the env builds its world and LiDAR from (no obstacles of its own)."""
        b = self.base
        return ScenarioConfig(name=self.name, n_static=0, n_dynamic=0, dynamic_speed_max_m_s=b.dynamic_speed_max_m_s,
                              radius_min_m=b.radius_min_m, radius_max_m=b.radius_max_m, arena=self.arena)


LARGE_PRESETS: dict[str, LargeWorldConfig] = {
    c.name: c for c in (LargeWorldConfig(name="large-a", density_of="a"),
                        LargeWorldConfig(name="large-d", density_of="d"))
}


def resolve_large(scenario: str | LargeWorldConfig) -> LargeWorldConfig:
    if isinstance(scenario, LargeWorldConfig):
        return scenario
    if scenario in LARGE_PRESETS:
        return LARGE_PRESETS[scenario]
    raise ScenarioError(f"scenario: unknown large scenario {scenario!r}; known: {', '.join(LARGE_PRESETS)}")


@dataclass(frozen=True)
class Mission:
    """One mission: home, the start pose above it, the items (ENU, m) and the obstacle field."""

    scenario: str
    instance: int
    seed: int
    home_enu_m: np.ndarray  # (3,) on the ground
    start_enu_m: np.ndarray  # (3,) above home
    start_yaw_enu_rad: float  # facing the first item
    items_enu_m: np.ndarray  # (legs, 3)
    obstacles: ObstacleField
    geofence_m: float

    @property
    def leg_starts_enu_m(self) -> np.ndarray:
        return np.vstack([self.start_enu_m[None, :], self.items_enu_m[:-1]])

    @property
    def leg_lengths_m(self) -> np.ndarray:
        return np.linalg.norm(self.items_enu_m - self.leg_starts_enu_m, axis=1)

    @property
    def straight_line_m(self) -> float:
        return float(self.leg_lengths_m.sum())

    def leg_episode(self, leg: int, start_enu_m: np.ndarray, yaw_enu_rad: float) -> Episode:
        """Leg ``leg`` as an :class:`Episode` (what a planner is given: from where the vehicle is)."""
        return Episode(self.scenario, self.instance, self.seed * 100 + leg, np.asarray(start_enu_m, float),
                       self.items_enu_m[leg].copy(), float(yaw_enu_rad), self.obstacles)


def _place(rng: np.random.Generator, n: int, radius: tuple[float, float], half_m: float,
           taken_c: np.ndarray, taken_r: np.ndarray, keep_clear: np.ndarray, clearance_m: float,
           name: str) -> tuple[np.ndarray, np.ndarray]:
    """``n`` non-overlapping cylinders in the square, clear of ``keep_clear`` by ``clearance_m``."""
    cap = len(taken_r) + n
    cs = np.empty((cap, 2))
    rs = np.empty(cap)
    k = len(taken_r)
    cs[:k], rs[:k] = taken_c.reshape(-1, 2), taken_r
    for _ in range(n):
        for _try in range(_MAX_TRIES):
            r = float(rng.uniform(*radius))
            lim = half_m - r
            c = rng.uniform(-lim, lim, size=2)
            if len(keep_clear) and np.any(np.hypot(*(keep_clear - c).T) < r + clearance_m):
                continue
            if k and np.any(np.hypot(*(cs[:k] - c).T) < r + rs[:k]):
                continue
            break
        else:
            raise SamplingError(f"could not place {n} obstacles in scenario {name!r}")
        cs[k], rs[k] = c, r
        k += 1
    return cs[len(taken_r):k].copy(), rs[len(taken_r):k].copy()


@lru_cache(maxsize=32)
def sample_large_layout(cfg: LargeWorldConfig, instance: int, split: Split = "train") -> StaticLayout:
    """The static cylinders of one instance, clear of home; depends only on (split, name, instance)."""
    b = cfg.base
    rng = instance_rng(cfg.name, instance, split)
    c, r = _place(rng, cfg.n_static, (b.radius_min_m, b.radius_max_m), cfg.half_m, np.zeros((0, 2)),
                  np.zeros(0), np.zeros((1, 2)), b.arena.endpoint_clearance_m, cfg.name)
    c.setflags(write=False)
    r.setflags(write=False)
    return StaticLayout(c, r)


def sample_mission(cfg: LargeWorldConfig, instance: int, seed: int, split: Split = "train") -> Mission:
    """The legs and the moving cylinders of mission ``seed`` on instance ``instance``."""
    b, arena = cfg.base, cfg.base.arena
    layout = sample_large_layout(cfg, instance, split)
    rng = episode_rng(cfg.name, instance, seed, split)
    lim = cfg.half_m - cfg.edge_margin_m
    clear_m = arena.endpoint_clearance_m

    def ok(q: np.ndarray) -> bool:
        if abs(q[0]) > lim or abs(q[1]) > lim or math.hypot(*q) > cfg.geofence_m:
            return False
        d = np.hypot(*(layout.centres_m - q).T)
        return bool(np.all(d >= layout.radii_m + clear_m))

    prev = np.zeros(2)
    items = []
    for leg in range(cfg.legs):
        for _try in range(_MAX_TRIES):
            heading = rng.uniform(-math.pi, math.pi)
            length = rng.uniform(cfg.leg_min_m, cfg.leg_max_m)
            q = prev + length * np.array([math.cos(heading), math.sin(heading)])
            if ok(q):
                break
        else:
            raise SamplingError(f"no clear waypoint for leg {leg} of mission {seed} in scenario {cfg.name!r}")
        items.append(q)
        prev = q
    z0 = float(rng.uniform(arena.start_altitude_min_m, arena.start_altitude_max_m))
    start = np.array([0.0, 0.0, z0])
    items_enu = np.array([[q[0], q[1], arena.goal_altitude_m] for q in items])
    keep = np.vstack([np.zeros((1, 2)), np.array(items)])
    dyn_c, dyn_r = _place(rng, cfg.n_dynamic, (b.radius_min_m, b.radius_max_m), cfg.half_m, layout.centres_m,
                          layout.radii_m, keep, clear_m, cfg.name)
    half = b.dynamic_speed_max_m_s / math.sqrt(2.0)
    dyn_v = rng.uniform(-half, half, size=(cfg.n_dynamic, 2))
    n_s = len(layout.radii_m)
    field = ObstacleField(
        centres_m=np.concatenate([layout.centres_m, dyn_c]),
        velocities_m_s=np.concatenate([np.zeros((n_s, 2)), dyn_v]),
        radii_m=np.concatenate([layout.radii_m, dyn_r]),
        dynamic=np.concatenate([np.zeros(n_s, dtype=bool), np.ones(cfg.n_dynamic, dtype=bool)]),
        height_m=arena.obstacle_height_m,
        bound_m=cfg.half_m,
    )
    yaw = math.atan2(items[0][1], items[0][0])
    return Mission(cfg.name, instance, seed, np.zeros(3), start, yaw, items_enu, field, cfg.geofence_m)
