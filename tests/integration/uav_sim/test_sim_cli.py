"""The uav-sim command line: help, config errors that name the field, SIGINT writes "aborted"."""

from __future__ import annotations

import json
import signal
import socket
import subprocess
import sys
import time
from pathlib import Path

from companion.core import wire

REPO = Path(__file__).resolve().parents[3]


def run_sim(*args: str, timeout_s: float = 60.0) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "simulator.commands.uav_sim", *args], cwd=REPO, capture_output=True,
                          text=True, timeout=timeout_s)


def test_help_names_the_main_flags() -> None:
    r = run_sim("--help")
    assert r.returncode == 0
    for flag in ("--scenario", "--mavlink", "--gcs", "--lidar-out", "--lockstep", "--lockstep-timeout-s", "--speed",
                 "--outcome-json", "--exit-after-episode", "--config", "--split"):
        assert flag in r.stdout


def test_bad_config_fails_at_start_naming_the_field(tmp_path) -> None:
    cfg = tmp_path / "sim.toml"
    cfg.write_text('[timing]\nlockstep = true\nbogus = 1\n\n[autopilot.params]\nMPC_XY_VEL_MAX = -3\n')
    r = run_sim("--config", str(cfg))
    assert r.returncode == 2
    assert "sim.timing.bogus: unknown key" in r.stderr
    assert "sim.autopilot.params" in r.stderr and "MPC_XY_VEL_MAX" in r.stderr
    r = run_sim("--mavlink", "tcp:1.2.3.4:5")
    assert r.returncode == 2 and "sim.links.mavlink" in r.stderr
    r = run_sim("--speed", "0")
    assert r.returncode == 2 and "sim.timing.speed" in r.stderr
    r = run_sim("--scenario", "empty", "--episodes", "3")
    assert r.returncode == 2 and "sim.episode" in r.stderr and "free flight" in r.stderr
    r = run_sim("--episodes", "-1")
    assert r.returncode == 2 and "sim.episode.episodes" in r.stderr


def test_sigint_writes_an_aborted_outcome(tmp_path) -> None:
    lidar = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    lidar.bind(("127.0.0.1", 0))
    lidar.settimeout(30.0)
    outcome = tmp_path / "out.json"
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind(("127.0.0.1", 0))
        mav_port = s.getsockname()[1]
    p = subprocess.Popen([sys.executable, "-m", "simulator.commands.uav_sim", "--scenario", "b", "--episode-seed", "3",
                          "--mavlink", f"udpout:127.0.0.1:{mav_port}", "--lidar-out",
                          f"127.0.0.1:{lidar.getsockname()[1]}", "--outcome-json", str(outcome)], cwd=REPO,
                         stderr=subprocess.PIPE, text=True)
    try:
        frame = wire.decode(lidar.recvfrom(65535)[0])  # running: the first LiDAR frame is out
        assert frame.sequence == 0 and frame.ranges_m.shape == (5, 216)
        time.sleep(0.5)
        p.send_signal(signal.SIGINT)
        _, err = p.communicate(timeout=20)
    finally:
        if p.poll() is None:
            p.kill()
        lidar.close()
    assert p.returncode == 130  # interrupted, as the companion and uav-eval exit on Ctrl-C
    out = json.loads(outcome.read_text())
    assert out["outcome"] == "aborted" and out["stop_reason"] == "signal SIGINT"
    assert out["scenario"] == "b" and out["episode_seed"] == 3 and not out["episode_started"]
    assert "event=config" in err  # the resolved config is logged at start
