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

Version 2 (authenticated; ``docs/protocol.md``) is the same header and scan with version 2,
no CRC, and an authentication trailer instead:

    end-28 1    key id (first byte of SHA-256(b"ULD2 key id" ‖ key))
    end-27 1    flags (0)
    end-26 2    reserved (0)
    end-24 8    authentication time, µs since the Unix epoch (uint64, sender's wall clock)
    end-16 16   HMAC-SHA256(key, everything before it), first 16 bytes

The encoder and the decoder live together here so that uav-sim and the companion cannot
drift apart. The decoder never raises on bad bytes with anything but
:class:`LidarDecodeError`, whose ``reason`` names the check that failed. Replay protection
is state across frames: :class:`ReplayWindow`.
"""

from __future__ import annotations

import functools
import hashlib
import hmac
import math
import struct
import time
import zlib
from dataclasses import dataclass

import numpy as np
from numba import njit

from companion.core.errors import CompanionError
from companion.core.spec import LIDAR, LidarGeometry

MAGIC = b"ULD1"
VERSION = 1
VERSION_AUTH = 2
_HEADER = struct.Struct("<4sBBHIQHHf")
#: key id, flags, reserved, authentication time (µs since the Unix epoch)
_AUTH = struct.Struct("<BBHQ")
TAG_BYTES = 16
AUTH_BYTES = _AUTH.size + TAG_BYTES
KEY_BYTES = 32
#: a receiver's default replay window: an authentication time further than this from its
#: wall clock is refused (the sensor's and the companion's clocks must agree this well)
REPLAY_WINDOW_S = 2.0
NO_RETURN = 0
INVALID = 0xFFFF


@njit(cache=True, nogil=True)
def _codes_to_m(mm: np.ndarray, out: np.ndarray) -> None:  # pragma: no cover - compiled
    """uint16 codes -> metres into ``out``: ``code * 0.001`` in float64, +inf for "no return",
    NaN for "invalid". A loop, not a 65,536-entry lookup table: the table (512 kB) falls out of
    cache between frames and a gather from it then costs a cache miss per ray."""
    for i in range(mm.shape[0]):
        c = mm[i]
        out[i] = np.inf if c == NO_RETURN else (np.nan if c == INVALID else c * 0.001)


@njit(cache=True, nogil=True)
def _inf_to(r: np.ndarray, value: float, out: np.ndarray) -> None:  # pragma: no cover - compiled
    src = r.reshape(-1)
    dst = out.reshape(-1)
    for i in range(src.size):
        dst[i] = value if src[i] == np.inf else src[i]


@functools.lru_cache(maxsize=16)
def _pitches(raw: bytes) -> tuple[float, ...]:
    """Layer pitches in degrees from their int16 centidegree codes (a sensor sends the same
    few bytes every frame: cached, ~5 us less a decision on a cold cache)."""
    return tuple(p / 100.0 for p in struct.unpack(f"<{len(raw) // 2}h", raw))


class LidarDecodeError(CompanionError):
    """A datagram that is not a valid LiDAR frame; the message says why.

    ``reason``: ``malformed`` (size, magic, version, CRC, geometry, values),
    ``unauthenticated`` (a version-1 frame where a key is set), ``no_key`` (a version-2
    frame where none is), ``bad_mac`` (another key or a forged or altered frame),
    ``replayed`` (authentication time not after the last accepted one) or ``stale``
    (authentication time outside the replay window)."""

    def __init__(self, message: str, reason: str = "malformed") -> None:
        super().__init__(message)
        self.reason = reason


@functools.lru_cache(maxsize=4)
def key_id(key: bytes) -> int:
    """The one-byte id a version-2 frame carries for ``key`` (tells "another key" from
    "forged" in the logs; it is not secret and proves nothing)."""
    return hashlib.sha256(b"ULD2 key id" + key).digest()[0]


def _check_key(key: bytes) -> bytes:
    if len(key) != KEY_BYTES:
        raise ValueError(f"a LiDAR key is {KEY_BYTES} bytes, got {len(key)}")
    return bytes(key)


class ReplayWindow:
    """Replay protection for version-2 frames from one sensor: an authentication time must be
    after the last one accepted and within ``window_s`` of the receiver's wall clock."""

    def __init__(self, window_s: float = REPLAY_WINDOW_S) -> None:
        if not (math.isfinite(window_s) and window_s > 0):
            raise ValueError(f"replay window must be a positive number of seconds, got {window_s}")
        self.window_us = int(window_s * 1e6)
        self.last_us: int | None = None

    def check(self, auth_us: int, now_us: int | None = None) -> None:
        """Accept ``auth_us`` (and remember it) or raise :class:`LidarDecodeError`."""
        now = time.time_ns() // 1000 if now_us is None else now_us
        if self.last_us is not None and auth_us <= self.last_us:
            raise LidarDecodeError(f"authentication time {auth_us} us is not after the last accepted "
                                   f"{self.last_us} us", "replayed")
        if abs(auth_us - now) > self.window_us:
            raise LidarDecodeError(f"authentication time is {(auth_us - now) / 1e6:+.3f} s from this "
                                   f"clock (window {self.window_us / 1e6:g} s)", "stale")
        self.last_us = auth_us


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
    #: version 2: the authentication time (µs since the Unix epoch, sender's clock); else None
    auth_us: int | None = None

    @property
    def invalid_count(self) -> int:
        return int(np.count_nonzero(np.isnan(self.ranges_m)))

    def ranges_or_max(self) -> np.ndarray:
        """Ranges with "no return" as max range (the policy's convention); NaN stays NaN."""
        r = np.ascontiguousarray(self.ranges_m)
        out = np.empty_like(r)
        _inf_to(r, self.max_range_m, out)
        return out


def _tag(key: bytes, body: bytes | memoryview) -> bytes:
    return hmac.new(key, body, hashlib.sha256).digest()[:TAG_BYTES]


def encode(ranges_m: np.ndarray, sequence: int, stamp_us: int, yaw_ned_rad: float,
           geometry: LidarGeometry = LIDAR, *, key: bytes | None = None, auth_us: int | None = None) -> bytes:
    """Pack one scan (layers, rays) in metres: ≥ max range or +inf → no return;
    NaN, -inf and negative → invalid. With ``key``: a version-2 frame authenticated at
    ``auth_us`` (default: now, µs since the Unix epoch)."""
    r = np.asarray(ranges_m, dtype=np.float64)
    shape = (geometry.n_layers, geometry.rays_per_layer)
    if r.shape != shape:
        raise ValueError(f"ranges_m has shape {r.shape}, expected {shape}")
    with np.errstate(invalid="ignore"):
        mm = np.rint(np.nan_to_num(r, nan=0.0, posinf=0.0, neginf=0.0) * 1000.0)
        mm = np.clip(mm, 1, 65534).astype("<u2")
        mm[np.isposinf(r) | (r >= geometry.max_range_m)] = NO_RETURN
        mm[np.isnan(r) | (r < 0.0)] = INVALID
    header = _HEADER.pack(MAGIC, VERSION if key is None else VERSION_AUTH, geometry.n_layers, geometry.rays_per_layer,
                          sequence & 0xFFFFFFFF, int(stamp_us), round(geometry.min_range_m * 1000),
                          round(geometry.max_range_m * 1000), float(yaw_ned_rad))
    pitches = np.rint(np.asarray(geometry.layer_pitch_deg) * 100).astype("<i2").tobytes()
    body = header + pitches + mm.tobytes()
    if key is None:
        return body + struct.pack("<I", zlib.crc32(body))
    key = _check_key(key)
    when = time.time_ns() // 1000 if auth_us is None else int(auth_us)
    body += _AUTH.pack(key_id(key), 0, 0, when)
    return body + _tag(key, body)


def decode(data: bytes, geometry: LidarGeometry | None = LIDAR, key: bytes | None = None) -> LidarFrame:
    """Unpack and validate one datagram. With ``geometry`` given, its shape must match.

    Without ``key`` only version 1 is decoded (a version-2 frame raises with reason
    ``no_key``); with ``key`` only version 2 whose tag verifies (version 1 raises with
    reason ``unauthenticated``). Replay is checked by the caller (:class:`ReplayWindow`)."""
    if len(data) < _HEADER.size + 4:
        raise LidarDecodeError(f"datagram too short: {len(data)} bytes")
    magic, version, layers, rays, seq, stamp, rmin, rmax, yaw = _HEADER.unpack_from(data)
    if magic != MAGIC:
        raise LidarDecodeError(f"bad magic {magic!r}")
    if version not in (VERSION, VERSION_AUTH):
        raise LidarDecodeError(f"unsupported version {version}")
    if version == VERSION and key is not None:
        raise LidarDecodeError("unauthenticated (version 1) frame; a LiDAR key is set", "unauthenticated")
    if version == VERSION_AUTH and key is None:
        raise LidarDecodeError("authenticated (version 2) frame but no LiDAR key is set (--lidar-key)", "no_key")
    body = _HEADER.size + 2 * layers + 2 * layers * rays
    expected = body + (4 if version == VERSION else AUTH_BYTES)
    if len(data) != expected:
        raise LidarDecodeError(f"datagram is {len(data)} bytes, header says {expected}")
    auth_us = None
    if key is None:
        (crc,) = struct.unpack_from("<I", data, body)
        if crc != zlib.crc32(memoryview(data)[:body]):  # a view: no 2 kB copy
            raise LidarDecodeError("CRC mismatch")
    else:
        kid, flags, _reserved, auth_us = _AUTH.unpack_from(data, body)
        if kid != key_id(key):
            raise LidarDecodeError(f"frame is for key id {kid}, ours is {key_id(key)}", "bad_mac")
        if not hmac.compare_digest(_tag(key, memoryview(data)[: expected - TAG_BYTES]),
                                   bytes(data[expected - TAG_BYTES:])):
            raise LidarDecodeError("authentication tag mismatch", "bad_mac")
        if flags:
            raise LidarDecodeError(f"unknown flags 0x{flags:02x}")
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
    ranges = np.empty((layers, rays))
    _codes_to_m(mm, ranges.reshape(-1))
    return LidarFrame(seq, stamp, float(yaw), rmin / 1000.0, rmax / 1000.0, pitches, ranges, auth_us)
