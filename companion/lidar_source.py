"""Where LiDAR frames come from. The control loop sees only :class:`LidarSource`, so a
real driver (a serial or Ethernet scanner) plugs in by implementing ``poll``.

:class:`UdpLidarSource` reads uav-sim's stream (``companion.core.wire``): it never raises
on bad bytes, counts what it drops, and hands frames over in sequence order.
"""

from __future__ import annotations

import logging
import socket
import time
from dataclasses import dataclass
from typing import Protocol

from companion.core import wire
from companion.core.errors import ConfigError
from companion.core.spec import LIDAR, LidarGeometry

log = logging.getLogger(__name__)


@dataclass
class LidarStats:
    frames: int = 0
    decode_errors: int = 0
    out_of_order: int = 0
    gaps: int = 0
    missing: int = 0


@dataclass(frozen=True)
class ReceivedFrame:
    """A decoded frame plus when it arrived (``time.monotonic()``) and the sequence gap
    since the frame before it (1 = none lost)."""

    frame: wire.LidarFrame
    received_s: float
    gap: int


class LidarSource(Protocol):
    stats: LidarStats

    def poll(self, timeout_s: float) -> ReceivedFrame | None:
        """The next frame, or None if none arrives within ``timeout_s``."""
        ...

    def close(self) -> None: ...


def parse_udp_url(url: str) -> tuple[str, int]:
    """``udp:HOST:PORT`` (also ``udpin:``) → (host, port)."""
    scheme, _, rest = url.partition(":")
    host, _, port = rest.rpartition(":")
    if scheme not in ("udp", "udpin") or not host or not port.isdigit():
        raise ConfigError(f"lidar.url: expected udp:HOST:PORT, got {url!r}")
    return host, int(port)


class UdpLidarSource:
    """Binds ``udp:HOST:PORT`` and decodes one frame per datagram."""

    def __init__(self, url: str, geometry: LidarGeometry = LIDAR) -> None:
        host, port = parse_udp_url(url)
        self.geometry = geometry
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.sock.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
        try:
            self.sock.bind((host, port))
        except OSError as exc:
            self.sock.close()
            raise ConfigError(f"lidar.url: cannot bind {host}:{port}: {exc}") from exc
        self.stats = LidarStats()
        self._last_seq: int | None = None
        self._last_log = 0.0

    def _warn(self, what: str, **kv) -> None:
        now = time.monotonic()
        if now - self._last_log > 1.0:  # rate-limited: a hostile stream must not flood the log
            self._last_log = now
            log.warning("event=lidar_%s %s stats=%s", what,
                        " ".join(f"{k}={v}" for k, v in kv.items()), self.stats)

    def poll(self, timeout_s: float) -> ReceivedFrame | None:
        deadline = time.monotonic() + timeout_s
        while True:
            remaining = deadline - time.monotonic()
            if remaining <= 0:
                return None
            self.sock.settimeout(remaining)
            try:
                data = self.sock.recv(65535)
            except (TimeoutError, BlockingIOError):
                return None
            except OSError as exc:
                self._warn("recv_error", error=exc)
                return None
            received = time.monotonic()
            try:
                frame = wire.decode(data, self.geometry)
            except wire.LidarDecodeError as exc:
                self.stats.decode_errors += 1
                self._warn("decode_error", error=str(exc))
                continue
            gap = 1
            if self._last_seq is not None:
                gap = (frame.sequence - self._last_seq) & 0xFFFFFFFF
                if gap == 0 or gap > 0x7FFFFFFF:  # duplicate or older than what we have
                    self.stats.out_of_order += 1
                    self._warn("out_of_order", seq=frame.sequence, last=self._last_seq)
                    continue
                if gap > 1:
                    self.stats.gaps += 1
                    self.stats.missing += gap - 1
            self._last_seq = frame.sequence
            self.stats.frames += 1
            return ReceivedFrame(frame, received, gap)

    def close(self) -> None:
        self.sock.close()
