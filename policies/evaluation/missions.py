"""The mission benchmark (``uav-missions``): N seeded 3-leg missions per large scenario, every
method on the same missions, in-process or over MAVLink.

A mission is fixed by (large scenario, instance, mission seed) on the ``test`` split
(:func:`simulator.world.large_world.sample_mission`). Learned policies and goal-shield fly
:class:`simulator.world.mission_env.MissionEnv` as the companion's ``--goal mission`` does: the
leg goal (:class:`companion.core.leg_goal.LegGoal`) with the vehicle facing it. Planners
(those with ``begin_episode``: RRT-DWA) are given each leg as an episode when it begins — the
leg's item and the *static* cylinders — plan it themselves and are shown the item itself, the
yaw held (RRT-DWA reads its position from the goal vector at the held yaw).

Over MAVLink (``mavlink``) each mission is one flight of the real processes
(:func:`simulator.flight.fly`): ``uav-sim --lockstep`` serves the large world and scores the
mission by the same rule (:mod:`simulator.world.mission_episode`), ``companion --goal mission``
flies it with the shared leg goal (:class:`companion.service.mission.MissionLegs`); only the
methods the companion runs (goal-shield and the learned variants) fly this way. A mission's two
rows agree when they end the same way with the same legs reached (:func:`agreement`, uav-eval's
transport comparison).
"""

from __future__ import annotations

import tempfile
import time
from collections import defaultdict
from concurrent.futures import ProcessPoolExecutor, as_completed
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Any

import numpy as np

from policies.evaluation.rollout import Policy
from policies.runtime.backends import DEFAULT_BACKEND


@dataclass(frozen=True)
class MissionRow:
    method: str
    transport: str
    scenario: str
    instance: int
    seed: int
    outcome: str  # goal, collision, geofence or timeout
    legs: int
    legs_begun: int
    legs_completed: int
    leg_outcomes: str  # comma-separated, one per leg begun
    path_length_m: float
    straight_line_m: float
    time_s: float
    steps: int
    decision_ms: float

    def as_dict(self) -> dict[str, Any]:
        return asdict(self)


def is_planner(policy: Policy) -> bool:
    return getattr(policy, "begin_episode", None) is not None


def mission_env(scenario: str, policy: Policy, frame_stack: bool = True, yaw_mode: str | None = None):
    """The env ``policy`` flies its missions in; ``yaw_mode`` None: "goal", a planner's "hold"."""
    from simulator.world.mission_env import MissionEnv

    planner = is_planner(policy)
    yaw = yaw_mode or ("hold" if planner else "goal")
    return MissionEnv(scenario=scenario, split="test", frame_stack=frame_stack, leg_goal=not planner, yaw_mode=yaw)


def run_mission(env, policy: Policy, instance: int, seed: int) -> MissionRow:
    """Fly one mission to its end; ``decision_ms`` times ``policy.act`` only, per call."""
    obs, info = env.reset(options={"instance": instance, "mission_seed": seed})
    policy.reset()
    planner = is_planner(policy)
    if planner:
        policy.begin_episode(env.episode)
    leg, spent, calls = 0, 0.0, 0
    while True:
        t0 = time.perf_counter()
        action = policy.act(obs)
        spent += time.perf_counter() - t0
        calls += 1
        obs, _r, terminated, truncated, info = env.step(action)
        if terminated or truncated:
            break
        if info["leg"] != leg:
            leg = info["leg"]
            if planner:
                policy.begin_episode(env.episode)
    legs = info["legs"]
    return MissionRow(
        method=policy.name, transport="inprocess", scenario=env.mission.scenario, instance=instance, seed=seed,
        outcome=str(info["outcome"]), legs=len(env.mission.items_enu_m), legs_begun=len(legs),
        legs_completed=int(info["legs_completed"]), leg_outcomes=",".join(r["outcome"] for r in legs),
        path_length_m=float(info["path_length_m"]), straight_line_m=float(info["straight_line_m"]),
        time_s=float(sum(r["time_s"] for r in legs)), steps=int(info["steps"]), decision_ms=1e3 * spent / max(calls, 1),
    )


_CACHE: dict[tuple, Any] = {}


def run_chunk(method: str, scenario: str, missions: list[tuple[int, int]], weights: str | None = None,
              backend: str = DEFAULT_BACKEND, yaw_mode: str | None = None) -> list[MissionRow]:
    """One method's missions on one scenario, in this process (policy and env built once)."""
    from policies.evaluation.methods import make_policy

    key = ("policy", method, weights, backend)
    if key not in _CACHE:
        _CACHE[key] = make_policy(method, weights, backend)
    policy = _CACHE[key]
    frames = int(getattr(policy, "frames", 2))
    ekey = ("env", scenario, is_planner(policy), frames, yaw_mode)
    if ekey not in _CACHE:
        _CACHE[ekey] = mission_env(scenario, policy, frame_stack=frames == 2, yaw_mode=yaw_mode)
    env = _CACHE[ekey]
    return [run_mission(env, policy, i, s) for i, s in missions]


def mavlink_row(method: str, sim: dict[str, Any], decision_ms: float) -> MissionRow:
    """A mission flown over MAVLink, from uav-sim's outcome (its MissionTracker summary)."""
    legs = sim.get("legs") or []
    return MissionRow(
        method=method, transport="mavlink", scenario=str(sim.get("scenario")), instance=int(sim.get("instance", -1)),
        seed=int(sim.get("mission_seed", -1)), outcome=str(sim.get("outcome")), legs=int(sim.get("legs_total", 0)),
        legs_begun=len(legs), legs_completed=int(sim.get("legs_completed", 0)),
        leg_outcomes=",".join(r["outcome"] for r in legs), path_length_m=float(sim.get("path_length_m", float("nan"))),
        straight_line_m=float(sim.get("straight_line_m", float("nan"))),
        time_s=float(sum(r["time_s"] for r in legs)), steps=int(sim.get("decisions", 0)), decision_ms=decision_ms,
    )


def run_mavlink_chunk(method: str, scenario: str, missions: list[tuple[int, int]], weights: str | None = None,
                      backend: str = DEFAULT_BACKEND, yaw_mode: str | None = None) -> list[MissionRow]:
    """One method's missions on one scenario over MAVLink, one uav-sim + companion flight each;
    ``decision_ms`` is the companion's median decision latency (uav-eval's). The companion faces
    its goal (``yaw_mode`` "goal" or None only)."""
    from policies.evaluation.runs import companion_flags, decision_latency_ms
    from simulator.flight import fly

    if yaw_mode not in (None, "goal"):
        raise ValueError(f"yaw_mode {yaw_mode!r}: over MAVLink the companion faces its goal")
    policy, path, extra = companion_flags(method, weights, backend)
    rows = []
    for instance, seed in missions:
        with tempfile.TemporaryDirectory(prefix="uav-missions-") as tmp:
            out = fly(scenario, instance, seed, policy=policy, weights=path, log_dir=Path(tmp), extra_companion=extra)
            ms = decision_latency_ms(Path(tmp))
        sim = {"scenario": scenario, "instance": instance, "mission_seed": seed, **out.sim}
        rows.append(mavlink_row(method, sim, ms))
    return rows


CHUNKS = {"inprocess": run_chunk, "mavlink": run_mavlink_chunk}


def plan(methods: list[str], scenarios: list[str], instances: int, missions: int, workers: int,
         weights: str | None = None, backend: str = DEFAULT_BACKEND, yaw_mode: str | None = None,
         transports: tuple[str, ...] | list[str] = ("inprocess",)) -> list[tuple]:
    """Chunk calls ``(fn, method, scenario, [(instance, seed), ...], weights, backend, yaw_mode)``, per
    transport (``fn``: :func:`run_chunk` in-process, :func:`run_mavlink_chunk` over MAVLink):
    instances 0..I-1 × seeds 0..ceil(N/I)-1, the first N, cut so every worker has work."""
    per = -(-missions // instances)
    grid = [(i, s) for s in range(per) for i in range(instances)][:missions]
    size = max(1, min(10, -(-len(grid) // max(1, 2 * workers))))
    return [(CHUNKS[t], m, sc, grid[k:k + size], weights, backend, yaw_mode)
            for t in transports for m in methods for sc in scenarios for k in range(0, len(grid), size)]


def run_all(calls: list[tuple], workers: int, progress=None) -> list[MissionRow]:
    rows: list[MissionRow] = []
    if workers <= 1:
        for fn, *a in calls:
            part = fn(*a)
            rows += part
            if progress:
                progress(len(part))
    else:
        with ProcessPoolExecutor(max_workers=workers) as pool:
            for f in as_completed([pool.submit(fn, *a) for fn, *a in calls]):
                part = f.result()
                rows += part
                if progress:
                    progress(len(part))
    rows.sort(key=lambda r: (r.transport, r.method, r.scenario, r.instance, r.seed))
    return rows


def summarize(rows: list[MissionRow]) -> list[dict[str, Any]]:
    """Per (transport, method, scenario): mission and leg success, failures, path / straight line.

    ``leg_success_rate`` is legs reached over legs begun (a mission stops at its first failed
    leg); ``path_ratio`` the mean over completed missions of path length / straight-line length."""
    groups: dict[tuple, list[MissionRow]] = defaultdict(list)
    for r in rows:
        groups[(r.transport, r.method, r.scenario)].append(r)
    out = []
    for (transport, method, scenario), rs in sorted(groups.items()):
        n = len(rs)
        ok = [r for r in rs if r.outcome == "goal"]
        begun = sum(r.legs_begun for r in rs)
        out.append({
            "transport": transport, "method": method, "scenario": scenario, "missions": n,
            "success_rate": len(ok) / n,
            "legs_begun": begun,
            "leg_success_rate": sum(r.legs_completed for r in rs) / max(begun, 1),
            "legs_completed_rate": sum(r.legs_completed for r in rs) / max(sum(r.legs for r in rs), 1),
            "collision_rate": sum(r.outcome == "collision" for r in rs) / n,
            "geofence_rate": sum(r.outcome == "geofence" for r in rs) / n,
            "timeout_rate": sum(r.outcome == "timeout" for r in rs) / n,
            "path_ratio": float(np.mean([r.path_length_m / r.straight_line_m for r in ok])) if ok else float("nan"),
            "straight_line_m": float(np.mean([r.straight_line_m for r in rs])),
            "decision_ms": float(np.mean([r.decision_ms for r in rs])),
        })
    return out


def agreement(rows: list[MissionRow]) -> list[dict[str, Any]]:
    """Per (method, scenario): the share of missions flown both in-process and over MAVLink that
    end the same way with the same legs reached — uav-eval's transport agreement
    (:func:`policies.evaluation.report.agreement`) on (outcome, legs reached) — and the success of
    each transport on those missions with the exact McNemar test between them (``only``: missions
    completed by one transport alone). Where a flight's outcome turns on rounding-level
    differences (large-d: the same weights on two fp32 engines agree on 6 of 10 missions,
    docs/results.md) the rates are what two transports can be asked to agree on."""
    from policies.evaluation.report import agreement as transport_agreement
    from policies.evaluation.stats import compare_success

    out = []
    for a in transport_agreement(rows, lambda r: (r.outcome, r.legs_completed)):
        done: dict[str, dict[tuple, bool]] = {}  # transport -> (instance, seed) -> completed
        for r in rows:
            if r.method == a["method"] and r.scenario == a["scenario"]:
                done.setdefault(r.transport, {})[(r.instance, r.seed)] = r.outcome == "goal"
        first, second = sorted(done)[:2]
        m = compare_success(first, second, done[first], done[second])
        shared = set(done[first]) & set(done[second])
        out.append({"method": a["method"], "scenario": a["scenario"], "missions": a["episodes"],
                    "agreement": a["agreement"],
                    "success": {t: sum(done[t][k] for k in shared) / len(shared) for t in (first, second)},
                    "only": {first: m.only_first, second: m.only_second}, "mcnemar_p": m.p_value})
    return out


def table(summary: list[dict[str, Any]]) -> str:
    """A markdown table of the summary rows."""
    head = ("| method | transport | scenario | missions | success | legs reached / begun | collision | geofence "
            "| timeout | path / straight line | decision ms |\n|---|---|---|---|---|---|---|---|---|---|---|\n")
    return head + "".join(
        f"| {s['method']} | {s['transport']} | {s['scenario']} | {s['missions']} | {100 * s['success_rate']:.1f} % "
        f"| {100 * s['leg_success_rate']:.1f} % of {s['legs_begun']} | {100 * s['collision_rate']:.1f} % "
        f"| {100 * s['geofence_rate']:.1f} % | {100 * s['timeout_rate']:.1f} % | {s['path_ratio']:.3f} "
        f"| {s['decision_ms']:.3f} |\n" for s in summary)
