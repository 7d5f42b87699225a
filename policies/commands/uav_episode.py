"""``uav-episode``: fly episodes in-process and print their outcomes.

    uav-episode --scenario a --episodes 100 --policy goal-shield
    uav-episode --scenario a --instance 0 --episode-seed 7 --policy proposed --gui
"""

from __future__ import annotations

import argparse
import json
import logging
import os
import sys
from typing import TextIO

from companion.core import cli_args
from companion.core.errors import CompanionError
from policies.evaluation.methods import make_policy
from policies.evaluation.rollout import episode_seeds, run_episode, summarize
from simulator.world.env import UAVNavEnv
from simulator.world.scenarios import scenario_names


def _parser() -> argparse.ArgumentParser:
    ap = cli_args.ArgumentParser(prog="uav-episode", description=__doc__)
    ap.add_argument("--scenario", default="a", help=f"one of: {', '.join(scenario_names())}")
    ap.add_argument("--policy", default="goal-shield", help="goal-shield | apf | rrt-dwa | proposed")
    ap.add_argument("--weights", default=None, help="weights file for --policy proposed (default: the shipped policies/weights/proposed.safetensors)")
    ap.add_argument("--instance", type=cli_args.non_negative_int, default=None, help="one instance (default: 0..instances-1)")
    ap.add_argument("--instances", type=cli_args.positive_int, default=1, help="instances 0..N-1 when --instance is not given")
    ap.add_argument("--episode-seed", type=cli_args.non_negative_int, default=None, help="one episode seed (default: seeds 0..--episodes-1 of each instance)")
    ap.add_argument("--episodes", type=cli_args.positive_int, default=1, help="episodes per instance (seeds 0..N-1)")
    ap.add_argument("--split", default="test", choices=["train", "validation", "test"],
                    help="which seeds' episodes")
    ap.add_argument("--no-shield", action="store_true", help="disable the shield (ablation)")
    ap.add_argument("--gui", action="store_true", help="open the PyBullet GUI")
    ap.add_argument("--json", metavar="PATH", help="write per-episode results and the summary as JSON ('-' = stdout) (default: not written)")
    ap.add_argument("--log-level", default="WARNING", type=cli_args.log_level, help="logging level")
    return ap


def main(argv: list[str] | None = None, out: TextIO | None = None) -> int:
    out = out if out is not None else sys.stdout  # looked up per call, not bound at import
    args = _parser().parse_args(argv)
    logging.basicConfig(level=args.log_level, format="%(levelname)s %(name)s %(message)s")
    try:
        if args.json not in (None, "-"):
            cli_args.output_file(args.json, "--json")
        try:
            policy = make_policy(args.policy, args.weights)
        except CompanionError as exc:
            raise CompanionError(f"--policy: {exc}") from exc
        frame_stack = policy.frames == 2
        from simulator.world.scenarios import scenario_names

        if args.scenario not in scenario_names():
            raise CompanionError(f"--scenario: unknown scenario {args.scenario!r}; known: {', '.join(scenario_names())}")
        if args.gui and sys.platform.startswith("linux") and not os.environ.get("DISPLAY"):
            raise CompanionError("--gui: no display (DISPLAY is not set); PyBullet's GUI needs an X server")
        from policies.runtime.runner import trained_shield

        # a network flies the shield it was trained with (docs/design.md §7)
        shield_kw = {} if args.no_shield else trained_shield(getattr(policy, "metadata", None))
        env = UAVNavEnv(scenario=args.scenario, split=args.split, shield=not args.no_shield,
                        gui=args.gui, frame_stack=frame_stack, **shield_kw)
    except CompanionError as exc:
        print(f"uav-episode: {exc}", file=sys.stderr)
        return 2
    if args.episode_seed is not None:
        seeds = [(args.instance or 0, args.episode_seed)]
    elif args.instance is not None:
        seeds = [(args.instance, e) for e in range(args.episodes)]
    else:
        seeds = episode_seeds(args.instances, args.episodes)
    report = sys.stderr if args.json == "-" else out  # stdout then carries the JSON document alone
    results = []
    try:
        for inst, seed in seeds:
            r = run_episode(env, policy, inst, seed)
            results.append(r)
            if len(seeds) == 1:
                print(f"outcome={r.outcome} scenario={r.scenario} instance={inst} seed={seed} "
                      f"path_m={r.path_length_m:.2f} steps={r.steps} sim_time_s={r.steps / 30:.1f} "
                      f"shield_activations={r.shield_activations}", file=report)
    finally:
        env.close()
    summary = summarize(results)
    if len(seeds) > 1:
        print(f"{'method':12s} {'scenario':9s} {'n':>5s} {'success':>8s} {'collision':>9s} "
              f"{'timeout':>8s} {'path_m':>7s}", file=report)
        print(f"{policy.name:12s} {args.scenario:9s} {summary['episodes']:5d} "
              f"{100 * summary['success_rate']:7.1f}% {100 * summary['collision_rate']:8.1f}% "
              f"{100 * summary['timeout_rate']:7.1f}% {summary['path_length_m']:7.2f}", file=report)
    if args.json:
        payload = json.dumps({"summary": summary, "episodes": [r.as_dict() for r in results]}, indent=2)
        if args.json == "-":
            print(payload, file=out)
        else:
            with open(args.json, "w") as f:
                f.write(payload)
    return 0 if all(r.outcome == "goal" for r in results) or len(results) > 1 else 1


if __name__ == "__main__":
    raise SystemExit(main())
