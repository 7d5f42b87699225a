"""The actor step with the convolutions in onnxruntime and the rest in numba, skipping the
weights of inputs that are zero.

Every layer that feeds a linear map in :class:`~policies.network.ActorNet` ends in a ReLU,
and in trained policies most of those activations are exactly zero: on a recorded flight of
the shipped weights ~99 % of the 5,760 CNN features that feed the 5,775 → 256 layer (5.9 of
the actor's 8.6 MB of fp32 weights) are zero, as are ~60 % of the first MLP layer's outputs
and ~50 % of the second's (the LSTM input). A batch-1 step is bound by streaming weights,
so :class:`SparseActor` stores each such layer input-major (one contiguous row of weights
per input) and multiplies only the rows of the non-zero inputs. Nothing is approximated:
the result is the same fp32 arithmetic as torch up to summation order (~1e-7), and a step
whose activations are all non-zero costs about what a dense one does.

The two convolutions (1.8 M multiply-adds, dense) run as an onnxruntime graph
(:func:`policies.onnx_graph.build_conv_model`, ~55 µs: written as numba loops they took
~400 µs); everything after them is one numba kernel (compiled once, cached on disk).
"""

from __future__ import annotations

from typing import Any

import numpy as np
from numba import njit

from policies.network import ActorNet, NetworkSpec
from policies.runner import ort_session


@njit(cache=True, fastmath=True, nogil=True)
def _sigmoid(x: float) -> float:
    one = np.float32(1.0)  # float32 throughout: a float64 literal would promote the exp
    return one / (one + np.exp(-x))


# The accumulators are allocated inside the kernel, not passed in: LLVM then knows they
# alias no weight array and vectorises the row updates (measured ~2-4x faster than
# updating a caller's buffer). Loops are written out for the same reason. Each matrix comes
# with a per-output scale: the weights are either float32 with scales of 1.0, or int16 codes
# with per-output-channel scales (numba compiles one version per weight dtype).
@njit(cache=True, fastmath=True, nogil=True)
def _tail(z, state, h, c, m0_cnn, m0_state, m0b, m2, m2s, m2b, wih, wihs, whh, whhs, bl, pi, pis, pib,
          tanh_head, act, actb):  # pragma: no cover - compiled
    f32 = np.float32
    feat = m0b.shape[0]
    f0 = m0b.copy()
    for k in range(z.shape[0]):           # the CNN features, flattened as torch does
        v = z[k]
        if v > 0.0:
            row = m0_cnn[k]
            for i in range(feat):
                f0[i] += v * row[i]
    for k in range(state.shape[0]):
        v = state[k]
        row = m0_state[k]
        for i in range(feat):
            f0[i] += v * row[i]
    acc = np.zeros(m2b.shape[0], f32)
    for k in range(feat):
        v = f0[k]
        if v > 0.0:                       # relu(f0) feeds mlp.2; its zeros are skipped
            row = m2[k]
            for i in range(acc.shape[0]):
                acc[i] += v * f32(row[i])
    f1 = np.empty(m2b.shape[0], f32)
    for i in range(f1.shape[0]):
        f1[i] = max(f32(0.0), m2b[i] + m2s[i] * acc[i])
    hidden = whh.shape[0]
    if hidden > 0:
        gi = np.zeros(bl.shape[0], f32)
        for k in range(f1.shape[0]):
            v = f1[k]
            if v > 0.0:
                row = wih[k]
                for i in range(gi.shape[0]):
                    gi[i] += v * f32(row[i])
        gh = np.zeros(bl.shape[0], f32)
        for k in range(hidden):
            v = h[k]
            if v != 0.0:
                row = whh[k]
                for i in range(gh.shape[0]):
                    gh[i] += v * f32(row[i])
        g = np.empty(bl.shape[0], f32)
        for i in range(g.shape[0]):
            g[i] = bl[i] + wihs[i] * gi[i] + whhs[i] * gh[i]
        for j in range(hidden):           # torch's gate order i, f, g, o
            cj = _sigmoid(g[hidden + j]) * c[j] + _sigmoid(g[j]) * np.tanh(g[2 * hidden + j])
            c[j] = cj
            h[j] = _sigmoid(g[3 * hidden + j]) * np.tanh(cj)
        latent = h
    else:
        latent = f1
    acc = np.zeros(pib.shape[0], f32)
    for k in range(latent.shape[0]):
        v = latent[k]
        if v != 0.0:
            row = pi[k]
            for i in range(acc.shape[0]):
                acc[i] += v * f32(row[i])
    x = np.empty(pib.shape[0], f32)
    for j in range(x.shape[0]):
        y = pib[j] + pis[j] * acc[j]
        x[j] = np.tanh(y) if tanh_head else max(y, f32(0.0))
    a = actb.copy()
    for k in range(x.shape[0]):
        v = x[k]
        row = act[k]
        for i in range(a.shape[0]):
            a[i] += v * row[i]
    for j in range(a.shape[0]):
        a[j] = min(f32(1.0), max(f32(-1.0), a[j]))
    return a


def quantize_int16(rows: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Symmetric per-output-channel int16 of input-major weights (in, out): codes and the
    (out,) float32 scales with ``rows ≈ codes * scales``."""
    peak = np.abs(rows).max(axis=0, initial=0.0).astype(np.float64)
    scale = np.where(peak > 0.0, peak / 32767.0, 1.0)
    codes = np.clip(np.rint(rows / scale), -32767, 32767).astype(np.int16)
    return np.ascontiguousarray(codes), scale.astype(np.float32)


#: weight storage of the dense layers after the first (mlp.2, the LSTM, pi.0): "fp32" is torch's
#: arithmetic up to summation order; "int16" halves the bytes streamed a step
PRECISIONS: tuple[str, ...] = ("fp32", "int16")


class SparseActor:
    """:class:`~policies.runner.PolicyRunner`'s engine interface (``reset``, ``state``,
    ``act``, ``step``) on an :class:`ActorNet`'s weights (see module doc)."""

    def __init__(self, actor: ActorNet, metadata: dict[str, Any] | None = None, threads: int = 1,
                 precision: str = "fp32") -> None:
        spec: NetworkSpec = actor.spec
        if spec.head_activation not in ("tanh", "relu"):
            raise ValueError(f"unknown head activation {spec.head_activation!r}")
        if precision not in PRECISIONS:
            raise ValueError(f"unknown precision {precision!r}; expected one of {PRECISIONS}")
        from policies.onnx_graph import build_conv_model

        self.spec = spec
        self.precision = precision
        self.metadata = metadata or {}
        self._conv = ort_session(build_conv_model(actor), threads)
        t = {k: v.detach().cpu().float().numpy() for k, v in actor.state_dict().items()}
        f32 = np.float32

        def rows(w: np.ndarray) -> np.ndarray:  # (out, in) -> input-major (in, out)
            return np.ascontiguousarray(w.T, f32)

        def dense(w: np.ndarray) -> tuple[np.ndarray, np.ndarray]:  # weights and per-output scales
            r = rows(w)
            return quantize_int16(r) if precision == "int16" else (r, np.ones(r.shape[1], f32))

        m0 = t["encoder.mlp.0.weight"]
        cnn_dim = m0.shape[1] - spec.state_dim
        hidden = spec.lstm_hidden
        if hidden:
            wih, whh = dense(t["lstm.weight_ih_l0"]), dense(t["lstm.weight_hh_l0"])
            bl = (t["lstm.bias_ih_l0"] + t["lstm.bias_hh_l0"]).astype(f32)
        else:
            wih = whh = dense(np.zeros((4, 0), f32))
            bl = np.zeros(4, f32)
        self._args = (
            rows(m0[:, :cnn_dim]), rows(m0[:, cnn_dim:]), t["encoder.mlp.0.bias"].astype(f32),
            *dense(t["encoder.mlp.2.weight"]), t["encoder.mlp.2.bias"].astype(f32),
            *wih, *whh, bl,
            *dense(t["pi.0.weight"]), t["pi.0.bias"].astype(f32), spec.head_activation == "tanh",
            rows(t["action_net.weight"]), t["action_net.bias"].astype(f32),
        )
        self._width = hidden if hidden > 0 else 1
        self.reset()

    @property
    def frames(self) -> int:
        return self.spec.frames

    def reset(self) -> None:
        self._h = np.zeros(self._width, np.float32)
        self._c = np.zeros(self._width, np.float32)

    @property
    def state(self) -> tuple[np.ndarray, np.ndarray]:
        """Copies of the recurrent state (h, c), each (1, 1, H)."""
        return self._h.reshape(1, 1, -1).copy(), self._c.reshape(1, 1, -1).copy()

    def act(self, obs: dict[str, np.ndarray]) -> np.ndarray:
        return self.step(np.asarray(obs["lidar"], dtype=np.float32), np.asarray(obs["state"], dtype=np.float32))

    def step(self, lidar: np.ndarray, state: np.ndarray) -> np.ndarray:
        """One decision on float32 ``lidar`` (frames, 5, 72) and ``state`` (15,), unchecked."""
        (z,) = self._conv.run(None, {"lidar": lidar[None]})
        return _tail(z.reshape(-1), np.ascontiguousarray(state, np.float32), self._h, self._c, *self._args)
