"""Average the weights of several actors of one network into one actor (a "model soup",
Wortsman et al. 2022; within one run's late checkpoints, stochastic weight averaging).

Runs fine-tuned from the same start, or one run's last checkpoints at a small learning rate,
stay close in weight space, and the element-wise mean of their parameters is often a policy
at least as good as the runs it comes from. Each actor is loaded as a policy is
(:meth:`~policies.runtime.runner.PolicyRunner.load`: metadata, SHA-256, network, observation
version checked); they must share one network. The mean is written with
:func:`~policies.training.export.export_actor`, its metadata naming every source (path, SHA-256,
steps) under ``averaged_from``, and loaded back before the command succeeds.

    .venv/bin/python tools/average_actors.py runs/ft-held/best.safetensors \\
        runs/ft-held-s1/best.safetensors runs/ft-held-s2/best.safetensors --out runs/soup.safetensors
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import numpy as np
import torch

from companion.core.errors import PolicyLoadError
from policies.net.network import ActorNet
from policies.runtime.runner import PolicyRunner
from policies.training.export import export_actor


def average(paths: list[Path], out: Path) -> Path:
    """The mean of ``paths``' actors written to ``out`` (+ .json); PolicyLoadError on a source
    that does not load or whose network differs from the first's."""
    runners = [PolicyRunner.load(p) for p in paths]
    spec = runners[0].spec
    for path, runner in zip(paths[1:], runners[1:], strict=True):
        if runner.spec != spec:
            raise PolicyLoadError(f"{path}: network {runner.spec.as_dict()} differs from {paths[0]}'s "
                                  f"{spec.as_dict()}")
    names = runners[0].weights.tensors
    mean = {k: np.mean([r.weights.tensors[k] for r in runners], axis=0, dtype=np.float64) for k in names}
    actor = ActorNet(spec)
    actor.load_state_dict({k: torch.from_numpy(v.astype(np.float32)) for k, v in mean.items()})
    sources = [{"path": str(p), "sha256": r.metadata.get("sha256"), "training_steps": r.metadata.get("training_steps")}
               for p, r in zip(paths, runners, strict=True)]
    steps = max(int(s["training_steps"] or 0) for s in sources)
    export_actor(actor, out, training_steps=steps, extra={"averaged_from": sources})
    PolicyRunner.load(out)  # the written file loads as any shipped policy
    return out


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0],
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("actors", nargs="+", type=Path, help="actor .safetensors files (each with its .json)")
    ap.add_argument("--out", type=Path, required=True, help="the averaged actor's .safetensors path")
    args = ap.parse_args(argv)
    if len(args.actors) < 2:
        print("average_actors: give at least two actors to average", file=sys.stderr)
        return 2
    if args.out.suffix != ".safetensors":
        print(f"average_actors: --out {args.out}: must end in .safetensors", file=sys.stderr)
        return 2
    if any(p.resolve() == args.out.resolve() for p in args.actors):
        print(f"average_actors: --out {args.out} is one of the sources", file=sys.stderr)
        return 2
    try:
        average(args.actors, args.out)
    except PolicyLoadError as exc:
        print(f"average_actors: {exc}", file=sys.stderr)
        return 2
    print(f"{args.out}: the mean of {len(args.actors)} actors")
    return 0


if __name__ == "__main__":
    sys.exit(main())
