"""The vehicle's velocity response, measured on :class:`simulator.world.world.World` every physics tick.

From a hover at 2 m, level, yaw 0, three manoeuvres with each controller:

* ``step``: 0.6 m/s along x → t50, t90 (first tick at or past 50 / 90 % of the command, seconds
  after it) and overshoot (peak over the command, %);
* ``reversal``: +0.6 m/s for 2 s, then −0.6 m/s → the distance flown forward after the
  reversal command, the most negative velocity, the largest tilt after the command;
* ``vertical``: 0.18 m/s up → t90.

Each manoeuvre is flown under a *timing*: ``decision`` holds each command for the env's 8 ticks
(one 30 Hz decision, the controller at 240 Hz), ``tick`` changes commands at any tick (uav-sim),
and ``control-30hz`` (dsl-pid only) runs the controller itself once per decision and holds its
motor RPMs, gym-pybullet-drones' VEL action at ``ctrl_freq=30``. Every command change here falls
on a decision boundary, so ``decision`` and ``tick`` fly the same ticks; both are reported.

:func:`measure_response` flies the cascaded controller with one
:class:`simulator.world.perturb.ResponseDraw` (velocity-loop gains and a command delay, each tick
flying the command sent that many ticks earlier): the response randomisation's vehicles.

``uav-bench response`` prints these figures; docs/vehicle.md records them.
"""

from __future__ import annotations

import math
from collections import deque
from collections.abc import Callable
from dataclasses import dataclass
from typing import Literal

import numpy as np

from simulator.world.dsl_pid import DSLPIDGains
from simulator.world.perturb import ResponseDraw
from simulator.world.world import CONTROLLERS, Controller, World

Timing = Literal["decision", "tick", "control-30hz"]
TIMINGS: tuple[Timing, ...] = ("decision", "tick", "control-30hz")
DECISION_TICKS = 8

# A side-by-side measurement of gym-pybullet-drones, not run here (commit 90b178a, HoverAviary,
# VEL action with SPEED_LIMIT 0.6 m/s, logged every tick): the controller at 240 Hz and at 30 Hz.
GPD_REFERENCE: dict[str, dict[str, float]] = {
    "gpd-240hz": {"step_t50_s": 0.225, "step_t90_s": 0.338, "step_overshoot_pct": 18.2,
                  "reversal_forward_m": 0.105, "reversal_min_velocity_m_s": -0.82, "reversal_max_tilt_deg": 27.0,
                  "vertical_t90_s": 0.121},
    "gpd-30hz": {"step_t50_s": 0.204, "step_t90_s": 0.296, "step_overshoot_pct": 21.4,
                 "reversal_forward_m": 0.101, "reversal_min_velocity_m_s": -1.25, "reversal_max_tilt_deg": 38.0,
                 "vertical_t90_s": 0.088},
}


@dataclass(frozen=True)
class ResponseSpec:
    """The manoeuvres' sizes and durations (seconds are multiples of one decision)."""

    speed_m_s: float = 0.6
    vertical_m_s: float = 0.18
    hover_altitude_m: float = 2.0
    settle_s: float = 0.5
    phase_s: float = 2.0
    physics_hz: int = 240


@dataclass(frozen=True)
class Trace:
    """Per-tick log after the command of interest: time since it (s), ENU position, velocity, tilt."""

    time_s: np.ndarray
    position_m: np.ndarray
    velocity_m_s: np.ndarray
    tilt_deg: np.ndarray
    position_at_command_m: np.ndarray


def _world(controller: Controller, timing: Timing, physics_hz: int) -> World:
    if timing == "control-30hz":
        if controller != "dsl-pid":
            raise ValueError(f"timing: 'control-30hz' is a dsl-pid timing, not {controller!r}'s")
        return World(controller=controller, physics_hz=physics_hz,
                     gains=DSLPIDGains(ticks_per_control=DECISION_TICKS))
    return World(controller=controller, physics_hz=physics_hz)


def fly(controller: Controller, timing: Timing, phases: list[tuple[np.ndarray, float]],
        spec: ResponseSpec = ResponseSpec(), setup: Callable[[World], None] | None = None,
        delay_ticks: int = 0) -> Trace:
    """Hover ``spec.settle_s``, then fly ``phases`` [(ENU velocity, seconds)]; the trace covers the
    last phase, one row per physics tick, its time counted from the command. ``setup`` may change
    the new world first (a what-if); with ``delay_ticks`` each tick flies the command sent that
    many ticks earlier (hover before the first), as the env's command delay."""
    if timing not in TIMINGS:
        raise ValueError(f"timing: unknown {timing!r}; known: {', '.join(TIMINGS)}")
    world = _world(controller, timing, spec.physics_hz)
    try:
        if setup is not None:
            setup(world)
        world.reset_vehicle(np.array([0.0, 0.0, spec.hover_altitude_m]), 0.0)
        schedule = [(np.zeros(3), spec.settle_s), *phases]
        per_call = 1 if timing == "tick" else DECISION_TICKS
        rows: list[tuple[float, ...]] = []
        start = np.zeros(3)
        pending: deque[np.ndarray] = deque([np.zeros(3)] * delay_ticks)
        for n, (v, seconds) in enumerate(schedule):
            ticks = round(seconds * spec.physics_hz)
            if ticks % DECISION_TICKS:
                raise ValueError(f"phase {n}: {seconds} s is not a whole number of decisions")
            last = n == len(schedule) - 1
            if last:
                start = world.snapshot().position_enu_m.copy()
            v = np.asarray(v, dtype=np.float64)
            for _ in range(ticks // per_call):
                # A decision's ticks one at a time: World.step(v, 8) gives the same ticks bit for bit
                # (tests/unit/simulator/world/test_quad_dsl_pid.py), and each tick is logged.
                for _ in range(per_call):
                    if delay_ticks:
                        pending.append(v)
                        world.step(pending.popleft(), 1)
                    else:
                        world.step(v, 1)
                    if last:
                        s = world.snapshot()
                        qx, qy = s.quaternion_xyzw[0], s.quaternion_xyzw[1]
                        tilt = math.degrees(math.acos(max(-1.0, min(1.0, 1.0 - 2.0 * (qx * qx + qy * qy)))))
                        rows.append((*s.position_enu_m, *s.velocity_enu_m_s, tilt))
    finally:
        world.close()
    a = np.array(rows)
    t = np.arange(1, len(a) + 1) / spec.physics_hz
    return Trace(t, a[:, 0:3], a[:, 3:6], a[:, 6], start)


def first_crossing_s(time_s: np.ndarray, signal: np.ndarray, level: float) -> float:
    """Time of the first sample at or past ``level`` (NaN if none)."""
    hit = np.nonzero(signal >= level)[0]
    return float(time_s[hit[0]]) if len(hit) else math.nan


def step_figures(tr: Trace, target_m_s: float, axis: int) -> dict[str, float]:
    v = tr.velocity_m_s[:, axis]
    return {
        "t50_s": first_crossing_s(tr.time_s, v, 0.5 * target_m_s),
        "t90_s": first_crossing_s(tr.time_s, v, 0.9 * target_m_s),
        "overshoot_pct": max(0.0, 100.0 * (float(v.max()) - target_m_s) / target_m_s),
    }


def reversal_figures(tr: Trace) -> dict[str, float]:
    return {
        "forward_m": float(tr.position_m[:, 0].max() - tr.position_at_command_m[0]),
        "min_velocity_m_s": float(tr.velocity_m_s[:, 0].min()),
        "max_tilt_deg": float(tr.tilt_deg.max()),
    }


def measure(controller: Controller, timing: Timing, spec: ResponseSpec = ResponseSpec(),
            setup: Callable[[World], None] | None = None, delay_ticks: int = 0) -> dict[str, float]:
    """The seven figures of one controller under one timing (``setup``, ``delay_ticks``: see :func:`fly`)."""
    if controller not in CONTROLLERS:
        raise ValueError(f"controller: unknown {controller!r}; known: {', '.join(CONTROLLERS)}")
    fwd = np.array([spec.speed_m_s, 0.0, 0.0])
    kw = {"setup": setup, "delay_ticks": delay_ticks}
    step = step_figures(fly(controller, timing, [(fwd, spec.phase_s)], spec, **kw), spec.speed_m_s, 0)
    rev = reversal_figures(fly(controller, timing, [(fwd, spec.phase_s), (-fwd, spec.phase_s)], spec, **kw))
    up = np.array([0.0, 0.0, spec.vertical_m_s])
    vert = step_figures(fly(controller, timing, [(up, spec.phase_s)], spec, **kw), spec.vertical_m_s, 2)
    return {
        "step_t50_s": step["t50_s"],
        "step_t90_s": step["t90_s"],
        "step_overshoot_pct": step["overshoot_pct"],
        "reversal_forward_m": rev["forward_m"],
        "reversal_min_velocity_m_s": rev["min_velocity_m_s"],
        "reversal_max_tilt_deg": rev["max_tilt_deg"],
        "vertical_t90_s": vert["t90_s"],
    }


def measure_response(draw: ResponseDraw, spec: ResponseSpec = ResponseSpec()) -> dict[str, float]:
    """The seven figures of the cascaded controller flying ``draw``'s gains and delay (the delay
    rounded to physics ticks, as the env applies it), under ``decision`` timing."""

    def gains(world: World) -> None:
        world.set_velocity_gains(draw.vel_p_xy, draw.vel_i_xy, draw.vel_p_z, draw.vel_i_z)

    return measure("cascaded", "decision", spec, setup=gains,
                   delay_ticks=round(draw.delay_ms * 1e-3 * spec.physics_hz))


def response_table(controllers: list[Controller], spec: ResponseSpec = ResponseSpec()) -> dict:
    """Every timing of each controller, plus gym-pybullet-drones' reference rows."""
    rows: dict[str, dict[str, float]] = {}
    for c in controllers:
        for timing in TIMINGS:
            if timing == "control-30hz" and c != "dsl-pid":
                continue
            rows[f"{c}/{timing}"] = measure(c, timing, spec)
    return {"spec": spec.__dict__, "rows": rows, "reference": GPD_REFERENCE}


def format_table(result: dict) -> str:
    """A fixed-width table of :func:`response_table`'s rows, then its reference rows."""
    cols = [("step_t50_s", "t50 s", "{:.3f}"), ("step_t90_s", "t90 s", "{:.3f}"),
            ("step_overshoot_pct", "over %", "{:.1f}"), ("reversal_forward_m", "fwd m", "{:.3f}"),
            ("reversal_min_velocity_m_s", "vmin m/s", "{:.2f}"), ("reversal_max_tilt_deg", "tilt deg", "{:.1f}"),
            ("vertical_t90_s", "z t90 s", "{:.3f}")]
    named = [*result["rows"].items(), *((f"{k} (reference)", v) for k, v in result["reference"].items())]
    w = max([26, *(len(n) + 2 for n, _ in named)])
    lines = [f"{'row':{w}s}" + "".join(f"{h:>10s}" for _, h, _ in cols)]
    for name, figs in named:
        lines.append(f"{name:{w}s}" + "".join(f"{fmt.format(figs[k]):>10s}" for k, _, fmt in cols))
    return "\n".join(lines)
