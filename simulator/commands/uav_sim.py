"""``uav-sim``: a PX4-compatible autopilot over MAVLink UDP, flying the PyBullet quad, with
a LiDAR UDP stream. See ``docs/protocol.md`` for the wire contract.

Examples::

    uav-sim --scenario a --instance 0 --episode-seed 7
    uav-sim --scenario empty                      # open arena, spawn at the centre
    uav-sim --scenario c --lockstep --outcome-json out.json --exit-after-episode
    uav-sim --scenario large-a --instance 0 --episode-seed 3   # a 3-leg mission for companion --goal mission
"""

from __future__ import annotations

import argparse
import logging
import signal
import sys
from pathlib import Path
from typing import Any

from companion.core import cli_args
from companion.core.errors import CompanionError, ConfigError
from simulator.world.large_world import LARGE_PRESETS
from simulator.world.scenarios import PRESETS

log = logging.getLogger(__name__)


def build_parser() -> argparse.ArgumentParser:
    ap = cli_args.ArgumentParser(
        prog="uav-sim",
        description="Simulated PX4 quadrotor on MAVLink UDP (sysid 1, compid 1) with a 5x216 LiDAR stream. "
                    "The vehicle spawns landed below the scenario start; the episode starts when it is first "
                    "in OFFBOARD in the air. Flags override the --config file; a flag left out keeps the "
                    "file's value or the default shown.")
    ap.add_argument("--config", type=Path, help="TOML file (sections links, timing, episode, autopilot); "
                                                "flags given here override it (default: the built-in defaults)")
    g = ap.add_argument_group("episode")
    g.add_argument("--scenario", choices=sorted([*PRESETS, *LARGE_PRESETS]),
                   help="obstacle configuration (default: a); empty = free flight; large-a, large-d: the 60 m "
                        "world of a's or d's density, its mission of --episode-seed preloaded for companion "
                        "--goal mission, a geofence of 45 m around home (docs/design.md §12)")
    g.add_argument("--instance", type=int, help="static layout seed (default: 0)")
    g.add_argument("--episode-seed", type=int, help="start, goal and moving obstacles; in a large world the "
                                                    "mission seed: its 3 legs and the moving obstacles (default: 0)")
    g.add_argument("--split", choices=("train", "validation", "test"), help="seed stream (default: test)")
    g.add_argument("--goal-mission", action="store_true", default=None,
                   help="preload the episode's goal as a one-waypoint mission (companion --goal mission)")
    g.add_argument("--outcome-json", type=Path, help="write the outcome here (also on SIGINT/SIGTERM) (default: logged only)")
    g.add_argument("--exit-after-episode", action="store_true", default=None,
                   help="exit 0 once the outcome (of the last episode) is written")
    g.add_argument("--episodes", type=int, help="back-to-back episodes (seeds episode-seed, episode-seed+1, ...); "
                                                "0: until stopped; the vehicle is reset, landed and disarmed, "
                                                "after each outcome (default: 1)")
    g = ap.add_argument_group("links")
    g.add_argument("--mavlink", help="offboard link (default: udpout:127.0.0.1:14540)")
    g.add_argument("--gcs", help="optional second link, e.g. udpout:127.0.0.1:14550 (default: none)")
    g.add_argument("--signing-key", type=Path, metavar="FILE",
                   help="MAVLink 2 signing key (32 raw bytes or 64 hex digits; chmod 600) (default: unsigned)")
    g.add_argument("--lidar-out", help="HOST:PORT for the LiDAR datagrams (default: 127.0.0.1:14600)")
    g.add_argument("--lidar-key", type=Path, metavar="FILE",
                   help="LiDAR key (32 raw bytes or 64 hex digits; chmod 600): authenticated datagrams (version 2) (default: CRC-checked datagrams, version 1)")
    g = ap.add_argument_group("timing")
    g.add_argument("--lockstep", action="store_true", default=None,
                   help="advance one decision only when its LiDAR frame is answered (setpoint time_boot_ms == "
                        "stamp_us // 1000) or after --lockstep-timeout-s")
    g.add_argument("--lockstep-timeout-s", type=cli_args.finite_float, help="wall seconds to wait for the answer (default: 0.5)")
    g.add_argument("--speed", type=cli_args.finite_float, help="real-time factor without lockstep (default: 1.0)")
    g = ap.add_argument_group("lidar faults (robustness: the env's lidar_noise_m / _dropout / _invalid)")
    g.add_argument("--lidar-noise", type=cli_args.finite_float, metavar="SIGMA_M", help="Gaussian range noise on returns (default: 0)")
    g.add_argument("--lidar-dropout", type=cli_args.fraction, metavar="FRACTION", help="rays whose return is lost (default: 0)")
    g.add_argument("--lidar-invalid", type=cli_args.fraction, metavar="FRACTION", help="rays flagged invalid on the wire (default: 0)")
    ap.add_argument("--stream-rate", action="append", metavar="NAME=HZ",
                    help="telemetry rate override, e.g. LOCAL_POSITION_NED=0 (off); repeatable (default: PX4's rates, docs/px4.md)")
    ap.add_argument("--gui", action="store_true", default=None, help="PyBullet window")
    ap.add_argument("--controller", choices=("cascaded", "dsl-pid"),
                    help="what tracks the autopilot's velocity: the cascaded PID or gym-pybullet-drones' "
                         "DSLPIDControl (docs/vehicle.md) (default: cascaded)")
    ap.add_argument("--log-level", choices=("DEBUG", "INFO", "WARNING", "ERROR"), help="logging level (default: INFO)")
    return ap


#: CLI flag (argparse dest) → (config section or None for a top-level field, field); a flag left
#: unset keeps the config's value
FLAG_FIELDS: dict[str, tuple[str | None, str]] = {
    "scenario": ("episode", "scenario"), "instance": ("episode", "instance"),
    "episode_seed": ("episode", "episode_seed"), "split": ("episode", "split"),
    "outcome_json": ("episode", "outcome_json"), "exit_after_episode": ("episode", "exit_after_episode"),
    "goal_mission": ("episode", "goal_mission"), "episodes": ("episode", "episodes"),
    "mavlink": ("links", "mavlink"), "gcs": ("links", "gcs"), "lidar_out": ("links", "lidar_out"),
    "lidar_key": ("links", "lidar_key"), "signing_key": ("links", "signing_key"),
    "lockstep": ("timing", "lockstep"), "lockstep_timeout_s": ("timing", "lockstep_timeout_s"),
    "speed": ("timing", "speed"),
    "lidar_noise": ("lidar_faults", "noise_m"), "lidar_dropout": ("lidar_faults", "dropout"),
    "lidar_invalid": ("lidar_faults", "invalid"),
    "stream_rate": ("autopilot", "stream_rates_hz"),
    "gui": (None, "gui"), "controller": (None, "controller"), "log_level": (None, "log_level"),
}


def _stream_rates(items: list[str] | None) -> dict[str, Any] | None:
    """``--stream-rate NAME=HZ`` (repeatable) → {name: hz}; a bad value is kept for pydantic to name."""
    if not items:
        return None
    rates: dict[str, Any] = {}
    for item in items:
        name, sep, hz = item.partition("=")
        try:
            rates[name.strip()] = float(hz) if sep else hz
        except ValueError:
            rates[name.strip()] = hz
    return rates


def flag_overrides(args: argparse.Namespace) -> tuple[dict[str, Any], dict[tuple[str | None, str], str]]:
    """The overrides of the flags actually given, nested the way :class:`SimConfig` is, and which
    flag set which field."""
    return cli_args.flag_overrides(argparse.Namespace(**{**vars(args), "stream_rate": _stream_rates(args.stream_rate)}),
                                   FLAG_FIELDS)


def overrides_from_args(args: argparse.Namespace) -> dict[str, Any]:
    """Only the flags actually given, nested the way :class:`SimConfig` is."""
    return flag_overrides(args)[0]


def preflight(cfg: Any) -> None:
    """The paths and keys, checked before the world is built: ConfigError naming the flag."""
    from companion.core.signing import load_signing_key

    if cfg.episode.outcome_json is not None:
        cli_args.output_file(cfg.episode.outcome_json, "--outcome-json")
    for path, flag in ((cfg.links.signing_key, "--signing-key"), (cfg.links.lidar_key, "--lidar-key")):
        if path is not None:
            load_signing_key(path, flag)


def main(argv: list[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    from simulator.px4.sim_config import SimConfig  # after argparse: --help stays fast

    try:
        overrides, given = flag_overrides(args)
        cfg = SimConfig.load(args.config, overrides)
        preflight(cfg)
    except ConfigError as exc:
        print(f"uav-sim: {cli_args.config_error_names_flags(str(exc), 'sim', given)}", file=sys.stderr)
        return 2
    logging.basicConfig(level=cfg.log_level, stream=sys.stderr,
                        format="%(asctime)s %(levelname)s %(name)s %(message)s")
    log.info("event=config %s", cfg.model_dump_json())
    from simulator.px4.sim_loop import SimRunner

    try:
        runner = SimRunner(cfg)
    except CompanionError as exc:
        log.error("event=start_failed error=%s", exc)
        return 2

    def on_signal(signum: int, _frame) -> None:
        runner.stop_reason = f"signal {signal.Signals(signum).name}"

    signal.signal(signal.SIGINT, on_signal)
    signal.signal(signal.SIGTERM, on_signal)
    try:
        rc = runner.run()
    except Exception:
        log.exception("event=crashed")
        return 1
    # stopped by Ctrl-C or SIGTERM: the outcome ("aborted") is written, and the exit status says
    # it was interrupted, as the companion's and uav-eval's do
    return 130 if (runner.stop_reason or "").startswith("signal ") else rc


if __name__ == "__main__":
    sys.exit(main())
