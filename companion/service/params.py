"""PARAM_VALUE decoding by parameter type, as PX4 encodes it.

PX4 advertises ``MAV_PROTOCOL_CAPABILITY_PARAM_ENCODE_BYTEWISE``: an integer parameter's bytes
are copied into the float ``param_value`` field (a union), so ``float(param_value)`` of an
INT32 parameter is a denormal near 0, never its value. Decode by ``param_type``.
"""

from __future__ import annotations

import struct

#: MAV_PARAM_TYPE -> struct format of the integer in the float's little-endian bytes
_INT_FORMATS = {1: "<B", 2: "<b", 3: "<H", 4: "<h", 5: "<I", 6: "<i"}
MAV_PARAM_TYPE_REAL32 = 9


def decode_param_value(param_value: float, param_type: int) -> float | int:
    """The value of a PARAM_VALUE: integers bytewise (PX4), REAL32 as is."""
    fmt = _INT_FORMATS.get(int(param_type))
    if fmt is None:
        return float(param_value)
    raw = struct.pack("<f", param_value)
    size = struct.calcsize(fmt)
    return int(struct.unpack(fmt, raw[:size])[0])


def encode_param_value(value: float | int, param_type: int) -> float:
    """Inverse of :func:`decode_param_value` (for PARAM_SET and tests)."""
    fmt = _INT_FORMATS.get(int(param_type))
    if fmt is None:
        return float(value)
    raw = struct.pack(fmt, int(value)).ljust(4, b"\x00")
    return float(struct.unpack("<f", raw)[0])
