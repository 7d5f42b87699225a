"""When a repeated event gets a log line: its 1st, 10th and 100th occurrence, then every
``every``-th, so a flood of bad input is visible in the log without flooding it."""

from __future__ import annotations


def worth_logging(count: int, every: int = 1000) -> bool:
    """True for the ``count``-th occurrence (1-based) that should be logged."""
    return count in (1, 10, 100) or count % every == 0
