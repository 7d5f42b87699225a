"""``uav-eval --sampled``: a network's stochastic policy, as its training rollouts flew it."""

from __future__ import annotations

import csv
from pathlib import Path

import numpy as np

from policies.evaluation.methods import SampledPolicy, make_policy
from simulator.world.env import UAVNavEnv


def _episode_actions(policy, env: UAVNavEnv, seed: int, n: int = 70) -> np.ndarray:
    obs, _ = env.reset(options={"instance": 0, "episode_seed": seed})
    policy.reset()
    policy.begin_episode(env.episode)
    out = []
    for _ in range(n):
        a = policy.act(obs)
        out.append(a)
        obs, _, term, trunc, _ = env.step(a)
        if term or trunc:
            break
    return np.array(out)


def test_the_noise_is_the_actors_spread_held_as_it_was_trained_and_seeded_per_episode() -> None:
    runner = make_policy("proposed-scratch")
    sampled = SampledPolicy(runner)
    assert sampled.hold == runner.metadata["training"]["ppo_config"]["sde_sample_freq"] == 30
    np.testing.assert_allclose(sampled.sigma, np.exp(runner.weights.tensors["log_std"]).reshape(-1))
    env = UAVNavEnv(scenario="a", split="test")
    first = _episode_actions(sampled, env, 3)
    again = _episode_actions(sampled, env, 3)
    other = _episode_actions(sampled, env, 4)
    np.testing.assert_array_equal(first, again)  # reproducible: the draws follow the episode
    assert not np.array_equal(first[:10], other[:10])
    # replay the same observations through the mean: the difference is held for 30 decisions
    obs, _ = env.reset(options={"instance": 0, "episode_seed": 3})
    runner.reset()
    noise = []
    for a in first:
        mean = runner.act(obs)
        # (a - μ) / σ is the draw wherever the sum was not clipped to the action's bounds
        noise.append(np.where(np.abs(a) < 1.0, (a - mean) / sampled.sigma, np.nan))
        obs, *_ = env.step(a)
    noise = np.array(noise)
    assert len(noise) >= 60
    for block in (noise[:30], noise[30:60]):
        for k in range(3):
            col = block[:, k][~np.isnan(block[:, k])]
            assert np.allclose(col, col[0] if len(col) else 0.0, atol=1e-4)  # held within the 30 decisions
    z = noise[:, 2]  # the vertical action stays inside its bounds: a new draw at decision 30
    assert not np.isnan(z[:60]).any() and abs(z[30] - z[0]) > 1e-3
    env.close()


def test_uav_eval_sampled_labels_its_rows(tmp_path: Path) -> None:
    from policies.commands.uav_eval import main

    assert main(["--methods", "proposed-scratch", "--sampled", "--scenarios", "a", "--instances", "1",
                 "--episodes", "2", "--workers", "1", "--no-progress", "--out", str(tmp_path / "r")]) == 0
    with open(tmp_path / "r" / "episodes.csv") as f:
        rows = list(csv.DictReader(f))
    assert [r["method"] for r in rows] == ["proposed-scratch~sampled"] * 2
