"""The chunked rollout buffer: shorter LSTM sequences, the rollout's own log-probabilities."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from policies.net.model import build_model, variant_spec
from policies.training.config import load_config, ppo_kwargs
from policies.training.diagnostics import _Quiet
from policies.training.recurrent_buffer import ChunkedRecurrentDictRolloutBuffer, use_chunked_buffer
from policies.training.train import make_vec_env


@pytest.mark.slow
@pytest.mark.parametrize("chunk", [None, 8])
def test_first_pass_reproduces_the_rollout(chunk: int | None) -> None:
    cfg = load_config(overrides=["rollout_steps=96", "n_envs=2", "batch_size=32", "max_episode_steps=30",
                                 "curriculum.beta_start=0.1"])
    torch.manual_seed(0)
    venv = make_vec_env(cfg)
    try:
        model = build_model(variant_spec("proposed"), venv, seed=0, **ppo_kwargs(cfg))
        use_chunked_buffer(model, chunk)
        assert isinstance(model.rollout_buffer, ChunkedRecurrentDictRolloutBuffer) == (chunk is not None)
        _, cb = model._setup_learn(cfg.rollout_steps, _Quiet(), reset_num_timesteps=True)
        cb.on_training_start({}, {})
        model.collect_rollouts(model.env, cb, model.rollout_buffer, n_rollout_steps=model.n_steps)
        # 48 steps an env, episodes of <= 30: every minibatch crosses an episode start
        assert model.rollout_buffer.episode_starts.sum() > 2
        longest = 0
        with torch.no_grad():
            for data in model.rollout_buffer.get(cfg.batch_size):
                _, logp, _ = model.policy.evaluate_actions(
                    data.observations, data.actions, data.lstm_states, data.episode_starts)
                mask = data.mask > 1e-8
                err = (logp - data.old_log_prob)[mask].abs().max()
                assert float(err) < 1e-4  # the recorded states restart each chunk exactly
                longest = max(longest, len(data.mask) // data.lstm_states.pi[0].shape[1])
        assert longest <= (chunk or cfg.batch_size)
        if chunk is not None:
            assert longest == chunk
    finally:
        venv.close()


def test_chunk_starts_follow_each_envs_trajectory() -> None:
    from gymnasium import spaces

    obs = spaces.Dict({"x": spaces.Box(-1, 1, (1,), np.float32)})
    buf = ChunkedRecurrentDictRolloutBuffer(10, obs, spaces.Box(-1, 1, (1,), np.float32), (10, 1, 3, 4),
                                            "cpu", n_envs=3, chunk_steps=4)
    starts = buf._chunk_start.reshape(3, 10)  # env-major after swap_and_flatten
    assert (starts == np.array([1, 0, 0, 0, 1, 0, 0, 0, 1, 0], np.float32)).all()
    with pytest.raises(ValueError, match="chunk_steps"):
        ChunkedRecurrentDictRolloutBuffer(10, obs, spaces.Box(-1, 1, (1,)), (10, 1, 3, 4), "cpu", chunk_steps=0)
