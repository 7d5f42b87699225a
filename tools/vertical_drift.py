"""What a policy does with its vertical action: each actor flies the training validation's
episodes (deterministic, beta 1, shield on) and the table gives, per actor, the outcomes, the
episodes that left the altitude band above and below it, the mean vertical action, the height at
the end, and the share of decisions in which the vertical speed alone lifted the vehicle's speed
over the reward's hover threshold (``RewardParams.hover_speed_m_s``, 0.12 m/s, on the 3-D speed)
while it was farther from the goal than ``near_goal_m``: decisions that escaped the hover
penalty by climbing or sinking.

    .venv/bin/python tools/vertical_drift.py runs/scratch/actors/actor_001516800.safetensors \
        policies/weights/proposed.safetensors
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import numpy as np
import torch

from companion.core.errors import CompanionError
from companion.core.spec import REWARD
from policies.runtime.runner import PolicyRunner
from policies.training.config import EvalConfig
from policies.training.validation import episode_set


def drift(weights: Path, episodes: list[tuple[str, int, int]]) -> dict[str, float]:
    import gymnasium as gym

    import simulator  # noqa: F401  (registers UAVNav-v0)

    actor = PolicyRunner.load(weights, backend="sparse").actor.eval()
    env = gym.make("UAVNav-v0", scenario=episodes[0][0], instance=episodes[0][1], split="validation",
                   guidance_beta=1.0, max_steps=1000)
    outcomes: list[str] = []
    above = below = 0
    a_z: list[float] = []
    heights: list[float] = []
    escaped = decisions = 0
    band = env.unwrapped.world.arena.altitude_band_min_m, env.unwrapped.world.arena.altitude_band_max_m
    with torch.no_grad():
        for scenario, instance, seed in episodes:
            env.unwrapped.set_scenario(scenario, instance)
            obs, _ = env.reset(options={"episode_seed": seed, "instance": instance})
            h, c = actor.initial_state(1)
            while True:
                lidar = torch.from_numpy(np.asarray(obs["lidar"], np.float32)).unsqueeze(0)
                state = torch.from_numpy(np.asarray(obs["state"], np.float32)).unsqueeze(0)
                action, h, c = actor(lidar, state, h, c)
                action = action.squeeze(0).numpy()
                a_z.append(float(action[2]))
                obs, _r, terminated, truncated, info = env.step(action)
                last = env.unwrapped.core.last
                v = np.asarray(last.velocity_m_s, np.float64)
                decisions += 1
                escaped += bool(last.goal_distance_m > REWARD.near_goal_m and float(np.hypot(v[0], v[1]))
                                < REWARD.hover_speed_m_s <= float(np.linalg.norm(v)))
                if terminated or truncated:
                    break
            z = float(env.unwrapped.world.snapshot().position_enu_m[2])
            heights.append(z)
            outcomes.append(info["outcome"])
            if info.get("collision_kind") == "altitude":
                above += z >= 0.5 * (band[0] + band[1])
                below += z < 0.5 * (band[0] + band[1])
    env.close()
    n = len(episodes)
    return {"episodes": n, "goal": outcomes.count("goal") / n, "collision": outcomes.count("collision") / n,
            "left_above": above / n, "left_below": below / n, "mean_a_z": float(np.mean(a_z)),
            "height_end_mean": float(np.mean(heights)), "hover_escaped": escaped / max(decisions, 1)}


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("weights", type=Path, nargs="+", help="actor .safetensors files (uav-train's actors/, "
                                                          "best.safetensors or a shipped policy)")
    args = ap.parse_args(argv)
    for w in args.weights:
        if not w.is_file():
            print(f"error: weights: no such file: {w}", file=sys.stderr)
            return 2
    episodes = episode_set(EvalConfig())
    print(f"{len(episodes)} validation episodes each (a-d x instances 0-1 x seeds 0-2, deterministic, beta 1)")
    print("| actor | goal % | collision % | left the band above % | below % | mean vertical action "
          "| height at the end m | decisions over the hover threshold by vertical speed alone % |")
    print("|---|---|---|---|---|---|---|---|")
    for w in args.weights:
        try:
            r = drift(w, episodes)
        except CompanionError as exc:
            print(f"error: {w}: {exc}", file=sys.stderr)
            return 2
        print(f"| {w} | {100 * r['goal']:.1f} | {100 * r['collision']:.1f} | {100 * r['left_above']:.1f} | "
              f"{100 * r['left_below']:.1f} | {r['mean_a_z']:+.3f} | {r['height_end_mean']:.2f} | "
              f"{100 * r['hover_escaped']:.1f} |")
    return 0


if __name__ == "__main__":
    sys.exit(main())
