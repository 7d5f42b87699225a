"""MAVLink over UDP: one socket per link, datagram parsing that bad bytes cannot break.

URLs follow pymavlink: ``udpout:HOST:PORT`` sends to HOST:PORT from an ephemeral port
(PX4 SITL's offboard-link convention, the peer answers to where we send from);
``udpin:HOST:PORT`` / ``udp:HOST:PORT`` binds and talks to whoever sends to it.
Every reply goes to the address and link the request came from; telemetry goes to
each link's peers; a received message another link should see is passed on byte for byte
(:mod:`simulator.px4.forward`, PX4's MAV_x_FORWARD). Each datagram is parsed on its own
(a truncated frame is dropped, not glued onto the next datagram), and no parser error escapes
:meth:`MavlinkLinks.poll`.
"""

from __future__ import annotations

import logging
import select
import socket
from dataclasses import dataclass

from companion.core.cli_args import host_port
from companion.core.errors import ConfigError
from companion.core.logcount import worth_logging
from companion.core.mavlink import mavlink2
from companion.core.signing import enable_signing, is_signature_reject
from simulator.px4.forward import Forwarder
from simulator.px4.input_rejects import RejectLog
from simulator.px4.mavlink_types import Outgoing, Source
from simulator.px4.params import ParamStore

log = logging.getLogger(__name__)

PEER_TIMEOUT_S = 10.0  # a udpin peer silent this long (wall time) stops getting telemetry
MAX_PEERS = 8
RCVBUF_BYTES = 1 << 20


@dataclass(frozen=True)
class LinkUrl:
    mode: str  # "out" sends to host:port; "in" binds host:port
    host: str
    port: int

    @classmethod
    def parse(cls, url: str, field: str = "mavlink") -> LinkUrl:
        scheme, _, rest = url.partition(":")
        address = host_port(rest) if scheme in ("udpout", "udpin", "udp") else None
        if address is None:
            raise ConfigError(f"{field}: expected udpout:HOST:PORT or udpin:HOST:PORT, got {url!r}")
        return cls("out" if scheme == "udpout" else "in", *address)


def new_parser() -> mavlink2.MAVLink:
    mav = mavlink2.MAVLink(None, srcSystem=1, srcComponent=1)
    mav.robust_parsing = True
    return mav


def parse_datagram(mav: mavlink2.MAVLink, data: bytes) -> tuple[list, list[tuple[str, str]]]:
    """Decode one datagram's MAVLink frames. Returns (messages, [(error kind, detail)]).

    The parser starts clean each time, so garbage or a cut-off frame cannot swallow
    the start of the next datagram.
    """
    mav.buf = bytearray()
    mav.buf_index = 0
    mav.expected_length = mavlink2.HEADER_LEN_V1 + 2
    mav.have_prefix_error = False
    msgs: list = []
    errors: list[tuple[str, str]] = []
    try:
        parsed = mav.parse_buffer(data) or []
    except Exception as exc:  # pymavlink can raise struct/index errors on hostile input
        return msgs, [("parse_exception", repr(exc))]
    for m in parsed:
        t = m.get_type()
        if t == "BAD_DATA":
            reason = str(getattr(m, "reason", ""))
            errors.append(("bad_signature" if is_signature_reject(reason) else "bad_data", reason))
        elif t == "UNKNOWN" or t.startswith("UNKNOWN_"):
            errors.append(("unknown_msgid", f"id {m.get_msgId()}"))
        else:
            msgs.append(m)
    if mav.buf_len() > 0:
        errors.append(("truncated", f"{mav.buf_len()} bytes left over"))
    return msgs, errors


class MavlinkEndpoint:
    """One link: a non-blocking UDP socket, its packer (own sequence numbers) and its peers."""

    def __init__(self, url: str, index: int, field: str = "mavlink") -> None:
        self.url = url
        self.index = index
        self.spec = LinkUrl.parse(url, field)
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.sock.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, RCVBUF_BYTES)
        try:
            if self.spec.mode == "in":
                self.sock.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
                self.sock.bind((self.spec.host, self.spec.port))
                self.dest: tuple[str, int] | None = None
            else:
                self.dest = (socket.gethostbyname(self.spec.host), self.spec.port)
                local = "127.0.0.1" if self.dest[0].startswith("127.") else "0.0.0.0"
                self.sock.bind((local, 0))
        except OSError as exc:
            self.sock.close()
            raise ConfigError(f"{field}: cannot open {url!r}: {exc}") from exc
        self.sock.setblocking(False)
        self.packer = mavlink2.MAVLink(None, srcSystem=1, srcComponent=1)
        self.parser = new_parser()
        self.peers: dict[tuple[str, int], float] = {}
        self.send_errors = 0

    def fileno(self) -> int:
        return self.sock.fileno()

    def targets(self, now_wall_s: float) -> list[tuple[str, int]]:
        if self.dest is not None:
            return [self.dest]
        return [a for a, t in self.peers.items() if now_wall_s - t < PEER_TIMEOUT_S]

    def note_peer(self, addr: tuple[str, int], now_wall_s: float) -> None:
        if addr in self.peers or len(self.peers) < MAX_PEERS:
            self.peers[addr] = now_wall_s
        else:  # replace the stalest peer
            oldest = min(self.peers, key=self.peers.__getitem__)
            del self.peers[oldest]
            self.peers[addr] = now_wall_s

    def pack(self, msg) -> bytes:
        buf = msg.pack(self.packer)
        self.packer.seq = (self.packer.seq + 1) % 256
        return buf

    def sendto(self, buf: bytes, addr: tuple[str, int]) -> None:
        try:
            self.sock.sendto(buf, addr)
        except OSError as exc:  # full buffer, unreachable peer: drop, count, go on
            self.send_errors += 1
            if worth_logging(self.send_errors, 10000):
                log.warning("event=send_failed link=%s addr=%s count=%d error=%s", self.url, addr,
                            self.send_errors, exc)

    def close(self) -> None:
        self.sock.close()


class MavlinkLinks:
    """All links of the autopilot; ``poll`` reads and decodes, ``send`` packs per link."""

    def __init__(self, urls: list[tuple[str, str]], rejects: RejectLog, clock,
                 signing_key: bytes | None = None, params: ParamStore | None = None) -> None:
        self.endpoints: list[MavlinkEndpoint] = []
        try:
            for field, url in urls:
                ep = MavlinkEndpoint(url, len(self.endpoints), field)
                self.endpoints.append(ep)
                if signing_key is not None:
                    enable_signing(ep.packer, signing_key, sign_outgoing=True, link_id=ep.index)
                    enable_signing(ep.parser, signing_key, sign_outgoing=False)
        except ConfigError:
            self.close()
            raise
        self.signing = signing_key is not None
        self.rejects = rejects
        self.clock = clock  # wall clock, for peer expiry
        self.datagrams = 0
        self.messages = 0
        self.forwarder = Forwarder(params, len(self.endpoints))

    def poll(self, timeout_s: float, max_datagrams: int) -> list[tuple[object, Source]]:
        """Wait up to ``timeout_s`` for input, then read at most ``max_datagrams`` datagrams."""
        try:
            ready, _, _ = select.select(self.endpoints, [], [], max(0.0, timeout_s))
        except (OSError, ValueError):
            return []
        out: list[tuple[object, Source]] = []
        budget = max_datagrams
        for ep in ready:
            while budget > 0:
                try:
                    data, addr = ep.sock.recvfrom(65535)
                except (BlockingIOError, InterruptedError):
                    break
                except OSError as exc:  # e.g. ICMP port unreachable reported on recv
                    self.rejects.note("recv_error", repr(exc))
                    break
                budget -= 1
                self.datagrams += 1
                msgs, errors = parse_datagram(ep.parser, data)
                for kind, detail in errors:
                    self.rejects.note(kind, detail)
                if msgs:
                    ep.note_peer(addr, self.clock())
                for m in msgs:
                    self.messages += 1
                    out.append((m, Source(ep.index, addr, m.get_srcSystem(), m.get_srcComponent())))
                    for i in self.forwarder.targets(m, ep.index):
                        self._pass_on(m, self.endpoints[i])
        return out

    def _pass_on(self, msg, ep: MavlinkEndpoint) -> None:
        frame = bytes(msg.get_msgbuf())
        for addr in ep.targets(self.clock()):
            ep.sendto(frame, addr)

    @property
    def forwarded(self) -> int:
        return self.forwarder.forwarded

    def send(self, item: Outgoing) -> None:
        if item.to is not None:
            ep = self.endpoints[item.to.link]
            ep.sendto(ep.pack(item.msg), item.to.address)
            return
        now = self.clock()
        for ep in self.endpoints:
            targets = ep.targets(now)
            if targets:
                buf = ep.pack(item.msg)
                for addr in targets:
                    ep.sendto(buf, addr)

    def close(self) -> None:
        for ep in self.endpoints:
            ep.close()
