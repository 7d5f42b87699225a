"""RecurrentPPO's rollout buffer, with each env's trajectory cut into LSTM chunks of fixed length.

sb3-contrib's :class:`RecurrentDictRolloutBuffer` cuts a minibatch into sequences only at
episode starts and where the data changes env. Its minibatches are contiguous runs of one
env's trajectory (256 samples, and episodes here last up to 1,000 steps), so a minibatch is
one or two sequences of ~256 steps, and the update runs the LSTM 256 steps deep at a batch
of one or two: the sequential, latency-bound part that takes most of an update on a CPU.

:class:`ChunkedRecurrentDictRolloutBuffer` also starts a sequence every ``chunk_steps``
steps of each env's trajectory. A chunk starts from the LSTM state the rollout recorded at
that step (the buffer stores the state of every step), not from zeros, and an episode start
still resets it (the policy masks the recorded state with the episode-start flag), so the
forward pass of the first epoch reproduces the rollout's log-probabilities exactly; what
changes is that gradients flow back through at most ``chunk_steps`` steps (truncated BPTT
with stored states). The minibatch then holds ``batch_size / chunk_steps`` sequences run
side by side.
"""

from __future__ import annotations

from typing import Any

import numpy as np
from sb3_contrib.common.recurrent.buffers import RecurrentDictRolloutBuffer


class ChunkedRecurrentDictRolloutBuffer(RecurrentDictRolloutBuffer):
    """A sequence starts at episode starts, env changes and every ``chunk_steps`` steps."""

    def __init__(self, *args: Any, chunk_steps: int, **kwargs: Any) -> None:
        if chunk_steps < 1:
            raise ValueError(f"chunk_steps must be >= 1, got {chunk_steps}")
        super().__init__(*args, **kwargs)
        self.chunk_steps = int(chunk_steps)
        # flat index i = env * buffer_size + step once the buffer is swapped and flattened
        steps = np.arange(self.buffer_size * self.n_envs) % self.buffer_size
        self._chunk_start = (steps % self.chunk_steps == 0).astype(np.float32)

    def _get_samples(self, batch_inds: np.ndarray, env_change: np.ndarray, env: Any = None) -> Any:
        cuts = np.maximum(env_change.reshape(-1), self._chunk_start).reshape(env_change.shape)
        return super()._get_samples(batch_inds, cuts, env)


def use_chunked_buffer(model: Any, chunk_steps: int | None) -> None:
    """Give a RecurrentPPO ``model`` a chunked rollout buffer of the same shape (``None``:
    keep sb3-contrib's). Call before the first rollout; the buffer holds no state between
    rollouts."""
    if chunk_steps is None or not isinstance(model.rollout_buffer, RecurrentDictRolloutBuffer):
        return
    old = model.rollout_buffer
    model.rollout_buffer = ChunkedRecurrentDictRolloutBuffer(
        old.buffer_size, old.observation_space, old.action_space, old.hidden_state_shape, old.device,
        gamma=old.gamma, gae_lambda=old.gae_lambda, n_envs=old.n_envs, chunk_steps=chunk_steps)
