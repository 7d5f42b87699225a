"""Incoming MAVLink: target filtering, commands with their COMMAND_ACK, the parameter
protocol, SET_MODE, offboard setpoints and TIMESYNC.

Socket-free: :meth:`MessageHandler.handle` takes a decoded pymavlink message and where it
came from, and returns the replies (each addressed to the sender, or to every link).
"""

from __future__ import annotations

import logging
import math
from collections.abc import Callable

from companion.mavlink import mavlink2
from simulator.autopilot import ACCEPTED, DENIED, FORCE_MAGIC, SEV_WARNING, UNSUPPORTED, Autopilot
from simulator.input_rejects import RejectLog
from simulator.mavlink_types import Outgoing, Source
from simulator.mission import MissionServer
from simulator.params import ParamStore, decode_value, encode_value
from simulator.px4_modes import AUTOPILOT_COMPID, AUTOPILOT_SYSID, mode_from_set_mode
from simulator.setpoints import Rejected, decode_setpoint
from simulator.telemetry import Telemetry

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
        self._handlers = {
            "COMMAND_LONG": self._command_long,
            "COMMAND_INT": self._command_int,
            "SET_MODE": self._set_mode_msg,
            "SET_POSITION_TARGET_LOCAL_NED": self._setpoint,
            "PARAM_REQUEST_LIST": self._param_list,
            "PARAM_REQUEST_READ": self._param_read,
            "PARAM_SET": self._param_set,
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
        out.append(self._ack(command, result, src))
        log.debug("event=command command=%d result=%d from=%d/%d", command, result, src.system, src.component)
        return out

    def _run_command(self, command: int, p: tuple, frame: int | None, src: Source, now_s: float,
                     out: list[Outgoing]) -> int:
        ap = self.ap
        if command == MSG.MAV_CMD_DO_SET_MISSION_CURRENT:
            seq = p[0]
            if not (isinstance(seq, int | float) and math.isfinite(seq)) or not 0 <= int(seq) < len(self.mission.items):
                return DENIED
            out.extend(self.mission.set_current(int(seq)))
            return ACCEPTED
        if command == MSG.MAV_CMD_COMPONENT_ARM_DISARM:
            force = p[1] == FORCE_MAGIC
            if p[0] == 1:
                return ap.arm(now_s, force=force)
            if p[0] == 0:
                return ap.disarm(now_s, force=force)
            return DENIED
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
            return DENIED if mode is None else ap.set_mode(now_s, mode)
        if command == MSG.MAV_CMD_SET_MESSAGE_INTERVAL:
            ok = _whole(p[0]) and self.telemetry.set_interval(int(p[0]), p[1], now_s)
            return ACCEPTED if ok else DENIED
        if command == MSG.MAV_CMD_GET_MESSAGE_INTERVAL:
            if not _whole(p[0]):
                return DENIED
            out.append(Outgoing(MSG.MAVLink_message_interval_message(
                int(p[0]), self.telemetry.interval_us(int(p[0]))), src))
            return ACCEPTED
        if command == MSG.MAV_CMD_REQUEST_MESSAGE:
            reply = self.telemetry.build(int(p[0]), now_s) if _whole(p[0]) else None
            if reply is None:
                return UNSUPPORTED
            out.append(Outgoing(reply, src))
            return ACCEPTED
        if command in (MSG.MAV_CMD_REQUEST_AUTOPILOT_CAPABILITIES, MSG.MAV_CMD_GET_HOME_POSITION):
            mid = (MSG.MAVLINK_MSG_ID_AUTOPILOT_VERSION if command == MSG.MAV_CMD_REQUEST_AUTOPILOT_CAPABILITIES
                   else MSG.MAVLINK_MSG_ID_HOME_POSITION)
            out.append(Outgoing(self.telemetry.build(mid, now_s), src))
            return ACCEPTED
        self.rejects.note("unsupported_command", f"command {command}")
        return UNSUPPORTED

    def _set_mode_msg(self, msg, src: Source, now_s: float) -> list[Outgoing]:
        cm = int(msg.custom_mode)
        mode = mode_from_set_mode(msg.base_mode, (cm >> 16) & 0xFF, (cm >> 24) & 0xFF)
        result = DENIED if mode is None else self.ap.set_mode(now_s, mode)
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

    # -- parameters -----------------------------------------------------------------------
    def _param_value(self, index: int):
        i, spec, value = self.params.items()[index]
        return MSG.MAVLink_param_value_message(spec.name.encode(), encode_value(value, spec.kind), spec.kind,
                                               len(self.params), i)

    def _param_list(self, msg, src: Source, now_s: float) -> list[Outgoing]:
        return [Outgoing(self._param_value(i), src) for i in range(len(self.params))]

    def _param_read(self, msg, src: Source, now_s: float) -> list[Outgoing]:
        index = int(msg.param_index)
        if index < 0:
            index = self.params.index(_param_name(msg.param_id))
        if index is None or not 0 <= index < len(self.params):
            self.rejects.note("param_unknown", f"PARAM_REQUEST_READ {_param_name(msg.param_id)!r}/{msg.param_index}")
            return []
        return [Outgoing(self._param_value(index), src)]

    def _param_set(self, msg, src: Source, now_s: float) -> list[Outgoing]:
        name = _param_name(msg.param_id)
        spec = self.params.spec(name)
        if spec is None:
            self.rejects.note("param_unknown", f"PARAM_SET {name!r}")
            return []
        value = decode_value(float(msg.param_value), spec.kind)
        error = self.params.set(name, value)
        index = self.params.index(name)
        if error:
            log.warning("event=param_set_refused name=%s value=%r error=%s", name, value, error)
            return [self._text(SEV_WARNING, f"{name}: {error}"), Outgoing(self._param_value(index), src)]
        log.info("event=param_set name=%s value=%g", name, value)
        return [Outgoing(self._param_value(index), None)]  # PX4 tells every link about a change

    def _timesync(self, msg, src: Source, now_s: float) -> list[Outgoing]:
        if msg.tc1 != 0:
            return []
        return [Outgoing(MSG.MAVLink_timesync_message(int(now_s * 1e9), msg.ts1), src)]


def _whole(value) -> bool:
    return isinstance(value, int | float) and math.isfinite(value) and value == int(value) and value >= 0


def _param_name(raw) -> str:
    if isinstance(raw, bytes | bytearray):
        raw = raw.decode("ascii", errors="replace")
    return str(raw).rstrip("\x00")
