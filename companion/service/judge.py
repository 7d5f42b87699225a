"""Pure verdicts on the vehicle's state: the watchdogs and the takeover rule (no I/O, no clock).

A PX4 client sees the mode and armed state only in HEARTBEAT, a constant 1 Hz stream
(PX4-Autopilot ``src/modules/mavlink/streams/HEARTBEAT.hpp``: ``const_rate()``), so these
rules never act on a heartbeat that could predate the event they judge.
"""

from __future__ import annotations

from dataclasses import dataclass

from companion.core import px4
from companion.service.config import WatchdogConfig

#: a non-OFFBOARD heartbeat received this soon after the switch may have been sent before it
SWITCH_MARGIN_S = 0.25
#: "the link is lost" needs the autopilot silent this long as well (other messages than HEARTBEAT)
SILENCE_S = 1.0


def link_lost(now: float, heartbeat_time: float, last_rx_time: float, wd: WatchdogConfig) -> str | None:
    """Why the autopilot link counts as lost, or None.

    Lost when no HEARTBEAT came for ``heartbeat_lost_s`` and nothing else from the autopilot
    for :data:`SILENCE_S` (a dead link or autopilot), or when no HEARTBEAT came for twice
    ``heartbeat_lost_s`` whatever else arrives (the mode is too old to fly on). Two heartbeats
    lost in a row on a lossy radio (1 % of seconds at 10 % loss) are not a lost link while
    the 30-100 Hz state stream still arrives."""
    hb_age = now - heartbeat_time
    if hb_age <= wd.heartbeat_lost_s:
        return None
    silent = now - last_rx_time
    if silent > SILENCE_S:
        return f"autopilot heartbeat lost for {hb_age:.1f} s (silent for {silent:.1f} s)"
    if hb_age > 2 * wd.heartbeat_lost_s:
        return f"autopilot heartbeat lost for {hb_age:.1f} s (other messages still arrive)"
    return None


@dataclass(frozen=True)
class Staleness:
    """The offboard watchdogs' verdict: ``action`` is "ok", "zero" (send zero velocity) or
    "hold" (ask for Hold, stop commanding; ``outcome`` and ``reason`` say why)."""

    action: str
    outcome: str = ""
    reason: str = ""


def staleness(lidar_age: float, state_age: float, hb_age: float, wd: WatchdogConfig) -> Staleness:
    """Graded watchdogs: inputs older than the zero thresholds → zero velocity; older than
    the hold thresholds → Hold. LiDAR and heartbeat gone together is the link, not the sensor."""
    if lidar_age > wd.lidar_hold_s:
        if hb_age > wd.lidar_hold_s:
            return Staleness("hold", "link_lost", f"autopilot silent for {hb_age:.2f} s and no LiDAR for "
                                                  f"{lidar_age:.2f} s; asked for Hold")
        return Staleness("hold", "lidar_lost", f"no LiDAR frame for {lidar_age:.2f} s; asked for Hold")
    if state_age > wd.state_hold_s:
        return Staleness("hold", "state_lost", f"vehicle state {state_age:.2f} s old; asked for Hold")
    if lidar_age > wd.lidar_zero_s or state_age > wd.state_zero_s:
        return Staleness("zero")
    return Staleness("ok")


class TakeoverJudge:
    """Has someone else (RC, a ground station, a failsafe) taken the vehicle out of OFFBOARD?

    Judged on heartbeats only, and only on one that cannot predate the switch: received more
    than :data:`SWITCH_MARGIN_S` after the switch was accepted, or after a heartbeat that
    already showed OFFBOARD. The first such heartbeat showing another mode ends the
    companion's commanding on the tick it arrives, so the takeover is honoured within one
    heartbeat period (1 s on PX4) of the mode change, two if that heartbeat is lost."""

    def __init__(self, offboard_t: float) -> None:
        self.offboard_t = offboard_t
        self.offboard_seen_t: float | None = None

    def left_offboard(self, heartbeat_time: float, custom_mode: int) -> bool:
        if heartbeat_time <= self.offboard_t:
            return False
        if custom_mode == px4.OFFBOARD:
            if self.offboard_seen_t is None:
                self.offboard_seen_t = heartbeat_time
            return False
        after_seen = self.offboard_seen_t is not None and heartbeat_time > self.offboard_seen_t
        return after_seen or heartbeat_time - self.offboard_t > SWITCH_MARGIN_S
