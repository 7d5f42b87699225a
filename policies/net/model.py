"""Build the SB3 algorithm for a network variant, and map its policy onto :class:`ActorNet`.

``proposed``, ``no-stack`` and ``no-shield`` are sb3-contrib ``RecurrentPPO`` with the
:class:`~policies.net.network.LidarStateEncoder` extractor shared by actor and critic,
separate actor and critic LSTMs (256) and heads ``pi = vf = [256]``; ``no-lstm`` is the
same extractor and heads under plain SB3 ``PPO``, and ``ppo`` (the feedforward PPO
baseline) is ``no-lstm`` on one LiDAR frame. The variant changes the network only
through the observation (``no-stack``, ``ppo``: one LiDAR frame) and the LSTM (``no-lstm``,
``ppo``); the ``no-shield`` variant differs in the env (shield off), not in the network.
"""

from __future__ import annotations

import logging
from typing import Any

import torch
from gymnasium import spaces
from sb3_contrib import RecurrentPPO
from sb3_contrib.ppo_recurrent.policies import MultiInputLstmPolicy
from stable_baselines3 import PPO
from stable_baselines3.common.base_class import BaseAlgorithm
from stable_baselines3.common.distributions import StateDependentNoiseDistribution
from stable_baselines3.common.vec_env import VecEnv

from companion.core.errors import PolicyLoadError
from companion.core.spec import LIDAR, OBSERVATION
from policies.net.netspec import Exploration
from policies.net.network import (
    SB3_ACTOR_PREFIXES,
    ActorNet,
    LidarStateEncoder,
    NetworkSpec,
    Variant,
    count_parameters,
    run_lstm,
)

logger = logging.getLogger(__name__)


def observation_space(frames: int) -> spaces.Dict:
    """The env's observation space for ``frames`` stacked LiDAR frames."""
    return spaces.Dict({
        "lidar": spaces.Box(0.0, 1.0, (frames, LIDAR.n_layers, LIDAR.sectors_per_layer), "float32"),
        "state": spaces.Box(-float("inf"), float("inf"), (OBSERVATION.state_dim,), "float32"),
    })


def policy_kwargs(spec: NetworkSpec) -> dict[str, Any]:
    kw: dict[str, Any] = {
        "features_extractor_class": LidarStateEncoder,
        "features_extractor_kwargs": {"features_dim": spec.features_dim},
        "share_features_extractor": True,
        "net_arch": {"pi": [spec.pi_hidden], "vf": [spec.pi_hidden]},
        # SB3's default eps; the fused CPU kernel: ~4 ms per step against ~160 ms for
        # the per-tensor loop SB3 gets by default (2.7 M parameters, 2 threads)
        "optimizer_kwargs": {"eps": 1e-5, "fused": True},
    }
    if spec.lstm_hidden > 0:
        kw.update(lstm_hidden_size=spec.lstm_hidden, n_lstm_layers=1, enable_critic_lstm=True,
                  shared_lstm=False)
    if spec.exploration == "held":
        kw["held_noise"] = True
    return kw


def algorithm_class(spec: NetworkSpec) -> type[BaseAlgorithm]:
    return RecurrentPPO if spec.lstm_hidden > 0 else PPO


def build_model(spec: NetworkSpec, env: VecEnv | Any, *, seed: int | None = None,
                device: str = "cpu", tensorboard_log: str | None = None,
                **ppo_kwargs: Any) -> BaseAlgorithm:
    """``RecurrentPPO`` / ``PPO`` (``MultiInputLstmPolicy`` / ``MultiInputPolicy``) on ``env``."""
    cls = algorithm_class(spec)
    policy = SequenceLstmPolicy if cls is RecurrentPPO else "MultiInputPolicy"
    return cls(policy, env, policy_kwargs=policy_kwargs(spec), seed=seed, device=device,
               tensorboard_log=tensorboard_log, verbose=0, use_sde=spec.uses_sde, **ppo_kwargs)


class HeldNoiseDistribution(StateDependentNoiseDistribution):
    """A Gaussian per action whose draw is held between SB3's noise resamples (``sde_sample_freq``):
    gSDE on a constant feature of 1, so the noise weights are the noise and the spread,
    exp(log_std) with log_std of shape (1, action_dim), does not depend on the state. Each
    decision's action is N(mean, exp(log_std)^2), the likelihood PPO uses, as with gSDE."""

    def proba_distribution_net(self, latent_dim: int, log_std_init: float = 0.0,
                               latent_sde_dim: int | None = None) -> tuple[torch.nn.Module, torch.nn.Parameter]:
        return super().proba_distribution_net(latent_dim, log_std_init, latent_sde_dim=1)

    def proba_distribution(self, mean_actions: torch.Tensor, log_std: torch.Tensor,
                           latent_sde: torch.Tensor) -> HeldNoiseDistribution:
        ones = torch.ones(mean_actions.shape[0], 1, dtype=mean_actions.dtype, device=mean_actions.device)
        return super().proba_distribution(mean_actions, log_std, ones)


class SequenceLstmPolicy(MultiInputLstmPolicy):
    """``MultiInputLstmPolicy`` whose LSTM runs a whole training sequence in one call.

    sb3-contrib steps the LSTM one time step at a time (a Python loop, ~0.7 s per
    256-sample minibatch on 2 cores) whenever any ``episode_start`` is set in the
    minibatch. Its recurrent buffer cuts sequences at every episode start, so an episode
    start can only sit at a sequence's first step (padding after the end carries 0).
    Masking the initial state with that first flag and running the sequence in one
    ``nn.LSTM`` call is then the same computation; anything else falls back to the loop.
    """

    #: dtype the update's forward pass (``evaluate_actions``) runs its matmuls, convolutions and
    #: LSTM in under CPU autocast; None keeps float32 (``TrainConfig.update_precision``). Values,
    #: log-probabilities and entropies come back as float32 either way, and the weights, their
    #: gradients and Adam's state stay float32.
    update_autocast: torch.dtype | None = None

    def __init__(self, *args: Any, held_noise: bool = False, **kwargs: Any) -> None:
        object.__setattr__(self, "held_noise", held_noise)  # read by _build, inside super().__init__
        super().__init__(*args, **kwargs)

    def evaluate_actions(self, obs: Any, actions: torch.Tensor, lstm_states: Any,
                         episode_starts: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor | None]:
        if self.update_autocast is None:
            return super().evaluate_actions(obs, actions, lstm_states, episode_starts)
        with torch.autocast("cpu", dtype=self.update_autocast):
            values, log_prob, entropy = super().evaluate_actions(obs, actions, lstm_states, episode_starts)
        return values.float(), log_prob.float(), None if entropy is None else entropy.float()

    def _build(self, lr_schedule: Any) -> None:
        if self.held_noise:  # exploration = "held": needs use_sde (gSDE's resampling machinery)
            d = self.action_dist
            if not isinstance(d, StateDependentNoiseDistribution):
                raise ValueError("held_noise needs use_sde=True")
            self.action_dist = HeldNoiseDistribution(d.action_dim, full_std=d.full_std, use_expln=d.use_expln,
                                                     squash_output=d.bijector is not None,
                                                     learn_features=d.learn_features)
        super()._build(lr_schedule)

    @staticmethod
    def _process_sequence(features: torch.Tensor, lstm_states: tuple[torch.Tensor, torch.Tensor],
                          episode_starts: torch.Tensor, lstm: torch.nn.LSTM
                          ) -> tuple[torch.Tensor, tuple[torch.Tensor, torch.Tensor]]:
        n_seq = lstm_states[0].shape[1]
        seq = features.reshape((n_seq, -1, lstm.input_size)).swapaxes(0, 1)
        starts = episode_starts.reshape((n_seq, -1)).swapaxes(0, 1)
        if seq.shape[0] > 1 and bool(torch.any(starts[1:] != 0.0)):
            return MultiInputLstmPolicy._process_sequence(features, lstm_states, episode_starts, lstm)
        keep = (1.0 - starts[0]).view(1, n_seq, 1)
        out, states = run_lstm(lstm, seq, (keep * lstm_states[0], keep * lstm_states[1]))
        return torch.flatten(out.transpose(0, 1), start_dim=0, end_dim=1), states


def build_policy(spec: NetworkSpec) -> torch.nn.Module:
    """The bare SB3 policy module for ``spec`` (no env, no rollout buffer)."""
    cls = algorithm_class(spec)
    policy_cls = SequenceLstmPolicy if cls is RecurrentPPO else cls.policy_aliases["MultiInputPolicy"]
    act = spaces.Box(-1.0, 1.0, (spec.action_dim,), "float32")
    return policy_cls(observation_space(spec.frames), act, lr_schedule=lambda _: 2.5e-4,
                      use_sde=spec.uses_sde, **policy_kwargs(spec))


def actor_parameter_count(policy: torch.nn.Module) -> int:
    """Parameters on the actor path: extractor + actor LSTM + pi head + action_net + log_std."""
    names = tuple(SB3_ACTOR_PREFIXES.values())
    seen: set[int] = set()
    n = 0
    for name, p in policy.named_parameters():
        if name.startswith(names) and id(p) not in seen:
            seen.add(id(p))
            n += p.numel()
    return n


def describe(spec: NetworkSpec) -> dict[str, int]:
    policy = build_policy(spec)
    return {"total_params": count_parameters(policy), "actor_params": actor_parameter_count(policy)}


def actor_state_dict(policy: torch.nn.Module) -> dict[str, torch.Tensor]:
    """The SB3 policy's actor path renamed to :class:`ActorNet` keys (contiguous CPU copies)."""
    sd = policy.state_dict()
    out: dict[str, torch.Tensor] = {}
    for ours, theirs in SB3_ACTOR_PREFIXES.items():
        for key, value in sd.items():
            if key == theirs or (theirs.endswith(".") and key.startswith(theirs)):
                out[ours + key[len(theirs):]] = value.detach().cpu().contiguous().clone()
    return out


def load_actor_into_policy(policy: torch.nn.Module, actor: ActorNet) -> None:
    """Copy ``actor``'s weights onto the SB3 policy's actor path (the inverse of
    :func:`actor_state_dict`); the critic's LSTM and heads are left as they are. Raises
    PolicyLoadError if the two networks differ in any actor tensor's name or shape."""
    theirs: dict[str, torch.Tensor] = {}
    for key, value in actor.state_dict().items():
        for ours, prefix in SB3_ACTOR_PREFIXES.items():
            if key == ours or (ours.endswith(".") and key.startswith(ours)):
                theirs[prefix + key[len(ours):]] = value
                break
    try:
        _, unexpected = policy.load_state_dict(theirs, strict=False)
    except RuntimeError as exc:  # a shape mismatch
        raise PolicyLoadError(f"actor does not fit the policy: {exc}") from exc
    loaded = actor_state_dict(policy)
    if unexpected or loaded.keys() != actor.state_dict().keys():
        raise PolicyLoadError(f"actor does not fit the policy: unexpected {unexpected}, "
                              f"missing {sorted(loaded.keys() - actor.state_dict().keys())}")


def actor_from_policy(policy: torch.nn.Module, spec: NetworkSpec) -> ActorNet:
    actor = ActorNet(spec)
    actor.load_state_dict(actor_state_dict(policy), strict=True)
    return actor.eval()


def variant_spec(variant: Variant, exploration: Exploration = "gaussian") -> NetworkSpec:
    return NetworkSpec.for_variant(variant, exploration)
