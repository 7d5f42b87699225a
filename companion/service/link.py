"""The MAVLink link to the autopilot: heartbeat out, vehicle state in, commands with acks.

A receive thread keeps :class:`AutopilotState` current; a heartbeat thread announces us
as an onboard computer (compid 191, type ONBOARD_CONTROLLER, autopilot INVALID) at 1 Hz.
Sends from either thread go through one lock, because pymavlink's sequence counter is
not thread-safe. Everything received and sent is copied to the tlog when one is open.
"""

from __future__ import annotations

import logging
import math
import queue
import threading
import time
from collections import deque
from dataclasses import dataclass, field

import numpy as np

from companion.core import px4
from companion.core.errors import LinkError
from companion.core.logcount import worth_logging
from companion.core.mavlink import mavlink2, mavutil
from companion.core.obstacle_distance import ObstacleDistance
from companion.core.setpoint_wire import SetpointPacker
from companion.core.signing import enable_signing, is_signature_reject
from companion.service.params import decode_param_value
from companion.service.tlog import TlogWriter
from companion.service.udp_peer import UdpPeer

log = logging.getLogger(__name__)

_ACK_NAMES = {
    0: "ACCEPTED", 1: "TEMPORARILY_REJECTED", 2: "DENIED", 3: "UNSUPPORTED", 4: "FAILED",
    5: "IN_PROGRESS", 6: "CANCELLED",
}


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

    @property
    def mode(self) -> str:
        return px4.mode_name(self.custom_mode)


class CommandRejectedError(LinkError):
    """The autopilot answered a command with something other than ACCEPTED."""


class MavlinkLink:
    """pymavlink connection + threads. ``url`` is any pymavlink connection string."""

    def __init__(self, url: str, source_system: int = 1, source_component: int = px4.ONBOARD_COMPID,
                 tlog: TlogWriter | None = None, signing_key: bytes | None = None) -> None:
        try:
            self.conn = mavutil.mavlink_connection(url, source_system=source_system,
                                                   source_component=source_component,
                                                   dialect="common", autoreconnect=True)
        except Exception as exc:  # pymavlink raises bare OSError/SerialException/ValueError
            raise LinkError(f"--connect {url!r}: {exc}") from exc
        self.url = url
        self.tlog = tlog
        self.state = AutopilotState()
        self._lock = threading.Lock()
        self._state_lock = threading.Lock()
        self._acks: dict[int, tuple[int, float]] = {}
        #: PARAM_VALUEs received: name -> (value decoded by its type, received)
        self.params: dict[str, tuple[float | int, float]] = {}
        self._ack_cv = threading.Condition()
        self._stop = threading.Event()
        self._threads: list[threading.Thread] = []
        self.rx_errors = 0
        #: mission-protocol replies for :class:`companion.service.mission.MissionClient` (bounded)
        self.mission_inbox: queue.Queue = queue.Queue(maxsize=1000)
        self.signature_rejects = 0
        #: with signing on: autopilot-looking heartbeats that came unsigned (anyone can send one)
        self.unsigned_heartbeats = 0
        self.signing = signing_key is not None
        #: on a listening UDP link: answer the autopilot's address only (companion/service/udp_peer.py)
        self.udp_peer = UdpPeer.install_if_listening(self.conn)
        if signing_key is not None:
            enable_signing(self.conn.mav, signing_key, sign_outgoing=True)
        if tlog is not None:
            self.conn.mav.set_send_callback(self._on_send)
        self._setpoints = SetpointPacker(self.conn)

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
        try:
            self.conn.close()
        except Exception:  # closing a dead serial port can raise anything
            log.debug("close failed", exc_info=True)

    def _on_send(self, msg, *_args) -> None:
        if self.tlog is not None:
            self.tlog.write(msg.get_msgbuf())

    def _send(self, fn, *args) -> None:
        with self._lock:
            fn(*args)

    # -- threads --------------------------------------------------------------------
    def _heartbeat_loop(self) -> None:
        while not self._stop.is_set():
            try:
                self._send(self.conn.mav.heartbeat_send, mavlink2.MAV_TYPE_ONBOARD_CONTROLLER,
                           mavlink2.MAV_AUTOPILOT_INVALID, 0, 0, mavlink2.MAV_STATE_ACTIVE)
            except OSError as exc:
                log.warning("event=heartbeat_send_failed error=%s", exc)
            self._stop.wait(1.0)

    def _rx_loop(self) -> None:
        while not self._stop.is_set():
            try:
                msg = self.conn.recv_match(blocking=True, timeout=0.05)
            except Exception as exc:  # malformed input must never kill the link
                self.rx_errors += 1
                if self.rx_errors < 5 or self.rx_errors % 1000 == 0:
                    log.warning("event=rx_error count=%d error=%r", self.rx_errors, exc)
                continue
            if msg is None:
                continue
            if self.tlog is not None and msg.get_type() != "BAD_DATA":
                self.tlog.write(msg.get_msgbuf())
            try:
                self._handle(msg)
            except Exception:  # a handler bug must not stop the receive thread
                log.exception("event=rx_handler_failed type=%s", msg.get_type())

    def _handle(self, msg) -> None:
        t = msg.get_type()
        now = time.monotonic()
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
            with self._state_lock:
                if st.sysid == 0:
                    st.sysid, st.compid = src_sys, src_comp
                    log.info("event=autopilot_found sysid=%d compid=%d autopilot=%d", src_sys, src_comp,
                             msg.autopilot)
                if (src_sys, src_comp) != (st.sysid, st.compid):
                    return
                if self.udp_peer is not None:
                    self.udp_peer.pin()
                st.autopilot = msg.autopilot
                st.heartbeat_time = now
                st.last_rx_time = now
                st.custom_mode = int(msg.custom_mode)
                st.base_mode = int(msg.base_mode)
                st.armed = bool(msg.base_mode & mavlink2.MAV_MODE_FLAG_SAFETY_ARMED)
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
            if getattr(msg, "target_system", 0) in (0, self.conn.mav.srcSystem) and \
                    getattr(msg, "target_component", 0) in (0, self.conn.mav.srcComponent):
                self._to_mission(msg)
        elif t == "COMMAND_ACK":
            # PX4 addresses an ack to the command's sender; another component's ack is not ours
            if getattr(msg, "target_system", 0) not in (0, self.conn.mav.srcSystem) or \
                    getattr(msg, "target_component", 0) not in (0, self.conn.mav.srcComponent):
                return
            with self._ack_cv:
                self._acks[int(msg.command)] = (int(msg.result), now)
                self._ack_cv.notify_all()
        elif t == "STATUSTEXT":
            text = msg.text if isinstance(msg.text, str) else bytes(msg.text).decode(errors="replace")
            st.statustext.append((now, int(msg.severity), text.rstrip("\x00")))
            st.statustext_count += 1
            log.info("event=statustext severity=%d text=%r", msg.severity, text)

    def _to_mission(self, msg) -> None:
        try:
            self.mission_inbox.put_nowait(msg)
        except queue.Full:  # nobody is reading (no --goal mission) or a flood: drop the oldest
            try:
                self.mission_inbox.get_nowait()
                self.mission_inbox.put_nowait(msg)
            except (queue.Empty, queue.Full):
                pass

    # -- queries --------------------------------------------------------------------
    def snapshot(self) -> AutopilotState:
        with self._state_lock:
            st = self.state
            return AutopilotState(st.sysid, st.compid, st.autopilot, st.heartbeat_time, st.custom_mode,
                                  st.base_mode, st.armed, st.yaw_ned_rad, st.attitude_time,
                                  st.position_ned_m.copy(), st.velocity_ned_m_s.copy(), st.position_time,
                                  st.landed_state, deque(st.statustext, maxlen=64), st.home,
                                  st.mission_current, st.statustext_count, st.landed_state_time,
                                  st.last_rx_time)

    def acks(self) -> dict[int, tuple[int, float]]:
        """The latest COMMAND_ACK per command: (MAV_RESULT, received)."""
        with self._ack_cv:
            return dict(self._acks)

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

    # -- commands -------------------------------------------------------------------
    def send_command(self, command: int, params: tuple[float, ...], confirmation: int = 0) -> None:
        """One COMMAND_LONG to the autopilot, not waited on (the caller paces its tries)."""
        st = self.snapshot()
        p = (list(params) + [0.0] * 7)[:7]
        self._send(self.conn.mav.command_long_send, st.sysid or 1, st.compid or 1, command, confirmation, *p)

    def request_param(self, name: str) -> None:
        """PARAM_REQUEST_READ by name; the answer lands in :attr:`params`."""
        st = self.state
        self._send(self.conn.mav.param_request_read_send, st.sysid or 1, st.compid or 1, name.encode(), -1)

    def command(self, command: int, params: tuple[float, ...] = (), timeout_s: float = 1.0,
                retries: int = 3) -> int:
        """COMMAND_LONG with retries; returns the MAV_RESULT; raises LinkError on no answer."""
        p = (list(params) + [0.0] * 7)[:7]
        st = self.snapshot()
        for attempt in range(retries):
            sent = time.monotonic()
            self._send(self.conn.mav.command_long_send, st.sysid or 1, st.compid or 1, command,
                       attempt, *p)
            deadline = sent + timeout_s
            with self._ack_cv:
                while time.monotonic() < deadline:
                    ack = self._acks.get(command)
                    if ack is not None and ack[1] >= sent:
                        if ack[0] == mavlink2.MAV_RESULT_IN_PROGRESS:
                            deadline = time.monotonic() + timeout_s
                        else:
                            return ack[0]
                    self._ack_cv.wait(timeout=max(0.0, deadline - time.monotonic()))
        raise LinkError(f"no COMMAND_ACK for command {command} after {retries} tries")

    def command_ok(self, command: int, params: tuple[float, ...] = (), what: str = "", **kw) -> None:
        result = self.command(command, params, **kw)
        if result != mavlink2.MAV_RESULT_ACCEPTED:
            raise CommandRejectedError(f"{what or command}: autopilot answered {_ACK_NAMES.get(result, result)}")

    def set_mode(self, mode: int, **kw) -> None:
        main, sub = px4.split_custom_mode(mode)
        self.command_ok(mavlink2.MAV_CMD_DO_SET_MODE,
                        (mavlink2.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, main, sub),
                        what=f"set mode {px4.mode_name(mode)}", **kw)

    def arm(self, **kw) -> None:
        self.command_ok(mavlink2.MAV_CMD_COMPONENT_ARM_DISARM, (1,), what="arm", **kw)

    def takeoff(self, altitude_m: float | None, **kw) -> None:
        alt = math.nan if altitude_m is None else altitude_m
        self.command_ok(mavlink2.MAV_CMD_NAV_TAKEOFF, (0, 0, 0, math.nan, math.nan, math.nan, alt),
                        what="takeoff", **kw)

    def land(self, **kw) -> None:
        self.command_ok(mavlink2.MAV_CMD_NAV_LAND, (0, 0, 0, math.nan, math.nan, math.nan, math.nan),
                        what="land", **kw)

    def send_velocity(self, velocity_ned_m_s: np.ndarray, yaw_ned_rad: float, time_boot_ms: int) -> None:
        """SET_POSITION_TARGET_LOCAL_NED, LOCAL_NED frame, velocity + yaw (type_mask 0x9C7):
        packed by :class:`SetpointPacker` (pymavlink's bytes, a fifth of its time), through
        pymavlink when signing."""
        st = self.state
        vn, ve, vd = (float(v) for v in velocity_ned_m_s)
        t_ms, target, comp = int(time_boot_ms) & 0xFFFFFFFF, st.sysid or 1, st.compid or 1
        with self._lock:
            frame = self._setpoints.pack(t_ms, target, comp, vn, ve, vd, float(yaw_ned_rad))
            if frame is None:
                self.conn.mav.set_position_target_local_ned_send(
                    t_ms, target, comp, mavlink2.MAV_FRAME_LOCAL_NED, px4.TYPE_MASK_VELOCITY_YAW,
                    0.0, 0.0, 0.0, vn, ve, vd, 0.0, 0.0, 0.0, float(yaw_ned_rad), 0.0)
                return
            self.conn.write(frame)
            self._setpoints.sent(frame)
            if self.tlog is not None:
                self.tlog.write(frame)

    def send_obstacle_distance(self, od: ObstacleDistance, time_usec: int) -> None:
        """OBSTACLE_DISTANCE (330) with the extension fields (increment_f, angle_offset, frame)."""
        self._send(self.conn.mav.obstacle_distance_send, int(time_usec), od.sensor_type,
                   [int(v) for v in od.distances_cm], od.increment_deg, od.min_distance_cm,
                   od.max_distance_cm, float(od.increment_f_deg), float(od.angle_offset_deg), od.frame)

    def send_mission(self, name: str, *fields) -> None:
        """A mission-protocol message to the autopilot: ``send_mission("mission_request_list", 0)``
        sends MISSION_REQUEST_LIST(target, mission_type 0)."""
        st = self.state
        self._send(getattr(self.conn.mav, f"{name}_send"), st.sysid or 1, st.compid or 1, *fields)

    def send_statustext(self, text: str, severity: int = mavlink2.MAV_SEVERITY_INFO) -> None:
        self._send(self.conn.mav.statustext_send, severity, text[:50].encode())
