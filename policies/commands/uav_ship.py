"""``uav-ship``: make a fine-tuning run's best actor the shipped ``policies/weights/<variant>.*``
(:mod:`policies.training.ship`; its module doc is the command's ``--help``)."""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from companion.core import cli_args
from companion.core.errors import PolicyLoadError
from policies.training import ship as ship_mod
from policies.training.ship import ship

FINETUNED = ("warm start fine-tuned by PPO with the shield and its reward in the loop (uav-train); best of the "
             "run by the validation set")
FROM_SCRATCH = ("RecurrentPPO from random initialisation (no teacher, no DAgger, no warm start) with the curriculum, "
                "the goal guidance and the shield and its reward in the loop (uav-train); best of the run by the "
                "validation set")


def main(argv: list[str] | None = None) -> int:
    p = cli_args.ArgumentParser(prog="uav-ship", description=ship_mod.__doc__.split("\n\n")[0],
                                formatter_class=argparse.RawDescriptionHelpFormatter,
                                epilog=ship_mod.__doc__.split("\n\n", 1)[1])  # (the description is its first paragraph)
    p.add_argument("--run", type=Path, required=True, help="uav-train run directory (its best.safetensors)")
    p.add_argument("--actor", type=Path,
                   help="ship this actor of the run's kept ones (RUN/actors/, e.g. picked by tools/revalidate.py) "
                        "in place of its best.safetensors (default: RUN/best.safetensors)")
    p.add_argument("--to", type=Path, help="default: policies/weights/<the run's variant>.safetensors")
    p.add_argument("--warm-start", type=Path, help="the uav-pretrain directory the run resumed (its rounds.json), recorded as the critic fit in the metadata (default: none, no critic_fit record)")
    p.add_argument("--command", dest="commands", action="append", default=[],
                   help="a command that reproduces the weights, in order; repeatable")
    p.add_argument("--from-scratch", action="store_true",
                   help="the run trained from random initialisation: recorded as training.warm_start null "
                        "(no --warm-start; default: a fine-tuning run)")
    p.add_argument("--method", default=None,
                   help="how the weights were trained, as recorded in the metadata's training.method "
                        f"(default: {FINETUNED!r}, or with --from-scratch {FROM_SCRATCH!r})")
    args = p.parse_args(argv)
    method = args.method or (FROM_SCRATCH if args.from_scratch else FINETUNED)
    try:
        to, meta = ship(args.run, args.to, args.warm_start, args.commands, method, args.from_scratch,
                         args.actor)
    except PolicyLoadError as exc:
        print(f"uav-ship: {exc}", file=sys.stderr)
        return 2
    print(f"shipped {to} variant={meta['variant']} ppo_steps={meta['training']['ppo_steps']} "
          f"validation={meta['evaluation'].get('success_rate')}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
