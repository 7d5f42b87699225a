"""uav-eval's process pool stops its workers when the caller stops early, even a worker whose
chunk turned the SIGTERM unwinding into an ordinary error (as numba's array boxing once did,
which left ``uav-eval`` waiting on Ctrl-C for a worker that had gone back for its next chunk)."""

from __future__ import annotations

import multiprocessing
import threading
import time

from policies.evaluation.runs import TERM_GRACE_S, pool_map


def _quick() -> list[str]:
    return ["quick"]


def _sleeps() -> list[str]:
    time.sleep(60)  # SIGTERM arrives here and unwinds it
    return ["slept"]


def _swallows_sigterm() -> list[str]:
    try:
        time.sleep(60)
    except SystemExit as exc:  # what a C extension's callback did with it: an ordinary error
        raise RuntimeError("a SIGTERM became an error") from exc
    return ["slept"]


def _close_in(gen, timeout_s: float) -> float | None:
    """``gen.close()`` on a thread: its seconds, or None if it had not returned in ``timeout_s``."""
    spent: list[float] = []

    def close() -> None:
        t0 = time.monotonic()
        gen.close()
        spent.append(time.monotonic() - t0)

    t = threading.Thread(target=close, daemon=True)  # a hung close must not hang the test run
    t.start()
    t.join(timeout_s)
    return spent[0] if spent else None


def _stopped_early(calls: list[tuple], timeout_s: float) -> float | None:
    gen = pool_map(calls, 2)
    assert next(gen) == ["quick"]  # the pool runs; the other worker is in a long chunk
    time.sleep(0.5)  # and the first has taken the next one
    return _close_in(gen, timeout_s)


def test_stopping_early_ends_the_running_chunks_at_once() -> None:
    spent = _stopped_early([(_quick,), (_sleeps,), (_sleeps,)], timeout_s=20)
    assert spent is not None and spent < 3.0, spent
    assert not multiprocessing.active_children()


def test_a_worker_that_turns_sigterm_into_an_error_is_still_ended() -> None:
    spent = _stopped_early([(_quick,), (_swallows_sigterm,), (_swallows_sigterm,)], timeout_s=TERM_GRACE_S + 15)
    assert spent is not None, "the pool waited for a worker that never exits"
    assert TERM_GRACE_S - 1 <= spent < TERM_GRACE_S + 5, spent  # ended by the grace period's alarm
    assert not multiprocessing.active_children()


def test_a_worker_keeps_its_own_swallowed_unwinding_quiet_and_reports_any_other() -> None:
    """A C callback that swallows the SIGTERM unwinding (llvmlite's, while numba compiles) makes
    Python print it as an ignored exception; in a worker that one is expected and stays quiet."""
    import subprocess
    import sys

    code = """
import signal
from policies.evaluation.runs import _worker_signals
_worker_signals()
class Unwinds:
    def __del__(self):
        raise SystemExit(128 + signal.SIGTERM)
class Breaks:
    def __del__(self):
        raise ValueError("a real problem")
Unwinds(); Breaks()
"""
    err = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=60).stderr
    assert "SystemExit" not in err and "a real problem" in err and "Exception ignored" in err, err
