"""The tiny training config the training tests share: two envs, 64 steps a rollout, the empty
scenario, a validation of one short episode."""

from __future__ import annotations

from collections.abc import Callable

import pytest

from policies.training.config import TrainConfig, load_config

TINY = [
    "n_envs=2", "rollout_steps=64", "batch_size=32", "n_epochs=2", "seed=0",
    "max_episode_steps=50", "torch_threads=1", "learning_rate=0.001",
    'curriculum.stage1_scenario="empty"', "curriculum.stage2_scenarios=[]",
    "curriculum.stage_ends=[1.0]", 'curriculum.stage3_scenario="empty"',
    'evaluation.scenarios=["empty"]', "evaluation.instances=[0]",
    "evaluation.episode_seeds=[0]", "evaluation.max_steps=10", "evaluation.every_updates=100",
]


@pytest.fixture
def tiny_cfg() -> Callable[..., TrainConfig]:
    """``tiny_cfg(*overrides)``: the tiny config with ``--set``-style overrides after it."""
    def make(*extra: str) -> TrainConfig:
        return load_config(None, [*TINY, *extra])
    return make
