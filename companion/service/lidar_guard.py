"""Who may feed the companion LiDAR frames, and which frames belong to the stream.

Pure logic (addresses, sequence numbers, stamps and a clock in, a verdict out), used by
:class:`companion.service.lidar_source.UdpLidarSource`; ``docs/protocol.md`` ("LiDAR link security")
states the rules.

* :class:`SourcePin` — one sensor at a time: a configured address (``HOST:PORT``), or the
  first address (of ``HOST``, if configured) that sends ``confirm_frames`` valid frames
  while no other address sends any. Datagrams from any other address are dropped before
  they are parsed. The pin moves only after the pinned address has sent no valid frame for
  ``silent_s`` (a sensor driver restarted on another port), by the same rule. Two senders
  of valid frames with no live pin are both held back (counted, logged as an error): the
  companion then has no LiDAR, so it holds, rather than fly whichever was heard first.
* :class:`StreamFollower` — a frame is *in line* when its sequence is 1 to ``max_jump``
  ahead of the last accepted one and its capture stamp is later than the last one by at
  most ``max_frame_interval_s`` per sequence step. Anything else (a duplicate, an older
  frame, a far jump, a stamp from another time) is dropped without changing the stream, so
  one stray datagram cannot make the real frames after it look out of order. Frames that
  are not in line but follow each other form a *candidate* stream; it replaces the current
  one (a re-sync: a sensor restarted with sequence 0) only after ``confirm_frames`` of them
  while the current stream has delivered nothing for ``resync_silent_s`` by the receive
  clock. A live stream always wins over a candidate.
"""

from __future__ import annotations

import ipaddress
import logging
from dataclasses import dataclass

from companion.core.cli_args import host_port
from companion.core.errors import ConfigError

log = logging.getLogger(__name__)

Address = tuple[str, int]
#: the gap reported with the first frame of a new stream (a re-pin or a re-sync): the loss is
#: unknown, larger than any real gap, so the frame stack starts again
RESTART_GAP = 1 << 32
#: senders remembered while no pin is live
MAX_CANDIDATES = 16


def parse_udp_url(url: str) -> tuple[str, int]:
    """``udp:HOST:PORT`` (also ``udpin:``) → (host, port)."""
    scheme, _, rest = url.partition(":")
    address = host_port(rest, 0) if scheme in ("udp", "udpin") else None
    if address is None:
        raise ConfigError(f"lidar.url: expected udp:HOST:PORT, got {url!r}")
    return address


def parse_source(text: str, field: str = "lidar.source") -> tuple[str, int | None]:
    """``HOST`` or ``HOST:PORT`` (an IPv4 address: datagrams carry numeric addresses)."""
    host, sep, port = text.rpartition(":") if text.count(":") == 1 else (text, "", "")
    try:
        ipaddress.IPv4Address(host)
    except ValueError:
        raise ConfigError(f"{field}: expected an IPv4 address, optionally with :PORT, got {text!r}") from None
    if sep and not (port.isdigit() and 0 < int(port) < 65536):
        raise ConfigError(f"{field}: port must be 1-65535, got {text!r}")
    return host, int(port) if sep else None


class SourcePin:
    """Which sender's datagrams are parsed and whose frames are delivered; see the module doc."""

    def __init__(self, source: tuple[str, int | None] | None = None, silent_s: float = 0.5,
                 confirm_frames: int = 3) -> None:
        self.host, self.port = source if source is not None else (None, None)
        self.silent_s = float(silent_s)
        self.confirm_frames = int(confirm_frames)
        self.pinned: Address | None = (self.host, self.port) if self.port is not None else None
        self._heard = -float("inf")
        #: senders of valid frames while no pin is live: address -> (last heard, frames)
        self._candidates: dict[Address, tuple[float, int]] = {}
        self.repins = 0
        #: frames held back because more than one sender was heard with no live pin
        self.contended = 0
        self._contention_logged = -float("inf")

    def allowed(self, addr: Address) -> bool:
        """Whether the configured source (if any) covers ``addr``."""
        return self.host is None or (addr[0] == self.host and self.port in (None, addr[1]))

    def admit(self, addr: Address, now_s: float) -> bool:
        """Parse this datagram? The pinned sender's, or any allowed one while no pin is live."""
        if not self.allowed(addr):
            return False
        return self.pinned is None or addr == self.pinned or now_s - self._heard >= self.silent_s

    def heard(self, addr: Address, now_s: float) -> str:
        """A valid frame came from ``addr``: ``"deliver"`` it, ``"restart"`` (deliver it as the
        first frame of a newly pinned sender) or ``"hold"`` it back (no pin decided yet)."""
        if addr == self.pinned and (self.port is not None or self._heard > -float("inf")):
            self._candidates.clear()
            first = self._heard == -float("inf")
            self._heard = now_s
            return "restart" if first else "deliver"
        # a candidate keeps its count however slowly it sends (uav-sim in lockstep sends one frame
        # per 0.5 s until answered); it is a competitor while heard within silent_s
        cands = self._candidates
        cands[addr] = (now_s, cands.get(addr, (0.0, 0))[1] + 1)
        if len(cands) > MAX_CANDIDATES:  # bounded: forget the longest silent
            del cands[min(cands, key=lambda a: cands[a][0])]
        live = {a: c for a, c in cands.items() if now_s - c[0] < self.silent_s}
        if len(live) > 1:  # two senders and none pinned: believe neither (pin one, or use a key)
            for a in live:  # and each needs confirm_frames of its own after the other stops
                cands[a] = (cands[a][0], 0)
            self.contended += 1
            if now_s - self._contention_logged >= 5.0:
                self._contention_logged = now_s
                log.error("event=lidar_sources_contended senders=%s held_frames=%d note=%s",
                          ",".join(f"{a[0]}:{a[1]}" for a in live), self.contended,
                          "more than one sender of valid LiDAR frames and none pinned; set --lidar-source or "
                          "--lidar-key")
            return "hold"
        if cands[addr][1] < self.confirm_frames:
            return "hold"
        if self.pinned is not None:
            self.repins += 1
        log.info("event=lidar_source address=%s:%d previous=%s", addr[0], addr[1],
                 f"{self.pinned[0]}:{self.pinned[1]}" if self.pinned else "none")
        self.pinned, self._heard = addr, now_s
        self._candidates.clear()
        return "restart"


@dataclass
class _Line:
    seq: int
    stamp_us: int
    received_s: float
    count: int = 1


class StreamFollower:
    """Which frames continue the stream; see the module doc."""

    def __init__(self, max_jump: int = 30, max_frame_interval_s: float = 0.5, confirm_frames: int = 3,
                 resync_silent_s: float = 0.25) -> None:
        self.max_jump = int(max_jump)
        self.max_step_us = int(max_frame_interval_s * 1e6)
        self.confirm_frames = int(confirm_frames)
        self.resync_silent_s = float(resync_silent_s)
        self.current: _Line | None = None
        self.candidate: _Line | None = None
        self.resyncs = 0
        self._started = False

    def reset(self) -> None:
        """A new sender: its first frame starts the stream."""
        self.current = self.candidate = None

    def _follows(self, line: _Line, seq: int, stamp_us: int) -> int:
        """The sequence gap if (seq, stamp) is in line after ``line``, else 0."""
        gap = (seq - line.seq) & 0xFFFFFFFF
        if not 1 <= gap <= self.max_jump:
            return 0
        step = stamp_us - line.stamp_us
        return gap if 0 < step <= gap * self.max_step_us else 0

    def offer(self, seq: int, stamp_us: int, now_s: float) -> int | None:
        """The frame's gap (1 = none lost; :data:`RESTART_GAP` for a stream that replaces
        another) if it is accepted, None if it is dropped."""
        cur = self.current
        if cur is None:
            self.current = _Line(seq, stamp_us, now_s)
            first, self._started = not self._started, True
            return 1 if first else RESTART_GAP
        gap = self._follows(cur, seq, stamp_us)
        if gap:
            cur.seq, cur.stamp_us, cur.received_s = seq, stamp_us, now_s
            cur.count += 1
            self.candidate = None  # the live stream wins
            return gap
        cand = self.candidate
        if cand is not None and self._follows(cand, seq, stamp_us):
            cand.seq, cand.stamp_us, cand.received_s = seq, stamp_us, now_s
            cand.count += 1
        else:
            cand = self.candidate = _Line(seq, stamp_us, now_s)
        if cand.count >= self.confirm_frames and now_s - cur.received_s >= self.resync_silent_s:
            log.info("event=lidar_resync seq=%d stamp_us=%d previous_seq=%d previous_stamp_us=%d",
                     seq, stamp_us, cur.seq, cur.stamp_us)
            self.current, self.candidate = cand, None
            self.resyncs += 1
            return RESTART_GAP
        return None
