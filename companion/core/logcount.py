"""When a repeated event gets a log line, so a flood of bad input is visible in the log
without flooding it: by count (its 1st, 10th and 100th occurrence, then every ``every``-th;
:func:`worth_logging`) or by time (at most one line per ``interval_s`` per kind of event;
:class:`LogThrottle`). Every rate-limited log line of the project goes through one of them."""

from __future__ import annotations

import time
from collections.abc import Callable


def worth_logging(count: int, every: int = 1000) -> bool:
    """True for the ``count``-th occurrence (1-based) that should be logged."""
    return count in (1, 10, 100) or count % every == 0


class LogThrottle:
    """``ready(kind)`` is True for the first event of a kind and then at most once per
    ``interval_s`` of ``clock``."""

    def __init__(self, interval_s: float, clock: Callable[[], float] = time.monotonic) -> None:
        self.interval_s = float(interval_s)
        self._clock = clock
        self._last: dict[str, float] = {}

    def ready(self, kind: str = "") -> bool:
        now = self._clock()
        last = self._last.get(kind)
        if last is not None and now - last < self.interval_s:
            return False
        self._last[kind] = now
        return True
