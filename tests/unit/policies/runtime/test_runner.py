"""Shipped weights: export → PolicyRunner round trip, refusals, SB3 agreement, ONNX agreement."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
import torch

from companion.core.errors import PolicyLoadError
from policies.net.model import actor_from_policy, build_policy, variant_spec
from policies.net.network import ActorNet, NetworkSpec
from policies.runtime.runner import PolicyRunner
from policies.training.export import export_actor, export_onnx


def _obs_seq(n: int, frames: int = 2, seed: int = 0) -> list[dict[str, np.ndarray]]:
    rng = np.random.default_rng(seed)
    return [{"lidar": rng.random((frames, 5, 72), dtype=np.float32),
             "state": rng.standard_normal(15).astype(np.float32)} for _ in range(n)]


def _random_actor(variant: str = "proposed", seed: int = 0) -> ActorNet:
    torch.manual_seed(seed)
    actor = ActorNet(NetworkSpec.for_variant(variant))
    with torch.no_grad():  # SB3 init leaves the mean near 0; spread it so clipping matters
        actor.action_net.weight.mul_(20.0)
    return actor.eval()


@pytest.fixture()
def shipped(tmp_path: Path) -> Path:
    return export_actor(_random_actor(), tmp_path / "proposed.safetensors", training_steps=123,
                        evaluation={"success_rate": 0.5})


def test_round_trip_reproduces_the_actor(shipped: Path) -> None:
    runner = PolicyRunner.load(shipped, expected_variant="proposed")
    assert runner.metadata["obs_version"] == "obs-v1"
    assert runner.metadata["training_steps"] == 123
    ref = _random_actor()
    h, c = ref.initial_state(1)
    for obs in _obs_seq(4):
        a = runner.act(obs)
        with torch.no_grad():
            want, h, c = ref(torch.from_numpy(obs["lidar"])[None], torch.from_numpy(obs["state"])[None], h, c)
        assert a.shape == (3,) and a.dtype == np.float32
        assert np.all(np.abs(a) <= 1.0)
        np.testing.assert_allclose(a, want[0].numpy(), atol=1e-6)


def test_reset_equals_a_fresh_runner(shipped: Path) -> None:
    obs = _obs_seq(6)
    used = PolicyRunner.load(shipped)
    for o in obs:
        used.act(o)
    assert np.abs(used.state[0]).sum() > 0
    used.reset()
    fresh = PolicyRunner.load(shipped)
    for o in obs[:3]:
        np.testing.assert_array_equal(used.act(o), fresh.act(o))


def test_state_is_carried_between_steps(shipped: Path) -> None:
    runner = PolicyRunner.load(shipped)
    o = _obs_seq(1)[0]
    first, second = runner.act(o), runner.act(o)
    assert not np.allclose(first, second)


def _edit_meta(path: Path, **changes) -> None:
    meta_path = path.with_suffix(".json")
    meta = json.loads(meta_path.read_text())
    meta.update(changes)
    meta_path.write_text(json.dumps(meta))


def test_refuses_wrong_obs_version(shipped: Path) -> None:
    _edit_meta(shipped, obs_version="obs-v0")
    with pytest.raises(PolicyLoadError, match="obs_version"):
        PolicyRunner.load(shipped)


def test_refuses_unexpected_variant(shipped: Path) -> None:
    with pytest.raises(PolicyLoadError, match="expected 'no-stack'"):
        PolicyRunner.load(shipped, expected_variant="no-stack")


def test_refuses_weights_that_do_not_fit_the_variant(shipped: Path) -> None:
    _edit_meta(shipped, variant="no-stack", network=NetworkSpec.for_variant("no-stack").as_dict())
    with pytest.raises(PolicyLoadError, match="do not fit"):
        PolicyRunner.load(shipped)


def test_refuses_missing_files(tmp_path: Path, shipped: Path) -> None:
    with pytest.raises(PolicyLoadError, match="missing"):
        PolicyRunner.load(tmp_path / "nope.safetensors")
    shipped.with_suffix(".json").unlink()
    with pytest.raises(PolicyLoadError, match="metadata missing"):
        PolicyRunner.load(shipped)


def test_refuses_truncated_file(shipped: Path) -> None:
    data = shipped.read_bytes()
    shipped.write_bytes(data[: len(data) // 2])
    with pytest.raises(PolicyLoadError, match="SHA-256"):
        PolicyRunner.load(shipped)
    _edit_meta(shipped, sha256=None)  # without the digest the safetensors reader must catch it
    with pytest.raises(PolicyLoadError, match="unreadable safetensors"):
        PolicyRunner.load(shipped)


def test_refuses_non_finite_and_unreadable_weights(tmp_path: Path) -> None:
    actor = _random_actor()
    with torch.no_grad():
        actor.pi[0].bias[3] = float("nan")
    with pytest.raises(PolicyLoadError, match=r"do not fit variant 'proposed': tensor pi\.0\.bias holds NaN"):
        PolicyRunner.load(export_actor(actor, tmp_path / "nan.safetensors"))
    bf16 = export_actor(_random_actor().to(torch.bfloat16), tmp_path / "bf16.safetensors")
    with pytest.raises(PolicyLoadError, match=r"bfloat16.*must be float16, float32 or float64"):
        PolicyRunner.load(bf16)
    # (the message depends on whether ml_dtypes has taught numpy bfloat16 in this process; the
    # refusal does not)
    half = export_actor(_random_actor().to(torch.float16), tmp_path / "half.safetensors")
    assert PolicyRunner.load(half).act(_obs_seq(1)[0]).dtype == np.float32  # widened to float32


def test_a_loaded_runner_builds_its_torch_actor_on_demand(shipped: Path) -> None:
    runner = PolicyRunner.load(shipped, backend="sparse")
    assert runner._actor is None  # the sparse engine and its check never needed torch's module
    ref = _random_actor()
    for k, v in ref.state_dict().items():
        assert torch.equal(runner.actor.state_dict()[k], v), k
    assert not any(p.requires_grad for p in runner.actor.parameters())


@pytest.mark.parametrize(("variant", "exploration"), [("proposed", "gaussian"), ("no-stack", "gaussian"),
                                                      ("no-lstm", "gaussian"), ("proposed", "sde"),
                                                      ("proposed", "held")])
def test_runner_matches_sb3_deterministic_predict(tmp_path: Path, variant: str, exploration: str) -> None:
    torch.manual_seed(7)
    spec = variant_spec(variant, exploration)
    policy = build_policy(spec).eval()
    with torch.no_grad():
        policy.action_net.weight.mul_(20.0)
    path = export_actor(actor_from_policy(policy, spec), tmp_path / "p.safetensors")
    runner = PolicyRunner.load(path, expected_variant=variant)
    state = None
    for i, o in enumerate(_obs_seq(5, frames=spec.frames, seed=3)):
        batch = {k: v[None] for k, v in o.items()}
        want, state = policy.predict(batch, state, np.array([i == 0]), deterministic=True)
        np.testing.assert_allclose(runner.act(o), want[0], atol=1e-5)


@pytest.mark.parametrize("variant", ["proposed", "no-lstm"])
def test_onnx_agrees_with_torch(tmp_path: Path, variant: str) -> None:
    ort = pytest.importorskip("onnxruntime")
    actor = _random_actor(variant, seed=11)
    path = export_onnx(actor, tmp_path / "actor.onnx")
    opts = ort.SessionOptions()
    opts.intra_op_num_threads = 1
    sess = ort.InferenceSession(str(path), opts, providers=["CPUExecutionProvider"])
    h, c = actor.initial_state(1)
    hn, cn = h.numpy(), c.numpy()
    worst = 0.0
    for o in _obs_seq(6, seed=5):
        lidar, state = o["lidar"][None], o["state"][None]
        with torch.no_grad():
            a, h, c = actor(torch.from_numpy(lidar), torch.from_numpy(state), h, c)
        an, hn, cn = sess.run(None, {"lidar": lidar, "state": state, "h": hn, "c": cn})
        worst = max(worst, float(np.abs(an - a.numpy()).max()), float(np.abs(hn - h.numpy()).max()))
    assert worst < 1e-5


def test_onnx_runner_follows_the_torch_runner(tmp_path: Path, shipped: Path) -> None:
    pytest.importorskip("onnxruntime")
    runner = PolicyRunner.load(shipped)
    onnx = runner.onnx_runner(tmp_path / "a.onnx")
    assert onnx.frames == runner.frames == 2
    obs = _obs_seq(5, seed=9)
    for o in obs:
        np.testing.assert_allclose(onnx.act(o), runner.act(o), atol=1e-5)
    onnx.reset()
    runner.reset()
    np.testing.assert_allclose(onnx.act(obs[0]), runner.act(obs[0]), atol=1e-5)
