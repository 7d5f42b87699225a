"""A real uav-sim and companion: a goal or a mission item outside the geofence is refused with
exit 2 and the vehicle never arms (the sim's heartbeats on a ground-station link, its texts and
its outcome show it)."""

from __future__ import annotations

import contextlib
import json
import os
import signal
import subprocess
import threading
import time
from pathlib import Path

from pymavlink import mavutil

from .hil import BIN, Gcs, free_port, spawn, stop

MAV_MODE_FLAG_SAFETY_ARMED = 128


def _watch(gcs: Gcs, seen: dict, stop_event: threading.Event) -> None:
    while not stop_event.is_set():
        m = gcs.conn.recv_match(type=["HEARTBEAT", "STATUSTEXT"], blocking=True, timeout=0.2)
        if m is None or m.get_srcSystem() != 1 or m.get_srcComponent() != 1:
            continue
        if m.get_type() == "HEARTBEAT":
            seen["heartbeats"] += 1
            seen["armed"] |= bool(m.base_mode & MAV_MODE_FLAG_SAFETY_ARMED)
        else:
            seen["texts"].append(m.text)


def _companion(*args: str) -> subprocess.CompletedProcess:
    return subprocess.run([str(BIN / "companion"), "--takeoff", "--policy", "goal-shield", "--log-level",
                           "WARNING", *args], capture_output=True, text=True, timeout=60,
                          env={**os.environ, "MAVLINK20": "1"})


def test_a_goal_or_mission_outside_the_geofence_is_refused_and_nothing_arms(tmp_path: Path) -> None:
    mav, lidar, gcs_port = free_port(), free_port(), free_port()
    outcome = tmp_path / "outcome.json"
    sim = spawn("uav-sim", "--scenario", "a", "--episode-seed", "7", "--goal-mission", "--mavlink",
                f"udpout:127.0.0.1:{mav}", "--gcs", f"udpout:127.0.0.1:{gcs_port}", "--lidar-out",
                f"127.0.0.1:{lidar}", "--outcome-json", str(outcome), log=tmp_path / "sim.log")
    gcs = Gcs(gcs_port)
    seen: dict = {"heartbeats": 0, "armed": False, "texts": []}
    done = threading.Event()
    watcher = None
    try:
        gcs.heartbeat(timeout_s=30.0)
        gcs.conn.mav.heartbeat_send(mavutil.mavlink.MAV_TYPE_GCS, mavutil.mavlink.MAV_AUTOPILOT_INVALID, 0, 0, 0)
        watcher = threading.Thread(target=_watch, args=(gcs, seen, done), daemon=True)
        watcher.start()
        link = ["--connect", f"udpin:127.0.0.1:{mav}", "--lidar", f"udp:127.0.0.1:{lidar}"]
        t0 = time.monotonic()
        far = _companion(*link, "--goal", "1e9,0,-2")
        far_s = time.monotonic() - t0
        assert far.returncode == 2, far.stderr
        assert "--goal" in far.stderr and "geofence_radius_m" in far.stderr and "Traceback" not in far.stderr
        # the sim's preloaded mission (the episode goal, > 3.5 m from the origin) against a 1 m fence
        fence = tmp_path / "fence.toml"
        fence.write_text("[mission]\ngeofence_radius_m = 1.0\n")
        t0 = time.monotonic()
        mission = _companion(*link, "--goal", "mission", "--config", str(fence))
        mission_s = time.monotonic() - t0
        assert mission.returncode == 2, mission.stderr + mission.stdout
        assert "outcome=refused" in mission.stdout and "mission item 0" in mission.stdout, mission.stdout
        time.sleep(1.2)  # one more sim heartbeat after the companion's end
    finally:
        done.set()
        if watcher is not None:
            watcher.join(timeout=2.0)
        gcs.close()
        if sim.poll() is None:
            sim.send_signal(signal.SIGINT)
            with contextlib.suppress(subprocess.TimeoutExpired):
                sim.wait(timeout=20)
        stop(sim)
    print(f"refused: --goal in {far_s:.2f} s, the mission in {mission_s:.2f} s; sim heartbeats {seen['heartbeats']}")
    assert seen["heartbeats"] >= 2 and not seen["armed"], seen
    assert not [t for t in seen["texts"] if "Armed" in t], seen["texts"]
    out = json.loads(outcome.read_text())
    assert out["outcome"] == "aborted" and not out["episode_started"] and out["stop_reason"] == "signal SIGINT"
