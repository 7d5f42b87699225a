"""``companion``: fly the learned avoidance policy over MAVLink.

    companion --goal 0,3.5,-2 --takeoff
    companion doctor --help

Listens for the autopilot where a PX4 SITL on this machine sends (``udp:127.0.0.1:14540``, the
default; ``udp:0.0.0.0:14540`` listens on every interface, for a PX4 on another host) or connects anywhere
pymavlink can (``udpout:HOST:PORT``, ``tcp:HOST:PORT``, ``/dev/ttyACM0,921600``); reads
the LiDAR stream (``--lidar udp:127.0.0.1:14600``; a sensor on another host needs an
explicit ``udp:0.0.0.0:14600``, best with ``--lidar-source`` and ``--lidar-key``). Exit code
0 when the goal was reached; otherwise non-zero with the reason printed (3 collision,
4 timeout, 5 yielded to the pilot, 6 sensor lost, 7 link lost, 8 refused by the autopilot,
9 outside uav-sim's geofence, 2 bad configuration or a goal or mission item it will not fly).

``--goal mission`` flies the autopilot's mission leg by leg: the policy is given a goal along
the leg never farther than its training goals, faces it, and each item is accepted at its
acceptance radius, reported with MISSION_ITEM_REACHED and the next one made current
(docs/design.md §12).

Before a first flight against a real autopilot, ``companion doctor --connect URL --lidar URL``
checks the link and names the PX4 setting behind every problem (``companion doctor --help``).

Every flag, config value and path is checked before the link opens: a bad one ends the
command with exit 2 and one line naming the flag (``companion: --goal (companion.mission.goal_ned_m):
(1e+09, 0, -2) is 1e+09 m from the origin, outside the geofence radius 7.5 m
(mission.geofence_radius_m)``); output paths (``--log-dir``, ``--result-json``) are checked
before the flight, and a result file that cannot be written after it does not change the
flight's exit code.

Back to back (``--flights N``, e.g. a soak against ``uav-sim --episodes N --goal-mission``):
each flight takes off, flies and ends; the next waits for the vehicle to be disarmed, then
takes off again. A goal, collision or timeout goes on to the next flight; anything else
ends the run. Exit code 0 only if every flight reached its goal.
"""

from __future__ import annotations

import argparse
import gc
import json
import logging
import math
import signal
import sys
import time
from pathlib import Path

from companion.core import cli_args
from companion.core.errors import CompanionError, ConfigError
from companion.service.config import CompanionConfig
from policies.runtime.backends import BACKENDS, DEFAULT_BACKEND

log = logging.getLogger("companion")


def _goal(text: str) -> tuple[float, float, float] | str:
    if text.strip().lower() == "mission":
        return "mission"
    try:
        n, e, d = (float(v) for v in text.split(","))
    except ValueError as exc:
        raise argparse.ArgumentTypeError(f"expected N,E,D in metres or 'mission', got {text!r}") from exc
    if not all(math.isfinite(v) for v in (n, e, d)):
        raise argparse.ArgumentTypeError(f"must be finite, got {text!r}")
    return n, e, d


def _parser() -> argparse.ArgumentParser:
    ap = cli_args.ArgumentParser(prog="companion", description=__doc__,
                                 usage="%(prog)s [options]  |  %(prog)s doctor [options] (checks a link first)")
    ap.add_argument("--connect", help="autopilot link (pymavlink URL); default udp:127.0.0.1:14540")
    ap.add_argument("--lidar", help="LiDAR stream to bind, udp:HOST:PORT; default udp:127.0.0.1:14600 (loopback; "
                                    "udp:0.0.0.0:PORT listens on every interface: pin --lidar-source, set --lidar-key)")
    ap.add_argument("--lidar-source", metavar="HOST[:PORT]",
                    help="the only sensor address believed (default: the first heard, re-pinned after silence)")
    ap.add_argument("--lidar-key", type=Path, metavar="FILE",
                    help="LiDAR key (32 raw bytes or 64 hex digits; chmod 600): accept authenticated frames only (default: unauthenticated datagrams, pinned to one sensor)")
    ap.add_argument("--goal", type=_goal, help="goal in local NED metres, N,E,D (e.g. 0,3.5,-2), or 'mission': fly the "
                         "autopilot's mission waypoints (a new upload moves the goal) (default: the config's [mission] goal_ned_m; one of them is needed)")
    ap.add_argument("--geofence-radius", type=cli_args.finite_float, metavar="M",
                    help="how far from the local origin a goal or mission waypoint may lie, horizontally, m "
                         "(default: 7.5, the 8 m arena's fence; uav-sim's large worlds need 45, their geofence)")
    ap.add_argument("--weights", type=Path, help="policy weights (default: the shipped policy)")
    ap.add_argument("--policy", choices=["proposed", "goal-shield"], help="which policy flies (default proposed)")
    ap.add_argument("--backend", choices=list(BACKENDS),
                    help=f"inference engine (default {DEFAULT_BACKEND}; see policies.runtime.runner)")
    ap.add_argument("--takeoff", action="store_true", help="arm, take off, then start offboard")
    ap.add_argument("--takeoff-alt", type=cli_args.finite_float, help="takeoff altitude, m (default: MIS_TAKEOFF_ALT)")
    ap.add_argument("--on-goal", choices=["hold", "land"], help="what to do at the goal (default hold)")
    ap.add_argument("--flights", type=cli_args.non_negative_int, help="fly N times back to back (0: until stopped), waiting for the "
                                                "disarm between flights, e.g. against uav-sim --episodes; "
                                                "needs --takeoff (default 1)")
    ap.add_argument("--max-flight-s", type=cli_args.finite_float, help="ask for Hold if the goal is not reached within this many seconds of OFFBOARD "
                        "(default: no limit)")
    ap.add_argument("--no-shield", action="store_true", help="fly without the safety shield (ablation only)")
    ap.add_argument("--shield-closing-horizon", type=cli_args.horizon_s, metavar="S",
                    help="the shield meets each sector's range as it will be S seconds on at the rate it closed "
                         "since the last decision (at most 2; 0 off; docs/design.md) (default, with "
                         "--shield-repulsion unset too: the shield the weights were trained with, for the "
                         "shipped ones the paper's)")
    ap.add_argument("--shield-repulsion", type=cli_args.fraction, metavar="R",
                    help="inside the safety distance the shield pushes out at R x its gain (0 off: the approach "
                         "is only stopped) (default: as --shield-closing-horizon's)")
    ap.add_argument("--signing-key", type=Path, metavar="FILE",
                    help="MAVLink 2 signing key (32 raw bytes or 64 hex digits; chmod 600) (default: unsigned)")
    ap.add_argument("--log-dir", type=Path, help="write flight.tlog and decisions.jsonl here (default: no logs are written)")
    ap.add_argument("--config", type=Path, help="TOML file with the sections of CompanionConfig (default: its own defaults)")
    ap.add_argument("--result-json", type=Path, help="write the outcome as JSON here (default: not written; the outcome line is printed either way)")
    ap.add_argument("--log-level", type=cli_args.log_level, default=None,
                    help=f"{', '.join(cli_args.LOG_LEVELS)} (default INFO)")
    return ap


#: CLI flag (argparse dest) → (config section, field); a flag left unset keeps the config's value
_FLAG_FIELDS: dict[str, tuple[str | None, str]] = {
    "connect": ("link", "connect"),
    "lidar": ("lidar", "url"),
    "lidar_source": ("lidar", "source"),
    "lidar_key": ("lidar", "key"),
    "goal": ("mission", "goal_ned_m"),
    "geofence_radius": ("mission", "geofence_radius_m"),
    "takeoff_alt": ("mission", "takeoff_altitude_m"),
    "on_goal": ("mission", "on_goal"),
    "flights": ("mission", "flights"),
    "max_flight_s": ("mission", "max_flight_s"),
    "weights": ("policy", "weights"),
    "policy": ("policy", "name"),
    "backend": ("policy", "backend"),
    "shield_closing_horizon": ("policy", "shield_closing_horizon_s"),
    "shield_repulsion": ("policy", "shield_repulsion"),
    "log_dir": ("log", "log_dir"),
    "signing_key": ("link", "signing_key"),
    "log_level": ("log", "level"),
}


def _given_flags(args: argparse.Namespace) -> dict[tuple[str | None, str], str]:
    """(section, field) → the flag that set it on this command line (a value from --config
    keeps its field's name alone)."""
    given = cli_args.flag_overrides(args, _FLAG_FIELDS)[1]
    if args.takeoff:
        given[("mission", "takeoff")] = "--takeoff"
    if args.no_shield:
        given[("policy", "shield")] = "--no-shield"
    return given


def _preflight(cfg: CompanionConfig, args: argparse.Namespace) -> tuple[bytes | None, bytes | None]:
    """Every path checked (and the keys read) before the policy loads and the link opens:
    ConfigError naming the flag. Returns the MAVLink and LiDAR keys."""
    from companion.core.signing import load_signing_key

    if cfg.policy.weights is not None:
        weights = cli_args.input_file(cfg.policy.weights, "--weights")
        from policies.net.netspec import metadata_path

        cli_args.input_file(metadata_path(weights), "--weights (its metadata)")
    if cfg.log.log_dir is not None:
        cli_args.output_dir(cfg.log.log_dir, "--log-dir")
        for name in ("flight.tlog", "decisions.jsonl"):
            cli_args.output_file(cfg.log.log_dir / name, "--log-dir")
    if args.result_json is not None:
        cli_args.output_file(args.result_json, "--result-json")
    key = load_signing_key(cfg.link.signing_key, "--signing-key") if cfg.link.signing_key else None
    lidar_key = load_signing_key(cfg.lidar.key, "--lidar-key") if cfg.lidar.key else None
    return key, lidar_key


def _overrides(args: argparse.Namespace) -> dict:
    o: dict[str, dict] = cli_args.flag_overrides(args, _FLAG_FIELDS)[0]
    if args.takeoff:
        o.setdefault("mission", {})["takeoff"] = True
    if o.get("mission", {}).get("goal_ned_m") == "mission":
        o["mission"].pop("goal_ned_m")
        o["mission"]["goal_source"] = "mission"
    if args.no_shield:
        o.setdefault("policy", {})["shield"] = False
    return o


def _stop_once(signum: int, frame: object) -> None:
    """Ctrl-C or SIGTERM stops the flight once: the shutdown after it (the link's threads joined,
    the logs closed) is not cut short by the next signal — e.g. uav-soak's SIGTERM after the
    terminal's Ctrl-C, which left a traceback in the soak's log."""
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    signal.signal(signal.SIGTERM, signal.SIG_IGN)
    raise KeyboardInterrupt


def main(argv: list[str] | None = None) -> int:
    handlers = {sig: signal.getsignal(sig) for sig in (signal.SIGINT, signal.SIGTERM)}
    try:
        return _main(argv)
    finally:  # _stop_once ignores both once stopped; a caller in this process gets them back
        if argv is not None:  # not the command itself (argv from sys.argv): a signal that comes
            for sig, handler in handlers.items():  # after its shutdown must not kill it at exit
                signal.signal(sig, handler)


def _main(argv: list[str] | None) -> int:
    argv = sys.argv[1:] if argv is None else list(argv)
    if argv[:1] == ["doctor"]:
        from companion.service.doctor import main as doctor_main

        return doctor_main(argv[1:])
    args = _parser().parse_args(argv)
    try:
        cfg = CompanionConfig.load(args.config, _overrides(args))
        key, lidar_key = _preflight(cfg, args)
    except ConfigError as exc:
        message = cli_args.config_error_names_flags(str(exc), "companion", _given_flags(args))
        print(f"companion: configuration error: {message}", file=sys.stderr)
        return 2
    logging.basicConfig(level=cfg.log.level.upper(), format="%(asctime)s %(levelname)s %(name)s %(message)s")
    log.info("event=config resolved=%s", cfg.model_dump_json())
    # Imported here so `companion --help` and config errors stay fast.
    from companion.core.errors import PolicyLoadError
    from companion.service.control import EPISODE_OUTCOMES, Companion
    from companion.service.decision_log import DecisionLog
    from companion.service.lidar_guard import parse_source
    from companion.service.lidar_source import UdpLidarSource
    from companion.service.link import MavlinkLink
    from companion.service.policy import load_policy
    from companion.service.tlog import TlogWriter

    tlog = decisions = link = lidar = None
    results: list = []
    interrupted = False
    try:
        try:
            policy = load_policy(cfg.policy.name, cfg.policy.weights, cfg.policy.backend, cfg.policy.threads)
        except PolicyLoadError as exc:
            raise ConfigError(f"--weights {cfg.policy.weights or '(the shipped policy)'}: {exc}") from exc
        from policies.runtime.runner import shield_mismatch, trained_shield

        meta = getattr(policy, "metadata", None)
        flown = cfg.policy.shield_params(trained_shield(meta))
        if meta is not None and (why := shield_mismatch(meta, {"shield_closing_horizon_s": flown.closing_horizon_s,
                                                               "shield_repulsion": flown.repulsion})):
            log.warning("event=shield_mismatch %s (--shield-closing-horizon, --shield-repulsion)", why)
        from companion.core.warmup import warm_up

        log.info("event=kernels_warm seconds=%.3f", warm_up())
        # everything loaded so far (torch, the weights) lives for the whole run: keep it out of
        # the collector's scans, whose full passes otherwise land in the control loop's p99
        gc.collect()
        gc.freeze()
        if cfg.log.log_dir is not None:
            tlog = TlogWriter(cfg.log.log_dir / "flight.tlog")
            decisions = DecisionLog(cfg.log.log_dir / "decisions.jsonl")
        lc = cfg.lidar
        lidar = UdpLidarSource(lc.url, source=parse_source(lc.source) if lc.source else None,
                               key=lidar_key,
                               repin_silent_s=lc.repin_silent_s, replay_window_s=lc.replay_window_s,
                               max_sequence_jump=lc.max_sequence_jump, max_frame_interval_s=lc.max_frame_interval_s)
        link = MavlinkLink(cfg.link.connect, cfg.link.source_system, cfg.link.source_component, tlog,
                           signing_key=key)
        link.start()
        signal.signal(signal.SIGINT, _stop_once)
        signal.signal(signal.SIGTERM, _stop_once)
        t0 = time.monotonic()
        flights = cfg.mission.flights
        while flights == 0 or len(results) < flights:
            result = Companion(cfg, link, lidar, policy, decisions, t0=t0, after_flight=bool(results)).run()
            results.append(result)
            if flights != 1:
                print(f"flight={len(results)} outcome={result.outcome} reason={result.reason!r} "
                      f"decisions={result.decisions} flight_s={result.flight_s:.1f}", flush=True)
            if result.outcome not in EPISODE_OUTCOMES:  # a lost link or sensor, a refusal, an error
                break
    except KeyboardInterrupt:
        interrupted = True
        if not results:
            print("companion: interrupted", file=sys.stderr)
            return 130
    except CompanionError as exc:
        print(f"companion: {exc}", file=sys.stderr)
        return 2
    finally:
        for closer in (link, lidar, decisions, tlog):
            if closer is not None:
                closer.close()
    if cfg.log.log_dir is not None:  # before the outcome line, which stays the last one
        print(f"logs: {cfg.log.log_dir / 'flight.tlog'}, {cfg.log.log_dir / 'decisions.jsonl'}")
    result = results[-1]
    summary = {"outcome": result.outcome, "reason": result.reason, "decisions": result.decisions,
               "flight_s": result.flight_s, "stats": result.stats}
    if cfg.mission.flights != 1:
        counts: dict[str, int] = {}
        for r in results:
            counts[r.outcome] = counts.get(r.outcome, 0) + 1
        summary["flights"] = {"flown": len(results), "outcomes": counts, "interrupted": interrupted,
                              "list": [{"outcome": r.outcome, "reason": r.reason, "decisions": r.decisions,
                                        "flight_s": r.flight_s} for r in results]}
        cut = f" (stopped in flight {len(results) + 1} (not counted) by Ctrl-C or SIGTERM)" if interrupted else ""
        print(f"flights={len(results)} " + " ".join(f"{k}={v}" for k, v in sorted(counts.items())) + cut)
    else:
        print(f"outcome={result.outcome} reason={result.reason!r} decisions={result.decisions} "
              f"flight_s={result.flight_s:.1f}")
    if args.result_json:
        try:  # checked before the flight; a failure now must not replace the flight's exit code
            args.result_json.write_text(json.dumps(summary, indent=2))
        except OSError as exc:
            print(f"companion: --result-json: cannot write {args.result_json}: {exc.strerror or exc}",
                  file=sys.stderr)
    if interrupted:
        return 130
    # back to back: 0 only if every flight reached its goal, else the last failure's code
    failed = [r for r in results if r.exit_code != 0]
    return failed[-1].exit_code if failed else 0


if __name__ == "__main__":
    raise SystemExit(main())
