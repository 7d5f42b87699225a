"""The training curriculum (docs/design.md §10): a pure schedule and the SB3 callback that applies it.

Stage 1 flies the fixed static layout ``curriculum-1`` with goal guidance; stage 2 walks
``curriculum-2a/2b/2c`` with a fresh random layout every episode (``instance=None``);
stage 3 is the ``curriculum-3`` mixture of a–d. β, the weight of the policy's velocity
against the goal-guidance velocity, stays at ``beta_start`` until ``beta_ramp_begin``, rises linearly to 1 at
``beta_ramp_fraction`` of training and stays at 1.

The schedule is a function of the step count alone, so a resumed run (whose step count
comes back with the checkpoint) lands in the same stage with the same β.
"""

from __future__ import annotations

import logging
from dataclasses import dataclass

from stable_baselines3.common.callbacks import BaseCallback

from policies.training.config import CurriculumConfig

logger = logging.getLogger(__name__)


@dataclass(frozen=True)
class Stage:
    """Where the curriculum stands: stage label, scenario, instance (None = random), β."""

    index: int
    label: str
    scenario: str
    instance: int | None
    beta: float


def stage_at(cfg: CurriculumConfig, step: int, total_steps: int) -> Stage:
    """The curriculum stage for env step ``step`` out of ``total_steps``."""
    frac = min(max(step / max(total_steps, 1), 0.0), 1.0)
    span = cfg.beta_ramp_fraction - cfg.beta_ramp_begin
    ramp = min(max(frac - cfg.beta_ramp_begin, 0.0) / span, 1.0)
    beta = cfg.beta_start + (1.0 - cfg.beta_start) * ramp
    ends = cfg.stage_ends
    if frac < ends[0]:
        return Stage(0, "1", cfg.stage1_scenario, 0, beta)
    for i, name in enumerate(cfg.stage2_scenarios):
        if frac < ends[i + 1]:
            return Stage(i + 1, f"2{chr(ord('a') + i)}", name, None, beta)
    return Stage(len(ends), "3", cfg.stage3_scenario, None, 1.0)


class CurriculumCallback(BaseCallback):
    """Sets scenario and β on every env before each rollout (changes land at next reset)."""

    def __init__(self, cfg: CurriculumConfig, total_steps: int) -> None:
        super().__init__()
        self.cfg = cfg
        self.total_steps = total_steps
        self.stage: Stage | None = None

    def apply(self, step: int) -> Stage:
        st = stage_at(self.cfg, step, self.total_steps)
        env = self.training_env
        if self.stage is None or (st.scenario, st.instance) != (self.stage.scenario, self.stage.instance):
            env.env_method("set_scenario", st.scenario, st.instance)
            logger.info("curriculum stage=%s scenario=%s step=%d", st.label, st.scenario, step)
        if self.stage is None or st.beta != self.stage.beta:
            env.env_method("set_guidance_beta", st.beta)
        self.stage = st
        return st

    def _on_training_start(self) -> None:
        self.apply(self.num_timesteps)

    def _on_rollout_start(self) -> None:
        st = self.apply(self.num_timesteps)
        self.logger.record("curriculum/stage", st.index)
        self.logger.record("curriculum/beta", st.beta)

    def _on_step(self) -> bool:
        return True
