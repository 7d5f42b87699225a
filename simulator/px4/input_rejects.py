"""Counting and rate-limited logging of refused input (bad bytes, bad setpoints, wrong ids).

A hostile or broken peer can send thousands of bad messages a second; each kind is
logged the first time and then at most once per ``interval_s`` with its running count,
so the log stays readable and the loop stays fast.
"""

from __future__ import annotations

import logging
import time
from collections import Counter

from companion.core.logcount import LogThrottle

log = logging.getLogger(__name__)


class RejectLog:
    """``note(kind, detail)`` counts and, rate-limited per kind, logs one WARNING line."""

    def __init__(self, interval_s: float = 5.0, clock=time.monotonic) -> None:
        self.counts: Counter[str] = Counter()
        self._throttle = LogThrottle(interval_s, clock)
        self._logged_count: dict[str, int] = {}

    def note(self, kind: str, detail: str = "") -> None:
        self.counts[kind] += 1
        if not self._throttle.ready(kind):
            return
        since = self.counts[kind] - self._logged_count.get(kind, 0)
        self._logged_count[kind] = self.counts[kind]
        log.warning("event=input_rejected kind=%s count=%d new_since_last_log=%d detail=%r",
                    kind, self.counts[kind], since, detail[:200])

    def total(self) -> int:
        return sum(self.counts.values())
