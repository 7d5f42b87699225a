"""Running policies on the in-process env: one episode, or a fixed seed set.

A *policy* is :class:`companion.core.policy.Policy`: the learned runner, the scripted
baselines. Every method evaluated on a (split, scenario, instance, episode seed) sees the
same start, goal and obstacle motion.
"""

from __future__ import annotations

import time
from collections.abc import Callable, Iterable
from dataclasses import asdict, dataclass

import numpy as np

from companion.core.policy import Policy
from simulator.world.env import UAVNavEnv


@dataclass(frozen=True)
class EpisodeResult:
    method: str
    scenario: str
    instance: int
    episode_seed: int
    outcome: str
    path_length_m: float
    steps: int
    shield_activations: int
    shield_correction_total: float
    decision_ms_mean: float
    #: what a collision hit: "obstacle", "fence" or "altitude" (left the band); "" otherwise
    collision_kind: str = ""

    def as_dict(self) -> dict:
        return asdict(self)


def run_episode(env: UAVNavEnv, policy: Policy, instance: int, episode_seed: int,
                on_step: Callable[[dict[str, np.ndarray]], None] | None = None) -> EpisodeResult:
    """Run one fixed episode to its end — the one episode loop of the evaluation, ``uav-episode``
    and the figures; ``decision_ms_mean`` times ``policy.act`` only, per call. ``on_step(obs)``
    (optional) is called with the first observation and after every step with the next one,
    the env in that step's state (``uav-plot`` records the path through it)."""
    obs, info = env.reset(options={"instance": instance, "episode_seed": episode_seed})
    policy.reset()
    begin = getattr(policy, "begin_episode", None)
    if begin is not None:  # planners that plan on the mission's static map (RRT-DWA)
        begin(env.episode)
    if on_step is not None:
        on_step(obs)
    spent = 0.0
    calls = 0  # fewer than steps when the env hovers through unusable scans (lidar_invalid)
    while True:
        t0 = time.perf_counter()
        action = policy.act(obs)
        spent += time.perf_counter() - t0
        calls += 1
        obs, _reward, terminated, truncated, info = env.step(action)
        if on_step is not None:
            on_step(obs)
        if terminated or truncated:
            break
    steps = int(info["steps"])
    return EpisodeResult(
        method=policy.name,
        scenario=str(env.episode.scenario),
        instance=instance,
        episode_seed=episode_seed,
        outcome=str(info["outcome"]),
        path_length_m=float(info["path_length_m"]),
        steps=steps,
        shield_activations=int(info["shield_activations"]),
        shield_correction_total=float(info["shield_correction_total"]),
        decision_ms_mean=1e3 * spent / max(calls, 1),
        collision_kind=str(info.get("collision_kind") or "") if info["outcome"] == "collision" else "",
    )


def episode_seeds(instances: int, episodes: int) -> list[tuple[int, int]]:
    """The fixed (instance, episode seed) grid: instances 0..n-1 × episodes 0..m-1."""
    return [(i, e) for i in range(instances) for e in range(episodes)]


def summarize(results: Iterable[EpisodeResult]) -> dict[str, float]:
    """Success / collision / timeout fractions and mean path length over successes."""
    rs = list(results)
    n = max(len(rs), 1)
    ok = [r for r in rs if r.outcome == "goal"]
    return {
        "episodes": len(rs),
        "success_rate": len(ok) / n,
        "collision_rate": sum(r.outcome == "collision" for r in rs) / n,
        "timeout_rate": sum(r.outcome == "timeout" for r in rs) / n,
        "path_length_m": float(np.mean([r.path_length_m for r in ok])) if ok else float("nan"),
        "decision_ms_mean": float(np.mean([r.decision_ms_mean for r in rs])) if rs else float("nan"),
    }
