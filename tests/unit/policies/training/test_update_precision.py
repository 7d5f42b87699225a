"""``TrainConfig.update_precision = "bfloat16"``: the update's forward under CPU autocast gives
PPO the log-probabilities, values and gradients float32 gives, to bfloat16's precision."""

from __future__ import annotations

import numpy as np
import pytest
import torch
from sb3_contrib.common.recurrent.type_aliases import RNNStates

from companion.core.errors import ConfigError
from policies.net.model import build_model, build_policy, variant_spec
from policies.training.config import load_config
from policies.training.train import init_log_std, make_vec_env, set_update_precision


def _batch(n_envs: int = 4, steps: int = 64) -> tuple[dict[str, torch.Tensor], torch.Tensor]:
    """Observations flown by random actions on the curriculum's first scenario, as one sequence."""
    cfg = load_config(None, [f"n_envs={n_envs}"])
    venv = make_vec_env(cfg)
    rng = np.random.default_rng(0)
    lidar, state, acts = [], [], []
    try:
        obs = venv.reset()
        for _ in range(steps // n_envs):
            a = rng.uniform(-1, 1, (n_envs, 3)).astype(np.float32)
            lidar.append(obs["lidar"]), state.append(obs["state"]), acts.append(a)
            obs, *_ = venv.step(a)
    finally:
        venv.close()
    return ({"lidar": torch.from_numpy(np.concatenate(lidar)), "state": torch.from_numpy(np.concatenate(state))},
            torch.from_numpy(np.concatenate(acts)))


def test_bfloat16_update_matches_float32_to_its_precision() -> None:
    cfg = load_config(None, ["n_envs=1", 'exploration="held"', "init_log_std_vertical=-1.6"])
    venv = make_vec_env(cfg)
    try:
        model = build_model(cfg.network_spec(), venv, seed=0)
    finally:
        venv.close()
    init_log_std(model, cfg)
    policy = model.policy
    policy.set_training_mode(True)
    obs, actions = _batch()
    h = torch.zeros(1, 1, 256)
    states = RNNStates((h, h.clone()), (h.clone(), h.clone()))
    starts = torch.zeros(len(actions))
    starts[0] = 1.0

    def run(precision: str) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
        set_update_precision(policy, precision)
        policy.zero_grad()
        values, log_prob, entropy = policy.evaluate_actions(obs, actions, states, starts)
        assert values.dtype == log_prob.dtype == torch.float32 and (entropy is None or entropy.dtype == torch.float32)
        (-log_prob.mean() + 0.5 * (values ** 2).mean()).backward()
        grad = torch.cat([p.grad.flatten() for p in policy.parameters() if p.grad is not None])
        assert all(p.dtype == torch.float32 for p in policy.parameters())
        return log_prob.detach(), values.detach(), grad

    lp32, v32, g32 = run("float32")
    lp16, v16, g16 = run("bfloat16")
    # the PPO ratio exp(logp_new - logp_old) off by at most a few percent; clip_range is 0.2
    ratio = torch.exp(lp16 - lp32)
    assert float((ratio - 1).abs().max()) < 0.05, float((ratio - 1).abs().max())
    assert float((v16 - v32).abs().max()) < 0.02 * max(1.0, float(v32.abs().max()))
    assert float(torch.nn.functional.cosine_similarity(g16, g32, dim=0)) > 0.99
    assert not torch.equal(lp16, lp32)  # bfloat16 did run


def test_the_feedforward_variants_refuse_bfloat16() -> None:
    policy = build_policy(variant_spec("no-lstm"))
    set_update_precision(policy, "float32")
    with pytest.raises(ConfigError, match="update_precision"):
        set_update_precision(policy, "bfloat16")
    with pytest.raises(ConfigError, match="update_precision"):
        load_config(None, ['update_precision="float16"'])
    for variant in ("no-lstm", "ppo"):  # refused where the config loads, before any env is built
        with pytest.raises(ConfigError, match="update_precision: 'bfloat16' needs a recurrent variant"):
            load_config(None, ['update_precision="bfloat16"', f'variant="{variant}"'])
    assert load_config(None, ['update_precision="bfloat16"']).update_precision == "bfloat16"
