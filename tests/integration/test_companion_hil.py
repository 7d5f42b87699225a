"""companion + uav-sim as real processes over loopback MAVLink: flight, watchdogs, bad input."""

from __future__ import annotations

import json
import re
import subprocess
import sys
import time
from datetime import datetime
from pathlib import Path

import numpy as np
import pytest

from companion.core import px4, wire
from companion.core.spec import LIDAR
from simulator.flight import fly

from .hil import hil

pytestmark = pytest.mark.slow

GOAL = "2.5,0,-2"  # 2.5 m north of the empty arena's centre, 2 m up


def _wait_offboard(h: dict, timeout_s: float = 40.0) -> None:
    h["gcs"].heartbeat()
    h["gcs"].wait_mode(px4.OFFBOARD, timeout_s)


def _result(h: dict, timeout_s: float) -> tuple[int, dict]:
    rc = h["companion"].wait(timeout=timeout_s)
    return rc, json.loads((h["tmp"] / "result.json").read_text())


@pytest.mark.ci  # the slow group's representative in the default run
def test_full_flight_to_goal_lockstep_with_logs(tmp_path: Path) -> None:
    # scenario a, instance 0, episode 2: the goal-shield baseline reaches the goal in-process
    out = fly("a", 0, 2, policy="goal-shield", log_dir=tmp_path, timeout_s=180)
    assert out.sim["outcome"] == "goal", out
    assert out.companion_rc == 0 and out.companion_line.startswith("outcome=goal")
    rows = [json.loads(line) for line in (tmp_path / "decisions.jsonl").read_text().splitlines()]
    # lockstep: one row per frame from the first OFFBOARD one on, no frame skipped (a frame a
    # watchdog answered with zero velocity is a row too: on a starved machine the state can age
    # past 100 ms of wall clock between two lockstep frames) ...
    seqs = [r["seq"] for r in rows]
    assert seqs == list(range(seqs[0], seqs[0] + len(seqs)))
    # ... so one per simulated decision, less the zero-velocity answers to the frames that came
    # before the companion saw the OFFBOARD heartbeat (one here; CI, starved, has seen two)
    assert 0 <= out.sim["decisions"] - len(rows) <= 4, out.sim["timing"]
    ok = [r for r in rows if r["watchdog"] == "ok"]
    assert len(ok) >= 0.95 * len(rows) and all(r["watchdog"] in ("ok", "stale") for r in rows)
    assert all(r["action"] is None and r["velocity_ned_m_s"] == [0.0, 0.0, 0.0] for r in rows if r not in ok)
    assert all(np.linalg.norm(r["velocity_ned_m_s"]) <= 0.6 + 1e-4 for r in rows)  # log keeps 5 decimals
    # each decision on the LOCAL_POSITION_NED of its frame's own tick (the link caught up on the
    # frame), not a sample a frame or two older (tests/integration/test_lockstep_repeats.py: the
    # same episode twice gives the same decisions)
    assert all(r["state_ms"] == r["stamp_us"] // 1000 for r in rows)
    # the tlog is a standard one: pymavlink's mavlogdump reads it back
    dump = subprocess.run([str(Path(sys.executable).parent / "mavlogdump.py"), "--types",
                           "SET_POSITION_TARGET_LOCAL_NED,HEARTBEAT", str(tmp_path / "flight.tlog")],
                          capture_output=True, text=True, timeout=120)
    assert dump.returncode == 0
    assert dump.stdout.count("SET_POSITION_TARGET_LOCAL_NED") >= len(rows)
    assert "HEARTBEAT" in dump.stdout


def test_lidar_loss_zero_velocity_then_hold(tmp_path: Path) -> None:
    with hil(tmp_path, goal="4.5,0,-2", companion_args=("--policy", "goal-shield")) as h:
        _wait_offboard(h)
        time.sleep(1.0)
        h["relay"].forwarding = False
        t0 = time.monotonic()
        rc, res = _result(h, 10)
        took = time.monotonic() - t0
        assert rc == 6 and res["outcome"] == "lidar_lost", res
        # the watchdog's own clock: Hold asked for once the last frame is lidar_hold_s (1 s) old;
        # the process's exit after it is bounded loosely (a loaded machine schedules it late)
        age = float(re.search(r"no LiDAR frame for ([0-9.]+) s", res["reason"]).group(1))
        assert 1.0 <= age < 2.0, res["reason"]
        assert 0.9 < took < 10.0
        assert res["stats"]["zero_setpoints"] > 0  # the graded stage before Hold
        h["gcs"].wait_mode(px4.AUTO_LOITER, 3.0)


def test_sim_killed_companion_stops_and_exits(tmp_path: Path) -> None:
    with hil(tmp_path, goal="4.5,0,-2", companion_args=("--policy", "goal-shield")) as h:
        _wait_offboard(h)
        h["sim"].kill()
        t_kill = time.time()
        t0 = time.monotonic()
        rc, res = _result(h, 15)
        exited = time.monotonic() - t0
        # LiDAR, state and heartbeat all stop at once: whichever watchdog fires first
        # (LiDAR/state at 1 s, heartbeat at 3 s) ends the flight with its reason
        assert rc in (6, 7) and res["outcome"] in ("lidar_lost", "state_lost", "link_lost"), res
        # detected (and commanding stopped) within 3 s of the kill, by the companion's own log
        # clock; then it asks a dead autopilot for Hold for up to command_timeout_s x retries
        log = (h["tmp"] / "companion.log").read_text()
        (stamp,) = re.findall(r"^(\S+ \S+) INFO companion.service.control event=stopping outcome=", log, re.M)
        detected = datetime.strptime(stamp, "%Y-%m-%d %H:%M:%S,%f").timestamp() - t_kill
        assert 0.9 <= detected <= 3.0, detected
        assert exited <= detected + 3.0 + 2.0, (exited, detected)


def test_pilot_mode_switch_makes_companion_yield(tmp_path: Path) -> None:
    with hil(tmp_path, goal="4.5,0,-2", companion_args=("--policy", "goal-shield")) as h:
        _wait_offboard(h)
        time.sleep(0.5)
        h["gcs"].set_mode(px4.AUTO_LOITER)
        rc, res = _result(h, 10)
        assert rc == 5 and res["outcome"] == "yielded", res
        # it never takes the vehicle back: Hold stays for the next 2 s
        gcs = h["gcs"]
        gcs.drain()
        t_end = time.monotonic() + 2.0
        while time.monotonic() < t_end:
            m = gcs.conn.recv_match(type="HEARTBEAT", blocking=True, timeout=0.5)
            if m is not None and m.get_srcComponent() == 1:
                assert m.custom_mode == px4.AUTO_LOITER


def test_hostile_lidar_stream_is_survived(tmp_path: Path) -> None:
    wire_rays = LIDAR.n_layers * LIDAR.rays_per_layer
    counter = {"n": 0}

    def mutate(data: bytes) -> list[bytes]:
        counter["n"] += 1
        n = counter["n"]
        if n % 29 == 0:  # every ray invalid: an unusable scan, answered with zero velocity
            f = wire.decode(data)
            return [wire.encode(np.full_like(f.ranges_or_max(), np.nan), f.sequence, f.stamp_us, f.yaw_ned_rad)]
        if n % 7 == 0:  # NaN and negative rays (wire: invalid), re-encoded with the same sequence
            f = wire.decode(data)
            r = f.ranges_or_max()
            r[:, ::9] = np.nan
            r[2, 5:9] = -1.0
            return [wire.encode(r, f.sequence, f.stamp_us, f.yaw_ned_rad)]
        if n % 11 == 0:
            return [data[: len(data) // 2], data]  # a truncated copy first
        if n % 13 == 0:
            return [b"\x00garbage" * 20, data]
        if n % 17 == 0:
            return []  # dropped: a sequence gap
        if n % 19 == 0:
            return [data, data]  # duplicate
        if n % 23 == 0:  # all-zero ranges: on the wire 0 is "no return", i.e. nothing within range
            f = wire.decode(data)
            return [wire.encode(np.zeros_like(f.ranges_or_max()), f.sequence, f.stamp_us, f.yaw_ned_rad)]
        return [data]

    with hil(tmp_path, goal=GOAL, companion_args=("--policy", "goal-shield")) as h:
        _wait_offboard(h)
        h["relay"].mutate = mutate
        rc, res = _result(h, 60)
        assert rc == 0 and res["outcome"] == "goal", res
        st = res["stats"]
        assert st["decode_errors"] >= 2
        assert st["out_of_order"] >= 1
        assert st["missing"] >= 1
        assert st["invalid_rays"] > 0
        assert st["unusable_frames"] >= 1
        assert h["sim"].poll() is None  # the sim is still running too
        assert counter["n"] >= 29
        # the decisions log keeps the unusable scans' zero-velocity answers as rows of their own
        rows = [json.loads(line) for line in (h["tmp"] / "logs" / "decisions.jsonl").read_text().splitlines()]
        invalid = [r for r in rows if r["watchdog"] == "invalid"]
        assert len(invalid) == st["unusable_frames"]
        assert all(r["invalid_rays"] == wire_rays and r["velocity_ned_m_s"] == [0.0, 0.0, 0.0] for r in invalid)


def test_an_ablation_flies_over_mavlink_as_it_does_in_process() -> None:
    """uav-eval --transport mavlink runs a learned variant through the real companion with its
    own weights and observation (no-stack: one LiDAR frame): the same episode, the same outcome.
    (The HIL episode starts after a real takeoff, so its first state differs from the env's by
    millimetres; a shielded policy absorbs that, the no-shield one can diverge from it, seen
    under CPU load: it is checked for what it must show instead, below.)"""
    import io

    from policies.commands.uav_eval import main

    out = io.StringIO()
    rc = main(["--methods", "no-stack", "--transport", "inprocess,mavlink", "--scenarios", "a",
               "--instances", "1", "--episodes", "1", "--workers", "1", "--no-progress", "--json", "-"], out=out)
    assert rc == 0
    text = out.getvalue()
    rows, _ = json.JSONDecoder().raw_decode(text[text.index("["):])  # the summary rows; text follows
    by = {r["transport"]: r for r in rows}
    assert set(by) == {"inprocess", "mavlink"}
    assert by["inprocess"]["success_rate"] == by["mavlink"]["success_rate"] == 1.0
    assert by["inprocess"]["path_length_m"] == pytest.approx(by["mavlink"]["path_length_m"], abs=0.05)


def test_the_no_shield_ablation_flies_over_mavlink_without_the_shield(tmp_path: Path) -> None:
    """uav-eval's mavlink transport hands the no-shield weights to the companion with
    --no-shield: every decision it logs is the policy's velocity, uncorrected."""
    from policies.evaluation.runs import _companion_args
    from policies.runtime.runner import WEIGHTS_DIR

    policy, weights, extra = _companion_args("no-shield", None)
    assert weights == str(WEIGHTS_DIR / "no-shield.safetensors") and extra == ["--no-shield"]
    out = fly("a", 0, 0, policy=policy, weights=weights, log_dir=tmp_path, extra_companion=extra)
    assert out.sim["episode_started"] and out.sim["decisions"] > 100, out
    rows = [json.loads(line) for line in (tmp_path / "decisions.jsonl").read_text().splitlines()]
    flown = [r for r in rows if r["watchdog"] == "ok"]
    assert len(flown) > 100
    assert all(r["shield_correction_m_s"] == 0.0 and r["shield_sectors"] == 0 for r in flown)


def test_a_degraded_lidar_over_the_wire(tmp_path: Path) -> None:
    """uav-sim --lidar-invalid/--lidar-noise corrupts the streamed scans as the env does
    (simulator.world.perturb): invalid rays reach the companion as the wire's invalid code, it counts
    and holds them (a scan over 20 % invalid would be hovered through), and flies on them."""
    out = fly("a", 0, 7, log_dir=tmp_path, extra_sim=["--lidar-invalid", "0.1", "--lidar-noise", "0.02"])
    assert out.sim["lidar_faults"] == {"noise_m": 0.02, "dropout": 0.0, "invalid": 0.1}, out
    assert out.sim["episode_started"] and out.sim["decisions"] > 100, out
    rows = [json.loads(line) for line in (tmp_path / "decisions.jsonl").read_text().splitlines()]
    flown = [r for r in rows if r["watchdog"] == "ok"]
    assert len(flown) > 100
    rays = np.array([r["invalid_rays"] for r in flown])
    assert 80 < rays.mean() < 136 and rays.min() > 40  # 10 % of 1,080: 108 ± 10 a scan
    assert out.companion_line.startswith("outcome=")
