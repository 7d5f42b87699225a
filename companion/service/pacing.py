"""Pacing without I/O: a fixed-rate schedule, and a MAVLink command's tries and verdicts.

Both take the time as an argument (``time.monotonic()`` in flight, any number in tests), so
the control loop's timing rules are unit-testable.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from enum import StrEnum

MAV_RESULT_ACCEPTED = 0
MAV_RESULT_IN_PROGRESS = 5


class RateSchedule:
    """Due every ``period_s`` on a fixed grid: the next time is the last *scheduled* one plus
    the period, not "now" plus the period, so events that can only happen on a frame (30 Hz)
    still average the requested rate. After a stall longer than a period the grid restarts
    at the stall's end (no burst to catch up)."""

    def __init__(self, period_s: float) -> None:
        if not period_s > 0:
            raise ValueError("period_s must be > 0")
        self.period_s = period_s
        self._next = -math.inf

    def due(self, now: float) -> bool:
        """True (and the schedule advanced) when an event is due at ``now``."""
        if now < self._next:
            return False
        nxt = self._next + self.period_s
        self._next = nxt if nxt > now else now + self.period_s
        return True


class Verdict(StrEnum):
    WAITING = "waiting"
    SEND = "send"          # send (the first time, or again: no answer within the pace)
    ACCEPTED = "accepted"  # an ACCEPTED ack, or the command's effect observed after it was sent
    REFUSED = "refused"    # the autopilot answered with something else, refusals exhausted
    NO_ANSWER = "no_answer"  # every try went unanswered


@dataclass
class CommandTries:
    """One command's tries: sent at most every ``pace_s``, ``max_tries`` times without an
    answer, ``max_refusals`` times after a refusal (pre-arm checks settling, a setpoint
    stream not yet seen), never more often.

    :meth:`step` is called every control tick with the latest COMMAND_ACK for this command
    (``(result, received_time)`` or None) and whether the command's effect has been observed
    in telemetry received after the first send (an armed bit, a new mode): either counts
    as acceptance, so a lost ack costs nothing but the next heartbeat.
    """

    what: str
    pace_s: float = 1.0
    max_tries: int = 3
    max_refusals: int = 0
    first_sent: float | None = None
    last_sent: float = -math.inf
    tries: int = 0
    refusals: int = 0
    last_result: int | None = None
    _answered_at: float = -math.inf

    def step(self, now: float, ack: tuple[int, float] | None, effect_seen: bool) -> Verdict:
        if self.first_sent is None:
            return self._send(now)
        if effect_seen:
            return Verdict.ACCEPTED
        if ack is not None and ack[1] >= self.first_sent and ack[1] > self._answered_at:
            result, t = ack
            if result == MAV_RESULT_ACCEPTED:
                return Verdict.ACCEPTED
            if result == MAV_RESULT_IN_PROGRESS:
                self.last_sent = max(self.last_sent, t)  # the autopilot is working on it: wait a pace more
            else:
                self._answered_at = t
                self.last_result = result
                self.refusals += 1
                self.tries = 0  # an answered try is not a lost one
                if self.refusals > self.max_refusals:
                    return Verdict.REFUSED
        if now - self.last_sent < self.pace_s:
            return Verdict.WAITING
        if self.tries >= self.max_tries:
            return Verdict.NO_ANSWER
        return self._send(now)

    def _send(self, now: float) -> Verdict:
        if self.first_sent is None:
            self.first_sent = now
        self.last_sent = now
        self.tries += 1
        return Verdict.SEND

    @property
    def confirmation(self) -> int:
        """The COMMAND_LONG confirmation field of the next send (0 first, then 1, 2, ...)."""
        return max(0, self.tries - 1)
