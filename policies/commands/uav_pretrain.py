"""``uav-pretrain``: DAgger warm start of the CNN-LSTM actor-critic from a scripted expert
(:mod:`policies.training.imitation`; its doc is the command's ``--help`` epilog)."""

from __future__ import annotations

import logging
import sys
from pathlib import Path

from companion.core import cli_args
from companion.core.errors import ConfigError, PolicyLoadError
from policies.training import imitation
from policies.training.imitation import pretrain
from policies.training.pretrain_config import FINETUNE_CONFIG, finetune_config, load_pretrain_config


def main(argv: list[str] | None = None) -> int:
    p = cli_args.ArgumentParser(prog="uav-pretrain", description=imitation.__doc__.split("\n\n")[0],
                               epilog=imitation.__doc__)
    p.add_argument("--config", type=Path, help="TOML file with PretrainConfig fields")
    p.add_argument("--set", dest="overrides", action="append", default=[], metavar="KEY=VALUE",
                   help="override one PretrainConfig field")
    p.add_argument("--train-config", type=Path,
                   help=f"uav-train config the resume directory carries (default {FINETUNE_CONFIG.name})")
    p.add_argument("--out", type=Path, default=Path("runs/pretrain"), help="run directory")
    p.add_argument("--log-level", default="INFO", type=cli_args.log_level, help="logging level")
    args = p.parse_args(argv)
    logging.basicConfig(level=args.log_level, format="%(asctime)s %(levelname)s %(name)s: %(message)s")
    try:
        cli_args.output_dir(args.out, "--out")
        cfg = load_pretrain_config(args.config, args.overrides)
        train_cfg = finetune_config(cfg, args.train_config)
        rounds = pretrain(cfg, args.out, train_cfg)
    except (ConfigError, PolicyLoadError) as exc:
        print(f"uav-pretrain: {exc}", file=sys.stderr)
        return 2
    last = rounds[-1] if rounds else {}
    val = last.get("validation")
    if val:
        print(f"validation success={val['success_rate']:.3f} collision={val['collision_rate']:.3f} "
              f"timeout={val['timeout_rate']:.3f}")
    print(f"resume dir: {args.out / 'resume'}  (continue: uav-train --resume {args.out / 'resume'})")
    return 0


if __name__ == "__main__":
    sys.exit(main())
