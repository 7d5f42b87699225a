"""``uav-fly``: a simulated flight as two processes, ``uav-sim`` and ``companion``, over
MAVLink UDP on loopback — the hardware-in-the-loop layout, with the simulator standing in
for PX4 — and print the outcome.

    uav-fly --scenario a --instance 0 --episode-seed 7

The goal handed to the companion (local NED) is the scenario episode's goal; the
companion arms, takes off, streams setpoints, switches to OFFBOARD and flies there.
Bad flags end it with exit 2 and one line naming the flag before either process starts.
"""

from __future__ import annotations

import json
import os
import shutil
import socket
import subprocess
import sys
import tempfile
import time
from dataclasses import dataclass
from pathlib import Path

from companion.core import cli_args, frames
from companion.core.errors import ConfigError
from simulator.scenarios import PRESETS, resolve, sample_episode, sample_layout


def free_udp_port() -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


def _exe(name: str) -> list[str]:
    """The console script next to this interpreter (venv) or on PATH."""
    here = Path(sys.executable).parent / name
    if here.exists():
        return [str(here)]
    found = shutil.which(name)
    if found:
        return [found]
    raise FileNotFoundError(f"{name} is not installed (pip install -e .)")


def episode_goal_ned(scenario: str, instance: int, episode_seed: int, split: str) -> tuple[float, float, float]:
    cfg = resolve(scenario)
    ep = sample_episode(cfg, sample_layout(cfg, instance, split), instance, episode_seed, split)
    n, e, d = frames.enu_to_ned(ep.goal_enu_m)
    return float(n), float(e), float(d)


@dataclass(frozen=True)
class FlightOutcome:
    sim: dict
    companion_rc: int
    companion_line: str
    wall_s: float


def fly(scenario: str, instance: int, episode_seed: int, split: str = "test", lockstep: bool = True,
        policy: str = "proposed", weights: str | None = None, log_dir: Path | None = None,
        timeout_s: float = 300.0, extra_sim: list[str] | None = None,
        extra_companion: list[str] | None = None) -> FlightOutcome:
    """Run one HIL episode end to end and collect both processes' views of it."""
    mav_port, lidar_port = free_udp_port(), free_udp_port()
    work = Path(tempfile.mkdtemp(prefix="uav-fly-"))
    outcome_json = work / "outcome.json"
    goal = episode_goal_ned(scenario, instance, episode_seed, split)
    sim_cmd = [*_exe("uav-sim"), "--scenario", scenario, "--instance", str(instance),
               "--episode-seed", str(episode_seed), "--split", split,
               "--mavlink", f"udpout:127.0.0.1:{mav_port}", "--lidar-out", f"127.0.0.1:{lidar_port}",
               "--outcome-json", str(outcome_json), "--exit-after-episode", "--log-level", "WARNING",
               *(["--lockstep"] if lockstep else []), *(extra_sim or [])]
    comp_cmd = [*_exe("companion"), "--connect", f"udpin:127.0.0.1:{mav_port}",
                "--lidar", f"udp:127.0.0.1:{lidar_port}", "--goal=" + ",".join(f"{v:.4f}" for v in goal),
                "--takeoff", "--policy", policy, "--log-level", "WARNING",
                *(["--weights", weights] if weights else []),
                *(["--log-dir", str(log_dir)] if log_dir else []), *(extra_companion or [])]
    env = {**os.environ, "MAVLINK20": "1"}
    t0 = time.monotonic()
    comp = subprocess.Popen(comp_cmd, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, env=env)
    sim = subprocess.Popen(sim_cmd, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, env=env)
    try:
        c_out, c_err = comp.communicate(timeout=timeout_s)
        try:
            sim.wait(timeout=15.0)
        except subprocess.TimeoutExpired:
            sim.terminate()
            sim.wait(timeout=5.0)
    except subprocess.TimeoutExpired:
        comp.kill()
        c_out, c_err = comp.communicate()
    finally:
        for p in (comp, sim):
            if p.poll() is None:
                p.kill()
                p.wait()
    sim_result = json.loads(outcome_json.read_text()) if outcome_json.exists() else {"outcome": "unknown"}
    line = (c_out.strip().splitlines() or [""])[-1]
    if comp.returncode not in (0, None) and not line.startswith("outcome="):
        line = (c_err.strip().splitlines() or [""])[-1]
    shutil.rmtree(work, ignore_errors=True)
    return FlightOutcome(sim_result, comp.returncode, line, time.monotonic() - t0)


#: the scenarios uav-sim flies as an episode (start, goal, outcome); ``empty`` is its free flight
EPISODE_SCENARIOS = sorted(name for name in PRESETS if name != "empty")


def main(argv: list[str] | None = None) -> int:
    ap = cli_args.ArgumentParser(prog="uav-fly", description=__doc__)
    ap.add_argument("--scenario", default="a", choices=EPISODE_SCENARIOS, metavar="SCENARIO",
                    help=f"one of: {', '.join(EPISODE_SCENARIOS)} (uav-sim's scenarios with an episode; "
                         "its 'empty' is free flight, without one)")
    ap.add_argument("--instance", type=cli_args.non_negative_int, default=0, help="static layout seed")
    ap.add_argument("--episode-seed", type=cli_args.non_negative_int, default=7, help="start, goal, moving obstacles")
    ap.add_argument("--split", default="test", choices=["train", "validation", "test"], help="seed stream")
    ap.add_argument("--policy", default="proposed", choices=["proposed", "goal-shield"], help="which policy flies")
    ap.add_argument("--weights", default=None, help="weights of the proposed policy (default: the shipped ones)")
    ap.add_argument("--realtime", action="store_true", help="pace the sim to the wall clock (default lockstep)")
    ap.add_argument("--log-dir", type=Path, help="companion logs (flight.tlog, decisions.jsonl)")
    ap.add_argument("--timeout-s", type=cli_args.finite_float, default=300.0, help="give up after this long")
    args = ap.parse_args(argv)
    try:
        if args.weights is not None:
            if args.policy != "proposed":
                raise ConfigError(f"--weights: does nothing for --policy {args.policy} (it has no network)")
            cli_args.input_file(args.weights, "--weights")
        if args.log_dir is not None:
            cli_args.output_dir(args.log_dir, "--log-dir")
        if not 1.0 <= args.timeout_s <= 86_400:
            raise ConfigError(f"--timeout-s: must lie within 1-86400 s, got {args.timeout_s:g}")
    except ConfigError as exc:
        print(f"uav-fly: {exc}", file=sys.stderr)
        return 2
    try:
        out = fly(args.scenario, args.instance, args.episode_seed, args.split, not args.realtime,
                  args.policy, args.weights, args.log_dir, args.timeout_s)
    except FileNotFoundError as exc:
        print(f"uav-fly: {exc}", file=sys.stderr)
        return 2
    sim = out.sim
    print(f"simulator: outcome={sim.get('outcome')} path_m={sim.get('path_length_m', float('nan')):.2f} "
          f"policy_sim_s={sim.get('episode_time_s', float('nan')):.1f}  (simulated seconds the policy flew)")
    print(f"companion: {out.companion_line} (exit {out.companion_rc}; flight_s: its wall-clock seconds in OFFBOARD"
          f"{', lockstep runs faster than real time' if not args.realtime else ''})")
    print(f"logs: {args.log_dir}" if args.log_dir is not None else
          "logs: not kept (the run's temporary folder is deleted; --log-dir DIR keeps flight.tlog and decisions.jsonl)")
    print(f"wall-clock: {out.wall_s:.1f} s for takeoff, flight and shutdown")
    return 0 if sim.get("outcome") == "goal" else 1


if __name__ == "__main__":
    raise SystemExit(main())
