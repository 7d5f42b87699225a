"""uav-sim's configuration: one pydantic root model, loadable from TOML, CLI flags on top.

Example ``sim.toml``::

    [links]
    mavlink = "udpout:127.0.0.1:14540"
    gcs = "udpout:127.0.0.1:14550"

    [timing]
    lockstep = true

    [episode]
    scenario = "c"
    episode_seed = 3

    [autopilot.params]
    MPC_XY_VEL_MAX = 0.8
"""

from __future__ import annotations

from pathlib import Path
from typing import Any, Literal

from pydantic import Field, field_validator, model_validator

from companion.core.config_file import FrozenModel, load_config
from companion.core.errors import ConfigError
from simulator.px4.lidar_stream import parse_host_port
from simulator.px4.mavlink_io import LinkUrl
from simulator.px4.params import ParamStore
from simulator.world.large_world import LARGE_PRESETS
from simulator.world.scenarios import PRESETS


class LinksConfig(FrozenModel):
    mavlink: str = Field("udpout:127.0.0.1:14540", description="offboard/companion link (pymavlink URL)")
    gcs: str | None = Field(None, description="optional second link, e.g. udpout:127.0.0.1:14550")
    lidar_out: str = Field("127.0.0.1:14600", description="HOST:PORT the LiDAR datagrams go to")
    lidar_key: Path | None = Field(None, description="LiDAR key file (32 raw bytes or 64 hex digits, mode 600): "
                                   "send authenticated version-2 datagrams (docs/protocol.md)")
    max_datagrams_per_tick: int = Field(64, gt=0, le=10_000, description="input read per physics tick at most")
    signing_key: Path | None = Field(
        None, description="MAVLink 2 signing key file (32 raw bytes or 64 hex digits, mode 600): sign "
                          "everything sent, refuse unsigned/forged/replayed input except HEARTBEAT, RADIO_STATUS")

    @field_validator("mavlink", "gcs")
    @classmethod
    def _url(cls, v: str | None) -> str | None:
        if v is not None:
            try:
                LinkUrl.parse(v)
            except ConfigError as exc:
                raise ValueError(str(exc).partition(": ")[2]) from exc
        return v

    @field_validator("lidar_out")
    @classmethod
    def _host_port(cls, v: str) -> str:
        try:
            parse_host_port(v)
        except ConfigError as exc:
            raise ValueError(str(exc).partition(": ")[2]) from exc
        return v


class TimingConfig(FrozenModel):
    lockstep: bool = Field(False, description="advance a decision only when its LiDAR frame is answered")
    lockstep_timeout_s: float = Field(0.5, gt=0, le=60, description="wall seconds to wait for that answer")
    speed: float = Field(1.0, gt=0, le=100, description="real-time factor when not in lockstep")
    pace_ticks: int = Field(1, ge=1, le=8, description="physics ticks between wall-clock waits (real time)")
    physics_hz: int = Field(240, gt=0)
    decision_hz: int = Field(30, gt=0)

    @model_validator(mode="after")
    def _divides(self) -> TimingConfig:
        if self.physics_hz % self.decision_hz:
            raise ValueError("decision_hz must divide physics_hz")
        return self


class EpisodeConfig(FrozenModel):
    scenario: str = Field("a", description="a, b, c, d, d-std, empty (free flight), curriculum-*, or a large "
                                           "world (large-a, large-d): its mission of episode_seed preloaded")
    instance: int = Field(0, ge=0)
    episode_seed: int = Field(0, ge=0)
    split: Literal["train", "validation", "test"] = "test"
    max_decisions: int = Field(1000, gt=0)
    exit_after_episode: bool = Field(False, description="exit 0 once the (last) outcome is written")
    episodes: int = Field(1, ge=0, description="back-to-back episodes with seeds episode_seed, episode_seed+1, "
                                               "...; 0: until stopped. reset_after_s after each outcome the "
                                               "vehicle is put back, landed and disarmed, at the next start "
                                               "(a simulator reset, not PX4 behaviour)")
    reset_after_s: float = Field(1.0, ge=0.0, le=60.0, description="sim seconds from an outcome to the reset "
                                                                  "that starts the next episode")
    goal_mission: bool = Field(False, description="preload the episode goal as a one-waypoint mission "
                                                  "(LOCAL_NED), for `companion --goal mission` (a large "
                                                  "world's mission is always preloaded)")
    outcome_json: Path | None = None

    @field_validator("scenario")
    @classmethod
    def _known(cls, v: str) -> str:
        if v not in PRESETS and v not in LARGE_PRESETS:
            raise ValueError(f"unknown scenario {v!r}; known: {', '.join(sorted([*PRESETS, *LARGE_PRESETS]))}")
        return v

    @model_validator(mode="after")
    def _episodes_need_a_goal(self) -> EpisodeConfig:
        if self.episodes != 1 and self.scenario == "empty":
            raise ValueError("episodes: scenario 'empty' is free flight, it has no episodes to repeat")
        return self


class LidarFaultsConfig(FrozenModel):
    """A degraded sensor (robustness over MAVLink): applied to every streamed scan exactly as
    ``UAVNav-v0``'s lidar_noise_m / lidar_dropout / lidar_invalid (simulator.world.perturb), seeded
    by each episode's seed and instance."""

    noise_m: float = Field(0.0, ge=0.0, le=1.0, description="Gaussian range noise (sigma, m) on returns")
    dropout: float = Field(0.0, ge=0.0, le=1.0, description="fraction of rays whose return is lost (no return)")
    invalid: float = Field(0.0, ge=0.0, le=1.0, description="fraction of rays flagged invalid on the wire "
                                                            "(0xFFFF), which the companion holds from its "
                                                            "last scan or hovers through")


class AutopilotConfig(FrozenModel):
    origin_lat_deg: float = Field(47.397742, ge=-89.0, le=89.0, description="latitude of the local origin")
    origin_lon_deg: float = Field(8.545594, ge=-180.0, le=180.0)
    origin_alt_amsl_m: float = Field(488.0, ge=-500.0, le=9000.0)
    params: dict[str, float] = Field(default_factory=dict, description="PX4 parameter overrides")
    stream_rates_hz: dict[str, float] = Field(
        default_factory=dict,
        description="telemetry rate overrides by message name, e.g. {LOCAL_POSITION_NED = 0} (0 = off), "
                    "as a PX4 link in another MAV_x_MODE would stream")

    @field_validator("stream_rates_hz")
    @classmethod
    def _rates(cls, v: dict[str, float]) -> dict[str, float]:
        from simulator.px4.telemetry import MAX_RATE_HZ, stream_ids

        known = stream_ids()
        for name, hz in v.items():
            if name == "HEARTBEAT":
                raise ValueError("HEARTBEAT: a constant 1 Hz stream, as PX4's; its rate cannot be set")
            if name not in known:
                raise ValueError(f"{name}: not a telemetry stream (known: {', '.join(sorted(known))})")
            if not 0.0 <= float(hz) <= MAX_RATE_HZ:
                raise ValueError(f"{name}: rate must be within 0-{MAX_RATE_HZ:g} Hz, got {hz}")
        return v

    @field_validator("params")
    @classmethod
    def _params(cls, v: dict[str, float]) -> dict[str, float]:
        store = ParamStore()
        for name, value in v.items():
            error = store.set(name, float(value), force=True)
            if error:
                raise ValueError(f"{name}: {error}")
        return v


class SimConfig(FrozenModel):
    """Root config of the ``uav-sim`` process."""

    links: LinksConfig = LinksConfig()
    timing: TimingConfig = TimingConfig()
    episode: EpisodeConfig = EpisodeConfig()
    autopilot: AutopilotConfig = AutopilotConfig()
    lidar_faults: LidarFaultsConfig = LidarFaultsConfig()
    gui: bool = False
    log_level: Literal["DEBUG", "INFO", "WARNING", "ERROR"] = "INFO"
    controller: Literal["cascaded", "dsl-pid"] = Field(
        "cascaded", description="what tracks the autopilot's velocity: 'cascaded' or 'dsl-pid' "
                                "(gym-pybullet-drones' DSLPIDControl; docs/vehicle.md)")

    @classmethod
    def load(cls, path: Path | None = None, overrides: dict[str, Any] | None = None) -> SimConfig:
        """TOML file (optional) + overrides: section → {key: value}, or a top-level key → value."""
        return load_config(cls, "sim", path, overrides)
