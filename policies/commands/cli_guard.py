"""Entry points of the commands that need the training dependencies (torch, Stable-Baselines3,
TensorBoard): on a flight-only install (``tools/install.sh flight``: the companion, uav-sim,
uav-eval and the benchmarks, no torch) they say what to install instead of a traceback."""

from __future__ import annotations

import importlib
import importlib.util
import sys

#: the top-level packages of pyproject's ``train`` extra
TRAINING_PACKAGES = frozenset({"torch", "stable_baselines3", "sb3_contrib", "tensorboard", "onnx"})


def run_training_command(module: str, name: str, packages: frozenset[str] = TRAINING_PACKAGES) -> int:
    """``module.main()``, or exit status 2 with an install hint if importing it needs one of
    ``packages`` that is not installed."""
    try:
        mod = importlib.import_module(module)
    except ModuleNotFoundError as exc:
        missing = (exc.name or "").split(".")[0]
        if missing not in packages:
            raise
        return _refuse(name, missing)
    return int(mod.main() or 0)


def _refuse(name: str, missing: str) -> int:
    print(f"{name}: needs the training dependencies ({missing} is not installed): run tools/install.sh, "
          f"or pip install -e '.[train]' with torch==2.13.0", file=sys.stderr)
    return 2


def require_training(name: str, packages: tuple[str, ...] = ("torch", "stable_baselines3", "sb3_contrib")
                     ) -> int | None:
    """None when ``packages`` import; else the install hint printed and exit status 2."""
    for pkg in packages:
        if importlib.util.find_spec(pkg) is None:
            return _refuse(name, pkg)
    return None


def train() -> int:
    return run_training_command("policies.commands.uav_train", "uav-train")


def pretrain() -> int:
    return run_training_command("policies.commands.uav_pretrain", "uav-pretrain")
