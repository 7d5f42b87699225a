"""uav-sim's episode is the env's episode: same obstacles from the same seeds, and its tick-by-tick
stepping gives the env's 8-tick physics bit for bit while the velocity is constant."""

from __future__ import annotations

import numpy as np

from simulator.px4.sim_config import SimConfig
from simulator.px4.sim_loop import SimRunner
from simulator.world.env import UAVNavEnv
from simulator.world.scenarios import resolve, sample_episode, sample_layout
from simulator.world.world import World


def test_uav_sim_builds_the_envs_episode() -> None:
    env = UAVNavEnv(scenario="c", instance=2, split="test")
    env.reset(seed=0, options={"instance": 2, "episode_seed": 11})
    cfg = SimConfig.load(None, {"episode": {"scenario": "c", "instance": 2, "episode_seed": 11},
                                "links": {"mavlink": "udpout:127.0.0.1:9", "lidar_out": "127.0.0.1:9"}})
    runner = SimRunner(cfg)
    try:
        a, b = env.episode, runner.episode
        np.testing.assert_array_equal(a.start_enu_m, b.start_enu_m)
        np.testing.assert_array_equal(a.goal_enu_m, b.goal_enu_m)
        np.testing.assert_array_equal(a.obstacles.centres_m, b.obstacles.centres_m)
        np.testing.assert_array_equal(a.obstacles.velocities_m_s, b.obstacles.velocities_m_s)
        # spawned landed below the start, facing the start yaw; takeoff ends at the start altitude
        pos = runner.world.snapshot().position_enu_m
        np.testing.assert_allclose(pos[:2], a.start_enu_m[:2], atol=1e-9)
        assert pos[2] < 0.05
        assert runner.params["MIS_TAKEOFF_ALT"] == a.start_enu_m[2]
    finally:
        runner.links.close()
        runner.lidar.close()
        runner.world.close()
        env.close()


def test_tick_by_tick_stepping_equals_the_envs_decision_step() -> None:
    cfg = resolve("d")
    ep_a = sample_episode(cfg, sample_layout(cfg, 0, "test"), 0, 5, "test")
    ep_b = sample_episode(cfg, sample_layout(cfg, 0, "test"), 0, 5, "test")
    band = (cfg.arena.altitude_band_min_m, cfg.arena.altitude_band_max_m)
    worlds = []
    for ep in (ep_a, ep_b):
        w = World(arena=cfg.arena)
        w.set_obstacles(ep.obstacles)
        w.reset_vehicle(ep.start_enu_m, ep.start_yaw_enu_rad)
        worlds.append(w)
    env_like, sim_like = worlds
    rng = np.random.default_rng(0)
    try:
        for _ in range(60):
            v = rng.uniform(-0.4, 0.4, size=3) * [1, 1, 0.3]
            hit_a = env_like.step(v, 8, altitude_band=band)
            hits = [sim_like.step(v, 1, altitude_band=band) for _ in range(8)]
            hit_b = next((h for h in hits if h is not None), None)
            sa, sb = env_like.snapshot(), sim_like.snapshot()
            if hit_a is not None or hit_b is not None:
                assert hit_a == hit_b  # the env stops at the hit; uav-sim scores it at the boundary
                break
            np.testing.assert_array_equal(sa.position_enu_m, sb.position_enu_m)
            np.testing.assert_array_equal(sa.velocity_enu_m_s, sb.velocity_enu_m_s)
            np.testing.assert_array_equal(env_like.obstacles.centres_m, sim_like.obstacles.centres_m)
    finally:
        for w in worlds:
            w.close()


def test_uav_sim_builds_the_mission_envs_mission_and_preloads_it() -> None:
    from companion.core import frames
    from simulator.world.mission_env import MissionEnv
    from simulator.world.mission_episode import MissionTracker

    env = MissionEnv(scenario="large-a", instance=1, split="test")
    env.reset(options={"instance": 1, "mission_seed": 4})
    cfg = SimConfig.load(None, {"episode": {"scenario": "large-a", "instance": 1, "episode_seed": 4},
                                "links": {"mavlink": "udpout:127.0.0.1:9", "lidar_out": "127.0.0.1:9"}})
    runner = SimRunner(cfg)
    try:
        a, b = env.mission, runner.episode
        np.testing.assert_array_equal(a.items_enu_m, b.items_enu_m)
        np.testing.assert_array_equal(a.obstacles.centres_m, b.obstacles.centres_m)
        np.testing.assert_array_equal(a.obstacles.velocities_m_s, b.obstacles.velocities_m_s)
        pos = runner.world.snapshot().position_enu_m
        np.testing.assert_allclose(pos[:2], a.home_enu_m[:2], atol=1e-9)
        assert pos[2] < 0.05 and runner.params["MIS_TAKEOFF_ALT"] == a.start_enu_m[2]
        # the mission a client downloads: one NAV_WAYPOINT per item, local NED (x, y in 1e-4 m)
        items = runner.mission.items
        assert [(it.seq, it.command, it.frame) for it in items] == [(i, 16, 1) for i in range(3)]
        ned = np.array([[it.x / 1e4, it.y / 1e4, it.z] for it in items])
        np.testing.assert_allclose(ned, [frames.enu_to_ned(p) for p in a.items_enu_m], atol=1e-4)
        assert isinstance(runner.tracker, MissionTracker) and runner.tracker.acceptance_m == 0.3
    finally:
        runner.links.close()
        runner.lidar.close()
        runner.world.close()
        env.close()
