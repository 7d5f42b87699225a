"""``uav-train``: RecurrentPPO with the CNN-LSTM policy, curriculum and shield in the loop
(:mod:`policies.training.train`; entry point :func:`policies.commands.cli_guard.train`)."""

from __future__ import annotations

import argparse
import json
import logging
import sys
from pathlib import Path
from typing import Any

from companion.core import cli_args
from companion.core.errors import ConfigError, PolicyLoadError
from policies.net.model import describe
from policies.net.netspec import VARIANTS
from policies.training import train as train_mod
from policies.training.train import resolve_config, train
from policies.training.train_state import convert_checkpoint, read_train_state_meta


def parse_args(argv: list[str] | None) -> argparse.Namespace:
    p = cli_args.ArgumentParser(
        prog="uav-train", description=train_mod.__doc__.split("\n\n")[0],
        epilog="Config keys: see policies/training/config.py (TrainConfig); nested keys use dots.")
    p.add_argument("--config", type=Path, help="TOML file with TrainConfig fields (default: TrainConfig's own defaults)")
    p.add_argument("--set", dest="overrides", action="append", default=[], metavar="KEY=VALUE",
                   help="override one config field, e.g. n_epochs=3 or evaluation.every_updates=2")
    p.add_argument("--variant", choices=VARIANTS, help="network/env variant (same as --set variant=) (default: the config's, proposed)")
    p.add_argument("--out", type=Path,
                   help="run directory (default runs/<variant>-<time>); with --convert-checkpoint "
                        "the resume directory to write, which must not exist or be empty")
    p.add_argument("--resume", type=Path, metavar="CKPT",
                   help="continue from a checkpoint zip or a resume directory (model, optimizer, "
                        "steps, curriculum), e.g. policies/weights/proposed-train (default: start from random initialisation)")
    p.add_argument("--convert-checkpoint", type=Path, metavar="ZIP",
                   help="write the SB3 checkpoint ZIP (+ its .state.json, config from its run's "
                        "config.json) as a pickle-free resume directory at --out, then exit (default: train)")
    p.add_argument("--describe", action="store_true", help="print parameter counts as JSON and exit")
    p.add_argument("--diagnose-gradients", type=int, metavar="N", default=None,
                   help="collect one rollout with the config's fresh model and print, as JSON, the "
                        "actor's and the critic's gradient norms over the shared encoder for N "
                        "minibatches (policies/training/diagnostics.py); no training (default: train)")
    p.add_argument("--diagnose-guidance", metavar="BETA[,BETA...]", default=None,
                   help="fly 8 stage-1 episodes per beta with an untrained policy's actions and print, "
                        "as JSON, what goal guidance alone reaches; no training (default: train)")
    p.add_argument("--no-progress", action="store_true", help="no progress bar")
    p.add_argument("--log-level", default="INFO", type=cli_args.log_level, help="logging level")
    return p.parse_args(argv)



def main(argv: list[str] | None = None) -> int:
    args = parse_args(argv)
    logging.basicConfig(level=args.log_level, format="%(asctime)s %(levelname)s %(name)s: %(message)s")
    try:
        cfg, run_dir = resolve_config(args)
        if args.describe:
            print(json.dumps(describe(cfg.network_spec())))
            return 0
        if args.diagnose_gradients is not None:
            if args.diagnose_gradients < 1:
                raise ConfigError("train: --diagnose-gradients N needs N >= 1")
            from policies.training.diagnostics import gradient_report

            print(json.dumps(gradient_report(cfg, args.diagnose_gradients), indent=1))
            return 0
        if args.diagnose_guidance is not None:
            from policies.training.diagnostics import guided_flight

            try:
                betas = [float(b) for b in args.diagnose_guidance.split(",")]
            except ValueError as exc:
                raise ConfigError(f"train: --diagnose-guidance: {exc}") from exc
            if not all(0.0 <= b <= 1.0 for b in betas):
                raise ConfigError("train: --diagnose-guidance: each beta must lie in [0, 1]")
            print(json.dumps(guided_flight(cfg, betas), indent=1))
            return 0
        if args.convert_checkpoint is not None:
            if run_dir.is_dir() and any(run_dir.iterdir()):  # never overwrite a resume state
                raise ConfigError(f"--out: exists and is not empty: {run_dir}; --convert-checkpoint writes "
                                  "a new folder (remove this one first to replace it)")
            out = convert_checkpoint(args.convert_checkpoint, run_dir, cfg)
            meta = read_train_state_meta(out)
            size = sum(f.stat().st_size for f in out.iterdir())
            print(f"resume dir: {out}  steps={meta['num_timesteps']}  size={size / 2**20:.1f} MiB")
            return 0
        cli_args.output_dir(run_dir, "--out")
        with cli_args.stop_on_sigterm():
            last = train(cfg, run_dir, resume=args.resume, progress=not args.no_progress)
    except (ConfigError, PolicyLoadError) as exc:
        print(f"uav-train: {exc}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print(f"\nuav-train: stopped. {_resume_note(run_dir, cfg)}", file=sys.stderr)
        return 130
    if last:
        print(f"{'steps':>10} {'success':>8} {'collision':>9} {'timeout':>8} {'return':>9}")
        print(f"{last['steps']:>10} {last['success_rate']:>8.3f} {last['collision_rate']:>9.3f} "
              f"{last['timeout_rate']:>8.3f} {last['mean_return']:>9.1f}")
    print(f"run dir: {run_dir}")
    return 0


def _resume_note(run_dir: Path, cfg: Any) -> str:
    """Where a stopped run can continue from (the resume state is written after every update)."""
    resume = run_dir / "resume"
    try:
        steps = read_train_state_meta(resume)["num_timesteps"]
    except Exception:
        return (f"No resume state yet in {resume}: the first is written when this run's first update "
                f"ends, {cfg.rollout_steps:,} steps after it started or resumed.")
    return (f"Resume state of step {steps:,} in {resume}; continue with "
            f"uav-train --resume {resume} --out {run_dir}")


if __name__ == "__main__":
    sys.exit(main())
