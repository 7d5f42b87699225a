"""policies.runtime.reference (the float64 self-check reference) against torch's ActorNet, and the
torch-free description of the network in policies.net.netspec."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from policies.net.netspec import VARIANTS, ActorWeights, NetworkSpec, parameter_shapes
from policies.net.network import ActorNet
from policies.runtime.reference import ReferenceActor
from policies.runtime.runner import PolicyRunner, max_action_error


def _actor(variant: str, seed: int = 0, *, head: str = "tanh") -> ActorNet:
    torch.manual_seed(seed)
    spec = NetworkSpec.for_variant(variant)
    actor = ActorNet(NetworkSpec(**{**spec.as_dict(), "head_activation": head}))
    with torch.no_grad():  # spread the mean so tanh and clipping are exercised
        for p in actor.parameters():
            p.mul_(3.0)
        actor.action_net.weight.mul_(5.0)
    return actor.eval()


def _obs(n: int, frames: int, seed: int = 0) -> tuple[np.ndarray, np.ndarray]:
    rng = np.random.default_rng(seed)
    return rng.random((n, frames, 5, 72), dtype=np.float32), rng.standard_normal((n, 15)).astype(np.float32)


@pytest.mark.parametrize("variant", VARIANTS)
def test_parameter_shapes_are_actornets(variant: str) -> None:
    spec = NetworkSpec.for_variant(variant)
    assert parameter_shapes(spec) == {k: tuple(v.shape) for k, v in ActorNet(spec).state_dict().items()}
    assert spec.cnn_dim == ActorNet(spec).encoder.cnn_dim


@pytest.mark.parametrize(("variant", "head"), [("proposed", "tanh"), ("no-stack", "tanh"), ("no-lstm", "tanh"),
                                               ("ppo", "tanh"), ("proposed", "relu")])
def test_reference_is_torch_to_float32_rounding(variant: str, head: str) -> None:
    actor = _actor(variant, seed=4, head=head)
    ref = ReferenceActor(ActorWeights.of(actor))
    torch_runner = PolicyRunner(actor)
    lidar, state = _obs(40, actor.spec.frames)
    actions = []
    for k in range(len(lidar)):
        want = torch_runner.act({"lidar": lidar[k], "state": state[k]})
        got = ref.step(lidar[k], state[k])
        actions.append(got)
        np.testing.assert_allclose(got, want, atol=2e-5)
        np.testing.assert_allclose(ref.state[0], torch_runner.state[0], atol=2e-5)
    assert 0.0 < np.mean(np.abs(np.stack(actions)) == 1.0) < 1.0  # some clipped, some not


def test_sequence_is_steps_in_a_row() -> None:
    ref = ReferenceActor(ActorWeights.of(_actor("proposed", seed=2)))
    lidar, state = _obs(12, 2, seed=5)
    batch = ref.sequence(lidar, state)
    h = ref.state[0]
    ref.reset()
    steps = np.stack([ref.step(lidar[k], state[k]) for k in range(12)])
    np.testing.assert_array_equal(batch, steps)
    np.testing.assert_array_equal(ref.state[0], h)
    assert batch.dtype == np.float32 and batch.shape == (12, 3)


def test_self_check_error_is_tiny_for_an_exact_engine() -> None:
    actor = _actor("proposed", seed=9)
    assert max_action_error(PolicyRunner(actor), actor) < 2e-5  # torch fp32 against float64


def test_actor_weights_refuse_what_does_not_fit() -> None:
    spec = NetworkSpec()
    good = {k: np.zeros(s, np.float32) for k, s in parameter_shapes(spec).items()}
    assert ActorWeights.checked(spec, good).tensors["log_std"].dtype == np.float32
    with pytest.raises(ValueError, match=r"missing \['log_std'\]"):
        ActorWeights.checked(spec, {k: v for k, v in good.items() if k != "log_std"})
    with pytest.raises(ValueError, match=r"unexpected \['extra'\]"):
        ActorWeights.checked(spec, {**good, "extra": np.zeros(1, np.float32)})
    with pytest.raises(ValueError, match=r"encoder\.conv1\.bias has shape"):
        ActorWeights.checked(spec, {**good, "encoder.conv1.bias": np.zeros(31, np.float32)})
    with pytest.raises(ValueError, match="dtype int32; the actor's tensors must be float16, float32 or float64"):
        ActorWeights.checked(spec, {**good, "log_std": np.zeros(3, np.int32)})
    bad = good["pi.0.bias"].copy()
    bad[7] = np.nan
    with pytest.raises(ValueError, match=r"pi\.0\.bias holds NaN"):
        ActorWeights.checked(spec, {**good, "pi.0.bias": bad})
    half = ActorWeights.checked(spec, {**good, "log_std": np.ones(3, np.float16)})
    assert half.tensors["log_std"].dtype == np.float32  # widened


def test_actor_weights_are_a_copy() -> None:
    actor = _actor("no-lstm")
    weights = ActorWeights.of(actor)
    with torch.no_grad():
        actor.log_std.add_(1.0)
    assert not np.allclose(weights.tensors["log_std"], actor.log_std.detach().numpy())
