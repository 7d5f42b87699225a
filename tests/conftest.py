"""Shared test configuration."""

from __future__ import annotations

import os
import signal

# One thread per test process: the tests time nothing, and CI has two cores.
os.environ.setdefault("OMP_NUM_THREADS", "1")
os.environ.setdefault("MAVLINK20", "1")

# A pytest started in the background of a script (`pytest &`, nohup) has SIGINT ignored, and so
# would every command the tests start: the Ctrl-C tests (tests/integration/test_interrupt.py)
# would then fail. A Python handler, unlike SIG_IGN, is reset to the default in each child.
if signal.getsignal(signal.SIGINT) is signal.SIG_IGN:
    signal.signal(signal.SIGINT, signal.default_int_handler)
