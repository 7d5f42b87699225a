"""Rank a uav-train run's kept actors (``evaluation.keep_actors``) on a larger validation set
than the run's own, to pick its best with less noise.

A run validates on ``evaluation.*`` (24 episodes by default): one episode is 4.2 points, and
two actors 8 points apart can swap places by chance. This flies every kept actor (or those
from ``--from-steps`` on) on ``--scenarios`` × ``--instances`` × ``--seeds`` of the same
``validation`` split with the run's own validation code (deterministic, β = 1), and prints
each beside the run's own figure. The test episodes are not touched, so the pick stays a
validation pick.

    .venv/bin/python tools/revalidate.py runs/abl-noguid --instances 0-2 --seeds 0-7 \\
        --from-steps 768000 --workers 2 --json runs/abl-noguid-revalidation.json
"""

from __future__ import annotations

import argparse
import json
import sys
from multiprocessing import get_context
from pathlib import Path
from typing import Any

import torch

from policies.runtime.runner import PolicyRunner
from policies.training.config import TrainConfig
from policies.training.validation import evaluate


def int_range(text: str) -> list[int]:
    """``"0-7"`` or ``"0,2,5"`` → the integers it names."""
    out: list[int] = []
    for part in text.split(","):
        lo, _, hi = part.partition("-")
        try:
            a, b = int(lo), int(hi or lo)
        except ValueError:
            raise argparse.ArgumentTypeError(f"not an integer range: {text!r} (e.g. 0-7 or 0,2,5)") from None
        if a < 0 or b < a:
            raise argparse.ArgumentTypeError(f"not an increasing range of non-negative integers: {text!r}")
        out.extend(range(a, b + 1))
    return out


def _fly(task: tuple[str, list[tuple[str, int, int]], dict[str, Any]]) -> dict[str, Any]:
    path, episodes, opts = task
    torch.set_num_threads(1)
    runner = PolicyRunner.load(Path(path))
    summary = evaluate(runner.actor, episodes, **opts)
    return {"actor": path, "steps": int(runner.metadata.get("training_steps", -1)), **summary.as_dict()}


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(prog="revalidate", description=__doc__.split("\n\n")[0])
    p.add_argument("run", type=Path, help="uav-train run directory with actors/ and evaluations.json")
    p.add_argument("--scenarios", default="a,b,c,d", help="comma list (default: a,b,c,d)")
    p.add_argument("--instances", type=int_range, default=[0, 1, 2], help="e.g. 0-2 (default)")
    p.add_argument("--seeds", type=int_range, default=list(range(8)), help="episode seeds, e.g. 0-7 (default)")
    p.add_argument("--from-steps", type=int, default=0, help="only actors kept at or after this step")
    p.add_argument("--workers", type=int, default=2, help="processes, one actor each (default 2)")
    p.add_argument("--json", type=Path, help="write the rows here")
    args = p.parse_args(argv)
    try:
        cfg = TrainConfig.model_validate_json((args.run / "config.json").read_text())
        own = {int(e["steps"]): e["success_rate"]
               for e in json.loads((args.run / "evaluations.json").read_text())}
    except (OSError, ValueError) as exc:
        print(f"revalidate: run: {exc}", file=sys.stderr)
        return 2
    actors = sorted((args.run / "actors").glob("actor_*.safetensors"))
    actors = [a for a in actors if int(a.stem.split("_")[1]) >= args.from_steps]
    if not actors:
        print(f"revalidate: no kept actors in {args.run / 'actors'} from step {args.from_steps} "
              f"(the run needs evaluation.keep_actors = true)", file=sys.stderr)
        return 2
    if args.workers < 1:
        print("revalidate: --workers must be at least 1", file=sys.stderr)
        return 2
    episodes = [(s, i, k) for s in args.scenarios.split(",") for i in args.instances for k in args.seeds]
    opts = cfg.validation_options()
    tasks = [(str(a), episodes, opts) for a in actors]
    if args.workers == 1:
        rows = [_fly(t) for t in tasks]
    else:
        with get_context("forkserver").Pool(min(args.workers, len(tasks))) as pool:
            rows = pool.map(_fly, tasks, chunksize=1)
    rows.sort(key=lambda r: r["steps"])
    n_own = cfg.evaluation.n_episodes
    best_file = cfg.resolved_export_path(args.run).with_suffix(".json")
    best_own = json.loads(best_file.read_text()).get("training_steps") if best_file.is_file() else None
    best_new = max(rows, key=lambda r: r["success_rate"])["steps"]
    print(f"| steps | the run's validation ({n_own} episodes) goal % | {len(episodes)} validation episodes: "
          f"goal / collision / timeout % |")
    print("|---|---|---|")
    for r in rows:
        mark = (" (the run's best)" if r["steps"] == best_own else "") + (" **(best here)**" if r["steps"] == best_new else "")
        o = own.get(r["steps"])
        print(f"| {r['steps']:,}{mark} | {'' if o is None else f'{100 * o:.1f}'} | "
              f"{100 * r['success_rate']:.1f} / {100 * r['collision_rate']:.1f} / {100 * r['timeout_rate']:.1f} |")
    if args.json:
        args.json.write_text(json.dumps({"run": str(args.run), "episodes": len(episodes), "rows": rows}, indent=1) + "\n")
    return 0


if __name__ == "__main__":
    sys.exit(main())
