"""The companion's configuration: one pydantic root model, loadable from TOML.

Every run logs the resolved config; a bad key or value fails at start with a message
that names the field (``companion.watchdog.lidar_hold_s: Input should be greater than 0``).
Every number must be finite (NaN and ±inf are refused everywhere: no threshold is switched
off by an infinite value; "off" is spelled ``None`` or 0 where a field offers it) and lie in
its bounds.
"""

from __future__ import annotations

import dataclasses
from pathlib import Path
from typing import Any, Literal

from pydantic import Field, field_validator, model_validator

from companion.core.cli_args import LOG_LEVELS, mavlink_url
from companion.core.config_file import FrozenModel, load_config
from companion.core.errors import ConfigError
from companion.core.mission import Geofence
from companion.core.spec import SHIELD, ShieldParams
from companion.service.lidar_guard import parse_source, parse_udp_url
from policies.runtime.backends import BACKENDS, DEFAULT_BACKEND


def _field_check(check, value: str) -> str:
    """Run a check that raises ConfigError("field: why") and re-raise the why for pydantic."""
    try:
        check(value)
    except ConfigError as exc:
        raise ValueError(str(exc).partition(": ")[2]) from exc
    return value


class LinkConfig(FrozenModel):
    connect: str = Field("udp:127.0.0.1:14540", description="pymavlink URL of the autopilot link")
    source_system: int = Field(1, ge=1, le=255, description="our sysid (the vehicle's)")
    source_component: int = Field(191, ge=1, le=255, description="191 = onboard computer")
    heartbeat_timeout_s: float = Field(30.0, gt=0, le=3600, description="wait this long for the first HEARTBEAT (the companion often boots before the autopilot)")
    command_timeout_s: float = Field(1.0, gt=0, le=30, description="wait per COMMAND_ACK: a command with neither an "
                                                             "answer nor its effect seen is re-sent this often")
    command_retries: int = Field(3, ge=1, le=100, description="tries of an unanswered command before giving up (exit 8)")
    signing_key: Path | None = Field(
        None, description="MAVLink 2 signing key file (32 bytes raw or 64 hex digits, mode 600); "
                          "when set, everything we send is signed and unsigned or forged input is refused")

    @field_validator("connect")
    @classmethod
    def _connect(cls, v: str) -> str:
        return _field_check(lambda u: mavlink_url(u, "link.connect"), v)


class LidarConfig(FrozenModel):
    """The LiDAR stream and who may send it (``docs/protocol.md``, "LiDAR link security")."""

    url: str = Field("udp:127.0.0.1:14600", description="udp:HOST:PORT to bind for the LiDAR stream; a "
                     "non-loopback host (udp:0.0.0.0:14600) lets any host that reaches the port send scans: "
                     "logged as a warning; pin the sensor (source) and set a key")
    source: str | None = Field(None, description="the sensor's address, HOST or HOST:PORT (IPv4); None: the "
                               "first sender of a valid frame, re-pinned only after repin_silent_s of silence")
    key: Path | None = Field(None, description="LiDAR key file (32 raw bytes or 64 hex digits, mode 600): only "
                             "authenticated version-2 frames are accepted")
    repin_silent_s: float = Field(0.5, gt=0, le=60, description="the pinned sensor silent this long: another "
                                  "address may take its place")
    replay_window_s: float = Field(2.0, gt=0, le=3600, description="with a key: an authentication time further "
                                   "than this from our clock is refused")
    max_sequence_jump: int = Field(30, ge=1, le=100_000, description="a frame further ahead than this is not "
                                   "taken as the stream's next (a restart is confirmed by the frames after it)")
    max_frame_interval_s: float = Field(0.5, gt=0, le=60, description="a capture stamp later than this per "
                                        "sequence step does not continue the stream")
    max_gap_frames: int = Field(3, ge=1, le=1000, description="a larger sequence gap resets the frame stack")

    @field_validator("source")
    @classmethod
    def _source(cls, v: str | None) -> str | None:
        if v is not None:
            try:
                parse_source(v)
            except ConfigError as exc:
                raise ValueError(str(exc).partition(": ")[2]) from exc
        return v

    @field_validator("url")
    @classmethod
    def _url(cls, v: str) -> str:
        try:
            parse_udp_url(v)
        except ConfigError as exc:
            raise ValueError(str(exc).partition(": ")[2]) from exc
        return v


class WatchdogConfig(FrozenModel):
    """Graded stale-data watchdog (PX4-Avoidance style): zero velocity, then Hold."""

    lidar_zero_s: float = Field(0.1, gt=0, le=1.0, description="older LiDAR → zero-velocity setpoints (s, "
                                                                 "at most 1)")
    lidar_hold_s: float = Field(1.0, gt=0, le=10.0, description="older LiDAR → ask for Hold, stop commanding "
                                                                "(s, at most 10: Hold cannot be switched off)")
    state_zero_s: float = Field(0.1, gt=0, le=1.0, description="older ATTITUDE/LOCAL_POSITION_NED → zero "
                                                                "velocity (s, at most 1)")
    state_hold_s: float = Field(1.0, gt=0, le=10.0, description="older state → ask for Hold (s, at most 10)")
    heartbeat_lost_s: float = Field(3.0, gt=0, le=30.0, description="no autopilot HEARTBEAT this long, with the "
                                    "autopilot silent for 1 s (or twice this long) → stop and exit (s, at most 30)")

    @model_validator(mode="after")
    def _order(self) -> WatchdogConfig:
        if self.lidar_zero_s >= self.lidar_hold_s:
            raise ValueError("lidar_zero_s must be below lidar_hold_s")
        if self.state_zero_s >= self.state_hold_s:
            raise ValueError("state_zero_s must be below state_hold_s")
        return self


class MissionConfig(FrozenModel):
    goal_ned_m: tuple[float, float, float] | None = Field(
        None, description="goal, local NED metres; must lie inside the geofence")
    geofence_radius_m: float = Field(
        7.5, gt=0, le=10_000, description="reach of every goal and mission waypoint: at most this far "
        "horizontally from the local origin (default: the 8 m arena's 10 m fence square, corners included)")
    geofence_min_alt_m: float = Field(0.5, ge=-1000, le=10_000, description="goals at least this high above "
                                      "the local origin (m; NED down = -altitude)")
    geofence_max_alt_m: float = Field(4.0, gt=0, le=10_000, description="goals at most this high above the "
                                      "local origin (m; default: the arena's 4 m fence height)")
    goal_source: Literal["fixed", "mission"] = Field(
        "fixed", description="fixed: goal_ned_m; mission: the autopilot's mission waypoints, kept current")
    wait_mission_s: float = Field(15.0, gt=0, le=3600, description="mission: wait this long for waypoints before offboard")
    mission_refresh_s: float = Field(2.0, gt=0, le=600, description="mission: download again this often")
    goal_radius_m: float = Field(0.3, gt=0, le=100, description="fixed goal: reached within this (m)")
    acceptance_radius_m: float | None = Field(
        None, gt=0, le=1000, description="mission: a waypoint without its own radius (param 2) is reached "
        "within this (m); None: the autopilot's NAV_ACC_RAD, read before OFFBOARD, as PX4's missions use it")
    takeoff: bool = Field(False, description="arm, take off, then start offboard")
    takeoff_altitude_m: float | None = Field(None, gt=0, description="None: the autopilot's MIS_TAKEOFF_ALT; "
                                             "at most geofence_max_alt_m; only with takeoff")
    on_goal: Literal["hold", "land"] = "hold"
    prestream_s: float = Field(1.2, ge=1.0, le=60, description="setpoints streamed before asking for OFFBOARD")
    max_flight_s: float | None = Field(None, gt=0, le=86_400, description="give up (Hold) after this long "
                                       "in offboard; None: no limit")
    wait_offboard_s: float = Field(30.0, gt=0, le=3600, description="without --takeoff: wait for an airborne vehicle")
    flights: int = Field(1, ge=0, description="flights back to back (0: until stopped), each from the ground: "
                                               "after a goal, collision or timeout wait for the vehicle to be "
                                               "disarmed (uav-sim --episodes resets it), then take off again")
    wait_disarmed_s: float = Field(120.0, gt=0, le=3600, description="flights > 1: wait this long for the disarm "
                                                           "between flights")

    @property
    def geofence(self) -> Geofence:
        return Geofence(self.geofence_radius_m, self.geofence_min_alt_m, self.geofence_max_alt_m)

    @model_validator(mode="after")
    def _flights_take_off(self) -> MissionConfig:
        if self.flights != 1 and not self.takeoff:
            raise ValueError("flights (--flights): back-to-back flights start from the ground and need "
                             "takeoff (--takeoff)")
        if self.takeoff_altitude_m is not None and not self.takeoff:
            raise ValueError("takeoff_altitude_m (--takeoff-alt) does nothing without takeoff (--takeoff)")
        if self.geofence_min_alt_m >= self.geofence_max_alt_m:
            raise ValueError("geofence_min_alt_m must be below geofence_max_alt_m")
        if self.takeoff_altitude_m is not None and self.takeoff_altitude_m > self.geofence_max_alt_m:
            raise ValueError(f"takeoff_altitude_m (--takeoff-alt) {self.takeoff_altitude_m:g} m is above "
                             f"geofence_max_alt_m {self.geofence_max_alt_m:g} m")
        if self.goal_ned_m is not None:
            if self.goal_source == "mission":
                raise ValueError("goal_ned_m: a fixed goal does nothing with goal_source 'mission' (--goal mission)")
            why = self.geofence.check(self.goal_ned_m)
            if why is not None:
                raise ValueError(f"goal_ned_m (--goal): {why}")
        return self


class PolicyConfig(FrozenModel):
    name: Literal["proposed", "goal-shield"] = "proposed"
    weights: Path | None = Field(None, description="weights file; None = the shipped policy")
    backend: str = Field(
        DEFAULT_BACKEND, description="inference engine (one of policies.runtime.backends.BACKENDS): sparse-int16 = "
                              "onnxruntime convolutions + numba for the rest, skipping zero activations, int16 "
                              "weights after the first fused layer (~1e-5 action error, the fastest); sparse = "
                              "the same in exact fp32; onnx = fp32 onnxruntime; onnx-int8 "
                              "trades ≤1e-3 action error; auto = the first of those that agrees")
    threads: int = Field(1, ge=1, le=64, description="inference threads (1 = lowest jitter at batch 1)")
    shield: bool = True
    shield_closing_horizon_s: float | None = Field(
        None, ge=0.0, le=2.0, allow_inf_nan=False,
        description="the shield meets each sector's range as it will be this many seconds on at the rate it "
                    "closed since the last decision (not the paper's: 0, off; docs/design.md §7); unset, with "
                    "shield_repulsion unset too: the shield the weights were trained with")
    shield_repulsion: float | None = Field(
        None, ge=0.0, le=1.0, allow_inf_nan=False,
        description="inside the safety distance the shield pushes out at this fraction of its gain (not the "
                    "paper's: 0, off); unset, with shield_closing_horizon_s unset too: the trained shield's")

    def shield_params(self, trained: dict[str, float] | None = None) -> ShieldParams:
        """The shield the companion flies: the paper's with the extensions as configured, or, when
        neither is set, as the weights were trained (``trained``: their run's
        ``shield_closing_horizon_s`` / ``shield_repulsion``; none: the paper's shield)."""
        given = self.shield_closing_horizon_s is not None or self.shield_repulsion is not None
        if given:
            horizon, repulsion = self.shield_closing_horizon_s or 0.0, self.shield_repulsion or 0.0
        else:
            horizon = (trained or {}).get("shield_closing_horizon_s", 0.0)
            repulsion = (trained or {}).get("shield_repulsion", 0.0)
        return dataclasses.replace(SHIELD, closing_horizon_s=horizon, repulsion=repulsion)

    @model_validator(mode="after")
    def _shield_extensions(self) -> PolicyConfig:
        if not self.shield and (self.shield_closing_horizon_s or self.shield_repulsion):
            raise ValueError("shield_closing_horizon_s, shield_repulsion (--shield-closing-horizon, "
                             "--shield-repulsion): the companion flies without the shield (--no-shield); drop them")
        return self

    @model_validator(mode="after")
    def _used_by_the_policy(self) -> PolicyConfig:
        """goal-shield is a rule, not a network: weights, an engine and threads do nothing for it."""
        if self.name == "goal-shield":
            unused = [f"{f} ({flag})" for f, flag in (("weights", "--weights"), ("backend", "--backend"),
                                                      ("threads", "[policy] threads"))
                      if f in self.model_fields_set]
            if unused:
                raise ValueError(f"{', '.join(unused)}: does nothing for the goal-shield policy (it has no "
                                 "network); drop it")
        return self

    @field_validator("backend")
    @classmethod
    def _known_backend(cls, v: str) -> str:
        if v not in BACKENDS:
            raise ValueError(f"unknown backend {v!r}; expected one of {', '.join(BACKENDS)}")
        return v


class ObstacleOutputConfig(FrozenModel):
    """OBSTACLE_DISTANCE (msg 330) from the middle LiDAR layer, for a GCS and PX4's collision prevention."""

    rate_hz: float = Field(10.0, ge=0.0, le=30.0, description="messages per second; 0 = off")
    frame: Literal["body", "north"] = Field(
        "body", description="body: MAV_FRAME_BODY_FRD (from the nose); north: MAV_FRAME_LOCAL_NED")


class LogConfig(FrozenModel):
    log_dir: Path | None = Field(None, description="write flight.tlog and decisions.jsonl here")
    level: str = Field("INFO", description=f"logging level, one of {', '.join(LOG_LEVELS)} (any case)")

    @field_validator("level")
    @classmethod
    def _level(cls, v: str) -> str:
        if v.upper() not in LOG_LEVELS:
            raise ValueError(f"expected one of {', '.join(LOG_LEVELS)}, got {v!r}")
        return v.upper()


class CompanionConfig(FrozenModel):
    """Root config of the ``companion`` process."""

    link: LinkConfig = LinkConfig()
    lidar: LidarConfig = LidarConfig()
    watchdog: WatchdogConfig = WatchdogConfig()
    mission: MissionConfig = MissionConfig()
    policy: PolicyConfig = PolicyConfig()
    obstacle_distance: ObstacleOutputConfig = ObstacleOutputConfig()
    log: LogConfig = LogConfig()

    @classmethod
    def load(cls, path: Path | None = None, overrides: dict[str, Any] | None = None) -> CompanionConfig:
        """TOML file (optional) + nested overrides (the CLI flags)."""
        return load_config(cls, "companion", path, overrides)
