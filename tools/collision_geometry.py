"""Who moved into whom: each collision of an evaluation's rows flown again, and at contact the
speed at which the vehicle was approaching the cylinder it hit (its horizontal velocity on the
line to the cylinder's axis) beside the speed at which the cylinder was approaching the vehicle
(its own velocity on the same line; 0 for a static one).

A collision where the vehicle approached at no more than ``--still`` m/s and the cylinder at more
is one the cylinder made: a shield that only bounds the vehicle's approach cannot prevent it,
only moving the vehicle out of the way can. The episodes are those of ``episodes.csv`` whose
outcome is ``collision`` (a filter on ``--method``, and ``--scenario``), flown again in-process
with the same method, vehicle (``--response-spread``) and shield flags as ``uav-eval``'s; an
episode that does not end in a collision again (the flags differ from the run's) is counted
apart.

    .venv/bin/python tools/collision_geometry.py docs/results/2026-12-17-response/table3-s1/episodes.csv \\
        --method proposed --scenario d --response-spread 1
"""

from __future__ import annotations

import argparse
import csv
import sys
from pathlib import Path

import numpy as np

from companion.core import cli_args
from companion.core.errors import CompanionError


def contact_speeds(env) -> tuple[bool, float, float]:
    """At the env's current state: (the nearest cylinder moves, the vehicle's approach speed toward
    its axis, the cylinder's approach speed toward the vehicle), m/s."""
    snap = env.world.snapshot()
    obstacles = env.world.obstacles
    p = snap.position_enu_m[:2]
    gaps = np.hypot(*(obstacles.centres_m - p).T) - obstacles.radii_m
    k = int(np.argmin(gaps))
    n = obstacles.centres_m[k] - p
    n = n / max(float(np.linalg.norm(n)), 1e-12)
    return (bool(obstacles.dynamic[k]), float(snap.velocity_enu_m_s[:2] @ n),
            float(-(obstacles.velocities_m_s[k] @ n)))


def geometry(rows: list[dict], method: str, weights: str | None, env_kwargs: dict) -> list[dict]:
    """Fly each row's episode again; one result per row: its keys, ``outcome`` flown and, for a
    collision with a cylinder, ``dynamic``, ``vehicle_m_s``, ``obstacle_m_s``."""
    from policies.evaluation.methods import make_policy
    from simulator.world.env import UAVNavEnv

    policy = make_policy(method, weights)
    envs: dict[str, UAVNavEnv] = {}
    out = []
    for r in rows:
        scenario, instance, seed = r["scenario"], int(r["instance"]), int(r["seed"])
        if scenario not in envs:
            envs[scenario] = UAVNavEnv(scenario=scenario, split="test", **env_kwargs)
        env = envs[scenario]
        obs, info = env.reset(options={"instance": instance, "episode_seed": seed})
        policy.reset()
        while True:
            obs, _reward, terminated, truncated, info = env.step(policy.act(obs))
            if terminated or truncated:
                break
        res = {"scenario": scenario, "instance": instance, "seed": seed, "outcome": str(info["outcome"]),
               "kind": str(info.get("collision_kind") or "")}
        if res["outcome"] == "collision" and res["kind"] == "obstacle":
            res["dynamic"], res["vehicle_m_s"], res["obstacle_m_s"] = contact_speeds(env)
        out.append(res)
    for env in envs.values():
        env.close()
    return out


def summary(results: list[dict], still_m_s: float) -> dict:
    hit = [r for r in results if "vehicle_m_s" in r]
    made_by_obstacle = [r for r in hit if r["vehicle_m_s"] <= still_m_s < r["obstacle_m_s"]]
    return {"rows": len(results), "again": len(hit), "not_again": len(results) - len(hit),
            "dynamic": sum(r["dynamic"] for r in hit),
            "vehicle_approaching": sum(r["vehicle_m_s"] > still_m_s for r in hit),
            "obstacle_approaching": sum(r["obstacle_m_s"] > still_m_s for r in hit),
            "made_by_obstacle": len(made_by_obstacle),
            "vehicle_m_s_median": float(np.median([r["vehicle_m_s"] for r in hit])) if hit else float("nan"),
            "obstacle_m_s_median": float(np.median([r["obstacle_m_s"] for r in hit])) if hit else float("nan")}


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0],
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("episodes", type=Path, help="an episodes.csv of uav-eval")
    ap.add_argument("--method", default="proposed", help="the rows' method, flown again (default proposed)")
    ap.add_argument("--weights", help="the method's weights file, as uav-eval's --weights (default: shipped)")
    ap.add_argument("--scenario", help="only this scenario's collisions (default: all)")
    ap.add_argument("--response-spread", type=cli_args.fraction, default=0.0, metavar="S",
                    help="the vehicle's response spread the rows were flown at (default 0)")
    ap.add_argument("--shield-closing-horizon", type=cli_args.horizon_s, default=0.0, metavar="S")
    ap.add_argument("--shield-repulsion", type=cli_args.fraction, default=0.0, metavar="R")
    ap.add_argument("--still", type=cli_args.non_negative_float, default=0.1, metavar="M_S",
                    help="an approach at most this fast is no approach (default 0.1 m/s)")
    args = ap.parse_args(argv)
    try:
        with args.episodes.open(newline="") as f:
            rows = [r for r in csv.DictReader(f)
                    if r["outcome"] == "collision" and r["method"].split("@")[0] == args.method
                    and (args.scenario is None or r["scenario"] == args.scenario)]
    except (OSError, KeyError, UnicodeDecodeError, csv.Error) as exc:
        print(f"error: episodes: {args.episodes}: {exc}", file=sys.stderr)
        return 2
    kwargs = {k: v for k, v in (("response_spread", args.response_spread),
                                ("shield_closing_horizon_s", args.shield_closing_horizon),
                                ("shield_repulsion", args.shield_repulsion)) if v}
    try:
        results = geometry(rows, args.method, args.weights, kwargs)
    except CompanionError as exc:
        print(f"error: --method {args.method}: {exc}", file=sys.stderr)
        return 2
    print("| scenario | instance | seed | outcome again | cylinder moves | vehicle approach m/s | "
          "cylinder approach m/s |")
    print("|---|---|---|---|---|---|---|")
    for r in results:
        if "vehicle_m_s" in r:
            print(f"| {r['scenario']} | {r['instance']} | {r['seed']} | collision | {'yes' if r['dynamic'] else 'no'} | "
                  f"{r['vehicle_m_s']:+.3f} | {r['obstacle_m_s']:+.3f} |")
        else:
            print(f"| {r['scenario']} | {r['instance']} | {r['seed']} | {r['outcome']} {r['kind']} | | | |")
    s = summary(results, args.still)
    print(f"\n{s['again']} of {s['rows']} collisions flown again hit a cylinder ({s['not_again']} did not); "
          f"{s['dynamic']} of them a moving one. The vehicle approached faster than {args.still:g} m/s in "
          f"{s['vehicle_approaching']}, the cylinder in {s['obstacle_approaching']}; the cylinder alone "
          f"(vehicle at most {args.still:g} m/s) in {s['made_by_obstacle']}. Medians: vehicle "
          f"{s['vehicle_m_s_median']:+.3f} m/s, cylinder {s['obstacle_m_s_median']:+.3f} m/s.")
    return 0


if __name__ == "__main__":
    sys.exit(main())
