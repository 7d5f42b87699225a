"""Robustness perturbations of UAVNav-v0: seeded, and each does what it says."""

from __future__ import annotations

import io

import numpy as np
import pytest

from companion.core.errors import ConfigError
from companion.core.lidar import MAX_INVALID_FRACTION
from companion.core.spec import LIDAR
from simulator.world.env import UAVNavEnv


def _first_scan(**kw) -> np.ndarray:
    env = UAVNavEnv(scenario="a", split="test", **kw)
    try:
        env.reset(options={"instance": 0, "episode_seed": 3})
        return env.last_ranges_m.copy()
    finally:
        env.close()


def test_noise_and_dropout_are_seeded_and_bounded() -> None:
    clean = _first_scan()
    noisy = _first_scan(lidar_noise_m=0.05)
    np.testing.assert_array_equal(noisy, _first_scan(lidar_noise_m=0.05))  # same episode, same noise
    hit = clean < LIDAR.max_range_m
    d = (noisy - clean)[hit]
    assert 0.03 < d.std() < 0.07 and np.all(noisy >= LIDAR.min_range_m) and np.all(noisy <= LIDAR.max_range_m)
    dropped = _first_scan(lidar_dropout=0.5)
    lost = (dropped == LIDAR.max_range_m) & hit
    assert 0.4 < lost.sum() / hit.sum() < 0.6


def test_a_few_invalid_rays_are_held_from_the_last_scan_and_the_policy_flies() -> None:
    # the first scan has no previous one: its invalid rays read as max range
    first, clean = _first_scan(lidar_invalid=0.05), _first_scan()
    changed = first != clean
    assert 0.02 < changed.mean() < 0.08 and np.all(first[changed] == LIDAR.max_range_m)

    def fly(**kw) -> tuple[np.ndarray, int]:
        env = UAVNavEnv(scenario="empty", split="test", **kw)
        try:
            env.reset(options={"instance": 0, "episode_seed": 0})
            for _ in range(30):
                obs, _r, _term, _trunc, _info = env.step(np.array([1.0, 0.0, 0.0]))
                assert np.all(np.isfinite(obs["lidar"])) and np.all(np.isfinite(env.last_ranges_m))
            return env.position_enu_m - env.episode.start_enu_m, env.unusable_scans
        finally:
            env.close()

    moved, unusable = fly(lidar_invalid=0.05)
    assert unusable == 0  # ~5 % invalid: every scan is flown on, as without any
    assert np.linalg.norm(moved) > 0.3 and np.allclose(moved, fly()[0], atol=0.05)


@pytest.mark.parametrize("fraction", [0.5, 1.0])
def test_scans_over_the_invalid_limit_are_hovered_through_as_the_companion_does(fraction: float) -> None:
    assert fraction > MAX_INVALID_FRACTION
    env = UAVNavEnv(scenario="empty", split="test", lidar_invalid=fraction, max_steps=40)
    try:
        env.reset(options={"instance": 0, "episode_seed": 0})  # reset hovers until time runs out
        start = env.episode.start_enu_m
        obs, _r, term, trunc, info = env.step(np.array([1.0, 0.0, 0.0]))  # never flown: the episode is over
        assert trunc and not term and info["outcome"] == "timeout"
        assert info["unusable_scans"] == env.steps - 1 >= 39
        assert np.linalg.norm(env.position_enu_m - start) < 0.2  # hovered
        assert np.all(np.isfinite(obs["lidar"]))
    finally:
        env.close()


def test_at_the_limit_the_policy_flies_the_usable_scans_and_hovers_through_the_rest() -> None:
    env = UAVNavEnv(scenario="empty", split="test", lidar_invalid=MAX_INVALID_FRACTION)  # ~half over the limit
    try:
        env.reset(options={"instance": 0, "episode_seed": 0})
        decisions = 0
        for _ in range(30):
            _obs, _r, term, trunc, _info = env.step(np.array([1.0, 0.0, 0.0]))
            decisions += 1
            if term or trunc:
                break
        assert 5 < env.unusable_scans < 3 * decisions
        assert env.steps == decisions + env.unusable_scans  # every hovered scan took a decision period
        assert np.linalg.norm(env.position_enu_m - env.episode.start_enu_m) > 0.5
    finally:
        env.close()


def test_control_delay_lags_the_response() -> None:
    def speed_after(steps: int, **kw) -> float:
        env = UAVNavEnv(scenario="empty", split="test", shield=False, **kw)
        try:
            env.reset(options={"instance": 0, "episode_seed": 0})
            for _ in range(steps):
                env.step(np.array([1.0, 0.0, 0.0]))
            return float(np.linalg.norm(env.world.snapshot().velocity_enu_m_s[:2]))
        finally:
            env.close()

    assert speed_after(3) > 0.1
    assert speed_after(3, control_delay_ms=100.0) < 0.5 * speed_after(3)


def test_bad_perturbation_names_the_field() -> None:
    with pytest.raises(ConfigError, match="lidar_dropout"):
        UAVNavEnv(lidar_dropout=1.5)


def test_uav_eval_refuses_a_control_delay_over_mavlink(capsys: pytest.CaptureFixture[str]) -> None:
    from policies.commands.uav_eval import main
    from policies.evaluation.runs import _SIM_FAULT_FLAGS

    assert main(["--methods", "goal-shield", "--transport", "mavlink", "--control-delay-ms", "50"],
                out=io.StringIO()) == 2
    assert "inprocess only" in capsys.readouterr().err
    # the LiDAR faults go to uav-sim: one flag for each of the env's fields, which uav-sim accepts
    from simulator.commands.uav_sim import build_parser, overrides_from_args

    assert set(_SIM_FAULT_FLAGS) == {"lidar_noise_m", "lidar_dropout", "lidar_invalid"}
    args = build_parser().parse_args([a for flag in _SIM_FAULT_FLAGS.values() for a in (flag, "0.25")])
    assert overrides_from_args(args)["lidar_faults"] == {"noise_m": 0.25, "dropout": 0.25, "invalid": 0.25}


def test_uav_sim_streams_the_faults_the_env_observes() -> None:
    """One implementation (simulator.world.perturb) and one seeding: for the same episode and pose,
    the datagram uav-sim sends with --lidar-noise/--lidar-dropout decodes to the scan the env
    observes with lidar_noise_m/lidar_dropout; each episode's fault stream starts afresh."""
    from companion.core import wire
    from simulator.px4.lidar_stream import LidarStream
    from simulator.world.perturb import LidarPerturbation

    env = UAVNavEnv(scenario="a", split="test", lidar_noise_m=0.05, lidar_dropout=0.2)
    try:
        env.reset(options={"instance": 1, "episode_seed": 4})
        snap = env.world.snapshot()
        stream = LidarStream("127.0.0.1:9", env.lidar, LidarPerturbation(noise_m=0.05, dropout=0.2))
        stream.reseed(4, 1)

        def frame() -> np.ndarray:
            r = wire.decode(stream.send(snap.position_enu_m, snap.yaw_enu_rad, env.world.obstacles, 0)).ranges_m
            return np.where(np.isinf(r), LIDAR.max_range_m, r)  # no return on the wire: the env's max range

        first = frame()
        np.testing.assert_allclose(first, env.last_ranges_m, atol=1e-9)
        assert not np.array_equal(frame(), first)  # the stream goes on ...
        stream.reseed(4, 1)
        np.testing.assert_array_equal(frame(), first)  # ... and restarts with the episode
        stream.close()
    finally:
        env.close()


def test_invalid_rays_go_on_the_wire_as_invalid() -> None:
    from companion.core import wire
    from simulator.px4.lidar_stream import LidarStream
    from simulator.world.lidar import AnalyticLidar
    from simulator.world.obstacles import ObstacleField
    from simulator.world.perturb import LidarPerturbation

    stream = LidarStream("127.0.0.1:9", AnalyticLidar(LIDAR), LidarPerturbation(invalid=0.3))
    frame = wire.decode(stream.send(np.array([0.0, 0.0, 1.5]), 0.0, ObstacleField.empty(), 0))
    assert 0.25 < frame.invalid_count / frame.ranges_m.size < 0.35 and frame.ranges_m.size == 1080
    assert LidarStream("127.0.0.1:9", AnalyticLidar(LIDAR), LidarPerturbation()).faults is None


@pytest.mark.parametrize("kw", [{"noise_m": -0.1}, {"dropout": 1.5}, {"invalid": float("nan")}])
def test_bad_faults_are_refused(kw: dict) -> None:
    from simulator.px4.sim_config import SimConfig
    from simulator.world.perturb import LidarPerturbation

    with pytest.raises(ValueError, match=next(iter(kw))):
        LidarPerturbation(**kw)
    with pytest.raises(ConfigError, match=next(iter(kw))):
        SimConfig.load(None, {"lidar_faults": kw})


def test_policy_time_is_per_call_when_scans_are_hovered_through() -> None:
    import time

    from policies.evaluation.rollout import run_episode

    class Slow:
        name = "slow"
        calls = 0

        def reset(self) -> None:
            pass

        def act(self, obs: dict) -> np.ndarray:
            self.calls += 1
            time.sleep(0.002)
            return np.array([1.0, 0.0, 0.0])

    pilot = Slow()
    env = UAVNavEnv(scenario="empty", split="test", lidar_invalid=MAX_INVALID_FRACTION, max_steps=60)
    try:
        r = run_episode(env, pilot, 0, 0)
    finally:
        env.close()
    assert pilot.calls < r.steps  # the hovered decisions ran no policy
    assert r.decision_ms_mean >= 2.0  # 2 ms a call, not spread over the hovered decisions
