"""uav-sim's geofence parameters (PX4's ``src/modules/navigator/geofence_params.c``): GF_MAX_HOR_DIST
(0, disabled, by default; a large world's run starts with its 45 m fence) is the fence its
missions are scored against, set by PARAM_SET for the next mission; GF_ACTION is Hold (2) only."""

from __future__ import annotations

import math

import pytest

from simulator.px4.params import MAV_PARAM_TYPE_INT32, MAV_PARAM_TYPE_REAL32, PARAMS, ParamStore
from simulator.px4.sim_config import SimConfig
from simulator.px4.sim_loop import SimRunner

LINKS = {"mavlink": "udpout:127.0.0.1:9", "lidar_out": "127.0.0.1:9"}


def _runner(scenario: str, params: dict | None = None) -> SimRunner:
    cfg = SimConfig.load(None, {"episode": {"scenario": scenario}, "links": LINKS,
                                "autopilot": {"params": params or {}}})
    return SimRunner(cfg)


def _close(r: SimRunner) -> None:
    r.links.close()
    r.lidar.close()
    r.world.close()


def test_the_geofence_parameters_have_px4s_names_types_and_defaults() -> None:
    spec = {s.name: s for s in PARAMS}
    assert spec["GF_MAX_HOR_DIST"].kind == MAV_PARAM_TYPE_REAL32 and spec["GF_MAX_HOR_DIST"].default == 0.0
    assert spec["GF_ACTION"].kind == MAV_PARAM_TYPE_INT32 and spec["GF_ACTION"].default == 2
    store = ParamStore()
    assert "only 2 modelled" in store.set("GF_ACTION", 3)  # Return: refused, the old value kept
    assert store["GF_ACTION"] == 2 and not store.set("GF_MAX_HOR_DIST", 30.0)


@pytest.mark.parametrize(("scenario", "fence"), [("large-a", 45.0), ("a", 0.0)])
def test_a_large_world_starts_with_its_fence_and_the_arena_with_none(scenario: str, fence: float) -> None:
    r = _runner(scenario)
    try:
        assert r.params["GF_MAX_HOR_DIST"] == fence
        if r.large is not None:
            assert r.tracker.summary(r.world.snapshot().position_enu_m)["geofence_m"] == fence
    finally:
        _close(r)


def test_the_missions_fence_follows_gf_max_hor_dist_and_zero_disables_it() -> None:
    for value, expect in ((20.0, 20.0), (0.0, math.inf)):
        r = _runner("large-a", {"GF_MAX_HOR_DIST": value})
        try:
            assert r.params["GF_MAX_HOR_DIST"] == value  # a configured value wins over the world's 45 m
            assert r.tracker.geofence_m == expect
        finally:
            _close(r)
