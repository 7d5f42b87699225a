"""``uav-pretrain``: DAgger warm start of the CNN-LSTM actor-critic from a scripted expert
(:mod:`policies.training.imitation`; its doc is the command's ``--help`` epilog)."""

from __future__ import annotations

import json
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
                               epilog=imitation.__doc__.split("\n\n", 1)[1])  # (the description is its first paragraph)
    p.add_argument("--config", type=Path, help="TOML file with PretrainConfig fields (default: PretrainConfig's own defaults)")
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
        with cli_args.stop_on_sigterm():
            rounds = pretrain(cfg, args.out, train_cfg)
    except (ConfigError, PolicyLoadError) as exc:
        print(f"uav-pretrain: {exc}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print(_stopped_message(args.out, len(cfg.steps_per_round)), file=sys.stderr)
        return 130
    last = rounds[-1] if rounds else {}
    val = last.get("validation")
    if val:
        print(f"validation success={val['success_rate']:.3f} collision={val['collision_rate']:.3f} "
              f"timeout={val['timeout_rate']:.3f}")
    print(f"resume dir: {args.out / 'resume'}  (continue: uav-train --resume {args.out / 'resume'})")
    return 0


def _stopped_message(out: Path, n_rounds: int) -> str:
    """What a stopped run kept: every finished round rewrites ``rounds.json``, the actor and the
    resume directory; the round in progress is lost."""
    try:
        done = len(json.loads((out / "rounds.json").read_text()))
    except (OSError, ValueError):
        done = 0
    if done == 0:
        return (f"uav-pretrain: stopped in round 1 of {n_rounds}; nothing kept but {out / 'config.json'} "
                f"(a round's data, actor and resume state are written when it finishes)")
    return (f"uav-pretrain: stopped in round {done + 1} of {n_rounds}; kept the {done} finished round(s) in {out}: "
            f"{out / 'pretrain.safetensors'}, {out / 'rounds.json'} and {out / 'resume'} "
            f"(continue: uav-train --resume {out / 'resume'})")


if __name__ == "__main__":
    sys.exit(main())
