"""A listening UDP link that answers the autopilot only.

On a listening connection (``udp:HOST:PORT`` / ``udpin:``, what PX4's onboard link sends to)
pymavlink's ``mavudp`` writes every outgoing frame to *every* address it has ever received a
datagram from (``udp_timeout=0``). Anyone who can reach the port therefore gets a copy of
every setpoint; one who sends a datagram from each of K source ports makes the companion
send K copies of everything (amplification, CPU), and the address table grows without bound.

:class:`UdpPeer` replaces the connection's ``recv_msg`` and ``write``:

* **Attribution.** Each message is tied to the address of the datagram whose bytes made it:
  messages still buffered from one datagram are parsed before the next datagram is read
  (pymavlink reads first, so a frame buffered from PX4 could surface after a stranger's
  datagram was read).
* **Pinning.** The link calls :meth:`pin` when it accepts the autopilot's HEARTBEAT (with a
  signing key: only a signed one). From then on frames go to that address alone, and
  datagrams from other addresses are dropped before parsing (counted), unless the pinned
  address has been silent for ``silent_s``: then a new address may prove itself with an
  autopilot heartbeat (PX4 restarted on another port) and the pin moves.
* **Before the pin** (the autopilot not yet heard) frames go to the addresses heard from,
  pymavlink's behaviour, but at most ``max_peers`` of them (the most recently heard).

Connections that are not listening UDP (``udpout:``, TCP, serial) are left untouched.
"""

from __future__ import annotations

import contextlib
import errno
import logging
import time
from collections import OrderedDict

from companion.core.logcount import worth_logging
from companion.core.mavlink import mavlink2, mavutil

log = logging.getLogger(__name__)

Address = tuple[str, int]


def _listening(conn) -> bool:
    return isinstance(conn, mavutil.mavudp) and conn.udp_server


class UdpPeer:
    """Installed on a listening ``mavutil.mavudp``; see the module doc."""

    def __init__(self, conn: mavutil.mavudp, silent_s: float = 3.0, max_peers: int = 16) -> None:
        if not _listening(conn):
            raise TypeError("UdpPeer needs a listening pymavlink UDP connection (udp:/udpin:)")
        self.conn = conn
        self.silent_s = float(silent_s)
        self.max_peers = int(max_peers)
        #: address of the datagram now in the parser's buffer, so of the last message returned
        self.last_address: Address | None = None
        self.pinned: Address | None = None
        self._pinned_heard = -float("inf")
        self._peers: OrderedDict[Address, float] = OrderedDict()
        #: datagrams from other addresses dropped while the pinned autopilot was talking
        self.foreign_datagrams = 0
        conn.recv_msg = self.recv_msg
        conn.write = self.write

    @classmethod
    def install_if_listening(cls, conn, silent_s: float = 3.0) -> UdpPeer | None:
        return cls(conn, silent_s=silent_s) if _listening(conn) else None

    # -- pin --------------------------------------------------------------------------
    def pin(self) -> None:
        """The message just returned was the autopilot's accepted HEARTBEAT: answer its address."""
        addr = self.last_address
        if addr is None or addr == self.pinned:
            return
        now = time.monotonic()
        if self.pinned is not None and now - self._pinned_heard < self.silent_s:
            return  # the pinned autopilot is alive: another address cannot take its place
        log.info("event=autopilot_address address=%s:%d previous=%s", addr[0], addr[1],
                 f"{self.pinned[0]}:{self.pinned[1]}" if self.pinned else "none")
        self.pinned = addr
        self._pinned_heard = now
        self._peers.clear()

    # -- the replaced mavudp methods -----------------------------------------------------
    def recv_msg(self):
        conn, mav = self.conn, self.conn.mav
        conn.pre_message()
        if mav.buf_len() > 0:  # frames left from the datagram already read come first
            m = mav.parse_char(b"")
            if m is not None:
                conn.post_message(m)
                return m
        data = self._read()
        if not data:
            return None
        if conn.first_byte:
            conn.auto_mavlink_version(data)
            mav = conn.mav
        m = mav.parse_char(data)
        if m is not None:
            conn.post_message(m)
        return m

    def _read(self) -> bytes:
        while True:
            try:
                data, addr = self.conn.port.recvfrom(mavutil.UDP_MAX_PACKET_LEN)
            except OSError as e:
                if e.errno in (errno.EAGAIN, errno.EWOULDBLOCK, errno.ECONNREFUSED):
                    return b""
                raise
            now = time.monotonic()
            if self.pinned is not None:
                if addr == self.pinned:
                    self._pinned_heard = now
                elif now - self._pinned_heard < self.silent_s:
                    self.foreign_datagrams += 1
                    if worth_logging(self.foreign_datagrams):
                        log.warning("event=foreign_datagram_dropped count=%d address=%s:%d",
                                    self.foreign_datagrams, addr[0], addr[1])
                    continue
            else:
                self._peers[addr] = now
                self._peers.move_to_end(addr)
                while len(self._peers) > self.max_peers:
                    self._peers.popitem(last=False)
            if self.last_address not in (None, addr) and self.conn.mav.buf_len() > 0:
                # a partial frame from one sender must not be completed by another's bytes (a
                # frame may span datagrams from one sender: serial-to-UDP bridges split anywhere)
                self._drop_partial()
            self.last_address = addr
            return data

    def _drop_partial(self) -> None:
        mav = self.conn.mav
        mav.buf = bytearray()
        mav.buf_index = 0
        mav.expected_length = mavlink2.HEADER_LEN_V1 + 2

    def write(self, buf) -> None:
        for addr in self.peers:
            with contextlib.suppress(OSError):  # as pymavlink: a send error drops the frame
                self.conn.port.sendto(buf, addr)

    @property
    def peers(self) -> list[Address]:
        """Where frames go now."""
        return [self.pinned] if self.pinned is not None else list(self._peers)

