"""The link's telemetry: messages from the autopilot in, :class:`AutopilotState` out.

:meth:`Telemetry.handle` takes one parsed message (the link's receive thread calls it) and
keeps the vehicle's state, the latest COMMAND_ACK per command, the PARAM_VALUEs and the
mission-protocol inbox. The first autopilot HEARTBEAT fixes the autopilot's ids; nothing
from anyone else moves the state after that. With signing on, an unsigned heartbeat that
claims to be the autopilot is ignored (MAVLink lets heartbeats travel unsigned; an autopilot
that signs signs its own).
"""

from __future__ import annotations

import logging
import math
import queue
import threading
import time
from collections import deque
from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np

from companion.core import px4
from companion.core.logcount import worth_logging
from companion.core.mavlink import mavlink2
from companion.core.signing import is_signature_reject
from companion.service.params import decode_param_value

log = logging.getLogger(__name__)


@dataclass
class AutopilotState:
    """What the companion knows about the vehicle; times are ``time.monotonic()``."""

    sysid: int = 0
    compid: int = 0
    autopilot: int = 0
    heartbeat_time: float = -math.inf
    custom_mode: int = 0
    base_mode: int = 0
    armed: bool = False
    yaw_ned_rad: float = 0.0
    attitude_time: float = -math.inf
    position_ned_m: np.ndarray = field(default_factory=lambda: np.zeros(3))
    velocity_ned_m_s: np.ndarray = field(default_factory=lambda: np.zeros(3))
    position_time: float = -math.inf
    landed_state: int = 0
    statustext: deque = field(default_factory=lambda: deque(maxlen=64))
    #: HOME_POSITION as (lat deg, lon deg, alt m AMSL, (x, y, z) local NED), or None
    home: tuple | None = None
    #: MISSION_CURRENT (seq, total) and when it last changed
    mission_current: tuple[int, int] | None = None
    #: STATUSTEXTs received in all (the deque keeps the last 64): what is new since a count
    statustext_count: int = 0
    #: when EXTENDED_SYS_STATE (``landed_state``) last arrived
    landed_state_time: float = -math.inf
    #: when anything from the autopilot last arrived (HEARTBEAT or any other message)
    last_rx_time: float = -math.inf
    #: the autopilot's ``time_boot_ms`` of the LOCAL_POSITION_NED held (-1: none yet)
    position_boot_ms: int = -1

    @property
    def mode(self) -> str:
        return px4.mode_name(self.custom_mode)


class Telemetry:
    """The autopilot's side of the link as the companion knows it.

    ``own_ids``: our (system, component) ids (an ack or mission message addressed to another
    component is not ours). ``signing``: the link signs, so unsigned autopilot heartbeats are
    ignored. ``on_autopilot_heartbeat``: called for each accepted autopilot HEARTBEAT (the UDP
    peer pins the sender's address)."""

    def __init__(self, own_ids: tuple[int, int] = (1, px4.ONBOARD_COMPID), signing: bool = False,
                 on_autopilot_heartbeat: Callable[[], None] | None = None) -> None:
        self.own_ids = own_ids
        self.signing = signing
        self.on_autopilot_heartbeat = on_autopilot_heartbeat
        self.state = AutopilotState()
        #: PARAM_VALUEs received: name -> (value decoded by its type, received)
        self.params: dict[str, tuple[float | int, float]] = {}
        #: mission-protocol replies for :class:`companion.service.mission.MissionClient` (bounded)
        self.mission_inbox: queue.Queue = queue.Queue(maxsize=1000)
        self.signature_rejects = 0
        #: with signing on: autopilot-looking heartbeats that came unsigned (anyone can send one)
        self.unsigned_heartbeats = 0
        self._state_lock = threading.Lock()
        self._acks: dict[int, tuple[int, float]] = {}
        self._ack_lock = threading.Lock()

    # -- queries ----------------------------------------------------------------------
    def snapshot(self) -> AutopilotState:
        """A copy of the state, consistent within itself."""
        with self._state_lock:
            st = self.state
            return AutopilotState(st.sysid, st.compid, st.autopilot, st.heartbeat_time, st.custom_mode,
                                  st.base_mode, st.armed, st.yaw_ned_rad, st.attitude_time,
                                  st.position_ned_m.copy(), st.velocity_ned_m_s.copy(), st.position_time,
                                  st.landed_state, deque(st.statustext, maxlen=64), st.home,
                                  st.mission_current, st.statustext_count, st.landed_state_time,
                                  st.last_rx_time, st.position_boot_ms)

    def acks(self) -> dict[int, tuple[int, float]]:
        """The latest COMMAND_ACK per command: (MAV_RESULT, received)."""
        with self._ack_lock:
            return dict(self._acks)

    def target(self) -> tuple[int, int]:
        """Where commands and setpoints go: the autopilot's ids, (1, 1) until it is found."""
        st = self.state
        return st.sysid or 1, st.compid or 1

    # -- messages in ------------------------------------------------------------------
    def handle(self, msg, now: float | None = None) -> None:
        """Take one parsed message (received at ``now``, ``time.monotonic()`` by default)."""
        t = msg.get_type()
        now = time.monotonic() if now is None else now
        src_sys, src_comp = msg.get_srcSystem(), msg.get_srcComponent()
        st = self.state
        if t == "BAD_DATA":
            if is_signature_reject(str(getattr(msg, "reason", ""))):
                self.signature_rejects += 1
                if worth_logging(self.signature_rejects):
                    log.warning("event=signature_rejected count=%d (unsigned, forged or replayed frame)",
                                self.signature_rejects)
            return
        if t == "HEARTBEAT":
            self._heartbeat(msg, now, src_sys, src_comp)
            return
        if st.sysid and (src_sys, src_comp) != (st.sysid, st.compid):
            return
        if st.sysid:
            st.last_rx_time = now
        if t == "ATTITUDE":
            if math.isfinite(msg.yaw):
                with self._state_lock:
                    st.yaw_ned_rad = float(msg.yaw)
                    st.attitude_time = now
        elif t == "LOCAL_POSITION_NED":
            vals = (msg.x, msg.y, msg.z, msg.vx, msg.vy, msg.vz)
            if all(math.isfinite(v) for v in vals):
                with self._state_lock:
                    st.position_ned_m = np.array(vals[:3], dtype=np.float64)
                    st.velocity_ned_m_s = np.array(vals[3:], dtype=np.float64)
                    st.position_time = now
                    st.position_boot_ms = int(msg.time_boot_ms)
        elif t == "EXTENDED_SYS_STATE":
            with self._state_lock:
                st.landed_state = int(msg.landed_state)
                st.landed_state_time = now
        elif t == "PARAM_VALUE":
            name = msg.param_id if isinstance(msg.param_id, str) else bytes(msg.param_id).decode(errors="replace")
            self.params[name.rstrip("\x00")] = (decode_param_value(msg.param_value, msg.param_type), now)
        elif t == "HOME_POSITION":
            vals = (msg.latitude, msg.longitude, msg.altitude, msg.x, msg.y, msg.z)
            if all(math.isfinite(v) for v in vals):
                with self._state_lock:
                    st.home = (msg.latitude / 1e7, msg.longitude / 1e7, msg.altitude / 1e3,
                               (float(msg.x), float(msg.y), float(msg.z)))
        elif t == "MISSION_CURRENT":
            with self._state_lock:
                st.mission_current = (int(msg.seq), int(msg.total))
            self._to_mission(msg)
        elif t in ("MISSION_COUNT", "MISSION_ITEM_INT", "MISSION_ACK"):
            if self._addressed_to_us(msg):
                self._to_mission(msg)
        elif t == "COMMAND_ACK":
            # PX4 addresses an ack to the command's sender; another component's ack is not ours
            if not self._addressed_to_us(msg):
                return
            with self._ack_lock:
                self._acks[int(msg.command)] = (int(msg.result), now)
        elif t == "STATUSTEXT":
            text = msg.text if isinstance(msg.text, str) else bytes(msg.text).decode(errors="replace")
            st.statustext.append((now, int(msg.severity), text.rstrip("\x00")))
            st.statustext_count += 1
            log.info("event=statustext severity=%d text=%r", msg.severity, text)

    def _heartbeat(self, msg, now: float, src_sys: int, src_comp: int) -> None:
        if msg.type in (mavlink2.MAV_TYPE_GCS, mavlink2.MAV_TYPE_ONBOARD_CONTROLLER) or \
                msg.autopilot == mavlink2.MAV_AUTOPILOT_INVALID:
            return
        if self.signing and not msg.get_signed():
            # Unsigned heartbeats pass the signing check (radios and ground stations send
            # them, as PX4 allows), but an autopilot with signing on signs its own: an
            # unsigned one claiming to be the autopilot must neither be adopted as it nor
            # move its mode, armed state or liveness.
            self.unsigned_heartbeats += 1
            if worth_logging(self.unsigned_heartbeats):
                log.warning("event=unsigned_heartbeat_ignored count=%d sysid=%d compid=%d",
                            self.unsigned_heartbeats, src_sys, src_comp)
            return
        st = self.state
        with self._state_lock:
            if st.sysid == 0:
                st.sysid, st.compid = src_sys, src_comp
                log.info("event=autopilot_found sysid=%d compid=%d autopilot=%d", src_sys, src_comp,
                         msg.autopilot)
            if (src_sys, src_comp) != (st.sysid, st.compid):
                return
            if self.on_autopilot_heartbeat is not None:
                self.on_autopilot_heartbeat()
            st.autopilot = msg.autopilot
            st.heartbeat_time = now
            st.last_rx_time = now
            st.custom_mode = int(msg.custom_mode)
            st.base_mode = int(msg.base_mode)
            st.armed = bool(msg.base_mode & mavlink2.MAV_MODE_FLAG_SAFETY_ARMED)

    def _addressed_to_us(self, msg) -> bool:
        return getattr(msg, "target_system", 0) in (0, self.own_ids[0]) and \
            getattr(msg, "target_component", 0) in (0, self.own_ids[1])

    def _to_mission(self, msg) -> None:
        try:
            self.mission_inbox.put_nowait(msg)
        except queue.Full:  # nobody is reading (no --goal mission) or a flood: drop the oldest
            try:
                self.mission_inbox.get_nowait()
                self.mission_inbox.put_nowait(msg)
            except (queue.Empty, queue.Full):
                pass
