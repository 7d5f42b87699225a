"""Shared test configuration."""

from __future__ import annotations

import os

# One thread per test process: the tests time nothing, and CI has two cores.
os.environ.setdefault("OMP_NUM_THREADS", "1")
os.environ.setdefault("MAVLINK20", "1")
