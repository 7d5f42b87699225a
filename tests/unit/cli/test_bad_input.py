"""Bad input on the command line of the policies' commands: exit 2, one line naming the flag,
no traceback, checked before any episode is flown or any training starts."""

from __future__ import annotations

from collections.abc import Callable

import pytest

from policies import bench, episode, eval_cli, imitation, plots, ship, train

from .refusal import assert_refused

BINARY = b"\x00\x01\x02\xffnot text"


@pytest.fixture(scope="module")
def files(tmp_path_factory: pytest.TempPathFactory) -> dict[str, str]:
    root = tmp_path_factory.mktemp("bad-input")
    binary = root / "binary.bin"
    binary.write_bytes(BINARY)
    a_file = root / "a-file"
    a_file.write_text("x\n")
    return {"binary": str(binary), "dir": str(root), "file": str(a_file),
            "missing": str(root / "missing" / "nothing.here"), "under_file": str(a_file / "x.json")}


EVAL_ONE = ["--methods", "goal-shield", "--scenarios", "a", "--instances", "1", "--episodes", "1", "--no-progress"]

#: (command, its main, argv with {placeholders}, the flag the message must name)
CASES: list[tuple[str, Callable, list[str], str]] = [
    ("uav-eval", eval_cli.main, ["--methods", "nope"], "--methods"),
    ("uav-eval", eval_cli.main, ["--scenarios", "zz", "--episodes", "1", "--instances", "1"], "--scenarios"),
    ("uav-eval", eval_cli.main, ["--episodes", "0"], "--episodes"),
    ("uav-eval", eval_cli.main, ["--episodes", "-3"], "--episodes"),
    ("uav-eval", eval_cli.main, ["--instances", "x"], "--instances"),
    ("uav-eval", eval_cli.main, ["--workers", "0"], "--workers"),
    ("uav-eval", eval_cli.main, ["--weights", "{missing}"], "--methods"),
    ("uav-eval", eval_cli.main, [*EVAL_ONE, "--out", "{file}"], "--out"),
    ("uav-eval", eval_cli.main, [*EVAL_ONE, "--out", "{under_file}"], "--out"),
    ("uav-eval", eval_cli.main, [*EVAL_ONE, "--json", "{dir}"], "--json"),
    ("uav-eval", eval_cli.main, [*EVAL_ONE, "--json", "{under_file}"], "--json"),
    ("uav-eval", eval_cli.main, ["--from-csv", "{missing}"], "--from-csv"),
    ("uav-eval", eval_cli.main, ["--from-csv", "{binary}"], "--from-csv"),
    ("uav-eval", eval_cli.main, ["--from-csv", "{dir}"], "--from-csv"),
    ("uav-eval", eval_cli.main, ["--lidar-noise", "nan"], "--lidar-noise"),
    ("uav-eval", eval_cli.main, ["--lidar-dropout", "1.5"], "--lidar-dropout"),
    ("uav-eval", eval_cli.main, ["--lidar-invalid", "inf"], "--lidar-invalid"),
    ("uav-eval", eval_cli.main, ["--control-delay-ms", "-1"], "--control-delay-ms"),
    ("uav-eval", eval_cli.main, ["--transport", "carrier-pigeon"], "--transport"),
    ("uav-episode", episode.main, ["--scenario", "zz"], "scenario"),
    ("uav-episode", episode.main, ["--policy", "nope"], "--policy"),
    ("uav-episode", episode.main, ["--policy", "proposed", "--weights", "{missing}"], "weights"),
    ("uav-episode", episode.main, ["--episodes", "0"], "--episodes"),
    ("uav-episode", episode.main, ["--log-level", "LOUD"], "--log-level"),
    ("uav-episode", episode.main, ["--scenario", "empty", "--json", "{under_file}"], "--json"),
    ("uav-train", train.main, ["--config", "{missing}", "--describe"], "config"),
    ("uav-train", train.main, ["--config", "{binary}", "--describe"], "config"),
    ("uav-train", train.main, ["--config", "{dir}", "--describe"], "config"),
    ("uav-train", train.main, ["--resume", "{missing}"], "resume"),
    ("uav-train", train.main, ["--log-level", "LOUD", "--describe"], "--log-level"),
    ("uav-train", train.main, ["--set", "total_timesteps=nan", "--describe"], "total_timesteps"),
    ("uav-train", train.main, ["--set", "no_such_key=1", "--describe"], "no_such_key"),
    ("uav-train", train.main, ["--set", "learning_rate=inf", "--describe"], "learning_rate"),
    ("uav-train", train.main, ["--out", "{under_file}", "--set", "total_timesteps=16"], "--out"),
    ("uav-train", train.main, ["--diagnose-guidance", "2"], "--diagnose-guidance"),
    ("uav-pretrain", imitation.main, ["--config", "{missing}"], "config"),
    ("uav-pretrain", imitation.main, ["--config", "{dir}"], "config"),
    ("uav-pretrain", imitation.main, ["--log-level", "LOUD"], "--log-level"),
    ("uav-pretrain", imitation.main, ["--out", "{under_file}"], "--out"),
    ("uav-ship", ship.main, ["--run", "{missing}"], "{missing}"),
    ("uav-plot", plots.main, ["training", "--logs", "{missing}", "--out", "{dir}/x.png"], "{missing}"),
    ("uav-plot", plots.main, ["bars", "--summary", "{binary}", "--out", "{dir}/x.png"], "{binary}"),
    ("uav-plot", plots.main, ["trajectories", "--scenario", "zz", "--out", "{dir}/x.png"], "scenario"),
    ("uav-plot", plots.main, ["bars", "--summary", "{binary}", "--out", "{under_file}"], "--out"),
    ("uav-plot", plots.main, ["checkpoints", "--actors", "{missing}", "--out", "{dir}/x.png"], "--actors"),
    ("uav-plot", plots.main, ["checkpoints", "--actors", "{dir}", "--count", "x", "--out", "{dir}/x.png"],
     "--count"),
    ("uav-bench", bench.main, ["env", "--scenario", "zz"], "--scenario"),
    ("uav-bench", bench.main, ["env", "--steps", "0"], "--steps"),
    ("uav-bench", bench.main, ["latency", "--weights", "{missing}"], "--weights"),
    ("uav-bench", bench.main, ["latency", "--decisions", "0"], "--decisions"),
    ("uav-bench", bench.main, ["env", "--steps", "10", "--json", "{under_file}"], "--json"),
    ("uav-bench", bench.main, ["scaling", "--workers", "x"], "--workers"),
    ("uav-bench", bench.main, ["train", "--updates", "0"], "--updates"),
]


@pytest.mark.parametrize("name, entry, argv, flag", CASES, ids=[f"{c[0]} {' '.join(c[2])}" for c in CASES])
def test_bad_input_exits_2_naming_the_flag(name: str, entry: Callable, argv: list[str], flag: str,
                                           files: dict[str, str], capsys: pytest.CaptureFixture[str]) -> None:
    assert_refused(entry, [a.format(**files) for a in argv], flag.format(**files), capsys)


def test_the_matrix_is_large_enough() -> None:
    assert len(CASES) >= 40 and len({c[0] for c in CASES}) == 7
