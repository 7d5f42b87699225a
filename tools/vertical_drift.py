"""What a policy does with its vertical action: each actor flies the training validation's
episodes (deterministic, beta 1, shield on) and the table gives, per actor, the outcomes, the
episodes that left the altitude band above and below it, the mean vertical action, the height at
the end, and the share of decisions in which the vertical speed alone lifted the vehicle's speed
over the reward's hover threshold (``RewardParams.hover_speed_m_s``, 0.12 m/s, on the 3-D speed)
while it was farther from the goal than ``near_goal_m``: decisions that escaped the hover
penalty by climbing or sinking. Then the vertical action as flown (``--noise``), the decisions in
which the shield corrected the command, and the action's component toward the goal (the
horizontal action projected on the goal's horizontal direction, 1 = full speed at it), over each
episode's first 100 decisions and over all of them.

``--noise SIGMA`` adds Gaussian noise of that spread to every action before the env clips it to
±1, as training's sampled actions are (seeded per episode): the deterministic policy beside the
one training flies.

    .venv/bin/python tools/vertical_drift.py runs/scratch/actors/actor_001516800.safetensors \
        policies/weights/proposed.safetensors
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import numpy as np

from companion.core.action import clip_action
from companion.core.errors import CompanionError
from companion.core.spec import REWARD
from policies.training.config import EvalConfig
from policies.training.validation import episode_set


class _Recording:
    """A policy that adds the noise to every action it returns and records what the env flies of it:
    the policy's vertical action, the vertical action after the env's clip, and the clipped action's
    component toward the goal."""

    def __init__(self, policy, noise: float = 0.0) -> None:
        self.policy = policy
        self.name = policy.name
        self.noise = noise
        self.rng = np.random.default_rng(0)
        self.a_z: list[float] = []
        self.flown_z: list[float] = []
        self.toward: list[float] = []

    def reset(self) -> None:
        self.policy.reset()

    def act(self, obs: dict) -> np.ndarray:
        action = np.asarray(self.policy.act(obs), dtype=np.float64)
        self.a_z.append(float(action[2]))
        if self.noise:
            action = action + self.rng.normal(0.0, self.noise, 3)
        flown = clip_action(action)  # what the env flies of it
        self.flown_z.append(float(flown[2]))
        g = np.asarray(obs["state"][:2], dtype=np.float64)
        self.toward.append(float(flown[:2] @ g) / max(float(np.linalg.norm(g)), 1e-9))
        return action


def drift(weights: Path, episodes: list[tuple[str, int, int]], noise: float = 0.0) -> dict[str, float]:
    from policies.evaluation.methods import make_policy
    from policies.evaluation.rollout import run_episode
    from simulator.world.env import UAVNavEnv

    policy = _Recording(make_policy("proposed", str(weights), backend="torch"), noise)
    env = UAVNavEnv(scenario=episodes[0][0], instance=episodes[0][1], split="validation", max_steps=1000)
    band = env.world.arena.altitude_band_min_m, env.world.arena.altitude_band_max_m
    outcomes: list[str] = []
    heights: list[float] = []
    above = below = escaped = decisions = shielded = 0
    toward_first: list[float] = []

    def after_step(_obs: dict) -> None:  # called once before the first step, then after each
        nonlocal escaped, decisions
        if env.steps == 0:
            return
        last = env.core.last
        v = np.asarray(last.velocity_m_s, np.float64)
        decisions += 1
        escaped += bool(last.goal_distance_m > REWARD.near_goal_m and float(np.hypot(v[0], v[1]))
                        < REWARD.hover_speed_m_s <= float(np.linalg.norm(v)))

    for k, (scenario, instance, seed) in enumerate(episodes):
        env.set_scenario(scenario, instance)
        policy.rng = np.random.default_rng(k)
        first = len(policy.toward)
        r = run_episode(env, policy, instance, seed, on_step=after_step)
        shielded += env.shield_activations
        toward_first.extend(policy.toward[first:first + 100])
        z = float(env.world.snapshot().position_enu_m[2])
        heights.append(z)
        outcomes.append(r.outcome)
        if r.collision_kind == "altitude":
            above += z >= 0.5 * (band[0] + band[1])
            below += z < 0.5 * (band[0] + band[1])
    env.close()
    n = len(episodes)
    return {"episodes": n, "goal": outcomes.count("goal") / n, "collision": outcomes.count("collision") / n,
            "left_above": above / n, "left_below": below / n, "mean_a_z": float(np.mean(policy.a_z)),
            "height_end_mean": float(np.mean(heights)), "hover_escaped": escaped / max(decisions, 1),
            "flown_a_z": float(np.mean(policy.flown_z)), "shielded": shielded / max(decisions, 1),
            "toward_first_100": float(np.mean(toward_first)), "toward": float(np.mean(policy.toward))}


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("weights", type=Path, nargs="+", help="actor .safetensors files (uav-train's actors/, "
                                                          "best.safetensors or a shipped policy)")
    ap.add_argument("--noise", type=float, default=0.0, metavar="SIGMA",
                    help="Gaussian noise of this spread on every action before the clip to +-1 (default 0: "
                         "the deterministic policy)")
    args = ap.parse_args(argv)
    if not (np.isfinite(args.noise) and 0.0 <= args.noise <= 5.0):
        print(f"error: --noise: must be a finite spread in [0, 5], got {args.noise}", file=sys.stderr)
        return 2
    for w in args.weights:
        if not w.is_file():
            print(f"error: weights: no such file: {w}", file=sys.stderr)
            return 2
    episodes = episode_set(EvalConfig())
    how = f"noise sigma {args.noise:g} on every action" if args.noise else "deterministic"
    print(f"{len(episodes)} validation episodes each (a-d x instances 0-1 x seeds 0-2, {how}, beta 1)")
    print("| actor | goal % | collision % | left the band above % | below % | mean vertical action "
          "| height at the end m | decisions over the hover threshold by vertical speed alone % "
          "| vertical action flown | decisions shielded % | toward the goal, first 100 / all decisions |")
    print("|---|---|---|---|---|---|---|---|---|---|---|")
    for w in args.weights:
        try:
            r = drift(w, episodes, args.noise)
        except CompanionError as exc:
            print(f"error: {w}: {exc}", file=sys.stderr)
            return 2
        print(f"| {w} | {100 * r['goal']:.1f} | {100 * r['collision']:.1f} | {100 * r['left_above']:.1f} | "
              f"{100 * r['left_below']:.1f} | {r['mean_a_z']:+.3f} | {r['height_end_mean']:.2f} | "
              f"{100 * r['hover_escaped']:.1f} | {r['flown_a_z']:+.3f} | {100 * r['shielded']:.1f} | "
              f"{r['toward_first_100']:+.2f} / {r['toward']:+.2f} |")
    return 0


if __name__ == "__main__":
    sys.exit(main())
