"""The network (docs/design.md §9): parameter counts, shapes, circular azimuth padding, LSTM routing."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from policies.net.model import SequenceLstmPolicy, build_policy, describe, variant_spec
from policies.net.network import ActorNet, LidarStateEncoder, NetworkSpec, count_parameters, run_lstm


def test_parameter_counts_match_the_paper() -> None:
    # worked by hand: conv 992 + 18,496, MLP 1,478,656 + 65,792, LSTM 526,336 each,
    # heads 65,792 each, action_net 771, log_std 3, value_net 257
    assert describe(variant_spec("proposed")) == {"total_params": 2_749_223, "actor_params": 2_156_838}


def test_actor_net_has_exactly_the_actor_path() -> None:
    assert count_parameters(ActorNet(NetworkSpec.for_variant("proposed"))) == 2_156_838


def test_ablation_variants_build() -> None:
    # one frame: conv1 loses 32*15 weights; no LSTM: both LSTMs gone
    assert describe(variant_spec("no-stack"))["total_params"] == 2_749_223 - 480
    assert describe(variant_spec("no-lstm"))["total_params"] == 2_749_223 - 2 * 526_336 + 0
    assert describe(variant_spec("no-shield")) == describe(variant_spec("proposed"))


@pytest.mark.parametrize("frames", [2, 1])
def test_extractor_shapes(frames: int) -> None:
    enc = LidarStateEncoder(frames=frames)
    lidar = torch.rand(3, frames, 5, 72)
    assert enc.conv_features(lidar).shape == (3, 64, 5, 18)
    assert enc.cnn_dim == 5_760
    out = enc({"lidar": lidar, "state": torch.rand(3, 15)})
    assert out.shape == (3, 256)
    assert enc.features_dim == 256


def _conv_delta(enc: LidarStateEncoder, layer: int, sector: int) -> torch.Tensor:
    torch.manual_seed(0)
    base = torch.rand(1, 2, 5, 72)
    bumped = base.clone()
    bumped[0, :, layer, sector] += 1.0
    with torch.no_grad():
        return (enc.conv_features(bumped) - enc.conv_features(base)).abs()[0].sum(dim=0)  # (5, 18)


def test_azimuth_padding_wraps_around() -> None:
    torch.manual_seed(1)
    enc = LidarStateEncoder(frames=2)
    # a return at sector 0 reaches the last output column (sectors 68..71 side) ...
    d0 = _conv_delta(enc, layer=2, sector=0)
    assert d0[:, 17].sum() > 0
    assert d0[:, 8].sum() == 0  # ... but not the far side of the ring
    # and a return at sector 71 reaches the first column
    d71 = _conv_delta(enc, layer=2, sector=71)
    assert d71[:, 0].sum() > 0


def test_pitch_padding_does_not_wrap() -> None:
    torch.manual_seed(1)
    enc = LidarStateEncoder(frames=2)
    d = _conv_delta(enc, layer=0, sector=36)
    assert d[0].sum() > 0
    assert d[4].sum() == 0  # the top layer's receptive field never sees the bottom layer


def _reference_sequence(features, states, starts, lstm):
    """sb3-contrib's per-step loop, copied as the reference."""
    n_seq = states[0].shape[1]
    seq = features.reshape((n_seq, -1, lstm.input_size)).swapaxes(0, 1)
    st = starts.reshape((n_seq, -1)).swapaxes(0, 1)
    out = []
    for x, s in zip(seq, st, strict=True):
        h, states = lstm(x.unsqueeze(0), ((1.0 - s).view(1, n_seq, 1) * states[0],
                                          (1.0 - s).view(1, n_seq, 1) * states[1]))
        out.append(h)
    return torch.flatten(torch.cat(out).transpose(0, 1), start_dim=0, end_dim=1)


@pytest.mark.parametrize("n_seq", [1, 3])
def test_sequence_lstm_equals_the_per_step_loop(n_seq: int) -> None:
    torch.manual_seed(2)
    lstm = torch.nn.LSTM(8, 6)
    T = 7
    feats = torch.randn(n_seq * T, 8)
    states = (torch.randn(1, n_seq, 6), torch.randn(1, n_seq, 6))
    starts = torch.zeros(n_seq, T)
    starts[0, 0] = 1.0  # a sequence that begins an episode: its stored state must be ignored
    starts = starts.flatten()
    got, _ = SequenceLstmPolicy._process_sequence(feats, states, starts, lstm)
    want = _reference_sequence(feats, states, starts, lstm)
    torch.testing.assert_close(got, want, rtol=1e-5, atol=1e-6)


def test_sequence_lstm_falls_back_on_mid_sequence_starts() -> None:
    torch.manual_seed(3)
    lstm = torch.nn.LSTM(4, 5)
    feats = torch.randn(2 * 6, 4)
    states = (torch.randn(1, 2, 5), torch.randn(1, 2, 5))
    starts = torch.zeros(2, 6)
    starts[1, 3] = 1.0
    got, _ = SequenceLstmPolicy._process_sequence(feats, states, starts.flatten(), lstm)
    torch.testing.assert_close(got, _reference_sequence(feats, states, starts.flatten(), lstm))


def test_run_lstm_single_step_and_single_sequence_match_plain_lstm() -> None:
    torch.manual_seed(4)
    lstm = torch.nn.LSTM(8, 6)
    for T, B in [(1, 1), (1, 4), (9, 1)]:
        x = torch.randn(T, B, 8)
        s = (torch.randn(1, B, 6), torch.randn(1, B, 6))
        out, (h, c) = run_lstm(lstm, x, s)
        ref, (hr, cr) = lstm(x, s)
        torch.testing.assert_close(out, ref)
        torch.testing.assert_close(h, hr)
        torch.testing.assert_close(c, cr)


def test_sb3_episode_start_resets_the_lstm_state() -> None:
    torch.manual_seed(5)
    spec = variant_spec("proposed")
    policy = build_policy(spec).eval()
    rng = np.random.default_rng(0)
    obs = {"lidar": rng.random((1, 2, 5, 72), dtype=np.float32),
           "state": rng.standard_normal((1, 15)).astype(np.float32)}
    fresh, _ = policy.predict(obs, None, np.array([True]), deterministic=True)
    carried = None
    for _ in range(5):
        _, carried = policy.predict(obs, carried, np.array([False]), deterministic=True)
    assert np.abs(carried[0]).sum() > 0
    still, _ = policy.predict(obs, carried, np.array([False]), deterministic=True)
    masked, _ = policy.predict(obs, carried, np.array([True]), deterministic=True)
    np.testing.assert_allclose(masked, fresh, atol=1e-6)
    assert not np.allclose(still, fresh, atol=1e-6)


def test_sde_exploration_changes_only_the_log_std_and_is_recorded() -> None:
    gaussian, sde = variant_spec("proposed"), variant_spec("proposed", "sde")
    g, s = describe(gaussian), describe(sde)
    assert s["total_params"] - g["total_params"] == 256 * 3 - 3 == s["actor_params"] - g["actor_params"]
    policy = build_policy(sde)
    assert policy.use_sde and tuple(policy.log_std.shape) == (256, 3) == tuple(ActorNet(sde).log_std.shape)
    assert NetworkSpec.from_dict(sde.as_dict()) == sde
    old = {k: v for k, v in gaussian.as_dict().items() if k != "exploration"}  # metadata written before the field
    assert NetworkSpec.from_dict(old).exploration == "gaussian"
    with pytest.raises(ValueError, match="exploration"):
        NetworkSpec(exploration="pink")  # type: ignore[arg-type]


def test_held_exploration_holds_one_draw_until_the_noise_is_resampled() -> None:
    spec = variant_spec("proposed", "held")
    assert describe(spec) == describe(variant_spec("proposed"))  # log-std (1, 3) instead of (3,)
    policy = build_policy(spec).eval()
    assert policy.use_sde and tuple(policy.log_std.shape) == (1, 3) == tuple(ActorNet(spec).log_std.shape)
    with torch.no_grad():
        policy.log_std.copy_(torch.tensor([[0.0, -1.0, -2.0]]))
    torch.manual_seed(0)
    state = (torch.zeros(1, 1, 256), torch.zeros(1, 1, 256))
    rng = np.random.default_rng(0)

    def noise() -> tuple[torch.Tensor, torch.Tensor]:
        obs = {"lidar": torch.as_tensor(rng.random((1, 2, 5, 72), dtype=np.float32)),
               "state": torch.as_tensor(rng.normal(size=(1, 15)).astype(np.float32))}
        with torch.no_grad():
            dist, _ = policy.get_distribution(obs, state, torch.ones(1))
            return dist.get_actions() - dist.distribution.mean, dist.distribution.stddev

    policy.reset_noise(1)
    (a, std_a), (b, std_b) = noise(), noise()
    assert torch.allclose(a, b)  # two states, one draw
    assert torch.allclose(std_a, torch.exp(torch.tensor([[0.0, -1.0, -2.0]])), rtol=1e-4)  # SB3 adds 1e-6 to the variance
    assert torch.equal(std_a, std_b)
    policy.reset_noise(1)
    assert not torch.allclose(noise()[0], a)  # a new draw
