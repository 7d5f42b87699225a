"""The tiny training config the training tests share: two envs, 64 steps a rollout, the empty
scenario, a validation of one short episode. Imported by the tests beside it
(``from .tiny_config import TINY, tiny_cfg``)."""

from __future__ import annotations

from policies.training.config import TrainConfig, load_config

TINY = [
    "n_envs=2", "rollout_steps=64", "batch_size=32", "n_epochs=2", "seed=0",
    "max_episode_steps=50", "torch_threads=1", "learning_rate=0.001",
    'curriculum.stage1_scenario="empty"', "curriculum.stage2_scenarios=[]",
    "curriculum.stage_ends=[1.0]", 'curriculum.stage3_scenario="empty"',
    'evaluation.scenarios=["empty"]', "evaluation.instances=[0]",
    "evaluation.episode_seeds=[0]", "evaluation.max_steps=10", "evaluation.every_updates=100",
]


def tiny_cfg(*extra: str) -> TrainConfig:
    """The tiny config with ``--set``-style overrides after it."""
    return load_config(None, [*TINY, *extra])
