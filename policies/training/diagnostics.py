"""Where the update's gradient goes: the actor's and the critic's share of the shared encoder.

``uav-train --diagnose-gradients`` builds the config's model (from scratch, or ``--resume``),
collects one rollout under the config's first curriculum stage and, for each of the first
minibatches of that rollout, back-propagates the two halves of RecurrentPPO's loss apart
(as sb3-contrib's ``RecurrentPPO.train`` forms them, normalised advantages included):

* the actor's: clipped surrogate + ``ent_coef`` × entropy loss,
* the critic's: ``vf_coef`` × value loss,

and reports the gradient norm of each over the shared CNN-MLP encoder, the norm of the sum
over every parameter, and the factor ``max_grad_norm`` clipping then applies to the whole
step (which also scales the actor-only parameters: a critic-dominated norm slows the actor
everywhere, not only in the encoder). No optimizer step is taken.
"""

from __future__ import annotations

import statistics
from typing import Any

import torch
from stable_baselines3.common.callbacks import BaseCallback

from companion.core.cli_args import ProgressLine
from policies.training.config import TrainConfig


class _Quiet(BaseCallback):
    def _on_step(self) -> bool:
        return True


class _Progress(BaseCallback):
    """The rollout's steps as a progress line on stderr (the report itself goes to stdout)."""

    def __init__(self, total_steps: int) -> None:
        super().__init__()
        self.line = ProgressLine("uav-train --diagnose-gradients", "collecting one rollout:", total_steps, "steps")

    def _on_step(self) -> bool:
        self.line.update(self.num_timesteps)
        return True


def _norm(grads: list[torch.Tensor | None]) -> float:
    return float(torch.sqrt(sum((g.detach() ** 2).sum() for g in grads if g is not None)))


def minibatch_gradients(model: Any, rollout_data: Any) -> dict[str, float]:
    """The actor/critic gradient split of one minibatch (see the module doc)."""
    policy = model.policy
    mask = rollout_data.mask > 1e-8
    values, log_prob, entropy = policy.evaluate_actions(
        rollout_data.observations, rollout_data.actions, rollout_data.lstm_states,
        rollout_data.episode_starts)
    adv = rollout_data.advantages
    if model.normalize_advantage:
        adv = (adv - adv[mask].mean()) / (adv[mask].std() + 1e-8)
    ratio = torch.exp(log_prob - rollout_data.old_log_prob)
    clip = model.clip_range(model._current_progress_remaining)
    surrogate = torch.min(adv * ratio, adv * torch.clamp(ratio, 1 - clip, 1 + clip))
    actor_loss = -surrogate[mask].mean() - model.ent_coef * entropy[mask].mean()
    critic_loss = model.vf_coef * ((rollout_data.returns - values.flatten()) ** 2)[mask].mean()
    params = [p for p in policy.parameters() if p.requires_grad]
    encoder = {id(p) for p in policy.features_extractor.parameters()}
    g_actor = torch.autograd.grad(actor_loss, params, retain_graph=True, allow_unused=True)
    g_critic = torch.autograd.grad(critic_loss, params, allow_unused=True)
    enc_a = [g for p, g in zip(params, g_actor, strict=True) if id(p) in encoder]
    enc_c = [g for p, g in zip(params, g_critic, strict=True) if id(p) in encoder]
    total = [None if a is None and c is None else (a if c is None else (c if a is None else a + c))
             for a, c in zip(g_actor, g_critic, strict=True)]
    total_norm = _norm(total)
    return {
        "actor_loss": float(actor_loss.detach()), "critic_loss": float(critic_loss.detach()),
        "encoder_actor_grad": _norm(enc_a), "encoder_critic_grad": _norm(enc_c),
        "total_grad": total_norm, "actor_grad_all": _norm(list(g_actor)),
        "clip_factor": min(1.0, model.max_grad_norm / max(total_norm, 1e-12)),
    }


def gradient_report(cfg: TrainConfig, minibatches: int = 8, model: Any = None) -> dict[str, Any]:
    """Medians over ``minibatches`` minibatches of one fresh rollout (``model``: default a new
    one built from ``cfg``, as ``uav-train`` would start)."""
    from policies.net.model import build_model
    from policies.training.config import ppo_kwargs
    from policies.training.train import make_vec_env

    torch.set_num_threads(cfg.torch_threads)
    venv = make_vec_env(cfg)
    try:
        if model is None:
            model = build_model(cfg.network_spec(), venv, seed=cfg.seed, **ppo_kwargs(cfg))
        else:
            model.set_env(venv)
        progress = _Progress(model.n_steps * model.n_envs)
        progress.line.update(0)
        _, callback = model._setup_learn(cfg.rollout_steps, progress, reset_num_timesteps=True)
        callback.on_training_start(locals(), globals())
        model.collect_rollouts(model.env, callback, model.rollout_buffer, n_rollout_steps=model.n_steps)
        progress.line.update(model.n_steps * model.n_envs, note=f"- now the gradients of {minibatches} minibatches",
                             force=True)
        rows = []
        for data in model.rollout_buffer.get(cfg.batch_size):
            rows.append(minibatch_gradients(model, data))
            if len(rows) >= minibatches:
                break
    finally:
        venv.close()
    med = {k: statistics.median(r[k] for r in rows) for k in rows[0]}
    ratios = [r["encoder_critic_grad"] / max(r["encoder_actor_grad"], 1e-12) for r in rows]
    return {
        "reward_scale": cfg.reward_scale, "beta": cfg.curriculum.beta_start,
        "scenario": cfg.curriculum.stage1_scenario, "minibatches": len(rows),
        "median": med, "encoder_critic_over_actor_median": statistics.median(ratios),
        "rollout_return_mean": float(model.rollout_buffer.returns.mean()),
    }


def guided_flight(cfg: TrainConfig, betas: list[float], episodes: int = 8) -> list[dict[str, Any]]:
    """What goal guidance achieves in stage 1 with an untrained policy's actions blended in:
    episodes of the stage-1 scenario flown with Gaussian actions of mean 0 and the config's
    initial spread (σ = exp(``init_log_std``), 1 when unset, as SB3 starts; the vertical action's
    exp(``init_log_std_vertical``) where set; drawn independently at every decision, as SB3's
    Gaussian: an ``exploration = "sde"`` or ``"held"`` config's noise is measured by
    tools/exploration_reach.py), clipped, at each β, shield on, in the training envs' reward (the
    config's reward options). Returns per β the outcomes, the episode lengths and each reward
    term's mean per step (raw units), so the share of the smoothness penalties is visible."""
    import math

    import gymnasium as gym
    import numpy as np

    import simulator  # noqa: F401  (registers UAVNav-v0)

    sigma = math.exp(cfg.init_log_std) if cfg.init_log_std is not None else 1.0
    sigma_z = math.exp(cfg.init_log_std_vertical) if cfg.init_log_std_vertical is not None else sigma
    spread = np.array([sigma, sigma, sigma_z])
    out = []
    from policies.training.train import env_kwargs

    # the training envs' kwargs (the config's reward options included), stage 1's scenario
    env = gym.make("UAVNav-v0", **{**env_kwargs(cfg), "reward_terms_in_info": True})
    try:
        for beta in betas:
            env.unwrapped.set_guidance_beta(beta)
            outcomes, steps = [], []
            terms: dict[str, float] = {}
            for seed in range(episodes):
                env.reset(seed=seed)
                rng = np.random.default_rng(seed)
                n = 0
                while True:
                    n += 1
                    _, _, term, trunc, info = env.step(np.clip(rng.normal(0.0, spread), -1.0, 1.0))
                    for k, v in info["reward_terms"].items():
                        terms[k] = terms.get(k, 0.0) + v
                    if term or trunc:
                        break
                outcomes.append(str(info["outcome"]))
                steps.append(n)
            total = sum(steps)
            out.append({"beta": beta, "sigma": sigma, "sigma_vertical": sigma_z, "scenario": cfg.curriculum.stage1_scenario,
                        "episodes": episodes, "success_rate": outcomes.count("goal") / episodes,
                        "outcomes": outcomes, "steps": steps,
                        "reward_per_step": {k: v / total for k, v in terms.items()}})
    finally:
        env.close()
    return out
