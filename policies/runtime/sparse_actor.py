"""The actor step with the convolutions in onnxruntime and the rest in numba, skipping the
weights of inputs that are zero.

Every layer that feeds a linear map in :class:`~policies.net.network.ActorNet` ends in a ReLU,
and in trained policies most of those activations are exactly zero: on a recorded flight of
the shipped weights ~99 % of the 5,760 CNN features that feed the 5,775 → 256 layer (5.9 of
the actor's 8.6 MB of fp32 weights) are zero, as are ~60 % of the first MLP layer's outputs
and ~50 % of the second's (the LSTM input). A batch-1 step is bound by streaming weights,
so :class:`SparseActor` stores each such layer input-major (one contiguous row of weights
per input) and multiplies only the rows of the non-zero inputs. Nothing is approximated:
the result is the same fp32 arithmetic as torch up to summation order (~1e-7), and a step
whose activations are all non-zero costs about what a dense one does.

The two convolutions (1.8 M multiply-adds, dense) run as an onnxruntime graph
(:func:`policies.runtime.onnx_graph.build_conv_model`, ~55 µs: written as numba loops they took
~400 µs); everything after them is one numba kernel (compiled once, cached on disk).
"""

from __future__ import annotations

from typing import Any

import numpy as np
from numba import njit

from policies.net.netspec import ActorWeights, NetworkSpec
from policies.runtime.runner import ort_session

# tanh as Eigen-style odd/even rational polynomials on [-7.905, 7.905] (past that tanh is
# 1 in float32): branch-free, so the gate and head loops vectorise, where libm's tanhf and
# expf are scalar calls (1,280 of them a step took ~25 us of a ~130 us kernel call, measured
# beside an evaluation run). Max error 2.6e-7 against float64 tanh, 1.7e-7 for the sigmoid
# (tests/unit/policies/runtime/test_backends.py checks [-30, 30]).
_TANH_CLAMP = np.float32(7.90531110763549805)
_TANH_P = tuple(np.float32(v) for v in (4.89352455891786e-03, 6.37261928875436e-04, 1.48572235717979e-05,
                                        5.12229709037114e-08, -8.60467152213735e-11, 2.00018790482477e-13,
                                        -2.76076847742355e-16))
_TANH_Q = tuple(np.float32(v) for v in (4.89352518554385e-03, 2.26843463243900e-03, 1.18534705686654e-04,
                                        1.19825839466702e-06))


@njit(cache=True, fastmath=True, nogil=True, inline="always")
def fast_tanh(x: float) -> float:
    p0, p1, p2, p3, p4, p5, p6 = _TANH_P
    q0, q1, q2, q3 = _TANH_Q
    x = min(max(x, -_TANH_CLAMP), _TANH_CLAMP)
    x2 = x * x
    p = x * (((((((p6 * x2 + p5) * x2 + p4) * x2 + p3) * x2 + p2) * x2 + p1) * x2) + p0)
    q = ((q3 * x2 + q2) * x2 + q1) * x2 + q0
    return p / q


@njit(cache=True, fastmath=True, nogil=True, inline="always")
def fast_sigmoid(x: float) -> float:
    half = np.float32(0.5)
    return half + half * fast_tanh(half * x)


@njit(cache=True, fastmath=True, nogil=True, inline="always")
def _nonzero(x, idx) -> int:  # pragma: no cover - compiled
    """Write the indices of x's non-zero entries into idx; return how many."""
    m = 0
    for k in range(x.shape[0]):
        if x[k] != 0.0:
            idx[m] = k
            m += 1
    return m


@njit(cache=True, fastmath=True, nogil=True, inline="always")
def _accumulate(acc, x, idx, m, rows) -> None:  # pragma: no cover - compiled
    """acc += sum over the m inputs idx[:m] of x[k] * rows[k], four rows a pass (one load and
    store of acc per four rows instead of per row; four independent weight streams)."""
    f32 = np.float32
    n = acc.shape[0]
    j = 0
    while j + 4 <= m:
        a, b, c, d = idx[j], idx[j + 1], idx[j + 2], idx[j + 3]
        va, vb, vc, vd = x[a], x[b], x[c], x[d]
        ra, rb, rc, rd = rows[a], rows[b], rows[c], rows[d]
        for i in range(n):
            acc[i] += (va * f32(ra[i]) + vb * f32(rb[i])) + (vc * f32(rc[i]) + vd * f32(rd[i]))
        j += 4
    while j < m:
        a = idx[j]
        va = x[a]
        ra = rows[a]
        for i in range(n):
            acc[i] += va * f32(ra[i])
        j += 1


# The accumulators are allocated inside the kernel, not passed in by the caller: LLVM then
# knows they alias no weight array and vectorises the row updates. Each matrix comes with a
# per-output scale: the weights are either float32 with scales of 1.0, or int16 codes with
# per-output-channel scales (numba compiles one version per weight dtype).
@njit(cache=True, fastmath=True, nogil=True)
def _tail(z, state, h, c, m0_cnn, m0_state, m0b, m2, m2s, m2b, wih, wihs, whh, whhs, bl, pi, pis, pib,
          tanh_head, act, actb, a):  # pragma: no cover - compiled
    """Everything after the convolution, into the action ``a`` (3,) float32 (an array out, not
    returned: see the note above :func:`companion.core.lidar._fill`)."""
    f32 = np.float32
    feat = m0b.shape[0]
    idx = np.empty(max(z.shape[0], state.shape[0], feat, h.shape[0]), np.int64)
    f0 = m0b.copy()
    _accumulate(f0, z, idx, _nonzero(z, idx), m0_cnn)   # the CNN features, flattened as torch does
    _accumulate(f0, state, idx, _nonzero(state, idx), m0_state)
    for i in range(feat):
        f0[i] = max(f0[i], f32(0.0))      # relu(f0) feeds mlp.2; its zeros are skipped
    acc = np.zeros(m2b.shape[0], f32)
    _accumulate(acc, f0, idx, _nonzero(f0, idx), m2)
    f1 = np.empty(m2b.shape[0], f32)
    for i in range(f1.shape[0]):
        f1[i] = max(f32(0.0), m2b[i] + m2s[i] * acc[i])
    hidden = whh.shape[0]
    if hidden > 0:
        gi = np.zeros(bl.shape[0], f32)
        _accumulate(gi, f1, idx, _nonzero(f1, idx), wih)
        gh = np.zeros(bl.shape[0], f32)
        _accumulate(gh, h, idx, _nonzero(h, idx), whh)
        g = np.empty(bl.shape[0], f32)
        for i in range(g.shape[0]):
            g[i] = bl[i] + wihs[i] * gi[i] + whhs[i] * gh[i]
        for j in range(hidden):           # torch's gate order i, f, g, o
            cj = fast_sigmoid(g[hidden + j]) * c[j] + fast_sigmoid(g[j]) * fast_tanh(g[2 * hidden + j])
            c[j] = cj
            h[j] = fast_sigmoid(g[3 * hidden + j]) * fast_tanh(cj)
        latent = h
    else:
        latent = f1
    acc = np.zeros(pib.shape[0], f32)
    _accumulate(acc, latent, idx, _nonzero(latent, idx), pi)
    x = np.empty(pib.shape[0], f32)
    for j in range(x.shape[0]):
        y = pib[j] + pis[j] * acc[j]
        x[j] = fast_tanh(y) if tanh_head else max(y, f32(0.0))
    a[:] = actb
    for k in range(x.shape[0]):
        v = x[k]
        row = act[k]
        for i in range(a.shape[0]):
            a[i] += v * row[i]
    for j in range(a.shape[0]):
        a[j] = min(f32(1.0), max(f32(-1.0), a[j]))


def quantize_rows(rows: np.ndarray, bits: int = 16) -> tuple[np.ndarray, np.ndarray]:
    """Symmetric per-output-channel quantization of input-major weights (in, out) to int16 or
    int8 codes: codes and the (out,) float32 scales with ``rows ≈ codes * scales``."""
    if bits not in (8, 16):
        raise ValueError(f"bits must be 8 or 16, got {bits}")
    top = 2 ** (bits - 1) - 1
    peak = np.abs(rows).max(axis=0, initial=0.0).astype(np.float64)
    scale = np.where(peak > 0.0, peak / top, 1.0)
    codes = np.clip(np.rint(rows / scale), -top, top).astype(np.int16 if bits == 16 else np.int8)
    return np.ascontiguousarray(codes), scale.astype(np.float32)


#: weight storage of the dense layers after the first (mlp.2, the LSTM, pi.0): "fp32" is torch's
#: arithmetic up to summation order; "int16" halves the bytes a step streams, "int8" quarters
#: them (and so evicts less of the rest of the decision from cache) at ~300x int16's error
PRECISIONS: tuple[str, ...] = ("fp32", "int16", "int8")
_BITS = {"int16": 16, "int8": 8}


class SparseActor:
    """:class:`~policies.runtime.runner.PolicyRunner`'s engine interface (``reset``, ``state``,
    ``act``, ``step``) on an actor's weights (:class:`~policies.net.netspec.ActorWeights`, or an
    ActorNet's current ones; see module doc)."""

    def __init__(self, actor: Any, metadata: dict[str, Any] | None = None, threads: int = 1,
                 precision: str = "fp32") -> None:
        weights = ActorWeights.of(actor)
        spec: NetworkSpec = weights.spec
        if spec.head_activation not in ("tanh", "relu"):
            raise ValueError(f"unknown head activation {spec.head_activation!r}")
        if precision not in PRECISIONS:
            raise ValueError(f"unknown precision {precision!r}; expected one of {PRECISIONS}")
        from policies.runtime.onnx_graph import build_conv_model

        self.spec = spec
        self.precision = precision
        self.metadata = metadata or {}
        self._conv = ort_session(build_conv_model(weights), threads)
        t = weights.tensors
        f32 = np.float32

        def rows(w: np.ndarray) -> np.ndarray:  # (out, in) -> input-major (in, out)
            return np.ascontiguousarray(w.T, f32)

        def dense(w: np.ndarray) -> tuple[np.ndarray, np.ndarray]:  # weights and per-output scales
            r = rows(w)
            return quantize_rows(r, _BITS[precision]) if precision in _BITS else (r, np.ones(r.shape[1], f32))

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
        # the convolutions read and write fixed buffers bound once (io binding): ~3 µs a step
        # less than session.run's per-call input wrapping and output allocation
        inp, out = self._conv.get_inputs()[0], self._conv.get_outputs()[0]
        self._lidar_in = np.zeros((1, spec.frames, spec.n_layers, spec.n_sectors), f32)
        self._z = np.zeros(cnn_dim, f32)
        self._binding = self._conv.io_binding()
        self._binding.bind_input(inp.name, "cpu", 0, f32, list(self._lidar_in.shape), self._lidar_in.ctypes.data)
        z_shape = [1, *out.shape[1:]]
        if not all(isinstance(d, int) for d in z_shape) or int(np.prod(z_shape)) != cnn_dim:
            raise ValueError(f"convolution output {out.shape} does not match the {cnn_dim} CNN features")
        self._binding.bind_output(out.name, "cpu", 0, f32, z_shape, self._z.ctypes.data)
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
        self._lidar_in[0] = lidar
        self._conv.run_with_iobinding(self._binding)
        a = np.empty_like(self._args[-1])  # the action bias: (3,) float32
        _tail(self._z, np.ascontiguousarray(state, np.float32), self._h, self._c, *self._args, a)
        return a
