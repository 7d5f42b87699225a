"""warm_up runs the decision path's kernels once, so a flight's first frame is not their first call."""

from __future__ import annotations

from companion.core import lidar, observation, pipeline, wire
from companion.core.warmup import warm_up


def test_warm_up_compiles_every_kernel_of_the_decision_path() -> None:
    assert warm_up() >= 0.0
    # (observation._build is the entry of the frame stack and the aux windows, pipeline._command
    # of the action mapping and the shield: each compiled into it)
    for kernel in (wire._codes_to_m, wire._inf_to, lidar._fill, lidar._pool, observation._build,
                   pipeline._command):
        assert kernel.signatures, f"{kernel.py_func.__name__} was not called"
