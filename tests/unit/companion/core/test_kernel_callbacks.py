"""No numba kernel on a decision path calls back into Python.

numba boxes a returned array through a Python function (``numba.core.serialize._numba_unpickle``).
That call is the first Python code to run after the kernel, so a signal that arrived while the
kernel ran is handled inside it, and the exception its handler raises comes out of the kernel
as ``SystemError``: Ctrl-C in the companion became a control-loop error, and uav-eval's
SIGTERM to a pool worker became a failed chunk, the worker staying alive. So the kernels write
their arrays into the caller's and return scalars; these tests hold that for every path that
decides (decode, fill, observe, command, shield, the sparse actor, the env, the planners)."""

from __future__ import annotations

import random
import signal
import sys
from collections import Counter
from collections.abc import Callable

import numpy as np
import pytest

from companion.core import wire
from companion.core.lidar import fill_invalid
from companion.core.pipeline import DecisionCore
from companion.core.shield import Shield
from companion.core.spec import LIDAR
from companion.core.types import VehicleState
from companion.core.warmup import warm_up


def _python_calls_from_numba(fn: Callable[[], object]) -> Counter:
    """Calls into numba's own Python modules while ``fn`` runs (after one call to compile)."""
    fn()
    seen: Counter = Counter()

    def profile(frame, event, _arg) -> None:
        if event == "call" and frame.f_globals.get("__name__", "").startswith("numba."):
            seen[frame.f_code.co_name] += 1

    sys.setprofile(profile)
    try:
        fn()
    finally:
        sys.setprofile(None)
    return seen


def _ranges(seed: int = 0) -> np.ndarray:
    r = np.random.default_rng(seed).uniform(0.3, LIDAR.max_range_m, (LIDAR.n_layers, LIDAR.rays_per_layer))
    r[0, 3] = np.nan
    return r


def _decisions(n: int, beta: float) -> Callable[[], None]:
    ranges = _ranges()
    state = VehicleState(np.zeros(3), np.array([0.2, 0.0, 0.0]), 0.3)
    goal = np.array([5.0, 1.0, -2.0])
    core = DecisionCore()

    def run() -> None:
        prev = None
        for k in range(n):
            frame = wire.decode(wire.encode(ranges, k, k, 0.1))
            filled, _ = fill_invalid(frame.ranges_or_max(), prev)
            prev = filled
            core.observe(filled, state, goal)
            core.command(np.array([0.5, -0.2, 0.1]), beta)

    return run


@pytest.mark.parametrize("beta", [1.0, 0.4])  # the one-call path (flight) and the guided one (training)
def test_the_decision_path_never_enters_python_from_a_kernel(beta: float) -> None:
    warm_up()
    assert _python_calls_from_numba(_decisions(20, beta)) == Counter()


def test_the_shield_alone_never_enters_python_from_a_kernel() -> None:
    shield = Shield(LIDAR)
    pooled = np.full((LIDAR.n_layers, LIDAR.rays_per_layer // LIDAR.rays_per_sector), 1.0)
    assert _python_calls_from_numba(lambda: shield.apply(np.array([0.6, 0.0, 0.0]), pooled)) == Counter()


@pytest.mark.parametrize("method", ["proposed", "goal-shield", "ego-planner", "cost-to-go"])
def test_policies_in_the_env_never_enter_python_from_a_kernel(method: str) -> None:
    from policies.evaluation.methods import make_policy
    from simulator.world.env import UAVNavEnv

    policy = make_policy(method)
    env = UAVNavEnv(scenario="d", split="test", frame_stack=policy.frames == 2)
    obs, _ = env.reset(options={"instance": 0, "episode_seed": 0})
    policy.reset()
    begin = getattr(policy, "begin_episode", None)
    if begin is not None:
        begin(env.episode)
    state = {"obs": obs}

    def steps() -> None:
        for _ in range(15):
            state["obs"], _r, done, cut, _info = env.step(policy.act(state["obs"]))
            assert not (done or cut)

    assert _python_calls_from_numba(steps) == Counter()


class _Stop(BaseException):
    """What Ctrl-C's KeyboardInterrupt or a worker's SystemExit is: not an Exception."""


def test_a_signal_during_the_decision_path_arrives_as_its_handlers_exception() -> None:
    """Timers fire at random points of decisions; every one reaches the caller as raised."""
    warm_up()
    run = _decisions(10_000, 1.0)
    run_guided = _decisions(10_000, 0.4)

    def handler(_signum, _frame) -> None:
        raise _Stop

    previous = signal.signal(signal.SIGALRM, handler)
    rng = random.Random(0)
    try:
        for trial in range(120):
            signal.setitimer(signal.ITIMER_REAL, rng.uniform(1e-4, 5e-3))
            with pytest.raises(_Stop):
                (run if trial % 2 else run_guided)()
    finally:
        signal.setitimer(signal.ITIMER_REAL, 0)
        signal.signal(signal.SIGALRM, previous)
