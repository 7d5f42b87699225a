"""MAVLink 2 message signing, shared by ``uav-sim`` and ``companion``.

A signed MAVLink 2 frame carries link id, a 48-bit timestamp (10 µs units since
2015-01-01) and the first 6 bytes of SHA-256(secret key ‖ frame up to the timestamp).
Both processes load the same 32-byte key with :func:`load_signing_key` and call
:func:`enable_signing` on their pymavlink ``MAVLink`` objects (duck-typed: this module does
not import pymavlink). Then:

* outgoing frames are signed (where ``sign_outgoing``);
* an incoming frame is accepted only if its signature verifies *and* its timestamp is
  newer than the last one accepted on its stream (link id, system, component) — a
  replayed frame is rejected — or, for a stream not seen before, at most one minute older
  than our clock (pymavlink's rule);
* unsigned frames are accepted only for the ids in ``UNSIGNED_OK`` (HEARTBEAT and
  RADIO_STATUS, as PX4 does), so a ground station's or a radio's unsigned heartbeat still
  shows up but cannot command anything;
* the outgoing timestamp follows the clock: the MAVLink 2 signing spec asks for the time
  since 2015-01-01 in 10 µs units, one more than the last one used when the clock has not
  moved. pymavlink reads ``signing.timestamp`` once when it packs and then adds one, so a
  timestamp set once at start would trail the clock by the process's uptime, and a peer that
  meets this stream for the first time more than a minute later would refuse every frame
  ("bad new stream"). :func:`enable_signing` gives the ``signing`` object a timestamp that
  reads as ``max(last used + 1, clock)`` on every pack, for every packer of both processes.

pymavlink's own check records a stream's timestamp *before* it compares the signature, so
one forged frame with a far-future timestamp would make every later genuine frame on that
stream look replayed. :func:`check_signature` (installed by :func:`enable_signing`)
verifies first and only then advances the stream.
"""

from __future__ import annotations

import hashlib
import hmac
import os
import stat
import time
from collections.abc import Callable
from pathlib import Path
from types import MethodType
from typing import Any

from companion.core.errors import ConfigError

KEY_BYTES = 32
#: HEARTBEAT, RADIO_STATUS
UNSIGNED_OK: frozenset[int] = frozenset({0, 109})
_EPOCH_2015 = 1420070400
#: pymavlink's limit for a new stream: one minute, in 10 µs units
NEW_STREAM_WINDOW = 6000 * 1000


def load_signing_key(path: str | os.PathLike[str], field: str = "signing_key") -> bytes:
    """The 32-byte key in ``path``: 32 raw bytes, or 64 hex digits (whitespace ignored).

    Refused with a :class:`ConfigError` naming ``field``: a missing or unreadable file, a
    file others may read (mode o+r; ``chmod 600 FILE``), or any other length.
    """
    p = Path(path)
    try:
        st = p.stat()
        if not stat.S_ISREG(st.st_mode):
            raise ConfigError(f"{field}: {p} is not a regular file")
        if st.st_mode & stat.S_IROTH:
            raise ConfigError(f"{field}: {p} is world-readable (mode {stat.S_IMODE(st.st_mode):o}); "
                              f"run: chmod 600 {p}")
        raw = p.read_bytes()
    except OSError as exc:
        raise ConfigError(f"{field}: cannot read {p}: {exc.strerror or exc}") from exc
    if len(raw) == KEY_BYTES:
        return raw
    text = b"".join(raw.split())
    if len(text) == 2 * KEY_BYTES:
        try:
            return bytes.fromhex(text.decode("ascii"))
        except (UnicodeDecodeError, ValueError):
            pass
    raise ConfigError(f"{field}: {p} must hold a {KEY_BYTES}-byte key, as {KEY_BYTES} raw bytes or "
                      f"{2 * KEY_BYTES} hex digits (got {len(raw)} bytes)")


def signing_timestamp(now_s: float | None = None) -> int:
    """The MAVLink signing clock: 10 µs units since 2015-01-01 UTC."""
    now = time.time() if now_s is None else now_s
    return int(max(now - _EPOCH_2015, 0.0) * 100_000)


def _clocked_signing_class(base: type, clock: Callable[[], float]) -> type:
    """A subclass of pymavlink's signing state whose ``timestamp`` follows ``clock``."""

    def get(self) -> int:
        return max(int(self.__dict__.get("_timestamp", 0)), signing_timestamp(clock()))

    def put(self, value: int) -> None:
        self.__dict__["_timestamp"] = int(value)

    return type(f"Clocked{base.__name__}", (base,), {"timestamp": property(get, put), "clocked": True})


def follow_clock(signing: Any, clock: Callable[[], float] = time.time) -> None:
    """Make ``signing.timestamp`` (a pymavlink ``MAVLinkSigning``) read ``max(stored, clock)``.

    Writes (pymavlink's ``+= 1`` after each signed frame, and the parser's advance to the
    newest accepted timestamp) store the value, so timestamps never repeat or go back even if
    the wall clock steps backwards.
    """
    stored = int(signing.__dict__.pop("timestamp", 0))
    if getattr(type(signing), "clocked", False):
        signing.__class__ = type(signing).__mro__[1]
    signing.__class__ = _clocked_signing_class(type(signing), clock)
    signing.timestamp = stored


def check_signature(mav: Any, msgbuf: bytearray, src_system: int, src_component: int) -> bool:
    """Verify a signed frame's signature, then its timestamp; see the module doc."""
    s = mav.signing
    if s.secret_key is None or len(msgbuf) < 13:
        return False
    expected = hashlib.sha256(bytes(s.secret_key) + bytes(msgbuf[:-6])).digest()[:6]
    if not hmac.compare_digest(expected, bytes(msgbuf[-6:])):
        return False
    link_id = msgbuf[-13]
    timestamp = int.from_bytes(bytes(msgbuf[-12:-6]), "little")
    key = (link_id, src_system, src_component)
    last = s.stream_timestamps.get(key)
    if last is not None:
        if timestamp <= last:
            return False  # replayed or reordered
    elif timestamp + NEW_STREAM_WINDOW < s.timestamp:
        return False  # a "new" stream from more than a minute ago: a recording
    s.stream_timestamps[key] = timestamp
    s.timestamp = max(s.timestamp, timestamp)
    return True


def enable_signing(mav: Any, key: bytes, *, sign_outgoing: bool, link_id: int = 0,
                   unsigned_ok: frozenset[int] = UNSIGNED_OK, now_s: float | None = None,
                   clock: Callable[[], float] | None = None) -> None:
    """Turn signing on for one pymavlink ``MAVLink`` object (parser, packer or both).

    The signing timestamp then follows ``clock`` (wall seconds; default :func:`time.time`, or a
    clock frozen at ``now_s`` when only that is given), see the module doc.
    """
    if len(key) != KEY_BYTES:
        raise ConfigError(f"signing_key: expected {KEY_BYTES} bytes, got {len(key)}")
    if not 0 <= link_id <= 255:
        raise ConfigError(f"signing_key: link id must be 0-255, got {link_id}")
    s = mav.signing
    s.secret_key = bytes(key)
    s.sign_outgoing = sign_outgoing
    s.link_id = link_id
    if clock is None:
        clock = time.time if now_s is None else (lambda: float(now_s))
    follow_clock(s, clock)
    allowed = frozenset(unsigned_ok)
    s.allow_unsigned_callback = lambda _mav, msg_id: msg_id in allowed
    mav.check_signature = MethodType(check_signature, mav)


def is_signature_reject(reason: str) -> bool:
    """Whether a pymavlink BAD_DATA reason is a signing refusal (unsigned, forged, replayed)."""
    return "signature" in reason.lower()
