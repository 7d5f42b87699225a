"""Back-to-back episodes (``uav-sim --episodes``, ``companion --flights``) and the ``uav-soak``
harness, with both real processes over loopback UDP."""

from __future__ import annotations

import json
import os
import subprocess
from pathlib import Path

import pytest

from .hil import BIN, finish, free_port, spawn

pytestmark = pytest.mark.slow


def test_three_episodes_back_to_back_in_one_pair_of_processes(tmp_path: Path) -> None:
    mav, lidar = free_port(), free_port()
    sim = spawn("uav-sim", "--scenario", "a", "--instance", "0", "--episode-seed", "7", "--episodes", "3",
                "--goal-mission", "--lockstep", "--mavlink", f"udpout:127.0.0.1:{mav}", "--lidar-out",
                f"127.0.0.1:{lidar}", "--outcome-json", str(tmp_path / "sim.json"), "--exit-after-episode",
                log=tmp_path / "sim.log")
    comp = spawn("companion", "--connect", f"udpin:127.0.0.1:{mav}", "--lidar", f"udp:127.0.0.1:{lidar}",
                 "--goal", "mission", "--takeoff", "--flights", "3", "--result-json", str(tmp_path / "comp.json"),
                 log=tmp_path / "comp.log")
    finish(comp, sim)
    s = json.loads((tmp_path / "sim.json").read_text())
    c = json.loads((tmp_path / "comp.json").read_text())
    eps = s["episodes"]["list"]
    assert [e["episode_seed"] for e in eps] == [7, 8, 9]  # each reset moves on to the next seed
    assert c["flights"]["flown"] == 3 and not c["flights"]["interrupted"]
    # every flight ended on the episode the simulator scored (a goal here, or its announced end)
    assert [f["outcome"] for f in c["flights"]["list"]] == [e["outcome"] for e in eps]
    log = (tmp_path / "comp.log").read_text()
    assert log.count("event=phase from=wait_disarmed to=arm") == 2
    assert "Traceback" not in log and "Traceback" not in (tmp_path / "sim.log").read_text()
    assert (comp.returncode == 0) == all(e["outcome"] == "goal" for e in eps)


def test_uav_soak_reports_memory_late_ticks_and_errors(tmp_path: Path) -> None:
    r = subprocess.run([str(BIN / "uav-soak"), "--minutes", "0.75", "--warmup-s", "15", "--sample-s", "1",
                        "--out", str(tmp_path)], capture_output=True, text=True, timeout=180,
                       env={**os.environ, "MAVLINK20": "1"})
    rep = json.loads((tmp_path / "soak.json").read_text())
    assert rep["checks"]["ran_to_the_end"] and rep["checks"]["no_errors"], (r.stdout, rep["errors"])
    assert rep["episodes"]["finished"] >= 1 and rep["flights"]["flown"] >= 1
    for name in ("uav-sim", "companion"):
        m = rep["memory"][name]
        assert m["warm_mb"] > 50 and m["growth_mb"] >= 0  # real processes, sampled after warm-up
        assert m["start_t_s"] >= 1 and m["start_mb"] > 5  # a running interpreter, not the fork
        assert rep["checks"]["memory"] == (max(v["growth_mb"] for v in rep["memory"].values()) <= 20)
    assert rep["ticks"] > 0.75 * 60 * 240 * 0.8 and 0 <= rep["late_tick_fraction"] < 1
    # late ticks are reported, not asserted: a loaded CI machine is not a flight computer
    assert rep["passed"] == all(rep["checks"].values())
    assert (r.returncode == 0) == rep["passed"]
    rows = (tmp_path / "memory.csv").read_text().splitlines()
    assert rows[0] == "t_s,uav_sim_rss_mb,companion_rss_mb" and len(rows) > 30
