"""One simulated flight as two processes, ``uav-sim`` and ``companion``, over MAVLink UDP on
loopback — the hardware-in-the-loop layout, with the simulator standing in for PX4 — and its
outcome. ``uav-fly`` (:mod:`simulator.commands.uav_fly`), ``uav-soak``, ``uav-sim-bench`` and
``uav-eval --transport mavlink`` fly through it.

The goal handed to the companion (local NED) is the scenario episode's goal; the
companion arms, takes off, streams setpoints, switches to OFFBOARD and flies there. In lockstep
uav-sim starts once the companion listens on both ports, so the simulation's first frame and
heartbeat reach it and simulation time starts with the companion. In a large
world (``large-a``, ``large-d``) the episode is a 3-leg mission: uav-sim preloads it and the
companion flies it with ``--goal mission`` (its geofence widened to the world's), leg by leg.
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

from companion.core import frames
from simulator.world.large_world import LARGE_PRESETS
from simulator.world.scenarios import PRESETS, resolve, sample_episode, sample_layout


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


def _udp_ports_bound() -> set[int] | None:
    """Local ports of this machine's UDP sockets (Linux ``/proc/net/udp``), None where unknown."""
    try:
        lines = Path("/proc/net/udp").read_text().splitlines()[1:]
    except OSError:
        return None
    return {int(line.split()[1].rsplit(":", 1)[1], 16) for line in lines if line.strip()}


def wait_listening(proc: subprocess.Popen, ports: tuple[int, ...], timeout_s: float) -> bool:
    """Wait until UDP sockets are bound on all ``ports`` (True), ``proc`` exits or ``timeout_s``
    pass, or the ports cannot be seen (False)."""
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline and proc.poll() is None:
        bound = _udp_ports_bound()
        if bound is None:
            return False
        if set(ports) <= bound:
            return True
        time.sleep(0.05)
    return False


#: how long a lockstep flight waits for the companion to listen before starting uav-sim (s)
COMPANION_START_S = 60.0

#: wall-clock limits of one flight (s): an arena episode, and a mission (three legs of up to 143 s
#: each, flown in lockstep on a loaded machine)
EPISODE_TIMEOUT_S = 300.0
MISSION_TIMEOUT_S = 1800.0


@dataclass(frozen=True)
class FlightOutcome:
    sim: dict
    companion_rc: int
    companion_line: str
    wall_s: float


def fly(scenario: str, instance: int, episode_seed: int, split: str = "test", lockstep: bool = True,
        policy: str = "proposed", weights: str | None = None, log_dir: Path | None = None,
        timeout_s: float | None = None, extra_sim: list[str] | None = None,
        extra_companion: list[str] | None = None) -> FlightOutcome:
    """Run one HIL episode (or a large world's mission) end to end and collect both processes'
    views of it; ``timeout_s`` None: EPISODE_TIMEOUT_S, a mission MISSION_TIMEOUT_S."""
    large = LARGE_PRESETS.get(scenario)
    if timeout_s is None:
        timeout_s = MISSION_TIMEOUT_S if large is not None else EPISODE_TIMEOUT_S
    mav_port, lidar_port = free_udp_port(), free_udp_port()
    work = Path(tempfile.mkdtemp(prefix="uav-fly-"))
    outcome_json = work / "outcome.json"
    if large is not None:  # the mission uav-sim preloads, inside the world's geofence
        goal_args = ["--goal", "mission", "--geofence-radius", f"{large.geofence_m:g}"]
    else:
        goal = episode_goal_ned(scenario, instance, episode_seed, split)
        goal_args = ["--goal=" + ",".join(f"{v:.4f}" for v in goal)]
    sim_cmd = [*_exe("uav-sim"), "--scenario", scenario, "--instance", str(instance),
               "--episode-seed", str(episode_seed), "--split", split,
               "--mavlink", f"udpout:127.0.0.1:{mav_port}", "--lidar-out", f"127.0.0.1:{lidar_port}",
               "--outcome-json", str(outcome_json), "--exit-after-episode", "--log-level", "WARNING",
               *(["--lockstep"] if lockstep else []), *(extra_sim or [])]
    comp_cmd = [*_exe("companion"), "--connect", f"udpin:127.0.0.1:{mav_port}",
                "--lidar", f"udp:127.0.0.1:{lidar_port}", *goal_args, "--takeoff", "--policy", policy,
                "--log-level", "WARNING",
                *(["--weights", weights] if weights else []),
                *(["--log-dir", str(log_dir)] if log_dir else []), *(extra_companion or [])]
    env = {**os.environ, "MAVLINK20": "1"}
    t0 = time.monotonic()
    comp = subprocess.Popen(comp_cmd, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, env=env)
    if lockstep:  # the sim's first frame and heartbeat find the companion listening
        wait_listening(comp, (mav_port, lidar_port), COMPANION_START_S)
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
#: the large worlds, whose episode is a mission flown with ``companion --goal mission``
MISSION_SCENARIOS = sorted(LARGE_PRESETS)
