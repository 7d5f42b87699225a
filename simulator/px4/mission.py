"""The MAVLink mission protocol, autopilot side (https://mavlink.io/en/services/mission.html).

Upload (MISSION_COUNT → MISSION_REQUEST_INT per item → MISSION_ITEM_INT → MISSION_ACK),
download (MISSION_REQUEST_LIST → MISSION_COUNT → MISSION_REQUEST_INT → MISSION_ITEM_INT →
the client's MISSION_ACK), MISSION_CLEAR_ALL, MISSION_SET_CURRENT (and
MAV_CMD_DO_SET_MISSION_CURRENT), and MISSION_CURRENT: streamed at 1 Hz and sent at once on
every change, so a companion sees an upload, a clear or a new current item within a
message. Items are stored as received (MISSION_ITEM_INT, or legacy MISSION_ITEM converted
to it); in AUTO.MISSION uav-sim flies them (:mod:`simulator.px4.mission_runner`), otherwise the
companion does (``--goal mission``).

One upload at a time: a MISSION_COUNT from someone else while an upload runs is refused
with MAV_MISSION_DENIED; an upload that stalls (no item for ``timeout_s`` after
``retries`` re-requests) is abandoned and the stored mission is unchanged. Geofence and
rally-point uploads of zero items are accepted (QGroundControl sends them with every plan);
others are refused with MAV_MISSION_UNSUPPORTED.
"""

from __future__ import annotations

import logging
import math
from dataclasses import dataclass, replace

from companion.core.mavlink import mavlink2
from companion.core.mission import MissionItem
from simulator.px4.mavlink_types import Outgoing, Source

log = logging.getLogger(__name__)
MSG = mavlink2
MISSION = MSG.MAV_MISSION_TYPE_MISSION
MAX_ITEMS = 500

#: Frames we store: global (AMSL or relative to home, float or int) and local NED.
FRAMES = {MSG.MAV_FRAME_GLOBAL, MSG.MAV_FRAME_GLOBAL_INT, MSG.MAV_FRAME_GLOBAL_RELATIVE_ALT,
          MSG.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT, MSG.MAV_FRAME_LOCAL_NED, MSG.MAV_FRAME_MISSION}


#: uav-sim stores the items as the companion's core reads them
Item = MissionItem


def item_message(item: Item, target: Source):
    """``item`` as MISSION_ITEM_INT addressed to ``target``."""
    return MSG.MAVLink_mission_item_int_message(
        target.system, target.component, item.seq, item.frame, item.command, item.current,
        item.autocontinue, item.param1, item.param2, item.param3, item.param4, item.x, item.y,
        item.z, MISSION)


def item_from_message(msg) -> Item | str:
    """An :class:`Item` from MISSION_ITEM_INT or MISSION_ITEM, or the reason it is refused."""
    t = msg.get_type()
    frame = int(msg.frame)
    if frame not in FRAMES:
        return f"frame {frame} unsupported"
    vals = (msg.param1, msg.param2, msg.param3, msg.param4, msg.x, msg.y, msg.z)
    if t == "MISSION_ITEM":  # float x/y: degrees or metres
        if not all(math.isfinite(v) for v in (msg.x, msg.y)):
            return "non-finite position"
        local = frame == MSG.MAV_FRAME_LOCAL_NED
        x, y = (round(msg.x * 1e4), round(msg.y * 1e4)) if local else (round(msg.x * 1e7), round(msg.y * 1e7))
    else:
        x, y = int(msg.x), int(msg.y)
    if not math.isfinite(msg.z) and msg.command in (MSG.MAV_CMD_NAV_WAYPOINT,):
        return "non-finite altitude"
    if any(isinstance(v, float) and math.isinf(v) for v in vals):
        return "infinite parameter"
    return Item(int(msg.seq), frame, int(msg.command), float(msg.param1), float(msg.param2), float(msg.param3),
                float(msg.param4), x, y, float(msg.z), current=int(msg.current), autocontinue=int(msg.autocontinue))


@dataclass
class _Upload:
    peer: Source
    count: int
    items: list[Item]
    last_s: float
    retries: int = 0


class MissionServer:
    """Mission storage and protocol state; ``handle`` and ``tick`` return the replies."""

    HANDLED = ("MISSION_COUNT", "MISSION_ITEM_INT", "MISSION_ITEM", "MISSION_REQUEST_LIST",
               "MISSION_REQUEST_INT", "MISSION_REQUEST", "MISSION_ACK", "MISSION_CLEAR_ALL",
               "MISSION_SET_CURRENT")

    def __init__(self, timeout_s: float = 0.5, retries: int = 5) -> None:
        self.items: list[Item] = []
        self.current = 0
        self.version = 0  # bumped on every accepted upload or clear
        self.state: int | None = None  # MISSION_STATE while flown (None: not started)
        self.timeout_s = timeout_s
        self.retries = retries
        self._upload: _Upload | None = None

    # -- helpers --------------------------------------------------------------------
    def _ack(self, to: Source, result: int, mission_type: int = MISSION) -> Outgoing:
        return Outgoing(MSG.MAVLink_mission_ack_message(to.system, to.component, result, mission_type), to)

    def _request(self, to: Source, seq: int) -> Outgoing:
        return Outgoing(MSG.MAVLink_mission_request_int_message(to.system, to.component, seq, MISSION), to)

    def mission_current(self):
        n = len(self.items)
        if n == 0:
            state = MSG.MISSION_STATE_NO_MISSION
        else:
            state = MSG.MISSION_STATE_NOT_STARTED if self.state is None else self.state
        return MSG.MAVLink_mission_current_message(min(self.current, max(n - 1, 0)), n, state, 0)

    def _changed(self) -> Outgoing:
        return Outgoing(self.mission_current(), None)

    # -- input ----------------------------------------------------------------------
    def handle(self, msg, src: Source, now_s: float) -> list[Outgoing]:
        t = msg.get_type()
        mission_type = int(getattr(msg, "mission_type", MISSION))
        if t == "MISSION_COUNT":
            return self._count(int(msg.count), mission_type, src, now_s)
        if t in ("MISSION_ITEM_INT", "MISSION_ITEM"):
            return self._item(msg, src, now_s)
        if t == "MISSION_REQUEST_LIST":
            if mission_type != MISSION:
                return [Outgoing(MSG.MAVLink_mission_count_message(src.system, src.component, 0, mission_type), src)]
            return [Outgoing(MSG.MAVLink_mission_count_message(src.system, src.component, len(self.items),
                                                               MISSION), src)]
        if t in ("MISSION_REQUEST_INT", "MISSION_REQUEST"):
            seq = int(msg.seq)
            if mission_type != MISSION or not 0 <= seq < len(self.items):
                return [self._ack(src, MSG.MAV_MISSION_INVALID_SEQUENCE, mission_type)]
            item = self.items[seq]
            if t == "MISSION_REQUEST_INT":
                return [Outgoing(item_message(item, src), src)]
            return [Outgoing(self._legacy(item, src), src)]
        if t == "MISSION_ACK":
            return []  # the end of a download; nothing to release
        if t == "MISSION_CLEAR_ALL":
            if mission_type != MISSION:
                return [self._ack(src, MSG.MAV_MISSION_ACCEPTED, mission_type)]
            self.items, self.current, self._upload = [], 0, None
            self.version += 1
            self.state = None
            log.info("event=mission_cleared")
            return [self._ack(src, MSG.MAV_MISSION_ACCEPTED), self._changed()]
        if t == "MISSION_SET_CURRENT":
            return self.set_current(int(msg.seq))
        return []

    def preload_local(self, points_ned_m: list[tuple[float, float, float]]) -> None:
        """Store NAV_WAYPOINTs at local NED points (the episode goal, ``--goal-mission``)."""
        self.items = [Item(i, MSG.MAV_FRAME_LOCAL_NED, MSG.MAV_CMD_NAV_WAYPOINT, 0.0, 0.0, 0.0, math.nan,
                           round(n * 1e4), round(e * 1e4), float(d), current=int(i == 0), autocontinue=1)
                      for i, (n, e, d) in enumerate(points_ned_m)]
        self.current = 0
        self.version += 1
        self.state = None

    def land_start_index(self) -> int | None:
        """The index of the mission's first DO_LAND_START item, or None."""
        return next((i for i, it in enumerate(self.items) if it.command == MSG.MAV_CMD_DO_LAND_START), None)

    def set_current(self, seq: int) -> list[Outgoing]:
        """MISSION_SET_CURRENT / DO_SET_MISSION_CURRENT; an invalid index changes nothing."""
        if not 0 <= seq < len(self.items):
            return [Outgoing(self.mission_current(), None)]
        self.current = seq
        log.info("event=mission_current seq=%d", seq)
        return [self._changed()]

    def _count(self, count: int, mission_type: int, src: Source, now_s: float) -> list[Outgoing]:
        if mission_type != MISSION:
            result = MSG.MAV_MISSION_ACCEPTED if count == 0 else MSG.MAV_MISSION_UNSUPPORTED
            return [self._ack(src, result, mission_type)]
        up = self._upload
        if up is not None and (up.peer.system, up.peer.component) != (src.system, src.component) \
                and now_s - up.last_s < self.timeout_s * (self.retries + 1):
            return [self._ack(src, MSG.MAV_MISSION_DENIED)]
        if count < 0 or count > MAX_ITEMS:
            return [self._ack(src, MSG.MAV_MISSION_NO_SPACE)]
        if count == 0:
            self.items, self.current, self._upload = [], 0, None
            self.version += 1
            self.state = None
            return [self._ack(src, MSG.MAV_MISSION_ACCEPTED), self._changed()]
        self._upload = _Upload(src, count, [], now_s)
        return [self._request(src, 0)]

    def _item(self, msg, src: Source, now_s: float) -> list[Outgoing]:
        up = self._upload
        if up is None or (up.peer.system, up.peer.component) != (src.system, src.component):
            return []  # not in an upload with this sender: a late duplicate, ignore
        if int(getattr(msg, "mission_type", MISSION)) != MISSION:
            return []
        expected = len(up.items)
        if int(msg.seq) != expected:
            return [self._request(src, expected)]  # duplicate or skipped: ask again for the one we need
        item = item_from_message(msg)
        if isinstance(item, str):
            self._upload = None
            log.warning("event=mission_item_refused seq=%d reason=%s", expected, item)
            return [self._ack(src, MSG.MAV_MISSION_UNSUPPORTED_FRAME if "frame" in item else MSG.MAV_MISSION_INVALID)]
        up.items.append(item)
        up.last_s, up.retries = now_s, 0
        if len(up.items) < up.count:
            return [self._request(src, len(up.items))]
        self.items = [replace(it, current=int(i == 0)) for i, it in enumerate(up.items)]
        self.current = 0
        self.version += 1
        self.state = None
        self._upload = None
        log.info("event=mission_uploaded items=%d version=%d", len(self.items), self.version)
        return [self._ack(src, MSG.MAV_MISSION_ACCEPTED), self._changed()]

    def tick(self, now_s: float) -> list[Outgoing]:
        """Re-request a stalled upload's next item; give up after ``retries``."""
        up = self._upload
        if up is None or now_s - up.last_s < self.timeout_s:
            return []
        if up.retries >= self.retries:
            self._upload = None
            log.warning("event=mission_upload_timeout received=%d of %d", len(up.items), up.count)
            return [self._ack(up.peer, MSG.MAV_MISSION_OPERATION_CANCELLED)]
        up.retries += 1
        up.last_s = now_s
        return [self._request(up.peer, len(up.items))]

    @staticmethod
    def _legacy(item: Item, to: Source):
        local = item.frame == MSG.MAV_FRAME_LOCAL_NED
        x, y = (item.x / 1e4, item.y / 1e4) if local else (item.x / 1e7, item.y / 1e7)
        return MSG.MAVLink_mission_item_message(to.system, to.component, item.seq, item.frame, item.command,
                                                item.current, item.autocontinue, item.param1, item.param2,
                                                item.param3, item.param4, x, y, item.z, MISSION)
