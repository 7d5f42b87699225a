"""The flight path needs neither torch nor the onnx package nor the training stack: the
companion's policy load, uav-eval's in-process chunk for every learned variant and baseline,
uav-bench latency and startup — run in a fresh interpreter in which importing any of them
fails, as on a flight-only install (``tools/install.sh flight``). The training commands and the
torch backend say what to install instead."""

from __future__ import annotations

import subprocess
import sys

import pytest

BLOCK = """
import importlib.abc, sys
HEAVY = {"torch", "onnx", "stable_baselines3", "sb3_contrib", "tensorboard", "ml_dtypes"}
class _Blocked(importlib.abc.MetaPathFinder):
    def find_spec(self, name, path=None, target=None):
        if name.split(".")[0] in HEAVY:
            raise ModuleNotFoundError(f"No module named {name!r} (blocked: a flight-only install)", name=name)
        return None
sys.meta_path.insert(0, _Blocked())
"""

FLIGHT = BLOCK + """
from companion.service.policy import load_policy
from policies.evaluation.bench import bench_latency
from policies.evaluation.runs import _inprocess_chunk, load_methods

runner = load_policy("proposed")
load_methods(["proposed", "ppo", "no-lstm", "no-stack", "no-shield", "goal-shield", "apf", "rrt-dwa"], None)
for backend in ("sparse", "onnx", "auto"):
    load_policy("proposed", backend=backend)
rows = _inprocess_chunk("proposed", "a", 0, [0], None)
lat = bench_latency(None, "sparse-int16", 60, 0)
heavy = sorted(m for m in HEAVY if m in sys.modules)
print(runner.backend, rows[0].outcome, lat["backend"], lat["threads"], heavy)
"""

REFUSALS = BLOCK + """
from companion.core.errors import PolicyLoadError
from policies.commands.cli_guard import pretrain, train
from policies.runtime.runner import PolicyRunner

assert train() == 2 and pretrain() == 2
try:
    PolicyRunner.load(backend="torch")
except PolicyLoadError as exc:
    print("refused:", exc)
"""


def _run(code: str) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=300, check=False)


@pytest.mark.slow
def test_flight_path_runs_without_torch_onnx_or_sb3() -> None:
    out = _run(FLIGHT)
    assert out.returncode == 0, out.stderr[-3000:]
    backend, outcome, bench_backend, threads, heavy = out.stdout.strip().splitlines()[-1].split(" ", 4)
    assert backend == bench_backend == "sparse-int16" and threads == "1"
    assert outcome in ("goal", "collision", "timeout")
    assert heavy == "[]", heavy


def test_training_commands_and_the_torch_backend_say_what_to_install() -> None:
    out = _run(REFUSALS)
    assert out.returncode == 0, out.stderr[-3000:]
    assert out.stderr.count("needs the training dependencies (torch is not installed): run tools/install.sh") == 2
    assert "refused: the torch backend needs torch" in out.stdout
    assert "tools/install.sh installs torch" in out.stdout


def test_a_missing_package_that_is_not_a_training_one_is_not_hidden() -> None:
    from policies.commands.cli_guard import run_training_command

    with pytest.raises(ModuleNotFoundError):
        run_training_command("policies.no_such_module_xyz", "uav-x")
