"""A large world's mission over MAVLink with the real processes: ``uav-sim --scenario large-a``
preloads the mission of its seed, ``companion --goal mission`` downloads it and flies its first
leg (18 m, past the training goals' 7 m) through the leg goal with the shipped policy, and a
ground station on uav-sim's second link sees the mission protocol as PX4 reports it:
MISSION_ITEM_REACHED for item 0 (the companion's, forwarded) before MISSION_CURRENT moves to
item 1. And ``uav-missions --transport inprocess,mavlink`` flying one whole mission both ways."""

from __future__ import annotations

import time
from pathlib import Path

import numpy as np
import pytest

from companion.core import frames
from simulator.flight import free_udp_port
from simulator.world.large_world import LARGE_PRESETS, sample_mission

from .hil import mavutil, spawn, stop

pytestmark = pytest.mark.slow
INSTANCE, SEED = 0, 0  # the test split's first mission of large-a; its first leg is 18.4 m


def test_the_first_leg_of_a_large_world_mission_is_flown_and_reported(tmp_path: Path) -> None:
    mission = sample_mission(LARGE_PRESETS["large-a"], INSTANCE, SEED, "test")
    mav, lidar, gcs_port = free_udp_port(), free_udp_port(), free_udp_port()
    gcs = mavutil.mavlink_connection(f"udpin:127.0.0.1:{gcs_port}", source_system=255, source_component=190,
                                     dialect="common")
    sim = spawn("uav-sim", "--scenario", "large-a", "--instance", str(INSTANCE), "--episode-seed", str(SEED),
                "--lockstep", "--mavlink", f"udpout:127.0.0.1:{mav}", "--gcs", f"udpout:127.0.0.1:{gcs_port}",
                "--lidar-out", f"127.0.0.1:{lidar}", "--log-level", "INFO", log=tmp_path / "sim.log")
    comp = spawn("companion", "--connect", f"udpin:127.0.0.1:{mav}", "--lidar", f"udp:127.0.0.1:{lidar}",
                 "--goal", "mission", "--geofence-radius", "45", "--takeoff", "--log-dir", str(tmp_path / "logs"),
                 log=tmp_path / "companion.log")
    seen: list[tuple[str, int, int]] = []
    position = None
    try:
        deadline, next_hb = time.monotonic() + 240.0, 0.0
        while time.monotonic() < deadline and comp.poll() is None:
            if time.monotonic() >= next_hb:  # a ground station's heartbeat: uav-sim forwards broadcasts to it
                gcs.mav.heartbeat_send(6, 8, 0, 0, 0)
                next_hb = time.monotonic() + 1.0
            m = gcs.recv_match(type=["MISSION_CURRENT", "MISSION_ITEM_REACHED", "LOCAL_POSITION_NED"],
                               blocking=True, timeout=0.5)
            if m is None:
                continue
            if m.get_type() == "LOCAL_POSITION_NED":
                position = np.array([m.x, m.y, m.z])
                continue
            key = (m.get_type(), int(m.seq), m.get_srcComponent())
            if not seen or seen[-1] != key:
                seen.append(key)
            if key == ("MISSION_CURRENT", 1, 1):
                break
    finally:
        stop(comp)
        stop(sim)
        gcs.close()
    logs = (tmp_path / "companion.log").read_text()[-3000:] + (tmp_path / "sim.log").read_text()[-3000:]
    assert ("MISSION_CURRENT", 1, 1) in seen, (seen, logs)
    reached = seen.index(("MISSION_ITEM_REACHED", 0, 191))  # from the companion (onboard computer)
    assert seen.index(("MISSION_CURRENT", 0, 1)) < reached < seen.index(("MISSION_CURRENT", 1, 1)), seen
    item0 = frames.enu_to_ned(mission.items_enu_m[0])
    assert position is not None and np.hypot(*(position[:2] - item0[:2])) < 1.0, (position, item0)
    sim_log = (tmp_path / "sim.log").read_text()
    assert "event=mission_leg_reached leg=0" in sim_log  # uav-sim scored the same leg as reached
    assert "scenario=large-a" in sim_log and "mission_ned=" in sim_log


def test_uav_missions_flies_a_mission_in_both_transports_and_reports_their_agreement(tmp_path: Path) -> None:
    import csv
    import io
    import json

    from policies.commands import uav_missions

    out = io.StringIO()
    rc = uav_missions.main(["--methods", "proposed", "--scenarios", "large-a", "--missions", "1", "--instances", "1",
                            "--workers", "1", "--transport", "inprocess,mavlink", "--no-progress",
                            "--out", str(tmp_path)], out=out)
    assert rc == 0, out.getvalue()
    with open(tmp_path / "missions.csv", newline="") as f:
        rows = {r["transport"]: r for r in csv.DictReader(f)}
    assert set(rows) == {"inprocess", "mavlink"}
    for r in rows.values():
        assert (r["scenario"], r["instance"], r["seed"], r["legs"]) == ("large-a", "0", "0", "3")
        assert r["outcome"] in ("goal", "collision", "geofence", "timeout"), r
        assert len(r["leg_outcomes"].split(",")) == int(r["legs_begun"]) >= 1
    (agree,) = json.loads((tmp_path / "summary.json").read_text())["agreement"]
    same = (rows["inprocess"]["outcome"], rows["inprocess"]["legs_completed"]) == \
        (rows["mavlink"]["outcome"], rows["mavlink"]["legs_completed"])
    ok = {t: float(r["outcome"] == "goal") for t, r in rows.items()}
    assert agree == {"method": "proposed", "scenario": "large-a", "missions": 1, "agreement": float(same),
                     "success": ok, "only": {"inprocess": int(ok["inprocess"] > ok["mavlink"]),
                                             "mavlink": int(ok["mavlink"] > ok["inprocess"])},
                     "mcnemar_p": 1.0}
    assert "success proposed large-a: inprocess" in out.getvalue() and "exact McNemar p = 1" in out.getvalue()
    assert "agreement proposed large-a: the same outcome and legs reached in both transports" in out.getvalue()
