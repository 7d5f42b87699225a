"""Robustness perturbations of UAVNav-v0: seeded, and each does what it says."""

from __future__ import annotations

import io

import numpy as np
import pytest

from companion.core.errors import ConfigError
from companion.core.spec import LIDAR
from simulator.env import UAVNavEnv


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


def test_uav_eval_refuses_perturbations_over_mavlink(capsys: pytest.CaptureFixture[str]) -> None:
    from policies.eval_cli import main

    assert main(["--methods", "goal-shield", "--transport", "mavlink", "--lidar-noise", "0.1"],
                out=io.StringIO()) == 2
    assert "inprocess only" in capsys.readouterr().err
