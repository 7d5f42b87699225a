"""The LiDAR UDP datagram: one full scan per datagram (pure codec, no sockets).

Layout, little-endian (``docs/protocol.md`` has the table):

    offset size field
    0      4    magic b"ULD1"
    4      1    version (1)
    5      1    layers L
    6      2    rays per layer R
    8      4    sequence (uint32, +1 per frame, wraps)
    12     8    capture time, µs (uint64; simulation time for uav-sim)
    20     2    min range, mm
    22     2    max range, mm
    24     4    vehicle yaw at capture, NED, radians (float32)
    28     2·L  layer pitch, centidegrees (int16 each)
    28+2L  2·L·R ranges, mm (uint16), layer-major, ray 0 forward, counter-clockwise,
                heading frame; 0 = no return, 65535 = invalid (sensor error)
    end    4    CRC-32 of everything before it

The encoder and the decoder live together here so that uav-sim and the companion cannot
drift apart. The decoder never raises on bad bytes with anything but
:class:`LidarDecodeError`.
"""

from __future__ import annotations

import functools
import math
import struct
import zlib
from dataclasses import dataclass

import numpy as np
from numba import njit

from companion.core.errors import CompanionError
from companion.core.spec import LIDAR, LidarGeometry

MAGIC = b"ULD1"
VERSION = 1
_HEADER = struct.Struct("<4sBBHIQHHf")
NO_RETURN = 0
INVALID = 0xFFFF


@njit(cache=True, nogil=True)
def _codes_to_m(mm: np.ndarray) -> np.ndarray:  # pragma: no cover - compiled
    """uint16 codes -> metres: ``code * 0.001`` in float64, +inf for "no return", NaN for
    "invalid". A loop, not a 65,536-entry lookup table: the table (512 kB) falls out of cache
    between frames and a gather from it then costs a cache miss per ray."""
    out = np.empty(mm.shape[0])
    for i in range(mm.shape[0]):
        c = mm[i]
        out[i] = np.inf if c == NO_RETURN else (np.nan if c == INVALID else c * 0.001)
    return out


@njit(cache=True, nogil=True)
def _inf_to(r: np.ndarray, value: float) -> np.ndarray:  # pragma: no cover - compiled
    out = r.copy()
    flat = out.reshape(-1)
    for i in range(flat.size):
        if flat[i] == np.inf:
            flat[i] = value
    return out


@functools.lru_cache(maxsize=16)
def _pitches(raw: bytes) -> tuple[float, ...]:
    """Layer pitches in degrees from their int16 centidegree codes (a sensor sends the same
    few bytes every frame: cached, ~5 us less a decision on a cold cache)."""
    return tuple(p / 100.0 for p in struct.unpack(f"<{len(raw) // 2}h", raw))


class LidarDecodeError(CompanionError):
    """A datagram that is not a valid LiDAR frame; the message says why."""


@dataclass(slots=True)  # per decision: a frozen dataclass costs ~2 us to build
class LidarFrame:
    """A decoded frame: ``ranges_m`` (layers, rays) float64; +inf where there was no
    return, NaN where the sensor flagged the ray invalid."""

    sequence: int
    stamp_us: int
    yaw_ned_rad: float
    min_range_m: float
    max_range_m: float
    layer_pitch_deg: tuple[float, ...]
    ranges_m: np.ndarray

    @property
    def invalid_count(self) -> int:
        return int(np.count_nonzero(np.isnan(self.ranges_m)))

    def ranges_or_max(self) -> np.ndarray:
        """Ranges with "no return" as max range (the policy's convention); NaN stays NaN."""
        return _inf_to(self.ranges_m, self.max_range_m)


def datagram_size(geometry: LidarGeometry = LIDAR) -> int:
    return _HEADER.size + 2 * geometry.n_layers + 2 * geometry.n_layers * geometry.rays_per_layer + 4


def encode(ranges_m: np.ndarray, sequence: int, stamp_us: int, yaw_ned_rad: float,
           geometry: LidarGeometry = LIDAR) -> bytes:
    """Pack one scan (layers, rays) in metres: ≥ max range or +inf → no return;
    NaN, -inf and negative → invalid."""
    r = np.asarray(ranges_m, dtype=np.float64)
    shape = (geometry.n_layers, geometry.rays_per_layer)
    if r.shape != shape:
        raise ValueError(f"ranges_m has shape {r.shape}, expected {shape}")
    with np.errstate(invalid="ignore"):
        mm = np.rint(np.nan_to_num(r, nan=0.0, posinf=0.0, neginf=0.0) * 1000.0)
        mm = np.clip(mm, 1, 65534).astype("<u2")
        mm[np.isposinf(r) | (r >= geometry.max_range_m)] = NO_RETURN
        mm[np.isnan(r) | (r < 0.0)] = INVALID
    header = _HEADER.pack(MAGIC, VERSION, geometry.n_layers, geometry.rays_per_layer,
                          sequence & 0xFFFFFFFF, int(stamp_us), round(geometry.min_range_m * 1000),
                          round(geometry.max_range_m * 1000), float(yaw_ned_rad))
    pitches = np.rint(np.asarray(geometry.layer_pitch_deg) * 100).astype("<i2").tobytes()
    body = header + pitches + mm.tobytes()
    return body + struct.pack("<I", zlib.crc32(body))


def decode(data: bytes, geometry: LidarGeometry | None = LIDAR) -> LidarFrame:
    """Unpack and validate one datagram. With ``geometry`` given, its shape must match."""
    if len(data) < _HEADER.size + 4:
        raise LidarDecodeError(f"datagram too short: {len(data)} bytes")
    magic, version, layers, rays, seq, stamp, rmin, rmax, yaw = _HEADER.unpack_from(data)
    if magic != MAGIC:
        raise LidarDecodeError(f"bad magic {magic!r}")
    if version != VERSION:
        raise LidarDecodeError(f"unsupported version {version}")
    expected = _HEADER.size + 2 * layers + 2 * layers * rays + 4
    if len(data) != expected:
        raise LidarDecodeError(f"datagram is {len(data)} bytes, header says {expected}")
    (crc,) = struct.unpack_from("<I", data, expected - 4)
    if crc != zlib.crc32(memoryview(data)[: expected - 4]):  # a view: no 2 kB copy
        raise LidarDecodeError("CRC mismatch")
    if geometry is not None and (layers, rays) != (geometry.n_layers, geometry.rays_per_layer):
        raise LidarDecodeError(
            f"frame is {layers}x{rays}, expected {geometry.n_layers}x{geometry.rays_per_layer}")
    if not math.isfinite(yaw):
        raise LidarDecodeError("yaw is not finite")
    if rmax == 0 or rmin >= rmax:
        raise LidarDecodeError(f"bad range limits {rmin}..{rmax} mm")
    off = _HEADER.size
    pitches = _pitches(data[off:off + 2 * layers])
    mm = np.frombuffer(data, dtype="<u2", count=layers * rays, offset=off + 2 * layers)
    ranges = _codes_to_m(mm).reshape(layers, rays)
    return LidarFrame(seq, stamp, float(yaw), rmin / 1000.0, rmax / 1000.0, pitches, ranges)
