"""``uav-pretrain``: config checks, the returns, and a tiny DAgger run that PPO can resume."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
import torch

from companion.core.errors import ConfigError
from policies.commands.uav_pretrain import main
from policies.net.model import build_policy, variant_spec
from policies.runtime.runner import PolicyRunner
from policies.training.imitation import _batch, collect, discounted_returns, policy_outputs, train_epochs
from policies.training.pretrain_config import load_pretrain_config
from policies.training.train_state import read_train_state_meta


def test_discounted_returns_by_hand() -> None:
    np.testing.assert_allclose(discounted_returns(np.array([1.0, 0.0, 2.0]), 0.5),
                               [1.0 + 0.25 * 2.0, 0.5 * 2.0, 2.0])


@pytest.mark.parametrize("overrides, field", [
    (["steps_per_round=[100, 100]"], "steps_per_round"),
    (["expert_fraction=[1.5, 0.5, 0.25, 0.0]"], "expert_fraction"),
    (['expert="oracle"'], "expert"),
    (["no_such_key=1"], "no_such_key"),
])
def test_bad_config_is_refused_with_the_field_named(overrides: list[str], field: str) -> None:
    with pytest.raises(ConfigError, match=field if field != "steps_per_round" else "one entry per round"):
        load_pretrain_config(None, overrides)


def test_batch_is_sequence_major_and_masks_the_padding() -> None:
    cfg = load_pretrain_config(None, ["seq_len=4"])
    from policies.training.imitation import Chunk

    def chunk(n: int, v: float) -> Chunk:
        return Chunk(np.full((n, 2, 5, 72), v, np.float32), np.full((n, 15), v, np.float32),
                     np.full((n, 3), v, np.float32), np.full(n, v, np.float32), np.zeros((4, 8), np.float32))

    b = _batch([chunk(4, 1.0), chunk(2, 2.0)], cfg.seq_len)
    assert b["mask"].tolist() == [1, 1, 1, 1, 1, 1, 0, 0]
    assert b["state"][:, 0].tolist() == [1, 1, 1, 1, 2, 2, 0, 0]
    assert b["h0"].shape == (4, 2, 8)


def test_collection_labels_with_the_expert_and_training_fits_it() -> None:
    import gymnasium as gym

    import simulator  # noqa: F401
    from policies.evaluation.methods import make_policy

    torch.manual_seed(0)
    cfg = load_pretrain_config(None, ["seq_len=16", "batch_sequences=8", "learning_rate=0.001"])
    # (refresh_states on by default: each epoch starts from the current network's states)
    policy = build_policy(variant_spec("proposed"))
    envs = [gym.make("UAVNav-v0", scenario="empty", instance=None, split="train", max_steps=60)
            for _ in range(2)]
    rng = np.random.default_rng(0)
    try:
        episodes, stats = collect(policy, envs, [make_policy("goal-shield") for _ in envs], 240, 1.0, cfg, rng)
    finally:
        for e in envs:
            e.close()
    chunks = [c for e in episodes for c in e]
    assert stats.steps == sum(len(c) for c in chunks) >= 240
    assert all(len(c) <= 16 for c in chunks)
    # the label is the expert's action on the observation stored with it
    expert = make_policy("goal-shield")
    c = chunks[0]
    np.testing.assert_allclose(c.target[3], expert.act({"lidar": c.lidar[3], "state": c.state[3]}), atol=1e-6)
    # the first chunk of an episode starts from the zero LSTM state
    assert not c.h0.any()

    def mse() -> float:
        with torch.no_grad():
            b = _batch(chunks[:8], cfg.seq_len)
            mean, _ = policy_outputs(policy, b)
            return float((((mean - b["target"]) ** 2).sum(-1) * b["mask"]).sum() / b["mask"].sum())

    before = mse()
    train_epochs(policy, episodes, 6, cfg, rng)
    assert mse() < 0.5 * before

    # refreshed states are what the current network carries into each chunk
    from sb3_contrib.common.recurrent.type_aliases import RNNStates

    from policies.training.imitation import refresh_states

    ep = max(episodes, key=len)
    assert len(ep) >= 3
    refresh_states(policy, episodes, cfg.seq_len)
    z = torch.zeros(1, 1, policy.lstm_actor.hidden_size)
    st = RNNStates((z, z.clone()), (z.clone(), z.clone()))
    with torch.no_grad():
        for t in range(2 * cfg.seq_len):
            c = ep[t // cfg.seq_len]
            obs = {"lidar": torch.from_numpy(c.lidar[t % cfg.seq_len][None]),
                   "state": torch.from_numpy(c.state[t % cfg.seq_len][None])}
            _, _, _, st = policy(obs, st, torch.tensor([float(t == 0)]), deterministic=True)
    np.testing.assert_allclose(ep[2].h0[0], st.pi[0][0, 0].numpy(), atol=1e-5)
    np.testing.assert_allclose(ep[2].h0[3], st.vf[1][0, 0].numpy(), rtol=1e-5, atol=1e-4)


def test_critic_targets_are_in_the_fine_tune_reward_units() -> None:
    """The resume directory declares the fine-tune's ``reward_scale``; the critic must be fitted
    to returns in those units, or PPO starts with a value head 1/scale off (seen: value loss
    ~500 against a policy loss of ~0.007 on resuming the shipped clone)."""
    import gymnasium as gym

    import simulator  # noqa: F401
    from policies.evaluation.methods import make_policy

    cfg = load_pretrain_config(None, ["seq_len=16"])
    policy = build_policy(variant_spec("proposed"))

    def returns(scale: float) -> np.ndarray:
        envs = [gym.make("UAVNav-v0", scenario="empty", instance=None, split="train", max_steps=40)
                for _ in range(2)]
        try:
            episodes, _ = collect(policy, envs, [make_policy("goal-shield") for _ in envs], 80, 1.0,
                                  cfg, np.random.default_rng(3), reward_scale=scale)
        finally:
            for e in envs:
                e.close()
        return np.concatenate([c.ret for e in episodes for c in e])

    raw, scaled = returns(1.0), returns(0.01)
    assert np.abs(raw).max() > 0.1
    np.testing.assert_allclose(scaled, 0.01 * raw, rtol=1e-5, atol=1e-7)


@pytest.mark.slow
def test_uav_pretrain_writes_a_runner_file_and_a_resume_dir(tmp_path: Path) -> None:
    out = tmp_path / "pt"
    rc = main(["--out", str(out), "--log-level", "WARNING",
               "--set", "steps_per_round=[64, 64]", "--set", "expert_fraction=[1.0, 0.0]",
               "--set", "epochs_per_round=[1, 1]", "--set", "n_envs=2", "--set", "seq_len=16",
               "--set", "validation=false", "--set", 'expert="apf"', "--set", "torch_threads=1",
               "--set", "fresh_data=[false, true]"])
    assert rc == 0
    runner = PolicyRunner.load(out / "pretrain.safetensors", expected_variant="proposed")
    assert runner.metadata["pretrain"]["expert"] == "apf"
    assert runner.metadata["pretrain"]["rounds"] == 2
    meta = read_train_state_meta(out / "resume")
    assert meta["num_timesteps"] == 0
    # the resume dir carries the fine-tuning config: stage 3 and beta = 1 from the first step
    assert meta["config"]["curriculum"]["stage_ends"] == [0.0, 0.0, 0.0, 0.0]
    assert meta["curriculum"]["label"] == "3" and meta["curriculum"]["beta"] == 1.0
    rounds = json.loads((out / "rounds.json").read_text())
    assert [r["expert_fraction"] for r in rounds] == [1.0, 0.0]
    # fresh_data: round 1 trained on its own collection only
    assert rounds[1]["dataset_steps"] == rounds[1]["collected"]["steps"] < \
        rounds[0]["dataset_steps"] + rounds[1]["collected"]["steps"]
    # log std handed to PPO is the configured one
    std = runner.actor.state_dict()["log_std"]
    assert torch.allclose(std, torch.full_like(std, -1.0))


def test_state_init_gain_scales_only_the_state_columns() -> None:
    from policies.training.imitation import scale_state_inputs

    torch.manual_seed(0)
    policy = build_policy(variant_spec("proposed"))
    enc = policy.features_extractor
    w = enc.mlp[0].weight.detach().clone()
    scale_state_inputs(policy, 10.0)
    w2 = enc.mlp[0].weight.detach()
    assert torch.equal(w2[:, :enc.cnn_dim], w[:, :enc.cnn_dim])
    assert torch.allclose(w2[:, enc.cnn_dim:], 10.0 * w[:, enc.cnn_dim:])
    assert w2.shape[1] - enc.cnn_dim == 15


def test_load_policy_weights_restores_a_saved_policy(tmp_path: Path) -> None:
    import gymnasium as gym
    from stable_baselines3.common.vec_env import DummyVecEnv

    import simulator  # noqa: F401
    from companion.core.errors import ConfigError as CfgError
    from policies.net.model import build_model
    from policies.training.config import load_config
    from policies.training.train_state import TrainState, load_policy_weights, save_train_state

    torch.manual_seed(0)
    venv = DummyVecEnv([lambda: gym.make("UAVNav-v0", scenario="empty", max_steps=10)])
    a = build_model(variant_spec("proposed"), venv, seed=0)
    save_train_state(a, TrainState(), load_config(None, ["n_envs=1", "rollout_steps=64"]), tmp_path / "s")
    torch.manual_seed(1)
    b = build_policy(variant_spec("proposed"))
    assert load_policy_weights(b, tmp_path / "s", "proposed") == 0
    for (k, va), (_, vb) in zip(a.policy.state_dict().items(), b.state_dict().items(), strict=True):
        assert torch.equal(va, vb), k
    with pytest.raises(CfgError, match="variant"):
        load_policy_weights(b, tmp_path / "s", "no-stack")
    venv.close()


@pytest.mark.parametrize("variant", ["no-lstm", "ppo"])
def test_feedforward_variants_clone_the_expert_too(variant: str) -> None:
    """The no-LSTM ablation and the PPO baseline go through the same DAgger pipeline."""
    import gymnasium as gym

    import simulator  # noqa: F401
    from policies.evaluation.methods import make_policy
    from policies.training.imitation import is_recurrent

    torch.manual_seed(0)
    cfg = load_pretrain_config(None, ["seq_len=16", "batch_sequences=8", "learning_rate=0.001",
                                      f'variant="{variant}"'])
    spec = variant_spec(variant)
    policy = build_policy(spec)
    assert not is_recurrent(policy)
    envs = [gym.make("UAVNav-v0", scenario="empty", instance=None, split="train", max_steps=60,
                     frame_stack=spec.frames == 2) for _ in range(2)]
    try:
        episodes, stats = collect(policy, envs, [make_policy("goal-shield") for _ in envs], 160, 1.0, cfg,
                                  np.random.default_rng(0))
    finally:
        for e in envs:
            e.close()
    chunks = [c for e in episodes for c in e]
    assert stats.steps >= 160 and chunks[0].lidar.shape[1] == spec.frames
    assert chunks[0].h0.shape == (4, 0)  # no recurrent state to carry

    def mse() -> float:
        with torch.no_grad():
            b = _batch(chunks[:8], cfg.seq_len)
            mean, value = policy_outputs(policy, b)
            assert value.shape == b["ret"].shape
            return float((((mean - b["target"]) ** 2).sum(-1) * b["mask"]).sum() / b["mask"].sum())

    before = mse()
    train_epochs(policy, episodes, 6, cfg, np.random.default_rng(1))
    assert mse() < 0.5 * before


def test_shielded_expert_labels_the_velocity_the_shield_would_fly() -> None:
    """no-shield ablation: the env has no shield, so the label must carry its correction."""
    from companion.core import action as action_mod
    from companion.core.shield import Shield
    from companion.core.spec import ACTION, LIDAR
    from policies.baselines.goal_shield import GoalShieldPolicy
    from policies.training.imitation import ShieldedExpert

    lidar = np.ones((2, LIDAR.n_layers, LIDAR.sectors_per_layer), np.float32)
    state = np.zeros(15, np.float32)
    state[0] = 0.5  # goal straight ahead
    obs = {"lidar": lidar, "state": state}
    inner = GoalShieldPolicy()
    expert = ShieldedExpert(inner)
    assert expert.name == "goal-shield+shield"
    np.testing.assert_allclose(expert.act(obs), inner.act(obs), atol=1e-12)  # free space: unchanged
    lidar[:, :, 0] = 0.3 / LIDAR.max_range_m  # a wall 0.3 m ahead, every layer
    label = expert.act(obs)
    assert label[0] < 0.5 * inner.act(obs)[0]  # the approach is (mostly) removed
    shielded = Shield().apply(action_mod.action_to_velocity(inner.act(obs)),
                              lidar[0].astype(np.float64) * LIDAR.max_range_m).velocity_m_s
    np.testing.assert_allclose(action_mod.action_to_velocity(label), shielded, atol=1e-9)
    assert ACTION.v_max_m_s > 0


def test_fresh_data_needs_one_entry_per_round() -> None:
    with pytest.raises(ConfigError, match="fresh_data"):
        load_pretrain_config(None, ["fresh_data=[true]"])  # default has four rounds
    cfg = load_pretrain_config(Path("policies/configs/pretrain.toml"), [])
    assert cfg.fresh_data == (False, False, True) and len(cfg.steps_per_round) == 3


def test_prev_action_noise_perturbs_only_the_observed_previous_action(monkeypatch) -> None:
    import policies.training.imitation as imitation
    from policies.training.imitation import PREV_ACTION, Chunk

    cfg = load_pretrain_config(None, ["seq_len=4", "batch_sequences=2", "prev_action_noise=0.5",
                                      "refresh_states=false"])
    state = np.tile(np.linspace(-0.9, 0.9, 15, dtype=np.float32), (4, 1))
    chunks = [Chunk(np.full((4, 2, 5, 72), 0.5, np.float32), state.copy(), np.full((4, 3), 0.25, np.float32),
                    np.zeros(4, np.float32), np.zeros((4, 256), np.float32)) for _ in range(2)]
    seen: list[dict[str, torch.Tensor]] = []
    real = imitation.policy_outputs

    def spy(policy, batch):
        seen.append({k: v.clone() for k, v in batch.items()})
        return real(policy, batch)

    monkeypatch.setattr(imitation, "policy_outputs", spy)
    policy = build_policy(variant_spec("proposed"))
    train_epochs(policy, [chunks], 2, cfg, np.random.default_rng(0))
    assert len(seen) == 2
    for b in seen:
        s = b["state"].numpy()
        keep = np.ones(15, bool)
        keep[PREV_ACTION] = False
        np.testing.assert_array_equal(s[:, keep], np.tile(state[0, keep], (8, 1)))
        assert np.abs(s[:, PREV_ACTION] - state[0, PREV_ACTION]).min() > 0.0  # every step perturbed
        assert np.all(np.abs(s[:, PREV_ACTION]) <= 1.0)
        np.testing.assert_array_equal(b["target"].numpy(), 0.25)
    assert not np.array_equal(seen[0]["state"].numpy(), seen[1]["state"].numpy())  # fresh each epoch
    np.testing.assert_array_equal(chunks[0].state, state)  # the stored data is untouched


@pytest.mark.parametrize("variant", ["proposed", "ppo"])
def test_an_exported_actor_loads_onto_the_policy_and_leaves_the_critic(variant: str) -> None:
    from companion.core.errors import PolicyLoadError
    from policies.net.model import actor_from_policy, actor_state_dict, load_actor_into_policy

    spec = variant_spec(variant)
    torch.manual_seed(0)
    actor = actor_from_policy(build_policy(spec), spec)
    torch.manual_seed(1)
    target = build_policy(spec)
    critic_before = {k: v.clone() for k, v in target.state_dict().items() if "value" in k}
    load_actor_into_policy(target, actor)
    got = actor_state_dict(target)
    assert got.keys() == actor.state_dict().keys()
    for k, v in actor.state_dict().items():
        assert torch.equal(got[k], v), k
    for k, v in critic_before.items():
        assert torch.equal(target.state_dict()[k], v), k
    other = "no-stack" if variant == "proposed" else "no-lstm"  # one LiDAR frame vs two
    with pytest.raises(PolicyLoadError, match="does not fit"):
        load_actor_into_policy(build_policy(variant_spec(other)), actor)


def test_init_actor_and_init_from_together_are_refused() -> None:
    with pytest.raises(ConfigError, match="init_from and init_actor"):
        load_pretrain_config(None, ['init_from="a"', 'init_actor="b.safetensors"'])


@pytest.mark.slow
def test_critic_fit_keeps_the_actor_and_trains_only_the_critic(tmp_path: Path) -> None:
    """``fit = "critic"`` from an exported actor: the exported weights come back bit for bit,
    the resume dir carries that actor, and the critic moved."""
    from safetensors.torch import load_file

    from policies.net.model import actor_from_policy
    from policies.training.export import export_actor
    from policies.training.train_state import _policy_state_dict

    spec = variant_spec("no-lstm")
    torch.manual_seed(3)
    src = tmp_path / "src.safetensors"
    export_actor(actor_from_policy(build_policy(spec), spec), src)
    runs = {}
    for epochs in (0, 2):
        out = tmp_path / f"cf{epochs}"
        assert main(["--config", "policies/configs/critic-fit.toml", "--out", str(out), "--log-level", "WARNING",
                     "--set", 'variant="no-lstm"', "--set", f'init_actor="{src}"',
                     "--set", "steps_per_round=[96]", "--set", f"epochs_per_round=[{epochs}]",
                     "--set", "n_envs=2", "--set", "seq_len=16", "--set", "validation=false",
                     "--set", "torch_threads=1"]) == 0
        exported = load_file(str(out / "pretrain.safetensors"))
        for k, v in load_file(str(src)).items():
            assert torch.equal(exported[k], v), k
        runs[epochs] = _policy_state_dict(out / "resume", read_train_state_meta(out / "resume"))
    assert torch.equal(runs[0]["action_net.weight"], runs[2]["action_net.weight"])
    assert torch.equal(runs[0]["features_extractor.mlp.0.weight"], runs[2]["features_extractor.mlp.0.weight"])
    assert not torch.equal(runs[0]["value_net.weight"], runs[2]["value_net.weight"])


def test_a_missing_init_actor_is_a_clear_error(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    rc = main(["--out", str(tmp_path / "x"), "--set", f'init_actor="{tmp_path / "none.safetensors"}"',
               "--set", "validation=false"])
    assert rc == 2
    assert "policy weights missing" in capsys.readouterr().err


def test_response_spread_reaches_the_rounds_envs_and_the_fine_tune_config(tmp_path: Path, monkeypatch) -> None:
    """``response_spread`` flies the DAgger rounds on the randomised vehicle, and the resume
    directory's fine-tune config keeps it, so ``uav-train --resume`` trains on the same vehicles."""
    from policies.training import imitation
    from policies.training.pretrain_config import finetune_config

    cfg = load_pretrain_config(None, ["response_spread=0.5", "n_envs=2"])
    train_cfg = finetune_config(cfg, None)
    assert train_cfg.response_spread == 0.5
    assert finetune_config(load_pretrain_config(None, []), None).response_spread == 0.0

    made: list[dict] = []

    class StopError(Exception):
        pass

    def make(env_id: str, **kwargs):
        made.append(kwargs)
        raise StopError

    monkeypatch.setattr(imitation.gym, "make", make)
    with pytest.raises(StopError):
        imitation.pretrain(cfg, tmp_path / "pt", train_cfg)
    assert made[0]["response_spread"] == 0.5
    with pytest.raises(ConfigError, match="response_spread"):
        load_pretrain_config(None, ["response_spread=1.5"])
