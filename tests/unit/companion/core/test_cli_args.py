"""The commands' shared command-line helpers (companion.core.cli_args) not covered by the
bad-input matrices in tests/unit/cli."""

from __future__ import annotations

import io

from companion.core.cli_args import ProgressLine


class _Clock:
    def __init__(self) -> None:
        self.t = 0.0

    def __call__(self) -> float:
        return self.t


def test_progress_line_says_what_how_far_and_how_long_at_most_once_per_interval() -> None:
    out, clock = io.StringIO(), _Clock()
    bar = ProgressLine("uav-soak", "flying", 1800, "s", interval_s=15.0, stream=out, clock=clock)
    clock.t = 0.006
    assert bar.update(0.004)  # the first line at once: the command is alive; no estimate from 4 ms
    clock.t = 5.0
    assert not bar.update(5)  # within the interval: quiet
    clock.t = 60.0
    assert bar.update(60, note="3 episodes")
    lines = out.getvalue().splitlines()
    assert lines == ["uav-soak: flying 0/1,800 s (0 %)", "uav-soak: flying 60/1,800 s (3 %, ~29 min left) 3 episodes"]
    clock.t = 61.0
    assert bar.update(1800, force=True)
    assert out.getvalue().splitlines()[-1] == "uav-soak: flying 1,800/1,800 s (100 %)"
