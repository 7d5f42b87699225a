"""The CNN-LSTM policy network (docs/design.md §9), as plain torch modules (no SB3 import).

:class:`LidarStateEncoder` is the shared features extractor: a two-layer CNN over the
LiDAR tensor ``(frames, 5, 72)`` (layers × azimuth sectors) with circular padding on
azimuth — sector 0 and sector 71 are neighbours — and zero padding on pitch, flattened
to 64·5·18 = 5,760 values, concatenated with the 15 state values and mapped by an MLP
5,775 → 256 → 256 (ReLU). It plugs into SB3 as ``features_extractor_class`` (SB3 only
needs the ``(observation_space, ...)`` constructor and ``features_dim``).

:class:`ActorNet` is the actor path only (encoder → actor LSTM → pi head → action mean,
plus the learned log-std), rebuilt from shipped weights by :mod:`policies.runtime.runner`.
Its parameter names map one-to-one onto SB3's (see :data:`SB3_ACTOR_PREFIXES`).
"""

from __future__ import annotations

import warnings
from typing import Any

import torch
from torch import nn
from torch.nn import functional

from companion.core.spec import LIDAR, OBSERVATION
from policies.net.netspec import (  # noqa: F401  (the torch-free description of the network, re-exported)
    CONV1_CHANNELS,
    CONV1_KERNEL,
    CONV2_CHANNELS,
    CONV2_KERNEL,
    FEEDFORWARD,
    SINGLE_FRAME,
    VARIANTS,
    NetworkSpec,
    Variant,
)

# torch.backends.mkldnn.flags() warns about Intel-GPU TF32 on every CPU build (see run_lstm)
warnings.filterwarnings("ignore", message="TF32 acceleration on top of oneDNN")

#: Our actor-module prefix -> SB3 policy state-dict prefix.
SB3_ACTOR_PREFIXES: dict[str, str] = {
    "encoder.": "features_extractor.",
    "lstm.": "lstm_actor.",
    "pi.": "mlp_extractor.policy_net.",
    "action_net.": "action_net.",
    "log_std": "log_std",
}


def pad_lidar(x: torch.Tensor, azimuth: int, pitch: int) -> torch.Tensor:
    """Pad ``x`` (N, C, pitch layers, azimuth sectors): wrap azimuth, zeros on pitch.

    Written as two explicit pads (rather than ``Conv2d(padding_mode=...)``, which would
    wrap pitch too) so the ONNX export sees the same graph.
    """
    x = functional.pad(x, (azimuth, azimuth, 0, 0), mode="circular")
    return functional.pad(x, (0, 0, pitch, pitch), mode="constant", value=0.0)


class LidarStateEncoder(nn.Module):
    """Features extractor: ``{"lidar": (N, frames, 5, 72), "state": (N, 15)}`` -> (N, 256).

    ``observation_space`` is the env's Dict space (its lidar shape fixes ``frames``);
    ``frames`` may be given instead when no space is at hand (the runner).
    """

    def __init__(self, observation_space: Any = None, features_dim: int = 256,
                 frames: int | None = None) -> None:
        super().__init__()
        if observation_space is not None:
            lidar_shape = tuple(observation_space["lidar"].shape)
            state_dim = int(observation_space["state"].shape[0])
        else:
            lidar_shape = (frames or OBSERVATION.frames, LIDAR.n_layers, LIDAR.sectors_per_layer)
            state_dim = OBSERVATION.state_dim
        if len(lidar_shape) != 3:
            raise ValueError(f"lidar space must be (frames, layers, sectors), got {lidar_shape}")
        c, h, w = lidar_shape
        self.lidar_shape = lidar_shape
        self.state_dim = state_dim
        self._features_dim = features_dim
        self.conv1 = nn.Conv2d(c, CONV1_CHANNELS, kernel_size=CONV1_KERNEL, stride=(1, 2))
        self.conv2 = nn.Conv2d(CONV1_CHANNELS, CONV2_CHANNELS, kernel_size=CONV2_KERNEL, stride=(1, 2))
        self.cnn_dim = NetworkSpec(frames=c, n_layers=h, n_sectors=w).cnn_dim  # 64·5·18 = 5,760 for 5×72
        self.mlp = nn.Sequential(
            nn.Linear(self.cnn_dim + state_dim, features_dim), nn.ReLU(),
            nn.Linear(features_dim, features_dim), nn.ReLU(),
        )

    @property
    def features_dim(self) -> int:
        return self._features_dim

    def conv_features(self, lidar: torch.Tensor) -> torch.Tensor:
        """CNN feature map, (N, frames, 5, 72) -> (N, 64, 5, 18)."""
        x = functional.relu(self.conv1(pad_lidar(lidar, azimuth=2, pitch=1)))
        return functional.relu(self.conv2(pad_lidar(x, azimuth=1, pitch=1)))

    def forward(self, obs: dict[str, torch.Tensor]) -> torch.Tensor:
        lidar = obs["lidar"].float()
        state = obs["state"].float()
        z = self.conv_features(lidar).flatten(1)
        return self.mlp(torch.cat([z, state], dim=1))


def run_lstm(lstm: torch.nn.LSTM, seq: torch.Tensor, state: tuple[torch.Tensor, torch.Tensor]
             ) -> tuple[torch.Tensor, tuple[torch.Tensor, torch.Tensor]]:
    """``lstm(seq (T, B, F), (h, c))`` routed around two slow oneDNN cases on CPU (torch 2.13).

    Measured on 2 cores: a single step runs ~3x faster without oneDNN (0.22 vs 0.74 ms at
    batch 1), and a long sequence at batch 1 takes ~1.7 s forward with oneDNN against
    ~12 ms at batch 2 — so one sequence is run beside a zero dummy row that is dropped.
    """
    if seq.shape[0] == 1:
        with torch.backends.mkldnn.flags(enabled=False):
            return lstm(seq, state)
    if seq.shape[1] == 1:
        out, (h, c) = lstm(torch.cat([seq, torch.zeros_like(seq)], dim=1),
                           (torch.cat([state[0], torch.zeros_like(state[0])], dim=1),
                            torch.cat([state[1], torch.zeros_like(state[1])], dim=1)))
        return out[:, :1], (h[:, :1], c[:, :1])
    return lstm(seq, state)


def _activation(name: str) -> nn.Module:
    if name == "tanh":
        return nn.Tanh()
    if name == "relu":
        return nn.ReLU()
    raise ValueError(f"unknown head activation {name!r}")


class ActorNet(nn.Module):
    """The actor path of the trained policy, one decision at a time.

    ``forward(lidar (N, frames, 5, 72), state (N, 15), h (1, N, H), c (1, N, H))`` returns
    ``(action mean (N, 3) clipped to [-1, 1], h, c)``. Without an LSTM (``lstm_hidden``
    = 0) ``h`` and ``c`` pass through unchanged (shape (1, N, 1)).
    """

    def __init__(self, spec: NetworkSpec) -> None:
        super().__init__()
        self.spec = spec
        self.encoder = LidarStateEncoder(features_dim=spec.features_dim, frames=spec.frames)
        latent = spec.features_dim
        self.lstm: nn.LSTM | None = None
        if spec.lstm_hidden > 0:
            self.lstm = nn.LSTM(spec.features_dim, spec.lstm_hidden, num_layers=1)
            latent = spec.lstm_hidden
        self.pi = nn.Sequential(nn.Linear(latent, spec.pi_hidden), _activation(spec.head_activation))
        self.action_net = nn.Linear(spec.pi_hidden, spec.action_dim)
        self.log_std = nn.Parameter(torch.zeros(spec.log_std_shape))

    @property
    def state_size(self) -> int:
        """Width H of the recurrent state (1 for the no-LSTM variant's dummy state)."""
        return self.spec.lstm_hidden if self.lstm is not None else 1

    def initial_state(self, batch: int = 1) -> tuple[torch.Tensor, torch.Tensor]:
        z = torch.zeros(1, batch, self.state_size)
        return z, z.clone()

    def forward(self, lidar: torch.Tensor, state: torch.Tensor, h: torch.Tensor,
                c: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
        f = self.encoder({"lidar": lidar, "state": state})
        if self.lstm is not None:
            out, (h, c) = run_lstm(self.lstm, f.unsqueeze(0), (h, c))
            f = out.squeeze(0)
        mean = self.action_net(self.pi(f))
        return torch.clamp(mean, -1.0, 1.0), h, c


def count_parameters(module: nn.Module) -> int:
    """Trainable parameters, shared modules counted once."""
    return sum(p.numel() for p in module.parameters() if p.requires_grad)
