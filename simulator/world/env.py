"""``UAVNav-v0``: the in-process gymnasium env on the same world as ``uav-sim``.

Observation ``Dict(lidar=Box(0, 1, (frames, 5, 72)), state=Box(-inf, inf, (15,)))``,
action ``Box(-1, 1, (3,))`` (heading-frame velocity, see :mod:`companion.core.action`).
One step = one 30 Hz decision = 8 physics ticks at 240 Hz. ``terminated`` on goal or
collision, ``truncated`` at ``max_steps`` decisions. The decision itself (observation,
action mapping, goal guidance, shield) is :class:`companion.core.pipeline.DecisionCore`,
the same code the flight service runs.
"""

from __future__ import annotations

import dataclasses
import logging
from collections import deque
from time import perf_counter
from typing import Any, ClassVar, Literal

import gymnasium as gym
import numpy as np
from gymnasium import spaces
from pydantic import BaseModel, ConfigDict, Field, ValidationError, field_validator, model_validator

from companion.core import frames
from companion.core import reward as rw
from companion.core.errors import ConfigError
from companion.core.geodesic import DetourField
from companion.core.lidar import condition_scan, quantize_mm
from companion.core.pipeline import DecisionCore
from companion.core.spec import LIDAR, OBSERVATION, REWARD, SHIELD, RewardParams, ShieldParams
from simulator.world.episode import Outcome, episode_outcome
from simulator.world.errors import SamplingError
from simulator.world.lidar import AnalyticLidar
from simulator.world.perturb import (
    NOMINAL_RESPONSE,
    RESPONSE_RANGES,
    LidarPerturbation,
    ResponseDraw,
    ResponsePerturbation,
    check_response_range,
)
from simulator.world.scenarios import (
    Episode,
    MixtureConfig,
    ScenarioConfig,
    StaticLayout,
    resolve,
    sample_episode,
    sample_layout,
)
from simulator.world.world import Controller, World

log = logging.getLogger(__name__)

class EnvConfig(BaseModel):
    """Keyword arguments of ``UAVNav-v0``; unknown keys and bad values fail at construction."""

    model_config = ConfigDict(frozen=True, extra="forbid", arbitrary_types_allowed=True)

    scenario: str | ScenarioConfig | MixtureConfig = "c"
    instance: int | None = Field(0, ge=0, description="layout instance; None draws one per episode")
    split: Literal["train", "validation", "test"] = "train"
    shield: bool = True
    shield_reward: bool = True
    shield_closing_horizon_s: float = Field(
        SHIELD.closing_horizon_s, ge=0.0, le=2.0, allow_inf_nan=False,
        description="the shield meets each sector's range as it will be this many seconds on at the rate it "
                    "closed since the last decision (not the paper's: 0, off; docs/design.md §7)")
    shield_repulsion: float = Field(
        SHIELD.repulsion, ge=0.0, le=1.0, allow_inf_nan=False,
        description="inside the safety distance the shield pushes out at this fraction of its gain (not the "
                    "paper's: 0, off, only the approach is stopped; docs/design.md §7)")
    frame_stack: bool = True
    guidance_beta: float = Field(1.0, ge=0.0, le=1.0)
    max_steps: int = Field(1000, gt=0)
    physics_hz: int = Field(240, gt=0)
    decision_hz: int = Field(30, gt=0)
    gui: bool = False
    mirror_obstacles: bool = False
    reward_terms_in_info: bool = False
    collision_reward: float = Field(REWARD.collision_reward, lt=0.0, allow_inf_nan=False,
                                    description="terminal reward of a collision (an obstacle, the fence or "
                                                "leaving the altitude band); the paper's -150 by default, "
                                                "docs/training.md for what a larger penalty changes")
    altitude_reward_gain: float = Field(REWARD.altitude_gain, ge=0.0, le=10.0, allow_inf_nan=False,
                                        description="a per-decision penalty -gain x |goal height - vehicle "
                                                    "height| / 0.5 m (not in the paper: 0, off, by default; "
                                                    "docs/training.md, \"The vertical channel\")")
    vertical_progress_gain: float = Field(REWARD.vertical_progress_gain, ge=0.0, le=1000.0, allow_inf_nan=False,
                                          description="a per-decision reward gain x (previous - current "
                                                      "|goal height - vehicle height|), per metre (not in the "
                                                      "paper: 0, off, by default; docs/training.md, "
                                                      "\"Vertical progress\")")
    detour_progress: bool = Field(False, description="the progress term pays for the fall of the distance plus "
                                                     "the detour around the static cylinders, not the straight-"
                                                     "line distance alone (not in the paper: off by default; "
                                                     "training-only, privileged; docs/training.md, \"A detour "
                                                     "the reward pays for\")")
    detour_clearance_m: float = Field(REWARD.detour_clearance_m, ge=0.0, le=1.0, allow_inf_nan=False,
                                      description="with detour_progress, how far the way around keeps from the "
                                                  "static cylinders; a gap narrower than twice this counts as "
                                                  "closed (default: the shield's safety distance at v_max, "
                                                  "0.232 m; its base distance, 0.16 m, opens every gap the "
                                                  "shield lets through at some speed)")
    timing: bool = Field(False, description="accumulate per-stage seconds in env.timings")
    random_instances: int = Field(10_000, gt=0, description="instance range when instance is None")
    # robustness evaluation (the paper's future work): perturb what the policy sees and does
    lidar_noise_m: float = Field(0.0, ge=0.0, le=1.0, description="Gaussian range noise (sigma, m) on returns")
    lidar_dropout: float = Field(0.0, ge=0.0, le=1.0, description="fraction of rays whose return is lost "
                                                                  "(read as no return: max range)")
    lidar_invalid: float = Field(0.0, ge=0.0, le=1.0, description="fraction of rays the sensor flags invalid "
                                                                  "(NaN), conditioned as the companion does: held "
                                                                  "from the last scan, and a scan with more than "
                                                                  "core.lidar.MAX_INVALID_FRACTION invalid is not "
                                                                  "shown to the policy, the vehicle hovering for "
                                                                  "that decision instead")
    control_delay_ms: float = Field(0.0, ge=0.0, le=1000.0, description="setpoint transport delay, "
                                                                        "applied at physics-tick resolution")
    controller: Controller = Field("cascaded", description="what tracks the velocity command: 'cascaded' "
                                                           "(simulator.world.quad) or 'dsl-pid' (gym-pybullet-drones' "
                                                           "DSLPIDControl under its VEL action, "
                                                           "simulator.world.dsl_pid; docs/vehicle.md)")
    # the autopilot's response, drawn per episode (simulator.world.perturb.ResponsePerturbation)
    response_spread: float = Field(0.0, ge=0.0, le=1.0, description="0: the nominal vehicle; S: each episode "
                                                                    "draws its velocity-loop gains and command "
                                                                    "delay within S x the ranges below "
                                                                    "(cascaded controller only)")
    response_vel_p_xy: tuple[float, float] = Field(RESPONSE_RANGES["vel_p_xy"],
                                                   description="horizontal velocity P, m/s^2 per m/s")
    response_vel_i_xy: tuple[float, float] = Field(RESPONSE_RANGES["vel_i_xy"],
                                                   description="horizontal velocity I, m/s^2 per m")
    response_vel_p_z: tuple[float, float] = Field(RESPONSE_RANGES["vel_p_z"],
                                                  description="vertical velocity P, m/s^2 per m/s")
    response_vel_i_z: tuple[float, float] = Field(RESPONSE_RANGES["vel_i_z"],
                                                  description="vertical velocity I, m/s^2 per m")
    response_delay_ms: tuple[float, float] = Field(RESPONSE_RANGES["delay_ms"],
                                                   description="command delay, ms (ticks), on top of "
                                                               "control_delay_ms")

    @field_validator("response_vel_p_xy", "response_vel_i_xy", "response_vel_p_z", "response_vel_i_z",
                     "response_delay_ms")
    @classmethod
    def _response_range(cls, v: tuple[float, float], info: Any) -> tuple[float, float]:
        check_response_range(info.field_name.removeprefix("response_"), float(v[0]), float(v[1]))
        return v

    @model_validator(mode="after")
    def _response_controller(self) -> EnvConfig:
        if self.response_spread > 0.0 and self.controller != "cascaded":
            raise ValueError("response_spread: the response randomisation sets the cascaded controller's "
                             f"gains; controller is {self.controller!r}")
        return self

    @model_validator(mode="after")
    def _shield_extensions(self) -> EnvConfig:
        if not self.shield and (self.shield_closing_horizon_s or self.shield_repulsion):
            raise ValueError("shield_closing_horizon_s, shield_repulsion: the env flies without the shield "
                             "(shield = false); drop them")
        return self

    def shield_params(self) -> ShieldParams:
        """The shield this env's decisions run: the paper's, with the two extensions as configured and
        the closing rate measured over one decision period."""
        return dataclasses.replace(SHIELD, closing_horizon_s=self.shield_closing_horizon_s,
                                   repulsion=self.shield_repulsion, decision_period_s=1.0 / self.decision_hz)

    def response_perturbation(self) -> ResponsePerturbation:
        return ResponsePerturbation(self.response_spread, tuple(
            (k, *getattr(self, f"response_{k}")) for k in RESPONSE_RANGES))


class UAVNavEnv(gym.Env):
    """Fly from start to goal through the scenario's cylinders (see module docstring)."""

    metadata: ClassVar[dict[str, Any]] = {"render_modes": [], "render_fps": 30}

    def __init__(self, render_mode: str | None = None, **kwargs: Any) -> None:
        try:
            self.config = EnvConfig(**kwargs)
        except ValidationError as exc:
            raise ConfigError.from_validation(exc, "env") from exc
        cfg = self.config
        if cfg.physics_hz % cfg.decision_hz:
            raise ConfigError("env.decision_hz: must divide physics_hz")
        self.render_mode = render_mode
        self.substeps = cfg.physics_hz // cfg.decision_hz
        self._scenario = resolve(cfg.scenario)
        self._instance = cfg.instance
        self.guidance_beta = cfg.guidance_beta
        self.reward_params: RewardParams = dataclasses.replace(
            REWARD, collision_reward=cfg.collision_reward, altitude_gain=cfg.altitude_reward_gain,
            vertical_progress_gain=cfg.vertical_progress_gain, detour_clearance_m=cfg.detour_clearance_m)
        arena = self._arena()
        gui = cfg.gui
        self.world = World(arena=arena, physics_hz=cfg.physics_hz, gui=gui,
                           mirror_obstacles=cfg.mirror_obstacles or gui, controller=cfg.controller)
        self.lidar = AnalyticLidar(LIDAR, arena.fence_half_m, arena.fence_height_m)
        self.core = DecisionCore(frame_stack=cfg.frame_stack, shield=cfg.shield,
                                 shield_params=cfg.shield_params())
        frames_n = 2 if cfg.frame_stack else 1
        self.observation_space = spaces.Dict(
            {
                "lidar": spaces.Box(0.0, 1.0, (frames_n, LIDAR.n_layers, LIDAR.sectors_per_layer), np.float32),
                "state": spaces.Box(-np.inf, np.inf, (OBSERVATION.state_dim,), np.float32),
            }
        )
        self.action_space = spaces.Box(-1.0, 1.0, (3,), np.float32)
        self._layouts: dict[tuple[str, int], StaticLayout] = {}
        self.timings: dict[str, float] = dict.fromkeys(("physics", "lidar", "observation", "shield", "reward"), 0.0)
        self.episode: Episode | None = None
        self._detour: DetourField | None = None
        self._lidar_faults = LidarPerturbation(cfg.lidar_noise_m, cfg.lidar_dropout, cfg.lidar_invalid)
        self._perturbed = self._lidar_faults.active
        self._base_delay_ticks = round(cfg.control_delay_ms * 1e-3 * cfg.physics_hz)
        self._delay_ticks = self._base_delay_ticks
        self._response = cfg.response_perturbation()
        self.response: ResponseDraw = NOMINAL_RESPONSE  # this episode's (the nominal one when off)
        self._pending: deque[np.ndarray] = deque()
        self._noise_rng = np.random.default_rng(0)
        self._reset_counters()

    # -- configuration --------------------------------------------------------------
    def _arena(self):
        s = self._scenario
        if isinstance(s, MixtureConfig):
            return resolve(s.components[0]).arena
        return s.arena

    def set_scenario(self, scenario: str | ScenarioConfig | MixtureConfig, instance: int | None = -1) -> None:
        """Switch scenario (and instance, unless -1) from the next reset: the curriculum hook."""
        self._scenario = resolve(scenario)
        if instance is None or instance >= 0:
            self._instance = instance

    def set_guidance_beta(self, beta: float) -> None:
        if not 0.0 <= beta <= 1.0:
            raise ConfigError(f"env.guidance_beta: must lie in [0, 1], got {beta}")
        self.guidance_beta = float(beta)

    # -- episode --------------------------------------------------------------------
    def _reset_counters(self) -> None:
        self.steps = 0
        self.path_length_m = 0.0
        self.shield_activations = 0
        self.shield_correction_total = 0.0
        self.unusable_scans = 0  # lidar_invalid: decisions hovered through instead of flown by the policy
        self.outcome: Outcome | None = None
        self._prev_scan: np.ndarray | None = None
        self._reset_end: tuple[str | None] | None = None  # lidar_invalid: (collision or None) if reset's hover ended it

    def _pick(self, rng: np.random.Generator) -> tuple[ScenarioConfig, int]:
        s = self._scenario
        if isinstance(s, MixtureConfig):
            s = resolve(s.components[int(rng.choice(len(s.components), p=s.probabilities()))])
        inst = self._instance
        if inst is None:
            inst = int(rng.integers(self.config.random_instances))
        return s, inst

    def _layout(self, cfg: ScenarioConfig, instance: int) -> StaticLayout:
        key = (cfg.name, instance if cfg.fixed_instance is None else -1)
        lay = self._layouts.get(key)
        if lay is None:
            if len(self._layouts) > 512:
                self._layouts.clear()
            lay = sample_layout(cfg, instance, self.config.split)
            self._layouts[key] = lay
        return lay

    def reset(self, *, seed: int | None = None, options: dict[str, Any] | None = None):
        super().reset(seed=seed)
        options = options or {}
        rng = self.np_random
        cfg, instance = self._pick(rng)
        if "instance" in options:
            instance = int(options["instance"])
        episode_seed = int(options["episode_seed"]) if "episode_seed" in options else int(rng.integers(2**31 - 1))
        for _attempt in range(100):
            layout = self._layout(cfg, instance)
            try:
                self.episode = sample_episode(cfg, layout, instance, episode_seed, self.config.split)
                break
            except SamplingError:
                # A random layout can leave no start/goal with 0.8 m clearance; a fixed
                # instance asked for by name is the caller's problem, a random one is not.
                if self._instance is not None or "instance" in options:
                    raise
                log.warning("event=layout_unusable scenario=%s instance=%d; drawing another", cfg.name, instance)
                instance = int(rng.integers(self.config.random_instances))
        else:
            raise SamplingError(f"no usable layout for scenario {cfg.name!r} in 100 draws")
        ep = self.episode
        self.world.set_obstacles(ep.obstacles)
        self.world.reset_vehicle(ep.start_enu_m, ep.start_yaw_enu_rad)
        self._goal_ned = frames.enu_to_ned(ep.goal_enu_m)
        arena = cfg.arena
        self._band = (arena.altitude_band_min_m, arena.altitude_band_max_m)
        self._goal_radius = arena.goal_radius_m
        self._reset_counters()
        self._detour = (DetourField.around_static(ep.obstacles.centres_m, ep.obstacles.radii_m, ep.obstacles.dynamic,
                                                  ep.goal_enu_m[:2], arena.fence_half_m, self.reward_params)
                        if self.config.detour_progress else None)
        self.core.reset()
        self._prev_action = np.zeros(3)
        self._noise_rng = LidarPerturbation.rng(episode_seed, instance)
        if self._response.active:
            self._draw_response(episode_seed, instance)
        self._pending = deque([np.zeros(3)] * self._delay_ticks)
        obs = self._observe()
        if obs is None:  # lidar_invalid: hover until a scan is usable, as the companion does
            obs, hit = self._hover_while_unusable()
            if obs is None:  # it ended first (hit, goal or time): the first step reports it, flying nothing
                self._reset_end = (hit,)
                obs = self._observe(force=True)
        info: dict[str, Any] = {"scenario": cfg.name, "instance": instance, "episode_seed": episode_seed}
        if self._response.active:
            info["response"] = self.response.as_dict()
        return obs, info

    def detour_m(self) -> float:
        """The detour at the vehicle's last observed position; 0 without ``detour_progress``."""
        return self._detour.detour_m(self._position) if self._detour is not None else 0.0

    def _draw_response(self, episode_seed: int, instance: int) -> None:
        """This episode's velocity-loop gains and command delay, from its own seeds."""
        d = self.response = self._response.draw(ResponsePerturbation.rng(episode_seed, instance))
        self.world.set_velocity_gains(d.vel_p_xy, d.vel_i_xy, d.vel_p_z, d.vel_i_z)
        self._delay_ticks = self._base_delay_ticks + round(d.delay_ms * 1e-3 * self.config.physics_hz)

    def _observe(self, force: bool = False) -> dict[str, np.ndarray] | None:
        """The policy's observation of the current state; None for a scan the companion would
        not fly on (only with ``lidar_invalid``; ``force`` observes it anyway)."""
        t0 = perf_counter() if self.config.timing else 0.0
        snap = self.world.snapshot()
        self._position = snap.position_enu_m
        ranges = self.lidar.scan(snap.position_enu_m, snap.yaw_enu_rad, self.world.obstacles)
        if self._perturbed:
            ranges = self._lidar_faults.apply(ranges, self._noise_rng)
        ranges = quantize_mm(ranges)
        usable = True
        if self.config.lidar_invalid > 0.0:
            ranges, _n_bad, usable = condition_scan(ranges, self._prev_scan)
            self._prev_scan = ranges
        if self.config.timing:
            t1 = perf_counter()
            self.timings["lidar"] += t1 - t0
            t0 = t1
        self.last_ranges_m = ranges
        state = snap.to_vehicle_state(self.world.time_s)
        self._yaw_enu = snap.yaw_enu_rad
        if not (usable or force):
            self._goal_distance = float(np.linalg.norm(state.goal_rel_heading(self._goal_ned)))
            return None
        obs = self.core.observe(ranges, state, self._goal_ned).as_dict()
        self._goal_distance = self.core.last.goal_distance_m
        if self.config.timing:
            self.timings["observation"] += perf_counter() - t0
        return obs

    def step(self, action: np.ndarray):
        if self.episode is None:
            raise RuntimeError("step() before reset()")
        if self.outcome is not None:
            raise RuntimeError("step() after the episode ended; call reset()")
        timing = self.config.timing
        prev = self.core.last
        prev_action = self._prev_action
        prev_detour = self.detour_m()
        t0 = perf_counter() if timing else 0.0
        a, cmd = self.core.command(action, self.guidance_beta)
        if timing:
            t1 = perf_counter()
            self.timings["shield"] += t1 - t0
            t0 = t1
        if cmd.shield_sectors:
            self.shield_activations += 1
            self.shield_correction_total += cmd.shield_correction_m_s
        v_enu = frames.heading_to_enu(cmd.velocity_heading_m_s, self._yaw_enu)
        pos_before = self._position
        if self._reset_end is not None:  # lidar_invalid: the episode ended while reset hovered
            (hit,), obs, self._reset_end = self._reset_end, None, None
        else:
            hit = self._fly(v_enu)
            if timing:
                self.timings["physics"] += perf_counter() - t0
            obs = self._observe()
        t0 = perf_counter() if timing else 0.0
        self.steps += 1
        self.path_length_m += float(np.linalg.norm(self._position - pos_before))
        if obs is None:  # lidar_invalid only
            if self._outcome(hit) is None:
                obs, hit = self._hover_while_unusable()
            if obs is None:  # the episode ends before a usable scan: observed anyway, never acted on
                obs = self._observe(force=True)
        cur = self.core.last
        outcome = self._outcome(hit)
        terminated = outcome in ("collision", "goal")
        truncated = outcome == "timeout"
        terms = rw.step_reward(
            prev_distance_m=prev.goal_distance_m,
            distance_m=cur.goal_distance_m,
            sector_ranges_m=cur.pooled_m,
            prev_sector_ranges_m=prev.pooled_m,
            velocity_m_s=cur.velocity_m_s,
            prev_velocity_m_s=prev.velocity_m_s,
            shield_correction_m_s=cmd.shield_correction_m_s if self.config.shield_reward else 0.0,
            action=a,
            prev_action=prev_action,
            outcome=outcome if terminated else None,
            goal_vertical_m=float(cur.goal_rel_m[2]),
            prev_goal_vertical_m=float(prev.goal_rel_m[2]),
            detour_m=self.detour_m(),
            prev_detour_m=prev_detour,
            p=self.reward_params,
        )
        self._prev_action = a
        if timing:
            self.timings["reward"] += perf_counter() - t0
        info: dict[str, Any] = {
            "shield_correction": cmd.shield_correction_m_s,
            "shield_sectors": cmd.shield_sectors,
        }
        if self.config.reward_terms_in_info:
            info["reward_terms"] = terms.as_dict()
        if outcome is not None:
            self.outcome = outcome
            info.update(
                outcome=outcome,
                collision_kind=hit,
                is_success=outcome == "goal",
                path_length_m=self.path_length_m,
                steps=self.steps,
                shield_activations=self.shield_activations,
                shield_correction_total=self.shield_correction_total,
                unusable_scans=self.unusable_scans,
            )
        return obs, float(terms.total), terminated, truncated, info

    def _fly(self, v_enu: np.ndarray):
        """One decision period at ``v_enu``; the collision, if any."""
        if self._delay_ticks:
            return self._step_delayed(v_enu)
        return self.world.step(v_enu, self.substeps, altitude_band=self._band)

    def _hover_while_unusable(self) -> tuple[dict[str, np.ndarray] | None, str | None]:
        """Zero velocity one decision at a time, as the companion answers a scan it will not fly
        on, until a scan is usable, something is hit, the goal is reached or time runs out.
        Returns (the usable observation or None, the collision or None); each hovered decision
        counts as a step."""
        zero = np.zeros(3)
        while True:
            pos_before = self._position
            hit = self._fly(zero)
            obs = self._observe()
            self.steps += 1
            self.unusable_scans += 1
            self.path_length_m += float(np.linalg.norm(self._position - pos_before))
            if obs is not None or self._outcome(hit) is not None:
                return obs, hit

    def _outcome(self, hit: str | None) -> Outcome | None:
        """How the episode ends at this step, if it does (:func:`simulator.world.episode.episode_outcome`)."""
        return episode_outcome(hit, self._goal_distance, self._goal_radius, self.steps, self.config.max_steps)

    def _step_delayed(self, v_enu: np.ndarray):
        """Each tick flies the command sent ``control_delay_ms`` earlier (hover before the first)."""
        hit = None
        for _ in range(self.substeps):
            self._pending.append(v_enu)
            hit = self.world.step(self._pending.popleft(), 1, altitude_band=self._band)
            if hit is not None:
                break
        return hit

    @property
    def position_enu_m(self) -> np.ndarray:
        """The vehicle position at the last observation, ENU metres (a copy)."""
        return np.array(self._position, dtype=np.float64, copy=True)

    def render(self) -> None:  # GUI mode renders continuously
        return None

    def close(self) -> None:
        self.world.close()
