"""The MAVLink parameter protocol, autopilot side, as PX4 answers it.

Imitates PX4-Autopilot ``src/modules/mavlink/mavlink_parameters.cpp``
(``MavlinkParametersManager::handle_message`` / ``send_one`` / ``send_param`` / ``send_error``):

* requests count only when addressed to system 1 and component 1 or 0 (broadcast system 0
  is not answered);
* PARAM_REQUEST_LIST: first a ``_HASH_CHECK`` PARAM_VALUE (index -1, i.e. 65535 on the wire,
  type UINT32, the hash in the value's bytes), then every parameter;
* PARAM_REQUEST_READ by name or index; ``_HASH_CHECK`` by name returns the hash; an unknown
  name or index is answered with PARAM_ERROR MAV_PARAM_ERROR_DOES_NOT_EXIST (to the sender,
  naming the parameter or its index);
* PARAM_SET: unknown name → PARAM_ERROR DOES_NOT_EXIST; a type that is not the parameter's →
  no answer; otherwise the value is stored (PX4 checks no bounds) and PARAM_VALUE goes to
  every link. Integers travel byte-wise.

uav-sim refuses values PX4 would store: non-finite floats, writes to the read-only identity
and calibration parameters it cannot honour (MAV_SYS_ID, MAV_COMP_ID, MAV_TYPE, CAL_*_ID,
SYS_HITL), and values of a parameter it models only in part (RTL_TYPE other than 0); it
answers with the unchanged value and a STATUSTEXT.
"""

from __future__ import annotations

import logging
import struct

from companion.core.mavlink import mavlink2
from simulator.px4.mavlink_types import Outgoing, Source
from simulator.px4.modes import AUTOPILOT_COMPID, AUTOPILOT_SYSID
from simulator.px4.params import ParamStore, decode_value, encode_value

log = logging.getLogger(__name__)
MSG = mavlink2
HASH_PARAM = "_HASH_CHECK"
SEV_WARNING = 4


def param_name(raw) -> str:
    if isinstance(raw, bytes | bytearray):
        raw = raw.decode("ascii", errors="replace")
    return str(raw).rstrip("\x00")[:16]


class ParamProtocol:
    """PARAM_REQUEST_LIST / PARAM_REQUEST_READ / PARAM_SET → replies (see module doc)."""

    HANDLED = ("PARAM_REQUEST_LIST", "PARAM_REQUEST_READ", "PARAM_SET")

    def __init__(self, params: ParamStore, statustext) -> None:
        self.params = params
        self.statustext = statustext  # (severity, text) -> STATUSTEXT message
        self.unknown = 0

    @staticmethod
    def for_us(msg) -> bool:
        return int(msg.target_system) == AUTOPILOT_SYSID and int(msg.target_component) in (0, AUTOPILOT_COMPID)

    def handle(self, msg, src: Source) -> list[Outgoing]:
        if not self.for_us(msg):
            return []
        t = msg.get_type()
        if t == "PARAM_REQUEST_LIST":
            return [Outgoing(self._hash_value(), src)] + [Outgoing(self.value(i), src) for i in range(len(self.params))]
        if t == "PARAM_REQUEST_READ":
            return self._read(msg, src)
        return self._set(msg, src)

    # -- messages -------------------------------------------------------------------
    def value(self, index: int):
        i, spec, value = self.params.items()[index]
        return MSG.MAVLink_param_value_message(spec.name.encode(), encode_value(value, spec.kind), spec.kind,
                                               len(self.params), i)

    def _hash_value(self):
        wire = struct.unpack("<f", struct.pack("<I", self.params.hash()))[0]
        return MSG.MAVLink_param_value_message(HASH_PARAM.encode(), wire, MSG.MAV_PARAM_TYPE_UINT32,
                                               len(self.params), 0xFFFF)

    def _error(self, src: Source, name: str, index: int) -> Outgoing:
        self.unknown += 1
        log.info("event=param_unknown name=%r index=%d from=%d/%d", name, index, src.system, src.component)
        return Outgoing(MSG.MAVLink_param_error_message(src.system, src.component, name.encode() if index < 0 else b"",
                                                        index, MSG.MAV_PARAM_ERROR_DOES_NOT_EXIST), src)

    # -- requests -------------------------------------------------------------------
    def _read(self, msg, src: Source) -> list[Outgoing]:
        index = int(msg.param_index)
        if index < 0:
            name = param_name(msg.param_id)
            if name == HASH_PARAM:
                return [Outgoing(self._hash_value(), src)]
            found = self.params.index(name)
            return [self._error(src, name, -1) if found is None else Outgoing(self.value(found), src)]
        if index >= len(self.params):
            return [self._error(src, "", index)]
        return [Outgoing(self.value(index), src)]

    def _set(self, msg, src: Source) -> list[Outgoing]:
        name = param_name(msg.param_id)
        if name == HASH_PARAM:
            return []  # a ground station's "stop sending": nothing to stop here
        spec = self.params.spec(name)
        if spec is None:
            return [self._error(src, name, -1)]
        if int(msg.param_type) != spec.kind:
            log.warning("event=param_type_mismatch name=%s type=%d expected=%d", name, msg.param_type, spec.kind)
            return []  # PX4: logged, no answer
        value = decode_value(float(msg.param_value), spec.kind)
        error = self.params.set(name, value, bounds=False)
        index = self.params.index(name)
        if error:
            log.warning("event=param_set_refused name=%s value=%r error=%s", name, value, error)
            return [Outgoing(self.statustext(SEV_WARNING, f"{name}: {error}"), None),
                    Outgoing(self.value(index), src)]
        log.info("event=param_set name=%s value=%g", name, value)
        return [Outgoing(self.value(index), None)]
