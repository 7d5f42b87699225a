"""SET_POSITION_TARGET_LOCAL_NED (84), velocity + yaw, packed in one struct call.

The setpoint is the one message the companion sends every decision. pymavlink builds it as a
message object (17 attribute stores, a generic ``_pack`` with per-message branches) and then
packs it: ~4 µs hot, ~15–20 µs inside the per-decision pipeline where the policy has just
flushed the caches (``uav-bench latency``, its ``encode`` stage). :class:`SetpointPacker`
writes the same bytes directly: the payload through one precompiled ``struct.Struct``, the
10-byte header with the connection's sequence number and ids, and the CRC-16/MCRF4XX with the
message's ``crc_extra`` (fastcrc's C routine, the one pymavlink itself uses). MAVLink 2 cuts a
payload's trailing zero bytes; this one ends in ``coordinate_frame`` = LOCAL_NED (1), so it
always goes out whole (53 bytes). ``tests/unit/companion/core/test_setpoint_wire.py`` checks the
frames byte for byte against pymavlink's.

Signing and MAVLink 1 stay pymavlink's: when the connection's ``mav`` signs outgoing frames or
is not MAVLink 2 (pymavlink swaps ``conn.mav`` for a MAVLink 1 one when it hears a MAVLink 1
autopilot), :meth:`SetpointPacker.pack` returns ``None`` and the caller sends through pymavlink.
"""

from __future__ import annotations

import struct
from typing import Any

from companion.core import px4
from companion.core.mavlink import mavlink2

try:
    from fastcrc.crc16 import mcrf4xx as _crc16
except ImportError:  # pragma: no cover - fastcrc is a dependency; pymavlink's pure-Python CRC then
    def _crc16(data: bytes) -> int:
        return mavlink2.x25crc(data).crc

_MSG = mavlink2.MAVLink_set_position_target_local_ned_message
#: fields in wire order (MAVLink sorts by size): time_boot_ms, x, y, z, vx, vy, vz, afx, afy,
#: afz, yaw, yaw_rate, type_mask, target_system, target_component, coordinate_frame
_PAYLOAD = struct.Struct("<I11fH3B")
_HEADER = struct.Struct("<BBBBBBBHB")
_CRC_EXTRA = bytes((_MSG.crc_extra,))
assert _PAYLOAD.size == _MSG.unpacker.size, "SET_POSITION_TARGET_LOCAL_NED layout changed"
assert mavlink2.MAV_FRAME_LOCAL_NED != 0, "the payload's last byte must be non-zero (no truncation)"


class SetpointPacker:
    """Velocity + yaw setpoints for ``conn`` (a pymavlink connection; its ``mav`` is read at
    every call, since pymavlink may replace it): the same bytes
    ``conn.mav.set_position_target_local_ned_send`` would write. :meth:`pack` does not advance
    the sequence number; :meth:`sent` does, as ``MAVLink.send`` would."""

    def __init__(self, conn: Any) -> None:
        self.conn = conn

    def pack(self, time_boot_ms: int, target_system: int, target_component: int,
             vn: float, ve: float, vd: float, yaw: float) -> bytes | None:
        """The frame, or None when outgoing signing is on (send it through pymavlink then)."""
        mav = self.conn.mav
        if mav.signing.sign_outgoing or not isinstance(mav, mavlink2.MAVLink):
            return None
        payload = _PAYLOAD.pack(time_boot_ms, 0.0, 0.0, 0.0, vn, ve, vd, 0.0, 0.0, 0.0, yaw, 0.0,
                                px4.TYPE_MASK_VELOCITY_YAW, target_system, target_component,
                                mavlink2.MAV_FRAME_LOCAL_NED)
        header = _HEADER.pack(mavlink2.PROTOCOL_MARKER_V2, len(payload), 0, 0, mav.seq,
                              mav.srcSystem, mav.srcComponent, _MSG.id & 0xFFFF, _MSG.id >> 16)
        crc = _crc16(header[1:] + payload + _CRC_EXTRA)
        return header + payload + crc.to_bytes(2, "little")

    def sent(self, frame: bytes) -> None:
        """Book ``frame`` as sent: sequence number and counters, as ``MAVLink.send`` does."""
        mav = self.conn.mav
        mav.seq = (mav.seq + 1) % 256
        mav.total_packets_sent += 1
        mav.total_bytes_sent += len(frame)
