"""Scenarios as pydantic models, and deterministic sampling from instance and episode seeds.

A scenario *instance* is a seed that fixes the static layout; its *episodes* draw the
start, the goal and the dynamic obstacles from the episode seed. Seeds are derived
with ``numpy.random.SeedSequence`` from (split, scenario name, instance[, episode]), so
the train, validation and test splits never share a stream.
"""

from __future__ import annotations

import math
import zlib
from dataclasses import dataclass
from typing import Literal

import numpy as np
from pydantic import BaseModel, ConfigDict, Field, ValidationError, model_validator

from simulator.world.errors import SamplingError, ScenarioError
from simulator.world.obstacles import ObstacleField

Split = Literal["train", "validation", "test"]
_SPLIT_CODE = {"train": 11, "validation": 23, "test": 37}


class ArenaConfig(BaseModel):
    """Arena geometry (docs/design.md §3)."""

    model_config = ConfigDict(frozen=True, extra="forbid")

    core_half_m: float = Field(4.0, gt=0)
    fence_half_m: float = Field(5.0, gt=0)
    fence_height_m: float = Field(4.0, gt=0)
    obstacle_height_m: float = Field(4.0, gt=0)
    start_offset_m: float = Field(3.5, gt=0)
    start_lateral_half_m: float = Field(3.0, ge=0)
    start_altitude_min_m: float = Field(1.9, gt=0)
    start_altitude_max_m: float = Field(2.1, gt=0)
    goal_altitude_m: float = Field(2.0, gt=0)
    altitude_band_min_m: float = Field(1.5, ge=0)
    altitude_band_max_m: float = Field(2.5, gt=0)
    endpoint_clearance_m: float = Field(0.8, ge=0)
    goal_radius_m: float = Field(0.3, gt=0)

    @model_validator(mode="after")
    def _check(self) -> ArenaConfig:
        if self.fence_half_m <= self.core_half_m:
            raise ValueError("fence_half_m must exceed core_half_m")
        if self.start_altitude_min_m > self.start_altitude_max_m:
            raise ValueError("start_altitude_min_m exceeds start_altitude_max_m")
        if self.altitude_band_min_m >= self.altitude_band_max_m:
            raise ValueError("altitude_band_min_m must be below altitude_band_max_m")
        return self


class ScenarioConfig(BaseModel):
    """One obstacle configuration, e.g. the paper's (a): 6 static, 18 dynamic, 0.15 m/s."""

    model_config = ConfigDict(frozen=True, extra="forbid")

    name: str = Field(min_length=1)
    n_static: int = Field(ge=0, le=200)
    n_dynamic: int = Field(ge=0, le=200)
    dynamic_speed_max_m_s: float = Field(0.15, ge=0)
    radius_min_m: float = Field(0.2, gt=0)
    radius_max_m: float = Field(0.3, gt=0)
    fixed_instance: int | None = Field(
        None, description="always use this instance's layout, whatever the env's instance"
    )
    arena: ArenaConfig = ArenaConfig()

    @model_validator(mode="after")
    def _check(self) -> ScenarioConfig:
        if self.radius_min_m > self.radius_max_m:
            raise ValueError("radius_min_m exceeds radius_max_m")
        return self


class MixtureConfig(BaseModel):
    """A weighted mix of named scenarios; each episode draws one (curriculum stage 3)."""

    model_config = ConfigDict(frozen=True, extra="forbid")

    name: str
    components: tuple[str, ...] = Field(min_length=1)
    weights: tuple[float, ...] | None = None

    @model_validator(mode="after")
    def _check(self) -> MixtureConfig:
        for c in self.components:
            if c not in PRESETS:
                raise ValueError(f"unknown component scenario {c!r}")
        if self.weights is not None:
            if len(self.weights) != len(self.components):
                raise ValueError("weights and components differ in length")
            if any(w < 0 for w in self.weights) or sum(self.weights) <= 0:
                raise ValueError("weights must be non-negative with a positive sum")
        return self

    def probabilities(self) -> np.ndarray:
        w = np.ones(len(self.components)) if self.weights is None else np.asarray(self.weights)
        return w / w.sum()


def _preset(name: str, n_static: int, n_dynamic: int, speed: float = 0.15, **kw) -> ScenarioConfig:
    return ScenarioConfig(name=name, n_static=n_static, n_dynamic=n_dynamic,
                          dynamic_speed_max_m_s=speed, **kw)


PRESETS: dict[str, ScenarioConfig] = {
    s.name: s
    for s in [
        _preset("empty", 0, 0),
        _preset("a", 6, 18),
        _preset("b", 25, 8),
        _preset("c", 16, 17),
        _preset("d", 8, 25, 0.35),
        _preset("d-std", 8, 25, 0.15),
        # curriculum: stage 1 a fixed static layout; stage 2 randomised layouts growing
        _preset("curriculum-1", 10, 0, fixed_instance=0),
        _preset("curriculum-2a", 10, 4),
        _preset("curriculum-2b", 14, 10),
        _preset("curriculum-2c", 16, 17),
    ]
}

MIXTURES: dict[str, MixtureConfig] = {}


def _register_mixtures() -> None:
    for m in [
        MixtureConfig(name="curriculum-3", components=("a", "c", "d", "d-std", "b"),
                      weights=(0.25, 0.2, 0.25, 0.2, 0.1)),
        MixtureConfig(name="mix-ad", components=("a", "b", "c", "d")),
    ]:
        MIXTURES[m.name] = m


_register_mixtures()


def scenario_names() -> list[str]:
    return sorted([*PRESETS, *MIXTURES])


def resolve(scenario: str | ScenarioConfig | MixtureConfig) -> ScenarioConfig | MixtureConfig:
    """Look a scenario up by name, or pass a config through."""
    if isinstance(scenario, ScenarioConfig | MixtureConfig):
        return scenario
    if isinstance(scenario, str):
        if scenario in PRESETS:
            return PRESETS[scenario]
        if scenario in MIXTURES:
            return MIXTURES[scenario]
    raise ScenarioError(f"scenario: unknown scenario {scenario!r}; known: {', '.join(scenario_names())}")


def scenario_from_dict(data: dict) -> ScenarioConfig:
    """Build a custom scenario, turning pydantic's error into a ScenarioError naming the field."""
    try:
        return ScenarioConfig.model_validate(data)
    except ValidationError as exc:
        raise ScenarioError.from_validation(exc, "scenario") from exc


def _name_code(name: str) -> int:
    return zlib.crc32(name.encode())


def instance_rng(name: str, instance: int, split: Split) -> np.random.Generator:
    return np.random.default_rng(np.random.SeedSequence([_SPLIT_CODE[split], _name_code(name), instance]))


def episode_rng(name: str, instance: int, episode_seed: int, split: Split) -> np.random.Generator:
    return np.random.default_rng(
        np.random.SeedSequence([_SPLIT_CODE[split], _name_code(name), instance, 1_000_003, episode_seed])
    )


@dataclass(frozen=True)
class StaticLayout:
    centres_m: np.ndarray  # (N, 2) ENU
    radii_m: np.ndarray  # (N,)


@dataclass(frozen=True)
class Episode:
    """Everything one episode needs: ENU start/goal, start yaw and the obstacle field."""

    scenario: str
    instance: int
    seed: int
    start_enu_m: np.ndarray
    goal_enu_m: np.ndarray
    start_yaw_enu_rad: float
    obstacles: ObstacleField


_MAX_TRIES = 5000


def _place(rng: np.random.Generator, n: int, cfg: ScenarioConfig, taken_c: list, taken_r: list,
           keep_clear: list[np.ndarray]) -> tuple[np.ndarray, np.ndarray]:
    arena = cfg.arena
    centres, radii = [], []
    for _ in range(n):
        for _try in range(_MAX_TRIES):
            r = float(rng.uniform(cfg.radius_min_m, cfg.radius_max_m))
            lim = arena.core_half_m - r
            c = rng.uniform(-lim, lim, size=2)
            if any(np.hypot(*(c - p)) < r + arena.endpoint_clearance_m for p in keep_clear):
                continue
            if any(np.hypot(*(c - oc)) < r + orr for oc, orr in zip(taken_c, taken_r, strict=True)):
                continue
            break
        else:
            raise SamplingError(f"could not place {n} obstacles in scenario {cfg.name!r}")
        taken_c.append(c)
        taken_r.append(r)
        centres.append(c)
        radii.append(r)
    return np.array(centres).reshape(-1, 2), np.array(radii)


def sample_layout(cfg: ScenarioConfig, instance: int, split: Split = "train") -> StaticLayout:
    """The static obstacles of one instance; depends only on (split, name, instance)."""
    inst = cfg.fixed_instance if cfg.fixed_instance is not None else instance
    rng = instance_rng(cfg.name, inst, split)
    c, r = _place(rng, cfg.n_static, cfg, [], [], [])
    return StaticLayout(c, r)


def sample_episode(cfg: ScenarioConfig, layout: StaticLayout, instance: int, episode_seed: int,
                   split: Split = "train") -> Episode:
    """Start, goal and dynamic obstacles of one episode of an instance."""
    arena = cfg.arena
    rng = episode_rng(cfg.name, instance, episode_seed, split)
    k0 = int(rng.integers(4))

    def clear(p: np.ndarray) -> bool:
        d = np.hypot(*(layout.centres_m - p).T) if len(layout.radii_m) else np.array([])
        return bool(np.all(d >= layout.radii_m + arena.endpoint_clearance_m))

    # The drawn side pair first; if the static layout blocks it, the other three in turn
    # (episodes that found a pair on the first side are unchanged by the fallback).
    found = None
    for k in (k0, (k0 + 1) % 4, (k0 + 2) % 4, (k0 + 3) % 4):
        angle = k * math.pi / 2.0
        rot = np.array([[math.cos(angle), -math.sin(angle)], [math.sin(angle), math.cos(angle)]])
        for _try in range(_MAX_TRIES):
            ys, yg = rng.uniform(-arena.start_lateral_half_m, arena.start_lateral_half_m, size=2)
            start_xy = rot @ np.array([-arena.start_offset_m, ys])
            goal_xy = rot @ np.array([arena.start_offset_m, yg])
            if clear(start_xy) and clear(goal_xy):
                found = (angle, start_xy, goal_xy)
                break
        if found is not None:
            break
    if found is None:
        raise SamplingError(f"no clear start/goal pair in scenario {cfg.name!r} instance {instance}")
    angle, start_xy, goal_xy = found
    z0 = float(rng.uniform(arena.start_altitude_min_m, arena.start_altitude_max_m))
    start = np.array([start_xy[0], start_xy[1], z0])
    goal = np.array([goal_xy[0], goal_xy[1], arena.goal_altitude_m])
    dyn_c, dyn_r = _place(rng, cfg.n_dynamic, cfg, list(layout.centres_m), list(layout.radii_m),
                          [start_xy, goal_xy])
    half = cfg.dynamic_speed_max_m_s / math.sqrt(2.0)
    dyn_v = rng.uniform(-half, half, size=(cfg.n_dynamic, 2))
    n_s = len(layout.radii_m)
    field = ObstacleField(
        centres_m=np.concatenate([layout.centres_m.reshape(-1, 2), dyn_c]),
        velocities_m_s=np.concatenate([np.zeros((n_s, 2)), dyn_v]),
        radii_m=np.concatenate([layout.radii_m, dyn_r]),
        dynamic=np.concatenate([np.zeros(n_s, dtype=bool), np.ones(cfg.n_dynamic, dtype=bool)]),
        height_m=arena.obstacle_height_m,
        bound_m=arena.core_half_m,
    )
    return Episode(cfg.name, instance, episode_seed, start, goal, angle, field)
