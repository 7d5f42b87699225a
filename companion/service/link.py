"""The MAVLink link to the autopilot, one part per capability, behind one object.

* :class:`~companion.service.link_connection.LinkConnection`: the pymavlink connection, its
  send lock, the tlog, signing and the UDP peer pin (``connection``);
* :class:`~companion.service.link_telemetry.Telemetry`: messages in, the vehicle's
  :class:`AutopilotState`, acks and parameters out (``telemetry``);
* :class:`~companion.service.link_commands.AutopilotCommands`: COMMAND_LONG, parameter reads,
  the mission protocol, none of them waited on (``commands``);
* :class:`~companion.service.link_offboard.OffboardStream`: velocity setpoints and
  OBSTACLE_DISTANCE (``offboard``).

:class:`MavlinkLink` runs two threads over them: a receive thread that hands every message to
the telemetry (:meth:`MavlinkLink.catch_up` lets the control loop take what has arrived before it
decides), and a heartbeat thread that announces us as an onboard computer (compid 191, type
ONBOARD_CONTROLLER, autopilot INVALID) at 1 Hz.
"""

from __future__ import annotations

import logging
import threading
import time
from typing import Any

from companion.core import px4
from companion.core.errors import LinkError
from companion.service.link_commands import AutopilotCommands
from companion.service.link_connection import LinkConnection
from companion.service.link_offboard import OffboardStream
from companion.service.link_telemetry import AutopilotState, Telemetry
from companion.service.tlog import TlogWriter

__all__ = ["AutopilotState", "MavlinkLink"]

log = logging.getLogger(__name__)

#: messages :meth:`MavlinkLink.catch_up` handles at most per call (a flood is left to the thread)
CATCH_UP_LIMIT = 1000


class MavlinkLink:
    """The link to the autopilot at ``url`` (any pymavlink connection string); ``conn``: an
    already open pymavlink connection instead (see :class:`LinkConnection`)."""

    def __init__(self, url: str, source_system: int = 1, source_component: int = px4.ONBOARD_COMPID,
                 tlog: TlogWriter | None = None, signing_key: bytes | None = None, conn: Any = None) -> None:
        self.connection = LinkConnection(url, source_system, source_component, tlog, signing_key, conn)
        peer = self.connection.udp_peer
        self.telemetry = Telemetry(self.connection.own_ids, self.connection.signing,
                                   None if peer is None else peer.pin)
        self.commands = AutopilotCommands(self.connection, self.telemetry)
        self.offboard = OffboardStream(self.connection, self.telemetry)
        self.url, self.conn, self.tlog = url, self.connection.conn, tlog
        self.signing, self.udp_peer = self.connection.signing, peer
        # what the control loop and the mission client use, by their names
        self.state = self.telemetry.state
        self.params = self.telemetry.params
        self.mission_inbox = self.telemetry.mission_inbox
        self.snapshot = self.telemetry.snapshot
        self.acks = self.telemetry.acks
        self.send_command = self.commands.send_command
        self.request_param = self.commands.request_param
        self.send_mission = self.commands.send_mission
        self.send_item_reached = self.commands.send_item_reached
        self.send_velocity = self.offboard.send_velocity
        self.send_obstacle_distance = self.offboard.send_obstacle_distance
        self._stop = threading.Event()
        self._rx_lock = threading.Lock()
        self._threads: list[threading.Thread] = []

    @property
    def signature_rejects(self) -> int:
        return self.telemetry.signature_rejects

    @property
    def unsigned_heartbeats(self) -> int:
        return self.telemetry.unsigned_heartbeats

    @property
    def rx_errors(self) -> int:
        return self.connection.rx_errors

    # -- lifecycle ------------------------------------------------------------------
    def start(self) -> None:
        for target, name in ((self._rx_loop, "mavlink-rx"), (self._heartbeat_loop, "mavlink-hb")):
            t = threading.Thread(target=target, name=name, daemon=True)
            t.start()
            self._threads.append(t)

    def close(self) -> None:
        self._stop.set()
        for t in self._threads:
            t.join(timeout=2.0)
        self.connection.close()

    # -- threads --------------------------------------------------------------------
    def _heartbeat_loop(self) -> None:
        while not self._stop.is_set():
            try:
                self.connection.send_heartbeat()
            except OSError as exc:
                log.warning("event=heartbeat_send_failed error=%s", exc)
            self._stop.wait(1.0)

    def _rx_loop(self) -> None:
        while not self._stop.is_set():
            if not self._receive_one():
                self.connection.wait(0.05)

    def _receive_one(self) -> bool:
        """Read and handle one message already received (or count one unreadable); False if there
        is none. Reading and handling are one step under the receive lock, so :meth:`catch_up`
        never finds a message read but not yet in the state."""
        with self._rx_lock:
            errors = self.connection.rx_errors
            msg = self.connection.receive(0.0)
            if msg is None:
                return self.connection.rx_errors != errors  # an unreadable one: on to the next
            try:
                self.telemetry.handle(msg)
            except Exception:  # a handler bug must not stop the receive thread
                log.exception("event=rx_handler_failed type=%s", msg.get_type())
            return True

    def catch_up(self, limit: int = CATCH_UP_LIMIT) -> int:
        """Handle now every message that has already arrived (at most ``limit``), as the receive
        thread would a moment later; returns how many. The control loop calls it on each LiDAR
        frame, so the decision sees everything the autopilot sent before the frame arrived —
        its state of the frame's time when the two come from one simulator — not whatever the
        receive thread happened to have handled by then."""
        n = 0
        while n < limit and self._receive_one():
            n += 1
        return n

    # -- queries --------------------------------------------------------------------
    def wait_heartbeat(self, timeout_s: float) -> AutopilotState:
        deadline = time.monotonic() + timeout_s
        while time.monotonic() < deadline:
            st = self.snapshot()
            if st.sysid:
                return st
            time.sleep(0.02)
        why = ""
        if self.unsigned_heartbeats or self.signature_rejects:
            why = (f" ({self.unsigned_heartbeats} unsigned autopilot heartbeats ignored, {self.signature_rejects} "
                   "frames refused by the signature check: is the autopilot signing with this --signing-key?)")
        raise LinkError(f"no autopilot HEARTBEAT on {self.url} within {timeout_s:.1f} s{why}")
