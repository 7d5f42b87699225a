"""The actor step written directly as an ONNX graph, in fp32 or with int8 weights on the big layer.

Built in memory from an actor's tensors (:class:`~policies.net.netspec.ActorWeights`, or an
:class:`~policies.net.network.ActorNet`) — no tracing, no file, and neither torch nor the ``onnx``
package (:mod:`policies.runtime.onnx_proto` writes the bytes) — so an onnxruntime session can be made
at load time even where the package directory is read-only. Inputs and outputs are those of :func:`policies.training.export.export_onnx`::

    lidar (N, frames, 5, 72), state (N, 15), h (1, N, H), c (1, N, H)
      -> action (N, 3) in [-1, 1], h_out (1, N, H), c_out (1, N, H)

The graph is one op per step of :class:`ActorNet`: a ``wrap`` Pad for the azimuth padding
(the pitch zero padding is the Conv's own ``pads``), Conv/Relu twice, Flatten, Concat with
the state, Gemm/Relu twice, one ONNX LSTM (torch's gate order i,f,g,o reordered to
ONNX's i,o,f,c), the tanh head and a Clip. In fp32 it matches torch to ~1e-7.

``int8=True`` stores the 5,775 → 256 layer (5.9 of the actor's 8.6 MB) as blockwise int8
(``com.microsoft.MatMulNBits``, 8 bits, symmetric, ``block_size`` inputs per scale,
``accuracy_level=4``: activations are quantized per block too and the dot products run
on VNNI). Batch-1 steps stream every weight once, so a 4x smaller layer is what makes the
step faster. The other layers stay fp32: quantizing the LSTM as well multiplies the action
error by 3–4 (past 1e-3 with a 20x action head) for 11–16 % more speed (measured; the
fp32 numbers are in :mod:`policies.runtime.runner`).
"""

from __future__ import annotations

from typing import TYPE_CHECKING

import numpy as np

from policies.net.netspec import ActorWeights
from policies.runtime import onnx_proto

if TYPE_CHECKING:
    from policies.net.network import ActorNet

OPSET = 19  # Pad mode "wrap" needs 19
IR_VERSION = 9
INT8_BLOCK = 32
#: ORT's MatMulNBits reads 8-bit codes as unsigned with this implicit zero point.
_ZERO_POINT = 128


def quantize_blockwise_int8(weight: np.ndarray, block_size: int = INT8_BLOCK
                            ) -> tuple[np.ndarray, np.ndarray]:
    """Symmetric int8 per block of ``block_size`` inputs, in MatMulNBits' layout.

    ``weight`` (N_out, K) float -> ``codes`` uint8 (N_out, ceil(K / block), block), value
    ``q + 128`` with q in [-127, 127] (K zero-padded to whole blocks), and ``scales``
    float32 (N_out * ceil(K / block),) so that ``w ≈ (codes - 128) * scale`` per block.
    """
    if block_size < 16 or block_size & (block_size - 1):
        raise ValueError(f"block_size must be a power of two >= 16, got {block_size}")
    w = np.asarray(weight, dtype=np.float64)
    n, k = w.shape
    blocks = -(-k // block_size)
    padded = np.zeros((n, blocks * block_size))
    padded[:, :k] = w
    padded = padded.reshape(n, blocks, block_size)
    scale = np.abs(padded).max(axis=-1) / 127.0
    scale[scale == 0.0] = 1.0  # an all-zero block: any scale decodes to zeros
    q = np.clip(np.rint(padded / scale[..., None]), -127, 127)
    return (q + _ZERO_POINT).astype(np.uint8), scale.astype(np.float32).reshape(-1)


def dequantize_blockwise_int8(codes: np.ndarray, scales: np.ndarray, k: int) -> np.ndarray:
    """Inverse of :func:`quantize_blockwise_int8`: (N_out, K) float32 weights."""
    n, blocks, block = codes.shape
    w = (codes.astype(np.float32) - _ZERO_POINT) * scales.reshape(n, blocks, 1)
    return w.reshape(n, blocks * block)[:, :k]


class _Graph:
    """Nodes and initializers under construction (serialized by :mod:`policies.runtime.onnx_proto`),
    with generated value names."""

    def __init__(self) -> None:
        self.nodes: list[bytes] = []
        self.initializers: list[bytes] = []
        self._n = 0

    def const(self, name: str, value: np.ndarray) -> str:
        self.initializers.append(onnx_proto.tensor(name, np.ascontiguousarray(value)))
        return name

    def op(self, op_type: str, inputs: list[str], n_out: int = 1, domain: str = "",
           outputs: list[str] | None = None, **attrs) -> str | list[str]:
        self._n += 1
        outs = outputs or [f"{op_type.lower()}_{self._n}_{i}" for i in range(n_out)]
        self.nodes.append(onnx_proto.node(op_type, inputs, outs, domain=domain, **attrs))
        return outs[0] if len(outs) == 1 else outs


def _conv_front(g: _Graph, t: dict[str, np.ndarray]) -> str:
    """Pad/Conv/Relu twice on input ``lidar``: the (N, 64, 5, 18) CNN feature map."""
    x = g.op("Pad", ["lidar", g.const("pad1", np.array([0, 0, 0, 2, 0, 0, 0, 2], np.int64))], mode="wrap")
    x = g.op("Conv", [x, g.const("conv1.w", t["encoder.conv1.weight"]), g.const("conv1.b", t["encoder.conv1.bias"])],
             kernel_shape=[3, 5], strides=[1, 2], pads=[1, 0, 1, 0])
    x = g.op("Relu", [x])
    x = g.op("Pad", [x, g.const("pad2", np.array([0, 0, 0, 1, 0, 0, 0, 1], np.int64))], mode="wrap")
    x = g.op("Conv", [x, g.const("conv2.w", t["encoder.conv2.weight"]), g.const("conv2.b", t["encoder.conv2.bias"])],
             kernel_shape=[3, 3], strides=[1, 2], pads=[1, 0, 1, 0])
    return g.op("Relu", [x])


def _model(g: _Graph, name: str, inputs: list[bytes], outputs: list[bytes]) -> bytes:
    graph = onnx_proto.graph(g.nodes, name, inputs, outputs, g.initializers)
    return onnx_proto.model(graph, {"": OPSET, "com.microsoft": 1}, ir_version=IR_VERSION,
                            producer_name="policies.runtime.onnx_graph")


def build_conv_model(actor: ActorWeights | ActorNet) -> bytes:
    """Serialized ONNX model of the actor's two convolutions only: ``lidar`` (N, frames, 5,
    72) -> ``features`` (N, 64, 5, 18) after the ReLU (the front of
    :class:`policies.runtime.sparse_actor.SparseActor`)."""
    weights = ActorWeights.of(actor)
    spec = weights.spec
    g = _Graph()
    g.op("Identity", [_conv_front(g, weights.tensors)], outputs=["features"])
    f32 = onnx_proto.FLOAT
    vi = onnx_proto.value_info
    return _model(g, f"conv-{spec.variant}", [vi("lidar", f32, ["N", spec.frames, spec.n_layers, spec.n_sectors])],
                  [vi("features", f32, ["N", 64, spec.n_layers, "W"])])


def build_actor_model(actor: ActorWeights | ActorNet, *, int8: bool = False,
                      block_size: int = INT8_BLOCK) -> bytes:
    """Serialized ONNX model of one actor step (see module doc); N (batch) is dynamic."""
    weights = ActorWeights.of(actor)
    spec = weights.spec
    t = weights.tensors
    g = _Graph()
    hidden = weights.state_size
    x = _conv_front(g, t)
    x = g.op("Concat", [g.op("Flatten", [x], axis=1), "state"], axis=1)
    w0, b0 = t["encoder.mlp.0.weight"], t["encoder.mlp.0.bias"]
    if int8:
        codes, scales = quantize_blockwise_int8(w0, block_size)
        x = g.op("MatMulNBits", [x, g.const("mlp0.codes", codes), g.const("mlp0.scales", scales)],
                 domain="com.microsoft", K=w0.shape[1], N=w0.shape[0], bits=8, block_size=block_size,
                 accuracy_level=4)
        x = g.op("Add", [x, g.const("mlp0.b", b0)])
    else:
        x = g.op("Gemm", [x, g.const("mlp0.w", w0), g.const("mlp0.b", b0)], transB=1)
    x = g.op("Relu", [x])
    x = g.op("Relu", [g.op("Gemm", [x, g.const("mlp2.w", t["encoder.mlp.2.weight"]),
                                    g.const("mlp2.b", t["encoder.mlp.2.bias"])], transB=1)])
    if spec.lstm_hidden > 0:
        h4 = hidden
        order = np.r_[0:h4, 3 * h4:4 * h4, h4:2 * h4, 2 * h4:3 * h4]  # torch i,f,g,o -> ONNX i,o,f,c
        w = g.const("lstm.W", t["lstm.weight_ih_l0"][order][None])
        r = g.const("lstm.R", t["lstm.weight_hh_l0"][order][None])
        b = g.const("lstm.B", np.concatenate([t["lstm.bias_ih_l0"][order], t["lstm.bias_hh_l0"][order]])[None])
        seq = g.op("Unsqueeze", [x, g.const("axis0", np.array([0], np.int64))])
        y, _, _ = g.op("LSTM", [seq, w, r, b, "", "h", "c"], outputs=["lstm_y", "h_out", "c_out"],
                       hidden_size=h4)
        x = g.op("Squeeze", [y, g.const("axes01", np.array([0, 1], np.int64))])
    else:  # the no-lstm ablation: the dummy state passes through
        g.op("Identity", ["h"], outputs=["h_out"])
        g.op("Identity", ["c"], outputs=["c_out"])
    act = {"tanh": "Tanh", "relu": "Relu"}.get(spec.head_activation)
    if act is None:
        raise ValueError(f"unknown head activation {spec.head_activation!r}")
    x = g.op(act, [g.op("Gemm", [x, g.const("pi.w", t["pi.0.weight"]), g.const("pi.b", t["pi.0.bias"])],
                        transB=1)])
    x = g.op("Gemm", [x, g.const("head.w", t["action_net.weight"]), g.const("head.b", t["action_net.bias"])],
             transB=1)
    g.op("Clip", [x, g.const("lo", np.array(-1.0, np.float32)), g.const("hi", np.array(1.0, np.float32))],
         outputs=["action"])
    f32 = onnx_proto.FLOAT
    vi = onnx_proto.value_info
    inputs = [vi("lidar", f32, ["N", spec.frames, spec.n_layers, spec.n_sectors]),
              vi("state", f32, ["N", spec.state_dim]),
              vi("h", f32, [1, "N", hidden]), vi("c", f32, [1, "N", hidden])]
    outputs = [vi("action", f32, ["N", spec.action_dim]),
               vi("h_out", f32, [1, "N", hidden]), vi("c_out", f32, [1, "N", hidden])]
    return _model(g, f"actor-{spec.variant}{'-int8' if int8 else ''}", inputs, outputs)
