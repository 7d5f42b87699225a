"""Lockstep: a decision advances only on the answer to its LiDAR frame (or the timeout), and a
run with the stand-in companion is deterministic and ends with the episode's outcome."""

from __future__ import annotations

import itertools
import json
import socket
import subprocess
import sys
import time
from pathlib import Path

import pytest
from pymavlink.dialects.v20 import common as mav

from companion.core import frames, wire
from simulator.flight import free_udp_port  # the launcher's helper: one definition
from simulator.world.scenarios import resolve, sample_episode, sample_layout

pytestmark = pytest.mark.slow
REPO = Path(__file__).resolve().parents[3]


def lockstep_episode(start_sim, tmp_path: Path, tag: str, scenario: str = "a", seed: int = 7) -> dict:
    """One lockstep episode with ``lockstep_responder --mode fly``; returns the outcome JSON."""
    mav, lidar = free_udp_port(), free_udp_port()
    cfg = resolve(scenario)
    ep = sample_episode(cfg, sample_layout(cfg, 0, "test"), 0, seed, "test")
    goal = frames.enu_to_ned(ep.goal_enu_m)
    ready = tmp_path / f"{tag}.ready"
    responder = subprocess.Popen(
        [sys.executable, "-m", "simulator.px4.lockstep_responder", "--mode", "fly", "--goal-ned", *map(str, goal),
         "--lidar", f"127.0.0.1:{lidar}", "--mavlink", f"udpin:127.0.0.1:{mav}", "--duration-s", "90",
         "--ready-file", str(ready)], cwd=REPO, stderr=subprocess.DEVNULL)
    try:
        deadline = time.monotonic() + 30
        while not ready.exists():
            assert time.monotonic() < deadline and responder.poll() is None, "responder did not start"
            time.sleep(0.05)
        outcome = tmp_path / f"{tag}.json"
        sim = start_sim("--scenario", scenario, "--episode-seed", str(seed), "--lockstep", "--exit-after-episode",
                        "--mavlink", f"udpout:127.0.0.1:{mav}", "--lidar-out", f"127.0.0.1:{lidar}",
                        "--outcome-json", str(outcome), "--log-level", "WARNING")
        sim.proc.wait(timeout=120)
        assert sim.proc.returncode == 0
        return json.loads(outcome.read_text())
    finally:
        responder.kill()
        responder.wait(timeout=10)


def test_lockstep_episode_is_deterministic(start_sim, tmp_path) -> None:
    a = lockstep_episode(start_sim, tmp_path, "first")
    b = lockstep_episode(start_sim, tmp_path, "second")
    assert a["outcome"] in ("goal", "collision", "timeout") and a["episode_started"]
    assert a["timing"]["lockstep_timeouts"] == 0
    # every frame but the last (sent as the episode ended) was answered
    assert a["timing"]["lockstep_answered"] == a["timing"]["lidar_frames"] - 1
    for key in ("outcome", "collision_kind", "decisions", "path_length_m", "final_position_enu_m", "sim_time_s"):
        assert a[key] == b[key], key
    assert a["decisions"] > 10 and a["path_length_m"] > 0.3  # it flew in OFFBOARD before it ended


def test_lockstep_waits_for_the_matching_answer(start_sim, tmp_path) -> None:
    mav_sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    mav_sock.bind(("127.0.0.1", 0))
    lidar_sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    lidar_sock.bind(("127.0.0.1", 0))
    timeout_s = 0.25
    start_sim("--scenario", "empty", "--lockstep", "--lockstep-timeout-s", str(timeout_s), "--mavlink",
              f"udpout:127.0.0.1:{mav_sock.getsockname()[1]}", "--lidar-out",
              f"127.0.0.1:{lidar_sock.getsockname()[1]}")
    packer = mav.MAVLink(None, srcSystem=1, srcComponent=191)
    lidar_sock.settimeout(30.0)

    def phase(seconds: float, answer) -> list[int]:
        """Receive frames for ``seconds``; answer each with time_boot_ms = answer(stamp_us)."""
        stamps = []
        end = time.monotonic() + seconds
        while time.monotonic() < end:
            lidar_sock.settimeout(max(0.01, end - time.monotonic()))
            try:
                data, _ = lidar_sock.recvfrom(65535)
            except TimeoutError:
                break
            frame = wire.decode(data)
            stamps.append(frame.stamp_us)
            if answer is not None:
                _, sim_addr = mav_sock.recvfrom(65535) if not sim_holder else (None, sim_holder[0])
                sim_holder[:] = [sim_addr]
                msg = mav.MAVLink_set_position_target_local_ned_message(answer(frame.stamp_us), 1, 1, 1, 0xDC7,
                                                                      *[0.0] * 11)
                mav_sock.sendto(msg.pack(packer), sim_addr)
        return stamps

    sim_holder: list = []
    try:
        first = lidar_sock.recvfrom(65535)  # the sim is up
        assert wire.decode(first[0]).stamp_us == 0
        wall = 1.5
        unanswered = phase(wall, None)
        wrong = phase(wall, lambda us: us // 1000 + 1)  # off by a millisecond: not an answer
        answered = phase(wall, lambda us: us // 1000)
    finally:
        mav_sock.close()
        lidar_sock.close()
    bound = wall / timeout_s + 2  # at most one decision per timeout without a matching answer
    assert len(unanswered) <= bound and len(wrong) <= bound, (len(unanswered), len(wrong))
    # consecutive frames are one decision apart in simulation time, whatever the wall clock did
    for stamps in (unanswered, wrong, answered):
        assert all(b - a == pytest.approx(33_333, abs=1) for a, b in itertools.pairwise(stamps))
    assert len(answered) > len(wrong)  # the matching answer released the steps early
