"""Incoming MAVLink: target filtering, commands with their COMMAND_ACK, SET_MODE, offboard
setpoints and TIMESYNC; the parameter protocol is :mod:`simulator.px4.mavlink_params`.

Socket-free: :meth:`MessageHandler.handle` takes a decoded pymavlink message and where it
came from, and returns the replies (each addressed to the sender, or to every link).

COMMAND_LONG / COMMAND_INT are answered as PX4 answers them:

* PX4-Autopilot ``src/modules/mavlink/mavlink_receiver.cpp`` (``evaluate_target_ok``,
  ``handle_message_command_both``, ``handle_request_message_command``, ``set_message_interval``):
  a command for another system or component (system 0 included; only
  REQUEST_AUTOPILOT_CAPABILITIES takes system 0) gets MAV_RESULT_FAILED; SET_MESSAGE_INTERVAL
  FAILED for HEARTBEAT (a constant-rate stream) and for a message with no stream;
  REQUEST_MESSAGE (and the legacy REQUEST_AUTOPILOT_CAPABILITIES, GET_HOME_POSITION) ACCEPTED
  when the message went out, DENIED otherwise; GET_MESSAGE_INTERVAL ACCEPTED;
* ``src/modules/commander/Commander.cpp`` (``handle_command``): ARM_DISARM refused →
  TEMPORARILY_REJECTED, a param1 other than 0/1 gets no ACK at all (a STATUSTEXT says why), a
  MAVLink arm runs the pre-arm checks even with the force code; NAV_TAKEOFF, NAV_LAND,
  NAV_RETURN_TO_LAUNCH and DO_SET_MODE whose mode change is refused → TEMPORARILY_REJECTED
  (DO_SET_MODE without the custom-mode flag and without AUTO / MANUAL base flags requests
  nothing and is ACCEPTED; AUTO with sub mode 0 is AUTO.MISSION); MISSION_START DENIED without
  a mission, TEMPORARILY_REJECTED when mission mode or arming is refused; anything else
  UNSUPPORTED;
* ``src/modules/navigator/navigator_main.cpp``: DO_CHANGE_SPEED ACCEPTED (param2 > 0 sets the
  cruise speed of the auto modes, otherwise the default comes back); DO_SET_MISSION_CURRENT
  ACCEPTED or FAILED (index out of range); DO_LAND_START ACCEPTED, starting the mission at its
  DO_LAND_START item when it has one.

PX4's commander answers none of these IN_PROGRESS, so uav-sim never does.
"""

from __future__ import annotations

import logging
import math
from collections.abc import Callable

from companion.core.mavlink import mavlink2
from simulator.px4.autopilot import (
    ACCEPTED,
    DENIED,
    FAILED,
    FORCE_MAGIC,
    SEV_CRITICAL,
    TEMPORARILY_REJECTED,
    UNSUPPORTED,
    Autopilot,
)
from simulator.px4.input_rejects import RejectLog
from simulator.px4.mavlink_params import ParamProtocol
from simulator.px4.mavlink_types import Outgoing, Source
from simulator.px4.mission import MissionServer
from simulator.px4.modes import (
    AUTO_MISSION,
    AUTOPILOT_COMPID,
    AUTOPILOT_SYSID,
    NO_MODE_REQUESTED,
    mode_from_set_mode,
)
from simulator.px4.params import ParamStore
from simulator.px4.setpoints import Rejected, decode_setpoint
from simulator.px4.telemetry import Telemetry

log = logging.getLogger(__name__)
MSG = mavlink2

# COMMAND_INT frames whose z is above home rather than above mean sea level
_RELATIVE_FRAMES = {MSG.MAV_FRAME_GLOBAL_RELATIVE_ALT, MSG.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT}


class MessageHandler:
    """Dispatches one message at a time to the autopilot, the parameters and telemetry."""

    def __init__(self, autopilot: Autopilot, params: ParamStore, telemetry: Telemetry, rejects: RejectLog,
                 origin_alt_amsl_m: float, on_setpoint: Callable[[int], None] | None = None,
                 mission: MissionServer | None = None) -> None:
        self.ap = autopilot
        self.params = params
        self.telemetry = telemetry
        self.rejects = rejects
        self.origin_alt_amsl_m = origin_alt_amsl_m
        self.on_setpoint = on_setpoint  # lockstep: called with time_boot_ms of each addressed setpoint
        self.mission = mission if mission is not None else MissionServer()
        self.setpoints_accepted = 0
        self.param_protocol = ParamProtocol(params, telemetry.statustext)
        self._handlers = {
            "COMMAND_LONG": self._command_long,
            "COMMAND_INT": self._command_int,
            "SET_MODE": self._set_mode_msg,
            "SET_POSITION_TARGET_LOCAL_NED": self._setpoint,
            **{t: self._param for t in ParamProtocol.HANDLED},
            "TIMESYNC": self._timesync,
            **{t: self._mission for t in MissionServer.HANDLED},
        }

    # -- entry --------------------------------------------------------------------------
    def handle(self, msg, src: Source, now_s: float) -> list[Outgoing]:
        if (src.system, src.component) == (AUTOPILOT_SYSID, AUTOPILOT_COMPID):
            self.rejects.note("own_ids", f"a peer uses our ids 1/1 ({msg.get_type()})")
            return []
        fn = self._handlers.get(msg.get_type())
        if fn is None:
            return []  # heartbeats and telemetry of other systems: nothing to do
        if msg.get_type() in ("COMMAND_LONG", "COMMAND_INT") and not self._command_for_us(msg):
            self.rejects.note("other_target", f"{msg.get_type()} {msg.command} for {msg.target_system}/"
                                              f"{msg.target_component}")
            return [self._ack(int(msg.command), FAILED, src)]  # mavlink_receiver.cpp: evaluate_target_ok
        if not self._for_us(msg):
            self.rejects.note("other_target", f"{msg.get_type()} for {getattr(msg, 'target_system', '?')}/"
                                              f"{getattr(msg, 'target_component', '?')}")
            return []
        return fn(msg, src, now_s)

    @staticmethod
    def _for_us(msg) -> bool:
        sysid = getattr(msg, "target_system", 0)
        compid = getattr(msg, "target_component", 0)
        return sysid in (0, AUTOPILOT_SYSID) and compid in (0, AUTOPILOT_COMPID)

    @staticmethod
    def _command_for_us(msg) -> bool:
        """PX4's evaluate_target_ok: system 1 exactly (0 too for REQUEST_AUTOPILOT_CAPABILITIES
        and REQUEST_PROTOCOL_VERSION, which ignore the component), component 1 or 0."""
        sysid, compid = int(msg.target_system), int(msg.target_component)
        if int(msg.command) in (MSG.MAV_CMD_REQUEST_AUTOPILOT_CAPABILITIES, MSG.MAV_CMD_REQUEST_PROTOCOL_VERSION):
            return sysid in (0, AUTOPILOT_SYSID)
        return sysid == AUTOPILOT_SYSID and compid in (0, AUTOPILOT_COMPID)

    def _param(self, msg, src: Source, now_s: float) -> list[Outgoing]:
        return self.param_protocol.handle(msg, src)

    def _mission(self, msg, src: Source, now_s: float) -> list[Outgoing]:
        return self.mission.handle(msg, src, now_s)

    def _ack(self, command: int, result: int, src: Source) -> Outgoing:
        return Outgoing(MSG.MAVLink_command_ack_message(command, result, 0, 0, src.system, src.component), src)

    def _text(self, severity: int, text: str) -> Outgoing:
        return Outgoing(self.telemetry.statustext(severity, text), None)

    # -- commands -----------------------------------------------------------------------
    def _command_long(self, msg, src: Source, now_s: float) -> list[Outgoing]:
        p = (msg.param1, msg.param2, msg.param3, msg.param4, msg.param5, msg.param6, msg.param7)
        return self._command(int(msg.command), p, None, src, now_s)

    def _command_int(self, msg, src: Source, now_s: float) -> list[Outgoing]:
        p = (msg.param1, msg.param2, msg.param3, msg.param4, msg.x * 1e-7, msg.y * 1e-7, msg.z)
        return self._command(int(msg.command), p, int(msg.frame), src, now_s)

    def _command(self, command: int, p: tuple, frame: int | None, src: Source, now_s: float) -> list[Outgoing]:
        out: list[Outgoing] = []
        result = self._run_command(command, p, frame, src, now_s, out)
        if result is not None:
            out.append(self._ack(command, result, src))
        log.debug("event=command command=%d result=%s from=%d/%d", command, result, src.system, src.component)
        return out

    def _run_command(self, command: int, p: tuple, frame: int | None, src: Source, now_s: float,
                     out: list[Outgoing]) -> int | None:
        """The MAV_RESULT for ``command`` (None: PX4 sends no ACK); replies go into ``out``."""
        ap = self.ap
        if command == MSG.MAV_CMD_DO_SET_MISSION_CURRENT:
            seq = p[0]
            if not (isinstance(seq, int | float) and math.isfinite(seq)) or not 0 <= int(seq) < len(self.mission.items):
                return FAILED
            out.extend(self.mission.set_current(int(seq)))
            return ACCEPTED
        if command == MSG.MAV_CMD_COMPONENT_ARM_DISARM:
            action = round(p[0]) if isinstance(p[0], int | float) and math.isfinite(p[0]) else None
            if action not in (0, 1):
                out.append(self._text(SEV_CRITICAL, f"Unsupported ARM_DISARM param: {p[0]:.3f}"))
                return None
            force = isinstance(p[1], int | float) and math.isfinite(p[1]) and round(p[1]) == FORCE_MAGIC
            return ap.arm(now_s) if action == 1 else ap.disarm(now_s, force=force)
        if command == MSG.MAV_CMD_NAV_TAKEOFF:
            z = p[6]
            if not isinstance(z, int | float) or not math.isfinite(z):
                return ap.takeoff(now_s, None)
            up = z if frame in _RELATIVE_FRAMES else z - self.origin_alt_amsl_m  # PX4: param7 is AMSL
            return ap.takeoff(now_s, up)
        if command == MSG.MAV_CMD_NAV_LAND:
            return ap.land(now_s)
        if command == MSG.MAV_CMD_NAV_RETURN_TO_LAUNCH:
            return ap.return_to_launch(now_s)
        if command == MSG.MAV_CMD_DO_SET_MODE:
            mode = mode_from_set_mode(p[0], p[1], p[2])
            if mode is None:
                return TEMPORARILY_REJECTED
            return ACCEPTED if mode == NO_MODE_REQUESTED else ap.set_mode(now_s, mode)
        if command == MSG.MAV_CMD_MISSION_START:
            return self._mission_start(p[0], now_s)
        if command == MSG.MAV_CMD_DO_LAND_START:
            start = self.mission.land_start_index()
            if start is None:
                log.warning("event=land_start_unavailable")
            else:
                self.mission.set_current(start)
                ap.set_mode(now_s, AUTO_MISSION)
            return ACCEPTED
        if command == MSG.MAV_CMD_DO_CHANGE_SPEED:
            ap.change_speed(p[1])
            return ACCEPTED
        if command == MSG.MAV_CMD_SET_MESSAGE_INTERVAL:
            ok = (_whole(p[0]) and int(p[0]) != MSG.MAVLINK_MSG_ID_HEARTBEAT
                  and self.telemetry.set_interval(int(p[0]), p[1], now_s))
            return ACCEPTED if ok else FAILED
        if command == MSG.MAV_CMD_GET_MESSAGE_INTERVAL:
            mid = int(p[0]) if _whole(p[0]) else 0
            out.append(Outgoing(MSG.MAVLink_message_interval_message(mid, self.telemetry.interval_us(mid)), src))
            return ACCEPTED
        if command in (MSG.MAV_CMD_REQUEST_MESSAGE, MSG.MAV_CMD_REQUEST_AUTOPILOT_CAPABILITIES,
                       MSG.MAV_CMD_GET_HOME_POSITION):
            mid = {MSG.MAV_CMD_REQUEST_AUTOPILOT_CAPABILITIES: MSG.MAVLINK_MSG_ID_AUTOPILOT_VERSION,
                   MSG.MAV_CMD_GET_HOME_POSITION: MSG.MAVLINK_MSG_ID_HOME_POSITION}.get(command)
            if mid is None:
                mid = round(p[0]) if isinstance(p[0], int | float) and math.isfinite(p[0]) else -1
            reply = self.telemetry.build(mid, now_s)
            if reply is None:
                return DENIED
            out.append(Outgoing(reply, src))
            return ACCEPTED
        self.rejects.note("unsupported_command", f"command {command}")
        return UNSUPPORTED

    def _mission_start(self, first, now_s: float) -> int:
        """MAV_CMD_MISSION_START as Commander.cpp: DENIED without a mission or with a bad first
        item; mission mode and arming, or TEMPORARILY_REJECTED when either is refused."""
        n = len(self.mission.items)
        if n == 0:
            self.ap.say(SEV_CRITICAL, "Mission start denied! No valid mission")
            return DENIED
        if not (isinstance(first, int | float) and math.isfinite(first) and -1 <= first < n):
            return DENIED
        if first >= 0:
            self.mission.set_current(int(first))
        if self.ap.set_mode(now_s, AUTO_MISSION) != ACCEPTED:
            return TEMPORARILY_REJECTED
        return ACCEPTED if self.ap.arm(now_s, reason="mission start") == ACCEPTED else TEMPORARILY_REJECTED

    def _set_mode_msg(self, msg, src: Source, now_s: float) -> list[Outgoing]:
        cm = int(msg.custom_mode)
        mode = mode_from_set_mode(msg.base_mode, (cm >> 16) & 0xFF, (cm >> 24) & 0xFF)
        if mode is None:
            result = TEMPORARILY_REJECTED
        else:
            result = ACCEPTED if mode == NO_MODE_REQUESTED else self.ap.set_mode(now_s, mode)
        return [self._ack(MSG.MAV_CMD_DO_SET_MODE, result, src)]

    # -- offboard -------------------------------------------------------------------------
    def _setpoint(self, msg, src: Source, now_s: float) -> list[Outgoing]:
        sp = decode_setpoint(msg, self.ap.sample.yaw_ned_rad, now_s)
        if isinstance(sp, Rejected):
            self.rejects.note(f"setpoint_{sp.kind}", sp.detail)
        else:
            self.setpoints_accepted += 1
            self.ap.offer_setpoint(sp)
        if self.on_setpoint is not None:
            self.on_setpoint(int(msg.time_boot_ms))
        return []

    def _timesync(self, msg, src: Source, now_s: float) -> list[Outgoing]:
        if msg.tc1 != 0:
            return []
        return [Outgoing(MSG.MAVLink_timesync_message(int(now_s * 1e9), msg.ts1), src)]


def _whole(value) -> bool:
    return isinstance(value, int | float) and math.isfinite(value) and value == int(value) and value >= 0
