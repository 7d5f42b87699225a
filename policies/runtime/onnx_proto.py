"""The few ONNX protobuf messages :mod:`policies.runtime.onnx_graph` writes, encoded directly.

onnxruntime takes a model as serialized ``ModelProto`` bytes. Building them with the
``onnx`` package costs ~0.65 s of import on this project's VM (most of it ``ml_dtypes``,
which ``onnx.helper`` pulls in) on every policy load, so the companion and every evaluation
worker paid it at start-up. The graphs here need a small, fixed subset of the format —
models, graphs, nodes with int / float / string / int-list attributes, raw-data tensors and
tensor value infos — and the protobuf wire format for them is a few lines: each field is a
varint key ``field_number << 3 | wire_type`` followed by a varint, a little-endian fixed32,
or a length-prefixed byte string (sub-messages and strings). Fields are written in field
number order and repeated scalars unpacked (onnx.proto is proto2), as ``onnx.helper`` +
``SerializeToString`` does; tests/unit/policies/runtime/test_onnx_proto.py checks the bytes are
identical to the ``onnx`` package's for every graph we build.

Field numbers are those of onnx/onnx.proto (IR version 9).
"""

from __future__ import annotations

import struct
from collections.abc import Iterable, Sequence

import numpy as np

#: TensorProto.DataType codes for the numpy dtypes a graph may hold
TENSOR_TYPES: dict[np.dtype, int] = {
    np.dtype(np.float32): 1, np.dtype(np.uint8): 2, np.dtype(np.int8): 3, np.dtype(np.int16): 5,
    np.dtype(np.int32): 6, np.dtype(np.int64): 7, np.dtype(np.float64): 11,
}
FLOAT = TENSOR_TYPES[np.dtype(np.float32)]
# AttributeProto.AttributeType
_ATTR_FLOAT, _ATTR_INT, _ATTR_STRING, _ATTR_FLOATS, _ATTR_INTS = 1, 2, 3, 6, 7
_VARINT, _FIXED32, _LEN = 0, 5, 2


def _varint(n: int) -> bytes:
    if n < 0:  # int64 fields: two's complement, ten bytes
        n += 1 << 64
    out = bytearray()
    while n > 0x7F:
        out.append(n & 0x7F | 0x80)
        n >>= 7
    out.append(n)
    return bytes(out)


def _int(field: int, n: int) -> bytes:
    return _varint(field << 3 | _VARINT) + _varint(int(n))


def _float(field: int, x: float) -> bytes:
    return _varint(field << 3 | _FIXED32) + struct.pack("<f", x)


def _bytes(field: int, data: bytes) -> bytes:
    return _varint(field << 3 | _LEN) + _varint(len(data)) + data


def _str(field: int, s: str) -> bytes:
    return _bytes(field, s.encode())


def tensor(name: str, array: np.ndarray) -> bytes:
    """TensorProto: dims (1), data_type (2), name (8), raw_data (9, little-endian)."""
    a = np.asarray(array)  # (tobytes is C order whatever the layout; ascontiguousarray would make 0-d 1-d)
    code = TENSOR_TYPES.get(a.dtype)
    if code is None:
        raise TypeError(f"tensor {name}: dtype {a.dtype} is not one of {sorted(map(str, TENSOR_TYPES))}")
    raw = a.astype(a.dtype.newbyteorder("<"), copy=False).tobytes()
    return b"".join(_int(1, d) for d in a.shape) + _int(2, code) + _str(8, name) + _bytes(9, raw)


def attribute(name: str, value: int | float | str | Sequence[int] | Sequence[float]) -> bytes:
    """AttributeProto: name (1), f (2) | i (3) | s (4) | floats (7) | ints (8), type (20)."""
    head = _str(1, name)
    if isinstance(value, bool | int | np.integer):
        return head + _int(3, int(value)) + _int(20, _ATTR_INT)
    if isinstance(value, float | np.floating):
        return head + _float(2, float(value)) + _int(20, _ATTR_FLOAT)
    if isinstance(value, str | bytes):
        return head + _bytes(4, value.encode() if isinstance(value, str) else value) + _int(20, _ATTR_STRING)
    values = list(value)
    if values and all(isinstance(v, bool | int | np.integer) for v in values):
        return head + b"".join(_int(8, int(v)) for v in values) + _int(20, _ATTR_INTS)
    if values and all(isinstance(v, int | float | np.integer | np.floating) for v in values):
        return head + b"".join(_float(7, float(v)) for v in values) + _int(20, _ATTR_FLOATS)
    raise TypeError(f"attribute {name}: unsupported value {value!r}")


def node(op_type: str, inputs: Iterable[str], outputs: Iterable[str], domain: str = "", **attrs) -> bytes:
    """NodeProto: input (1), output (2), op_type (4), attribute (5, sorted by name), domain (7)."""
    return (b"".join(_str(1, i) for i in inputs) + b"".join(_str(2, o) for o in outputs) + _str(4, op_type)
            + b"".join(_bytes(5, attribute(k, v)) for k, v in sorted(attrs.items()) if v is not None)
            + _str(7, domain))


def value_info(name: str, elem_type: int, shape: Sequence[int | str]) -> bytes:
    """ValueInfoProto of a tensor: name (1), type (2) -> tensor_type (1) -> elem_type (1) and
    shape (2) -> dim (1) -> dim_value (1) or dim_param (2)."""
    dims = b"".join(_bytes(1, _int(1, d) if isinstance(d, int) else _str(2, d)) for d in shape)
    tensor_type = _int(1, elem_type) + _bytes(2, dims)
    return _str(1, name) + _bytes(2, _bytes(1, tensor_type))


def graph(nodes: Iterable[bytes], name: str, inputs: Iterable[bytes], outputs: Iterable[bytes],
          initializers: Iterable[bytes]) -> bytes:
    """GraphProto: node (1), name (2), initializer (5), input (11), output (12)."""
    return (b"".join(_bytes(1, n) for n in nodes) + _str(2, name) + b"".join(_bytes(5, t) for t in initializers)
            + b"".join(_bytes(11, v) for v in inputs) + b"".join(_bytes(12, v) for v in outputs))


def model(graph_bytes: bytes, opsets: dict[str, int], *, ir_version: int, producer_name: str) -> bytes:
    """ModelProto: ir_version (1), producer_name (2), graph (7), opset_import (8) -> domain (1),
    version (2)."""
    return (_int(1, ir_version) + _str(2, producer_name) + _bytes(7, graph_bytes)
            + b"".join(_bytes(8, _str(1, d) + _int(2, v)) for d, v in opsets.items()))
