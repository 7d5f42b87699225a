"""The actor step in float64 numpy: the reference every fast backend is checked against at load.

:class:`ReferenceActor` computes what :class:`~policies.net.network.ActorNet` computes — circular
azimuth padding and zero pitch padding, the two ReLU convolutions, the 5,775 → 256 → 256
MLP, the LSTM (torch's gate order i, f, g, o), the pi head and the clipped action — from an
:class:`~policies.net.netspec.ActorWeights`, in float64, so its own rounding (~1e-15) is far
below the fp32 engines' (~1e-7) and the int16 / int8 ones' (1e-5 / 5e-3). It needs neither
torch nor onnxruntime, which lets :class:`~policies.runtime.runner.PolicyRunner` run the 128-step
self-check of a sparse or ONNX backend without importing torch. It agrees with torch's fp32
ActorNet to ~1e-7 (tests/unit/policies/runtime/test_reference.py); at ~0.3 ms a step it is a check,
not a flight engine.
"""

from __future__ import annotations

import numpy as np
from numpy.lib.stride_tricks import sliding_window_view

from policies.net.netspec import ActorWeights


def _conv_relu(x: np.ndarray, w: np.ndarray, b: np.ndarray, azimuth_pad: int) -> np.ndarray:
    """relu(conv(x)) for x (T, C, layers, sectors): azimuth wrapped by ``azimuth_pad``, pitch
    zero-padded by 1, stride 2 on azimuth, 1 on pitch (LidarStateEncoder.conv_features)."""
    x = np.concatenate([x[..., -azimuth_pad:], x, x[..., :azimuth_pad]], axis=-1)
    x = np.pad(x, ((0, 0), (0, 0), (1, 1), (0, 0)))
    kh, kw = w.shape[2:]
    windows = sliding_window_view(x, (kh, kw), axis=(2, 3))[:, :, :, ::2]  # (T, C, H, W_out, kh, kw)
    return np.maximum(np.einsum("tchwij,ocij->tohw", windows, w, optimize=True) + b[:, None, None], 0.0)


def _sigmoid(x: np.ndarray) -> np.ndarray:
    return 0.5 * (1.0 + np.tanh(0.5 * x))


class ReferenceActor:
    """The engine interface of :class:`~policies.runtime.runner.PolicyRunner` (``reset``, ``state``,
    ``act``, ``step``) in float64 numpy; actions are returned as float32."""

    def __init__(self, weights: ActorWeights) -> None:
        if weights.spec.head_activation not in ("tanh", "relu"):
            raise ValueError(f"unknown head activation {weights.spec.head_activation!r}")
        self.spec = weights.spec
        self._t = {k: v.astype(np.float64) for k, v in weights.tensors.items()}
        self._width = weights.state_size
        self.reset()

    @property
    def frames(self) -> int:
        return self.spec.frames

    def reset(self) -> None:
        self._h = np.zeros(self._width)
        self._c = np.zeros(self._width)

    @property
    def state(self) -> tuple[np.ndarray, np.ndarray]:
        """Copies of the recurrent state (h, c), each (1, 1, H), float32."""
        return (self._h.astype(np.float32).reshape(1, 1, -1), self._c.astype(np.float32).reshape(1, 1, -1))

    def act(self, obs: dict[str, np.ndarray]) -> np.ndarray:
        return self.step(np.asarray(obs["lidar"]), np.asarray(obs["state"]))

    def step(self, lidar: np.ndarray, state: np.ndarray) -> np.ndarray:
        """One decision: (3,) float32; advances the recurrent state."""
        return self.sequence(np.asarray(lidar)[None], np.asarray(state)[None])[0]

    def sequence(self, lidar: np.ndarray, state: np.ndarray) -> np.ndarray:
        """T decisions in a row from the current state: ``lidar`` (T, frames, 5, 72), ``state``
        (T, 15) -> actions (T, 3) float32, as T calls of :meth:`step` (the layers before the
        LSTM see one observation each, so they run as one batch)."""
        t = self._t
        x = _conv_relu(np.asarray(lidar, np.float64), t["encoder.conv1.weight"], t["encoder.conv1.bias"], 2)
        x = _conv_relu(x, t["encoder.conv2.weight"], t["encoder.conv2.bias"], 1)
        f = np.concatenate([x.reshape(len(x), -1), np.asarray(state, np.float64)], axis=1)  # torch's flatten(1)
        f = np.maximum(f @ t["encoder.mlp.0.weight"].T + t["encoder.mlp.0.bias"], 0.0)
        f = np.maximum(f @ t["encoder.mlp.2.weight"].T + t["encoder.mlp.2.bias"], 0.0)
        if self.spec.lstm_hidden > 0:
            gates = f @ t["lstm.weight_ih_l0"].T + t["lstm.bias_ih_l0"] + t["lstm.bias_hh_l0"]
            whh = t["lstm.weight_hh_l0"]
            f = np.empty((len(f), self._width))
            for k, g in enumerate(gates):
                i, fg, cell, o = np.split(g + whh @ self._h, 4)  # torch's gate order i, f, g, o
                self._c = _sigmoid(fg) * self._c + _sigmoid(i) * np.tanh(cell)
                self._h = _sigmoid(o) * np.tanh(self._c)
                f[k] = self._h
        f = f @ t["pi.0.weight"].T + t["pi.0.bias"]
        f = np.tanh(f) if self.spec.head_activation == "tanh" else np.maximum(f, 0.0)
        action = f @ t["action_net.weight"].T + t["action_net.bias"]
        return np.clip(action, -1.0, 1.0).astype(np.float32)
