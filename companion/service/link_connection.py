"""The link's connection: one pymavlink connection that the link's parts share.

Every send goes through one lock, because pymavlink's sequence counter is not thread-safe
(the heartbeat thread and the control loop both send). Everything sent and received is
copied to the tlog when one is open. MAVLink 2 signing is switched on here, and on a
listening UDP link the autopilot's address is pinned (:mod:`companion.service.udp_peer`).
"""

from __future__ import annotations

import logging
import threading
import time
from collections.abc import Iterator
from contextlib import contextmanager
from typing import Any

from companion.core import px4
from companion.core.errors import LinkError
from companion.core.mavlink import mavlink2, mavutil
from companion.core.signing import enable_signing
from companion.service.tlog import TlogWriter
from companion.service.udp_peer import UdpPeer

log = logging.getLogger(__name__)


class LinkConnection:
    """A pymavlink connection to ``url`` (any pymavlink connection string), or ``conn``: an
    open one (anything with pymavlink's ``mav``, ``write``, ``recv_match`` and ``close``)."""

    def __init__(self, url: str, source_system: int = 1, source_component: int = px4.ONBOARD_COMPID,
                 tlog: TlogWriter | None = None, signing_key: bytes | None = None, conn: Any = None) -> None:
        if conn is None:
            try:
                conn = mavutil.mavlink_connection(url, source_system=source_system,
                                                  source_component=source_component,
                                                  dialect="common", autoreconnect=True)
            except Exception as exc:  # pymavlink raises bare OSError/SerialException/ValueError
                raise LinkError(f"--connect {url!r}: {exc}") from exc
        self.url = url
        self.conn = conn
        self.tlog = tlog
        self.signing = signing_key is not None
        #: messages that could not be parsed or read (malformed input never ends the link)
        self.rx_errors = 0
        self._lock = threading.Lock()
        #: on a listening UDP link: answer the autopilot's address only
        self.udp_peer = UdpPeer.install_if_listening(conn)
        if signing_key is not None:
            enable_signing(conn.mav, signing_key, sign_outgoing=True)
        if tlog is not None:
            conn.mav.set_send_callback(self._on_send)

    @property
    def own_ids(self) -> tuple[int, int]:
        """Our (system, component) ids: what the autopilot addresses its answers to."""
        return self.conn.mav.srcSystem, self.conn.mav.srcComponent

    # -- out --------------------------------------------------------------------------
    def send(self, name: str, *fields) -> None:
        """One message through pymavlink: ``send("heartbeat", ...)`` calls ``mav.heartbeat_send``."""
        with self._lock:
            getattr(self.conn.mav, f"{name}_send")(*fields)

    @contextmanager
    def sending(self) -> Iterator[Any]:
        """The send lock held, pymavlink's ``MAVLink`` object given: for a frame packed from its
        sequence number, which must go out (:meth:`write`) before anyone else sends."""
        with self._lock:
            yield self.conn.mav

    def write(self, frame: bytes) -> None:
        """A packed frame out as it is, copied to the tlog; call it inside :meth:`sending`."""
        self.conn.write(frame)
        if self.tlog is not None:
            self.tlog.write(frame)

    def send_heartbeat(self) -> None:
        """Our HEARTBEAT: an onboard computer (type ONBOARD_CONTROLLER, autopilot INVALID)."""
        self.send("heartbeat", mavlink2.MAV_TYPE_ONBOARD_CONTROLLER, mavlink2.MAV_AUTOPILOT_INVALID, 0, 0,
                  mavlink2.MAV_STATE_ACTIVE)

    def _on_send(self, msg, *_args) -> None:
        if self.tlog is not None:
            self.tlog.write(msg.get_msgbuf())

    # -- in ---------------------------------------------------------------------------
    def receive(self, timeout_s: float) -> Any:
        """The next message (copied to the tlog unless BAD_DATA), or None within ``timeout_s``
        (0: only one already received, never waiting); a read or parse error is counted and
        logged (rate-limited) and returns None."""
        try:
            msg = self.conn.recv_match(blocking=timeout_s > 0, timeout=timeout_s if timeout_s > 0 else None)
        except Exception as exc:  # malformed input must never kill the link
            self.rx_errors += 1
            if self.rx_errors < 5 or self.rx_errors % 1000 == 0:
                log.warning("event=rx_error count=%d error=%r", self.rx_errors, exc)
            return None
        if msg is not None and self.tlog is not None and msg.get_type() != "BAD_DATA":
            self.tlog.write(msg.get_msgbuf())
        return msg

    def wait(self, timeout_s: float) -> None:
        """Wait up to ``timeout_s`` for input to arrive (a connection without ``select``: sleep a
        little)."""
        select = getattr(self.conn, "select", None)
        if select is None:
            time.sleep(min(timeout_s, 0.01))
            return
        try:
            select(timeout_s)
        except Exception:  # a closed or broken connection: the next receive reports it
            time.sleep(min(timeout_s, 0.01))

    def close(self) -> None:
        try:
            self.conn.close()
        except Exception:  # closing a dead serial port can raise anything
            log.debug("close failed", exc_info=True)
