"""Where LiDAR frames come from. The control loop sees only :class:`LidarSource`, so a
real driver (a serial or Ethernet scanner) plugs in by implementing ``poll``.

:class:`UdpLidarSource` reads uav-sim's stream (``companion.core.wire``): it never raises
on bad bytes, counts what it drops, and hands frames over in sequence order.
"""

from __future__ import annotations

import contextlib
import logging
import socket
import time
from dataclasses import dataclass
from typing import Protocol

from companion.core import wire
from companion.core.errors import ConfigError
from companion.core.logcount import LogThrottle
from companion.core.spec import LIDAR, LidarGeometry
from companion.service.lidar_guard import RESTART_GAP, SourcePin, StreamFollower, parse_udp_url

__all__ = ["LidarSource", "LidarStats", "ReceivedFrame", "UdpLidarSource", "parse_udp_url"]

log = logging.getLogger(__name__)


@dataclass
class LidarStats:
    frames: int = 0
    #: malformed datagrams from the sensor (or from anyone before one is pinned)
    decode_errors: int = 0
    #: valid frames that do not continue the stream: duplicates, older, far jumps, odd stamps
    out_of_order: int = 0
    gaps: int = 0
    missing: int = 0
    #: datagrams from another address than the pinned sensor's, dropped unparsed
    lidar_foreign: int = 0
    #: with a key: version-1 frames; without one: version-2 frames
    lidar_unauthenticated: int = 0
    #: version-2 frames whose tag does not verify (another key, forged, altered)
    lidar_bad_mac: int = 0
    #: version-2 frames whose authentication time is not new, or outside the replay window
    lidar_replayed: int = 0
    #: the stream restarted on the same sender (confirmed by the frames after it)
    lidar_resyncs: int = 0
    #: the sensor moved to another address after its old one fell silent
    lidar_repins: int = 0
    #: valid frames held back because two senders were heard and none was pinned
    lidar_contended: int = 0


@dataclass(frozen=True)
class ReceivedFrame:
    """A decoded frame plus when it arrived (``time.monotonic()``) and the sequence gap
    since the frame before it (1 = none lost; ``lidar_guard.RESTART_GAP`` when the stream
    started again: another sensor address, or a restart confirmed by the frames after it)."""

    frame: wire.LidarFrame
    received_s: float
    gap: int


class LidarSource(Protocol):
    stats: LidarStats

    def poll(self, timeout_s: float) -> ReceivedFrame | None:
        """The next frame, or None if none arrives within ``timeout_s``."""
        ...

    def close(self) -> None: ...


#: the receive buffer asked for: ~470 frames, so a burst of junk does not push real frames out
#: of the kernel's queue before the loop reads them (Linux caps it at net.core.rmem_max)
RCVBUF_BYTES = 1 << 20
_REASON_STAT = {"unauthenticated": "lidar_unauthenticated", "no_key": "lidar_unauthenticated",
                "bad_mac": "lidar_bad_mac", "replayed": "lidar_replayed", "stale": "lidar_replayed"}


class UdpLidarSource:
    """Binds ``udp:HOST:PORT`` and decodes one frame per datagram.

    ``source``: the sensor's address (``HOST`` or ``HOST:PORT``), None for the first one
    heard; ``key``: the 32-byte LiDAR key (version-2 frames only); the rest: the rules of
    :mod:`companion.service.lidar_guard` and :class:`companion.core.wire.ReplayWindow`."""

    def __init__(self, url: str, geometry: LidarGeometry = LIDAR, *, source: tuple[str, int | None] | None = None,
                 key: bytes | None = None, repin_silent_s: float = 0.5, replay_window_s: float = wire.REPLAY_WINDOW_S,
                 max_sequence_jump: int = 30, max_frame_interval_s: float = 0.5, confirm_frames: int = 3) -> None:
        host, port = parse_udp_url(url)
        self.geometry = geometry
        self.key = key
        self.replay = wire.ReplayWindow(replay_window_s) if key is not None else None
        self.pin = SourcePin(source, repin_silent_s, confirm_frames)
        self.follower = StreamFollower(max_sequence_jump, max_frame_interval_s)
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.sock.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
        with contextlib.suppress(OSError):  # a smaller buffer still works
            self.sock.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, RCVBUF_BYTES)
        try:
            self.sock.bind((host, port))
        except OSError as exc:
            self.sock.close()
            raise ConfigError(f"--lidar (lidar.url): cannot bind {host}:{port}: {exc}") from exc
        if not (host.startswith("127.") or host == "localhost"):
            log.warning("event=lidar_listening_beyond_loopback address=%s:%d authenticated=%s note=%s", host, port,
                        key is not None, "any host that can reach this port can send scans; pin the sensor "
                        "(--lidar-source) and set --lidar-key")
        self.stats = LidarStats()
        self._log_throttle = LogThrottle(1.0)  # a hostile stream must not flood the log

    def _warn(self, what: str, **kv) -> None:
        if self._log_throttle.ready():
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
                data, addr = self.sock.recvfrom(65535)
            except (TimeoutError, BlockingIOError):
                return None
            except OSError as exc:
                self._warn("recv_error", error=exc)
                return None
            received = time.monotonic()
            rf = self._accept(data, addr, received)
            if rf is not None:
                return rf

    def _accept(self, data: bytes, addr: tuple[str, int], received: float) -> ReceivedFrame | None:
        if not self.pin.admit(addr, received):
            self.stats.lidar_foreign += 1
            self._warn("foreign", address=f"{addr[0]}:{addr[1]}")
            return None
        try:
            frame = wire.decode(data, self.geometry, self.key)
            if self.replay is not None and frame.auth_us is not None:  # decode with a key sets it
                self.replay.check(frame.auth_us)
        except wire.LidarDecodeError as exc:
            stat = _REASON_STAT.get(exc.reason, "decode_errors")
            setattr(self.stats, stat, getattr(self.stats, stat) + 1)
            self._warn(exc.reason, error=str(exc), address=f"{addr[0]}:{addr[1]}")
            return None
        verdict = self.pin.heard(addr, received)
        self.stats.lidar_repins, self.stats.lidar_contended = self.pin.repins, self.pin.contended
        if verdict == "hold":
            return None
        if verdict == "restart":
            self.follower.reset()
        gap = self.follower.offer(frame.sequence, frame.stamp_us, received)
        self.stats.lidar_resyncs = self.follower.resyncs
        if gap is None:
            self.stats.out_of_order += 1
            cur = self.follower.current
            self._warn("out_of_order", seq=frame.sequence, stamp_us=frame.stamp_us,
                       last=cur.seq if cur else None, last_stamp_us=cur.stamp_us if cur else None)
            return None
        if 1 < gap < RESTART_GAP:
            self.stats.gaps += 1
            self.stats.missing += gap - 1
        self.stats.frames += 1
        return ReceivedFrame(frame, received, gap)

    def close(self) -> None:
        self.sock.close()
