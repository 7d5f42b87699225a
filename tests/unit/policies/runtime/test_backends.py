"""PolicyRunner backends: the in-memory ONNX graph (fp32 and int8) against torch, selection, errors."""

from __future__ import annotations

import sys
from pathlib import Path

import numpy as np
import pytest
import torch

from companion.core.errors import PolicyLoadError
from policies.commands import uav_bench
from policies.net.network import ActorNet, NetworkSpec
from policies.runtime import runner as runner_mod
from policies.runtime.onnx_graph import build_actor_model, dequantize_blockwise_int8, quantize_blockwise_int8
from policies.runtime.runner import ACTION_TOLERANCE, BACKENDS, PolicyRunner
from policies.training.export import export_actor

pytest.importorskip("onnxruntime")
pytest.importorskip("onnx")


def _obs_seq(n: int, frames: int = 2, seed: int = 0) -> list[dict[str, np.ndarray]]:
    rng = np.random.default_rng(seed)
    return [{"lidar": rng.random((frames, 5, 72), dtype=np.float32),
             "state": rng.standard_normal(15).astype(np.float32)} for _ in range(n)]


def _actor(variant: str = "proposed", seed: int = 0, head_gain: float = 20.0) -> ActorNet:
    torch.manual_seed(seed)
    actor = ActorNet(NetworkSpec.for_variant(variant))
    with torch.no_grad():  # SB3's init leaves the mean near 0; a large head is the hard case
        actor.action_net.weight.mul_(head_gain)
    return actor.eval()


def _max_error(a: PolicyRunner, b: PolicyRunner, obs: list[dict[str, np.ndarray]]) -> float:
    a.reset()
    b.reset()
    return max(float(np.abs(a.act(o) - b.act(o)).max()) for o in obs)


def test_quantize_blockwise_by_hand() -> None:
    w = np.zeros((2, 40), np.float32)  # K = 40: two blocks of 32, the second zero-padded
    w[0, 0], w[0, 1], w[0, 2] = 1.27, -0.64, 0.004  # block max 1.27 -> scale 0.01
    w[1, 35] = -2.54  # row 1: first block all zero, second block scale 0.02
    codes, scales = quantize_blockwise_int8(w, 32)
    assert codes.shape == (2, 2, 32) and codes.dtype == np.uint8
    np.testing.assert_allclose(scales, [0.01, 1.0, 1.0, 0.02], rtol=1e-6)  # zero block: scale 1
    assert codes[0, 0, :3].tolist() == [128 + 127, 128 - 64, 128 + 0]  # 0.004 / 0.01 rounds to 0
    assert codes[1, 1, 3] == 128 - 127
    assert codes[0, 1].tolist() == [128] * 32
    back = dequantize_blockwise_int8(codes, scales, 40)
    assert back.shape == (2, 40)
    assert np.abs(back - w).max() <= 0.02 / 2 + 1e-7  # at most half a step of the block's scale


def test_int8_layer_layout_matches_onnxruntime() -> None:
    """One MatMulNBits node on activations that block-quantize exactly (integers, each block's
    max 127) computes x @ dequantized(W).T: our codes, scales and zero point mean what ORT reads."""
    import onnx
    import onnxruntime as ort

    rng = np.random.default_rng(1)
    k, n = 64, 8
    w = rng.standard_normal((n, k)).astype(np.float32)
    codes, scales = quantize_blockwise_int8(w, 32)
    x = rng.integers(-127, 128, size=(1, k)).astype(np.float32)
    x[0, 0] = x[0, 32] = 127.0
    node = onnx.helper.make_node("MatMulNBits", ["x", "codes", "scales"], ["y"], domain="com.microsoft",
                                 K=k, N=n, bits=8, block_size=32, accuracy_level=4)
    graph = onnx.helper.make_graph(
        [node], "one", [onnx.helper.make_tensor_value_info("x", onnx.TensorProto.FLOAT, [1, k])],
        [onnx.helper.make_tensor_value_info("y", onnx.TensorProto.FLOAT, [1, n])],
        [onnx.numpy_helper.from_array(codes, "codes"), onnx.numpy_helper.from_array(scales, "scales")])
    model = onnx.helper.make_model(graph, opset_imports=[onnx.helper.make_opsetid("", 19),
                                                         onnx.helper.make_opsetid("com.microsoft", 1)])
    model.ir_version = 9
    sess = ort.InferenceSession(model.SerializeToString(), providers=["CPUExecutionProvider"])
    (y,) = sess.run(None, {"x": x})
    want = x.astype(np.float64) @ dequantize_blockwise_int8(codes, scales, k).T.astype(np.float64)
    np.testing.assert_allclose(y, want, rtol=1e-5, atol=1e-3)


@pytest.mark.parametrize("variant", ["proposed", "no-stack", "no-lstm"])
def test_onnx_fp32_backend_matches_torch(variant: str) -> None:
    actor = _actor(variant, seed=3)
    frames = actor.spec.frames
    onnx = PolicyRunner(actor, backend="onnx")
    assert onnx.backend == "onnx" and onnx.agreement_max_abs is not None
    assert onnx.agreement_max_abs < 1e-5
    assert _max_error(onnx, PolicyRunner(actor), _obs_seq(20, frames, seed=4)) < 1e-5


def test_onnx_graph_takes_a_batch() -> None:
    import onnxruntime as ort

    actor = _actor(seed=5)
    sess = ort.InferenceSession(build_actor_model(actor), providers=["CPUExecutionProvider"])
    rng = np.random.default_rng(6)
    lidar = rng.random((3, 2, 5, 72), dtype=np.float32)
    state = rng.standard_normal((3, 15)).astype(np.float32)
    h = rng.standard_normal((1, 3, 256)).astype(np.float32)
    c = rng.standard_normal((1, 3, 256)).astype(np.float32)
    a, h1, c1 = sess.run(None, {"lidar": lidar, "state": state, "h": h, "c": c})
    with torch.no_grad():
        want = actor(*(torch.from_numpy(v) for v in (lidar, state, h, c)))
    for got, ref in zip((a, h1, c1), want, strict=True):
        np.testing.assert_allclose(got, ref.numpy(), atol=1e-5)


def test_int8_backend_stays_within_the_action_budget() -> None:
    actor = _actor(seed=7)  # head x20: |a| ~ 0.4, the int8 error scales with it
    int8 = PolicyRunner(actor, backend="onnx-int8")
    assert int8.backend == "onnx-int8"
    err = _max_error(int8, PolicyRunner(actor), _obs_seq(200, seed=8))
    assert 1e-6 < err <= ACTION_TOLERANCE  # quantized (not the fp32 graph), yet within budget


def test_int8_reset_equals_a_fresh_runner_and_state_is_carried() -> None:
    actor = _actor(seed=9)
    obs = _obs_seq(6, seed=10)
    used = PolicyRunner(actor, backend="onnx-int8")
    first, second = used.act(obs[0]), used.act(obs[0])
    assert not np.allclose(first, second)  # the LSTM state moved
    for o in obs:
        used.act(o)
    h, c = used.state
    assert h.shape == c.shape == (1, 1, 256) and np.abs(h).sum() > 0
    used.reset()
    assert np.abs(used.state[0]).sum() == 0
    fresh = PolicyRunner(actor, backend="onnx-int8")
    for o in obs[:3]:
        np.testing.assert_array_equal(used.act(o), fresh.act(o))


def test_load_with_backend_writes_nothing(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    path = export_actor(_actor(seed=11), tmp_path / "w" / "proposed.safetensors")
    before = sorted(p.name for p in path.parent.iterdir())
    import tempfile

    def no_temp(*_a, **_k):
        raise AssertionError("a backend must not need a temporary file")

    monkeypatch.setattr(tempfile, "mkdtemp", no_temp)
    monkeypatch.setattr(tempfile, "mkstemp", no_temp)
    runner = PolicyRunner.load(path, backend="auto")
    assert runner.backend == "sparse-int16"
    assert sorted(p.name for p in path.parent.iterdir()) == before
    assert runner.act(_obs_seq(1)[0]).shape == (3,)


def test_unknown_backend_is_a_value_error(tmp_path: Path) -> None:
    with pytest.raises(ValueError, match="unknown policy backend 'tensorrt'"):
        PolicyRunner(_actor(), backend="tensorrt")
    with pytest.raises(ValueError, match="expected one of"):  # before any file is read
        PolicyRunner.load(tmp_path / "nope.safetensors", backend="int4")


def test_missing_onnxruntime(monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setitem(sys.modules, "onnxruntime", None)  # import now raises ImportError
    with pytest.raises(PolicyLoadError, match="onnxruntime is not installed"):
        PolicyRunner(_actor(), backend="onnx")
    auto = PolicyRunner(_actor(), backend="auto")
    assert auto.backend == "torch" and auto.agreement_max_abs is None


def test_a_backend_that_disagrees_is_refused_or_skipped(monkeypatch: pytest.MonkeyPatch) -> None:
    actor = _actor(seed=12)
    monkeypatch.setattr(runner_mod, "ACTION_TOLERANCE", 1e-5)  # fp32 passes, int8 cannot
    with pytest.raises(PolicyLoadError, match="'onnx-int8' disagrees with the float64 reference"):
        PolicyRunner(actor, backend="onnx-int8")
    assert PolicyRunner(actor, backend="onnx").backend == "onnx"
    int16_err = PolicyRunner(actor, backend="sparse-int16").agreement_max_abs
    fp32_err = PolicyRunner(actor, backend="sparse").agreement_max_abs
    assert fp32_err < int16_err
    monkeypatch.setattr(runner_mod, "AUTO_CHECK_TOLERANCE", 0.5 * (fp32_err + int16_err))
    assert PolicyRunner(actor, backend="auto").backend == "sparse"  # int16 refused, exact fp32 next
    monkeypatch.setattr(runner_mod, "AUTO_CHECK_TOLERANCE", 1e-3)
    assert PolicyRunner(actor, backend="auto").backend == "sparse-int16"  # the default, tried first
    monkeypatch.setattr(runner_mod, "AUTO_CHECK_TOLERANCE", 1e-5)
    monkeypatch.setattr(runner_mod, "AUTO_ORDER", ("onnx-int8", "onnx"))
    assert PolicyRunner(actor, backend="auto").backend == "onnx"
    monkeypatch.setattr(runner_mod, "AUTO_ORDER", ("sparse", "onnx-int8", "onnx"))
    monkeypatch.setattr(runner_mod, "AUTO_CHECK_TOLERANCE", 0.0)
    assert PolicyRunner(actor, backend="auto").backend == "torch"


def test_bench_offers_the_runner_backends() -> None:
    assert uav_bench.BACKENDS == BACKENDS


@pytest.mark.parametrize("variant", ["proposed", "no-stack", "no-lstm"])
def test_sparse_backend_is_exact_fp32_and_carries_the_state(variant: str) -> None:
    actor = _actor(variant, seed=13)
    frames = actor.spec.frames
    sparse = PolicyRunner(actor, backend="sparse")
    assert sparse.backend == "sparse" and sparse.agreement_max_abs < 1e-5
    obs = _obs_seq(64, frames=frames, seed=14)
    assert _max_error(sparse, PolicyRunner(actor), obs) < 1e-5
    sparse.reset()
    ref = PolicyRunner(actor)
    for o in obs[:10]:
        sparse.act(o)
        ref.act(o)
    for a, b in zip(sparse.state, ref.state, strict=True):
        assert a.shape == b.shape
        np.testing.assert_allclose(a, b, atol=1e-5)
    sparse.reset()
    assert np.abs(sparse.state[0]).sum() == 0 and np.abs(sparse.state[1]).sum() == 0


@pytest.mark.parametrize("variant", ["proposed", "no-lstm"])
def test_sparse_int16_stays_within_the_auto_budget_and_carries_the_state(variant: str) -> None:
    """int16 weights after the first fused layer: the same kernel, half the bytes streamed."""
    actor = _actor(variant, seed=17)
    q = PolicyRunner(actor, backend="sparse-int16")
    assert q.backend == "sparse-int16" and q._engine.precision == "int16"
    assert 1e-9 < q.agreement_max_abs < runner_mod.AUTO_CHECK_TOLERANCE  # quantised, and close
    obs = _obs_seq(200, frames=actor.spec.frames, seed=18)
    assert _max_error(q, PolicyRunner(actor), obs) < 1e-4  # over 200 carried steps
    q.reset()
    assert np.abs(q.state[0]).sum() == 0


@pytest.mark.parametrize(("bits", "dtype"), [(16, np.int16), (8, np.int8)])
def test_quantiser_is_per_output_channel_and_round_trips(bits: int, dtype: type) -> None:
    from policies.runtime.sparse_actor import quantize_rows

    rng = np.random.default_rng(19)
    w = (rng.normal(size=(64, 32)) * rng.uniform(0.01, 10.0, size=32)).astype(np.float32)
    w[:, 5] = 0.0  # an all-zero output column keeps scale 1 (no division by zero)
    codes, scale = quantize_rows(w, bits)
    assert codes.dtype == dtype and scale.shape == (32,) and scale[5] == 1.0
    assert np.abs(codes).max() == 2 ** (bits - 1) - 1
    err = np.abs(codes * scale - w).max(axis=0)
    assert (err <= 0.5 * scale + 1e-12).all()  # half a code step, per column
    with pytest.raises(ValueError, match="bits must be 8 or 16"):
        quantize_rows(w, 4)


def test_sparse_int8_has_its_own_budget_and_is_never_auto() -> None:
    actor = _actor(seed=21)
    q8 = PolicyRunner(actor, backend="sparse-int8")
    assert q8.backend == "sparse-int8" and q8._engine.precision == "int8"
    q16 = PolicyRunner(actor, backend="sparse-int16")
    # int8 codes: coarser than int16, inside the budget int8 has of its own
    assert q16.agreement_max_abs < q8.agreement_max_abs <= runner_mod.BACKEND_TOLERANCE["sparse-int8"]
    assert "sparse-int8" not in runner_mod.AUTO_ORDER


def test_fast_tanh_and_sigmoid_match_float64() -> None:
    """The sparse kernel's branch-free tanh/sigmoid (they let the gate loops vectorise)."""
    from numba import njit

    from policies.runtime.sparse_actor import fast_sigmoid, fast_tanh

    @njit
    def both(x):
        t = np.empty_like(x)
        s = np.empty_like(x)
        for i in range(x.shape[0]):
            t[i] = fast_tanh(x[i])
            s[i] = fast_sigmoid(x[i])
        return t, s

    x = np.concatenate([np.linspace(-30.0, 30.0, 600_001), [0.0, -0.0, 1e-30, -1e-30, np.inf, -np.inf]]
                       ).astype(np.float32)
    t, s = both(x)
    x64 = x.astype(np.float64)
    assert np.abs(t - np.tanh(x64)).max() < 4e-7
    assert np.abs(s - 1.0 / (1.0 + np.exp(-x64))).max() < 3e-7
    assert (np.abs(t) <= 1.0).all() and ((s >= 0.0) & (s <= 1.0)).all()


def test_sparse_backend_skips_zero_inputs_without_changing_the_answer() -> None:
    """The features that feed the big layer are mostly exact zeros in a trained policy; here
    conv2's bias is pushed down so that most are, as in the shipped weights (~99 %)."""
    actor = _actor(seed=15)
    with torch.no_grad():
        actor.encoder.conv2.bias.sub_(0.5)
    obs = _obs_seq(40, seed=16)
    with torch.no_grad():
        z = actor.encoder.conv_features(torch.from_numpy(np.stack([o["lidar"] for o in obs])))
    assert (z == 0).float().mean() > 0.9
    assert _max_error(PolicyRunner(actor, backend="sparse"), PolicyRunner(actor), obs) < 1e-5


def test_the_shipped_policy_flies_on_mostly_zero_cnn_features() -> None:
    """What the sparse backend's speed rests on (policies.runtime.sparse_actor): on a real flight of
    the shipped weights almost all of the big layer's 5,760 inputs are exactly zero."""
    from simulator.world.env import UAVNavEnv

    runner = PolicyRunner.load()
    env = UAVNavEnv(scenario="d", split="test")
    obs, _ = env.reset(options={"instance": 0, "episode_seed": 3})
    lidar = []
    for _ in range(150):
        lidar.append(obs["lidar"])
        obs, _, term, trunc, _ = env.step(runner.act(obs))
        if term or trunc:
            break
    env.close()
    with torch.no_grad():
        z = runner.actor.encoder.conv_features(torch.from_numpy(np.stack(lidar)))
    assert float((z == 0).float().mean()) > 0.95
