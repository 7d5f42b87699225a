"""``companion --goal mission`` over real processes: a ground station (MAVSDK 4.x) uploads a
mission to uav-sim, the companion downloads it and flies its waypoints in order, setting the
current item as it goes; a new mission uploaded in flight moves the goal (paper Fig. 13)."""

from __future__ import annotations

import asyncio
import json
from pathlib import Path

import numpy as np
import pytest

mavsdk = pytest.importorskip("mavsdk.asyncio")
from mavsdk.asyncio import ComponentType, Configuration, Mavsdk  # noqa: E402
from mavsdk.asyncio.plugins.mission_raw import MissionItem, MissionRawAsync  # noqa: E402
from mavsdk.asyncio.plugins.telemetry import TelemetryAsync  # noqa: E402

from companion.core.frames import ned_to_geodetic  # noqa: E402
from simulator.flight import free_udp_port  # noqa: E402
from simulator.px4.sim_config import AutopilotConfig  # noqa: E402

from .hil import spawn, stop, until  # noqa: E402

pytestmark = pytest.mark.slow
ORIGIN = AutopilotConfig()
ALT_M = 2.0
FRAME_GLOBAL_RELATIVE_ALT_INT, NAV_WAYPOINT = 6, 16


def _items(points_ne: list[tuple[float, float]]) -> list[MissionItem]:
    out = []
    for seq, (n, e) in enumerate(points_ne):
        lat, lon, _ = ned_to_geodetic(np.array([n, e, 0.0]), ORIGIN.origin_lat_deg, ORIGIN.origin_lon_deg,
                                      ORIGIN.origin_alt_amsl_m)
        out.append(MissionItem(seq, FRAME_GLOBAL_RELATIVE_ALT_INT, NAV_WAYPOINT, int(seq == 0), 1, 0.0, 0.0, 0.0,
                               float("nan"), round(lat * 1e7), round(lon * 1e7), ALT_M, 0))
    return out


async def _scenario(gcs_port: int, start_companion) -> dict:
    seen: dict = {}
    cfg = Configuration.create_with_component_type(ComponentType.GROUND_STATION)
    async with Mavsdk(cfg) as m:
        await m.add_any_connection(f"udpin://127.0.0.1:{gcs_port}")
        system = await m.first_autopilot(timeout_s=30.0)
        assert system is not None
        mission, tel = MissionRawAsync(system), TelemetryAsync(system)
        await mission.upload_mission(_items([(2.0, 0.0), (2.0, 2.0)]))
        down = await mission.download_mission()
        seen["downloaded"] = [(i.seq, i.x, i.y, i.z) for i in down]
        proc = start_companion()
        # the companion reaches item 0 and moves the autopilot's current item to 1
        prog = await until(lambda: _progress_at_least(mission, 1), 60.0, 0.2)
        assert prog is not None, "the companion never advanced the current mission item"
        seen["current_after_first"] = prog
        # a new mission in flight: one waypoint somewhere else
        await mission.upload_mission(_items([(-1.5, -1.5)]))
        rc = await asyncio.get_running_loop().run_in_executor(None, lambda: proc.wait(timeout=90))
        seen["rc"] = rc
        pos = (await tel.position_velocity_ned()).position
        seen["final_ne"] = (pos.north_m, pos.east_m)
    return seen


async def _progress_at_least(mission, seq: int):
    p = await mission.mission_progress()
    return p.current if p.current >= seq else None


def test_mavsdk_upload_companion_flies_it_and_follows_a_new_mission(tmp_path: Path) -> None:
    mav, lidar, gcs = free_udp_port(), free_udp_port(), free_udp_port()
    sim = spawn("uav-sim", "--scenario", "empty", "--mavlink", f"udpout:127.0.0.1:{mav}",
                "--gcs", f"udpout:127.0.0.1:{gcs}", "--lidar-out", f"127.0.0.1:{lidar}", "--log-level", "INFO",
                log=tmp_path / "sim.log")
    procs = []

    def start_companion():
        procs.append(spawn("companion", "--connect", f"udpin:127.0.0.1:{mav}", "--lidar", f"udp:127.0.0.1:{lidar}",
                           "--goal", "mission", "--takeoff", "--policy", "goal-shield",
                           "--result-json", str(tmp_path / "result.json"), log=tmp_path / "companion.log"))
        return procs[-1]

    try:
        seen = asyncio.run(_scenario(gcs, start_companion))
    finally:
        for p in procs:
            stop(p)
        stop(sim)
    assert [s for s, *_ in seen["downloaded"]] == [0, 1]
    assert seen["rc"] == 0, (tmp_path / "companion.log").read_text()[-3000:]
    result = json.loads((tmp_path / "result.json").read_text())
    assert result["outcome"] == "goal" and "mission complete (1 waypoints)" in result["reason"], result
    log = (tmp_path / "companion.log").read_text()
    assert "event=waypoint_reached seq=0 next_seq=1" in log
    assert "reason=mission_changed" in log
    assert np.hypot(seen["final_ne"][0] + 1.5, seen["final_ne"][1] + 1.5) < 0.5, seen
