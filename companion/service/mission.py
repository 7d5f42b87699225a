"""``--goal mission``: the autopilot's mission, kept current in a background thread, and how it is flown.

:class:`MissionClient` downloads the mission (MISSION_REQUEST_LIST → MISSION_COUNT →
MISSION_REQUEST_INT per item → MISSION_ITEM_INT, then MISSION_ACK), converts it to local
NED waypoints with the home position (:mod:`companion.core.mission`), and downloads it again
whenever MISSION_CURRENT's item count changes and every ``refresh_s`` (an upload of the same
length is caught by the periodic check), so a mission uploaded in flight moves the goal.
The first download is made when the client starts, before the control loop runs; after that
the control loop reads :meth:`snapshot` and never waits on the link.

A mission with an item that is not finite or lies outside the geofence
(:func:`companion.core.mission.refusal`) is refused whole: its snapshot has no waypoints and
says why in ``refused``, so none of its items becomes a goal; the control loop then stops
(before arming: exit 2; in flight: Hold, then exit 2).
"""

from __future__ import annotations

import logging
import queue
import threading
import time
from dataclasses import dataclass, field

import numpy as np

from companion.core.leg_goal import LEG_GOAL, NAV_ACC_RAD_M, LegGoal, LegGoalParams, item_reached, yaw_toward
from companion.core.mission import (
    Geofence,
    Home,
    MissionItem,
    Waypoint,
    index_for_current,
    refusal,
    waypoints,
)
from companion.service.link import MavlinkLink

log = logging.getLogger(__name__)
MISSION = 0


class MissionDownloadError(Exception):
    pass


@dataclass(frozen=True)
class MissionSnapshot:
    version: int = 0  # bumped whenever the waypoints change
    waypoints: tuple[Waypoint, ...] = ()
    notes: tuple[str, ...] = field(default_factory=tuple)
    error: str | None = None
    #: why the autopilot's mission is not flown (an item not finite or outside the geofence)
    refused: str | None = None
    #: a download has completed or failed at least once: the mission (or its absence) is known
    checked: bool = False


class MissionClient:
    def __init__(self, link: MavlinkLink, refresh_s: float = 2.0, timeout_s: float = 0.5, retries: int = 4,
                 fence: Geofence | None = None) -> None:
        self.link = link
        self.fence = fence
        self.refresh_s = refresh_s
        self.timeout_s = timeout_s
        self.retries = retries
        self._lock = threading.Lock()
        self._snap = MissionSnapshot()
        self._items: list[MissionItem] | None = None
        self._home_used: tuple | None = None
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None
        self._last_total: int | None = None  # MISSION_CURRENT's item count at the last download
        self._next_refresh = 0.0
        self.downloads = 0

    def start(self) -> None:
        """The first download now, before the control loop answers a frame (so its first frame
        already knows the mission, whenever the download took), then the thread keeps it current."""
        self._refresh()
        self._thread = threading.Thread(target=self._run, name="mission", daemon=True)
        self._thread.start()

    def close(self) -> None:
        self._stop.set()
        if self._thread is not None:
            self._thread.join(timeout=2.0)

    def snapshot(self) -> MissionSnapshot:
        with self._lock:
            return self._snap

    def set_current(self, seq: int) -> None:
        """Tell the autopilot (and so the ground station) which item we fly now."""
        self.link.send_mission("mission_set_current", int(seq))

    def item_reached(self, seq: int) -> None:
        """Report item ``seq`` reached (MISSION_ITEM_REACHED), as PX4 does in AUTO.MISSION."""
        self.link.send_item_reached(int(seq))

    # -- the thread -----------------------------------------------------------------
    def _run(self) -> None:
        while not self._stop.is_set():
            self._refresh()
            self._stop.wait(0.1)

    def _refresh(self) -> None:
        """Download the mission when due: every ``refresh_s``, on a new item count, on a new home."""
        st = self.link.snapshot()
        total = st.mission_current[1] if st.mission_current else None
        now = time.monotonic()
        due = now >= self._next_refresh or (total is not None and total != self._last_total) or (
            st.home is not None and st.home != self._home_used and self._items is not None)
        if not (st.sysid and due):
            return
        self._last_total = total
        self._next_refresh = now + self.refresh_s
        try:
            items = self.download()
            self.publish(items, st.home)
        except MissionDownloadError as exc:
            log.warning("event=mission_download_failed error=%s", exc)
            with self._lock:
                s = self._snap
                self._snap = MissionSnapshot(s.version, s.waypoints, s.notes, str(exc), s.refused, True)

    def publish(self, items: list[MissionItem], home_raw: tuple | None) -> None:
        """Make a downloaded mission (``items``, with HOME_POSITION's fields ``home_raw``) the
        snapshot: its waypoints, or none and the refusal's reason when an item is not finite or
        outside the geofence. The version moves only when the waypoints or the refusal change."""
        home = None if home_raw is None else Home(home_raw[0], home_raw[1], home_raw[2], tuple(home_raw[3]))
        if items == self._items and home_raw == self._home_used:
            return
        wps, notes = waypoints(items, home)
        self._items, self._home_used = items, home_raw
        refused = None if self.fence is None else refusal(items, wps, home, self.fence)
        if refused is not None:
            log.error("event=mission_refused reason=%r items=%d", refused, len(items))
            wps = []
        with self._lock:
            changed = tuple(wps) != self._snap.waypoints or refused != self._snap.refused
            version = self._snap.version + int(changed)
            self._snap = MissionSnapshot(version, tuple(wps), tuple(notes), None, refused, True)
        if changed and refused is None:
            log.info("event=mission_loaded version=%d waypoints=%d items=%d notes=%s", version, len(wps),
                     len(items), list(notes))

    def _expect(self, types: tuple[str, ...], cond=lambda m: True):
        deadline = time.monotonic() + self.timeout_s
        while (left := deadline - time.monotonic()) > 0:
            try:
                m = self.link.mission_inbox.get(timeout=left)
            except queue.Empty:
                return None
            if m.get_type() in types and cond(m):
                return m
        return None

    def download(self) -> list[MissionItem]:
        """One complete download (raises :class:`MissionDownloadError`)."""
        inbox = self.link.mission_inbox
        while not inbox.empty():
            try:
                inbox.get_nowait()
            except queue.Empty:
                break
        for _ in range(self.retries):
            self.link.send_mission("mission_request_list", MISSION)
            cnt = self._expect(("MISSION_COUNT",), lambda m: getattr(m, "mission_type", 0) == MISSION)
            if cnt is not None:
                break
        else:
            raise MissionDownloadError("no MISSION_COUNT answer to MISSION_REQUEST_LIST")
        items: list[MissionItem] = []
        for seq in range(int(cnt.count)):
            for _ in range(self.retries):
                self.link.send_mission("mission_request_int", seq, MISSION)
                m = self._expect(("MISSION_ITEM_INT", "MISSION_ACK"), lambda m, s=seq: m.get_type() == "MISSION_ACK"
                                 or m.seq == s)
                if m is not None and m.get_type() == "MISSION_ACK":
                    raise MissionDownloadError(f"autopilot ended the download at item {seq} (MISSION_ACK {m.type})")
                if m is not None:
                    items.append(MissionItem(int(m.seq), int(m.frame), int(m.command), float(m.param1),
                                             float(m.param2), float(m.param3), float(m.param4), int(m.x),
                                             int(m.y), float(m.z)))
                    break
            else:
                raise MissionDownloadError(f"no MISSION_ITEM_INT {seq} after {self.retries} requests")
        self.link.send_mission("mission_ack", 0, MISSION)  # MAV_MISSION_ACCEPTED
        self.downloads += 1
        return items


@dataclass(frozen=True)
class LegStep:
    """What :meth:`MissionLegs.step` decided for one decision."""

    goal_ned_m: np.ndarray  # the goal handed to the policy (the leg goal; the item once final)
    yaw_ned_rad: float  # the yaw to command: facing that goal (PX4's MIS_YAWMODE 0)
    index: int  # the waypoint being flown
    reached: bool  # the item ``index`` was reached at this decision (the caller advances)


class MissionLegs:
    """The mission step of ``--goal mission``, as the env's missions fly it (MissionEnv): the policy
    is given :class:`companion.core.leg_goal.LegGoal`'s goal along the leg into the current waypoint,
    the vehicle faces it, and the waypoint counts as reached at its acceptance radius (its own, or
    NAV_ACC_RAD, :func:`companion.core.leg_goal.item_reached`). A leg runs from the previous
    waypoint, or, for the first one flown (and after the mission or its current item changed),
    from where the vehicle was when it began. Pure: NED metres, times in seconds of one clock."""

    def __init__(self, params: LegGoalParams = LEG_GOAL, acceptance_m: float = NAV_ACC_RAD_M) -> None:
        self.params = params
        self.acceptance_m = acceptance_m
        self._key: tuple | None = None
        self._leg: LegGoal | None = None

    def step(self, wps: tuple[Waypoint, ...] | list[Waypoint], index: int, version: int,
             position_ned_m: np.ndarray, t_s: float, yaw_ned_rad: float) -> LegStep:
        pos = np.asarray(position_ned_m, dtype=np.float64)
        wp = wps[index]
        key = (version, index, wp.ned_m)
        if key != self._key:
            follows = self._key is not None and self._key[0] == version and self._key[1] == index - 1
            start = np.asarray(wps[index - 1].ned_m, float) if follows else pos
            self._leg, self._key = LegGoal(start, wp.ned_m, self.params), key
        item = np.asarray(wp.ned_m, dtype=np.float64)
        reached = item_reached(pos, item, wp.acceptance_m or self.acceptance_m)
        goal = self._leg.update(pos, t_s)
        # NED yaw is atan2(east, north): the frame's own y over x, as yaw_toward computes it
        return LegStep(goal, yaw_toward(pos, goal, yaw_ned_rad), index, reached)


class MissionFollower:
    """Which waypoint ``--goal mission`` flies, and the goal and yaw of each decision.

    The waypoint: the autopilot's current item when a mission (or a new version of it) arrives,
    and again whenever someone else (a ground station) changes the current item; the companion's
    own MISSION_SET_CURRENT is not mistaken for such a change for a second. Each decision runs
    :class:`MissionLegs` (the leg goal, the yaw facing it, acceptance at the item's radius). An
    item reached is reported as PX4's navigator reports one in AUTO.MISSION (PX4-Autopilot
    src/modules/mavlink/mavlink_mission.cpp, ``MavlinkMissionManager::send``; the navigator moves
    on after it, src/modules/navigator/mission_base.cpp, ``advance_mission``): MISSION_ITEM_REACHED
    (seq) first, then the next item made current (MISSION_SET_CURRENT, which the autopilot answers
    with MISSION_CURRENT), and the next leg flown from that item at the same decision."""

    def __init__(self, client: MissionClient, acceptance_m: float = NAV_ACC_RAD_M,
                 params: LegGoalParams = LEG_GOAL) -> None:
        self.client = client
        self.legs = MissionLegs(params, acceptance_m)
        self.index = 0
        self.version = -1
        self._ap_seq: int | None = None
        self._set_seq_t = -float("inf")
        self._wps: tuple[Waypoint, ...] = ()
        self._reported: tuple[int, int] | None = None  # (version, seq) of the last item reported reached

    def _reached(self, seq: int) -> None:
        self._reported = (self.version, seq)
        self.client.item_reached(seq)

    def report_last(self) -> None:
        """The autopilot says the mission is done (uav-sim's "Episode goal", scored on the true
        position a sample before ours): report the item being flown reached, unless it was."""
        if self._wps and self._reported != (self.version, self._wps[self.index].seq):
            self._reached(self._wps[self.index].seq)

    def select(self, wps: tuple[Waypoint, ...], version: int, ap_seq: int | None, now: float) -> None:
        """Pick the waypoint to fly: a new mission, or a current item set by someone else, moves it."""
        self._wps = wps
        if version != self.version:
            first = self.version < 0
            self.version = version
            self.index = index_for_current(list(wps), ap_seq or 0)
            log.info("event=mission_goal reason=%s index=%d seq=%d goal_ned=%s", "start" if first else
                     "mission_changed", self.index, wps[self.index].seq, list(wps[self.index].ned_m))
        elif ap_seq is not None and ap_seq != self._ap_seq and now - self._set_seq_t > 1.0 \
                and ap_seq != wps[self.index].seq:
            self.index = index_for_current(list(wps), ap_seq)
            log.info("event=mission_goal reason=current_changed index=%d seq=%d goal_ned=%s", self.index,
                     wps[self.index].seq, list(wps[self.index].ned_m))
        if ap_seq is not None and now - self._set_seq_t > 1.0:
            self._ap_seq = ap_seq

    def decide(self, wps: tuple[Waypoint, ...], position_ned_m: np.ndarray, t_s: float, yaw_ned_rad: float,
               now: float) -> LegStep | None:
        """This decision's goal and yaw; None once the last waypoint is reached (reported)."""
        while True:
            step = self.legs.step(wps, self.index, self.version, position_ned_m, t_s, yaw_ned_rad)
            if not step.reached:
                return step
            wp = wps[self.index]
            self._reached(wp.seq)
            if self.index + 1 >= len(wps):
                log.info("event=waypoint_reached seq=%d next_seq=none", wp.seq)
                return None
            self.index += 1
            nxt = wps[self.index]
            self.client.set_current(nxt.seq)
            self._set_seq_t, self._ap_seq = now, nxt.seq
            log.info("event=waypoint_reached seq=%d next_seq=%d goal_ned=%s", wp.seq, nxt.seq, list(nxt.ned_m))
