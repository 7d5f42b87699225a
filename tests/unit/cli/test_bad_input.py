"""Bad input on the command line of the policies' commands: exit 2, one line naming the flag,
no traceback, checked before any episode is flown or any training starts."""

from __future__ import annotations

from collections.abc import Callable

import pytest

from policies.commands import uav_bench, uav_episode, uav_eval, uav_plot, uav_pretrain, uav_ship, uav_train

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
    ("uav-eval", uav_eval.main, ["--methods", "nope"], "--methods"),
    ("uav-eval", uav_eval.main, ["--scenarios", "zz", "--episodes", "1", "--instances", "1"], "--scenarios"),
    ("uav-eval", uav_eval.main, ["--episodes", "0"], "--episodes"),
    ("uav-eval", uav_eval.main, ["--methods", "goal-shield", "--sampled", "--episodes", "1"], "--sampled"),
    ("uav-eval", uav_eval.main, ["--methods", "proposed", "--sampled", "--transport", "mavlink", "--episodes", "1"],
     "--sampled"),
    ("uav-eval", uav_eval.main, ["--episodes", "-3"], "--episodes"),
    ("uav-eval", uav_eval.main, ["--instances", "x"], "--instances"),
    ("uav-eval", uav_eval.main, ["--workers", "0"], "--workers"),
    ("uav-eval", uav_eval.main, ["--weights", "{missing}"], "--weights"),
    ("uav-eval", uav_eval.main, [*EVAL_ONE, "--out", "{file}"], "--out"),
    ("uav-eval", uav_eval.main, [*EVAL_ONE, "--out", "{under_file}"], "--out"),
    ("uav-eval", uav_eval.main, [*EVAL_ONE, "--json", "{dir}"], "--json"),
    ("uav-eval", uav_eval.main, [*EVAL_ONE, "--json", "{under_file}"], "--json"),
    ("uav-eval", uav_eval.main, ["--from-csv", "{missing}"], "--from-csv"),
    ("uav-eval", uav_eval.main, ["--from-csv", "{binary}"], "--from-csv"),
    ("uav-eval", uav_eval.main, ["--from-csv", "{dir}"], "--from-csv"),
    ("uav-eval", uav_eval.main, ["--lidar-noise", "nan"], "--lidar-noise"),
    ("uav-eval", uav_eval.main, ["--lidar-dropout", "1.5"], "--lidar-dropout"),
    ("uav-eval", uav_eval.main, ["--lidar-invalid", "inf"], "--lidar-invalid"),
    ("uav-eval", uav_eval.main, ["--control-delay-ms", "-1"], "--control-delay-ms"),
    ("uav-eval", uav_eval.main, ["--transport", "carrier-pigeon"], "--transport"),
    ("uav-eval", uav_eval.main, ["--shield-closing-horizon", "nan"], "--shield-closing-horizon"),
    ("uav-eval", uav_eval.main, ["--shield-closing-horizon", "3"], "--shield-closing-horizon"),
    ("uav-eval", uav_eval.main, ["--shield-repulsion", "-0.5"], "--shield-repulsion"),
    ("uav-eval", uav_eval.main, [*EVAL_ONE, "--methods", "no-shield", "--shield-repulsion", "0.5"],
     "--shield-repulsion"),
    ("uav-episode", uav_episode.main, ["--scenario", "zz"], "uav-episode: --scenario"),
    ("uav-episode", uav_episode.main, ["--policy", "nope"], "uav-episode: --policy"),
    ("uav-episode", uav_episode.main, ["--policy", "proposed", "--weights", "{missing}"], "weights"),
    ("uav-episode", uav_episode.main, ["--episodes", "0"], "--episodes"),
    ("uav-episode", uav_episode.main, ["--log-level", "LOUD"], "--log-level"),
    ("uav-episode", uav_episode.main, ["--scenario", "empty", "--json", "{under_file}"], "--json"),
    ("uav-train", uav_train.main, ["--config", "{missing}", "--describe"], "config"),
    ("uav-train", uav_train.main, ["--config", "{binary}", "--describe"], "config"),
    ("uav-train", uav_train.main, ["--config", "{dir}", "--describe"], "config"),
    ("uav-train", uav_train.main, ["--resume", "{missing}"], "--resume"),
    ("uav-train", uav_train.main, ["--convert-checkpoint", "{missing}", "--out", "{dir}/ckpt"], "--convert-checkpoint"),
    ("uav-train", uav_train.main, ["--log-level", "LOUD", "--describe"], "--log-level"),
    ("uav-train", uav_train.main, ["--set", "total_timesteps=nan", "--describe"], "total_timesteps"),
    ("uav-train", uav_train.main, ["--set", "no_such_key=1", "--describe"], "no_such_key"),
    ("uav-train", uav_train.main, ["--set", "learning_rate=inf", "--describe"], "learning_rate"),
    ("uav-train", uav_train.main, ["--set", "shield_repulsion=2", "--describe"], "shield_repulsion"),
    ("uav-train", uav_train.main, ["--set", "variant=no-shield", "--set", "shield_closing_horizon_s=0.5",
                                   "--describe"], "shield_closing_horizon_s"),
    ("uav-train", uav_train.main, ["--out", "{under_file}", "--set", "total_timesteps=16"], "--out"),
    ("uav-train", uav_train.main, ["--diagnose-guidance", "2"], "--diagnose-guidance"),
    ("uav-pretrain", uav_pretrain.main, ["--config", "{missing}"], "config"),
    ("uav-pretrain", uav_pretrain.main, ["--config", "{dir}"], "config"),
    ("uav-pretrain", uav_pretrain.main, ["--log-level", "LOUD"], "--log-level"),
    ("uav-pretrain", uav_pretrain.main, ["--out", "{under_file}"], "--out"),
    ("uav-ship", uav_ship.main, ["--run", "{missing}"], "--run"),
    ("uav-ship", uav_ship.main, [], "--run"),
    ("uav-plot", uav_plot.main, ["training", "--logs", "{missing}", "--out", "{dir}/x.png"], "{missing}"),
    ("uav-plot", uav_plot.main, ["bars", "--summary", "{binary}", "--out", "{dir}/x.png"], "{binary}"),
    ("uav-plot", uav_plot.main, ["trajectories", "--scenario", "zz", "--out", "{dir}/x.png"], "--scenario"),
    ("uav-plot", uav_plot.main, ["trajectories", "--methods", "nope", "--out", "{dir}/x.png"], "--methods nope"),
    ("uav-plot", uav_plot.main, ["lidar", "--method", "nope", "--out", "{dir}/x.png"], "--method nope"),
    ("uav-plot", uav_plot.main, ["bars", "--summary", "{binary}", "--out", "{under_file}"], "--out"),
    ("uav-plot", uav_plot.main, ["checkpoints", "--actors", "{missing}", "--out", "{dir}/x.png"], "--actors"),
    ("uav-plot", uav_plot.main, ["checkpoints", "--actors", "{dir}", "--count", "x", "--out", "{dir}/x.png"],
     "--count"),
    ("uav-bench", uav_bench.main, ["env", "--scenario", "zz"], "--scenario"),
    ("uav-bench", uav_bench.main, ["env", "--steps", "0"], "--steps"),
    ("uav-bench", uav_bench.main, ["latency", "--weights", "{missing}"], "--weights"),
    ("uav-bench", uav_bench.main, ["latency", "--decisions", "0"], "--decisions"),
    ("uav-bench", uav_bench.main, ["env", "--steps", "10", "--json", "{under_file}"], "--json"),
    ("uav-bench", uav_bench.main, ["scaling", "--workers", "x"], "--workers"),
    ("uav-bench", uav_bench.main, ["train", "--updates", "0"], "--updates"),
]


@pytest.mark.parametrize("name, entry, argv, flag", CASES, ids=[f"{c[0]} {' '.join(c[2])}" for c in CASES])
def test_bad_input_exits_2_naming_the_flag(name: str, entry: Callable, argv: list[str], flag: str,
                                           files: dict[str, str], capsys: pytest.CaptureFixture[str]) -> None:
    assert_refused(entry, [a.format(**files) for a in argv], flag.format(**files), capsys)


def test_the_matrix_is_large_enough() -> None:
    assert len(CASES) >= 40 and len({c[0] for c in CASES}) == 7


@pytest.mark.parametrize("entry", [uav_pretrain.main, uav_ship.main])
def test_help_prints_the_description_once_and_says_what_pretrain_clones(entry: Callable,
                                                                       capsys: pytest.CaptureFixture[str]) -> None:
    with pytest.raises(SystemExit):
        entry(["--help"])
    text = capsys.readouterr().out
    first = text.split("\n\n")[1].strip()  # the description, after the usage block
    assert text.count(first) == 1, text
    if entry is uav_pretrain.main:
        assert "cost-to-go" in text and "clones the ``goal-shield`` controller" not in text
        assert "epochs_per_round=[1]      " not in text  # an example's continuation line stays a line
    else:
        assert "how the weights were trained" in text  # --method has its help


def test_headless_gui_is_refused_naming_the_display(monkeypatch: pytest.MonkeyPatch,
                                                     capsys: pytest.CaptureFixture[str]) -> None:
    monkeypatch.delenv("DISPLAY", raising=False)
    assert_refused(uav_episode.main, ["--gui", "--episodes", "1"], "--gui: no display (DISPLAY", capsys)


def test_an_unknown_method_names_the_flag_it_came_from(capsys: pytest.CaptureFixture[str]) -> None:
    assert_refused(uav_eval.main, ["--methods", "propsed"], "uav-eval: --methods propsed: unknown policy", capsys)
    capsys.readouterr()
    uav_eval.main(["--methods", "propsed"])
    assert "--policy" not in capsys.readouterr().err  # uav-eval has no --policy


def test_uav_eval_help_lists_its_own_scenarios(capsys: pytest.CaptureFixture[str]) -> None:
    from simulator.world.scenarios import scenario_names

    with pytest.raises(SystemExit):
        uav_eval.main(["--help"])
    text = " ".join(capsys.readouterr().out.split())
    assert "uav-fly --help lists" not in text
    for name in scenario_names():
        assert name in text, name


def test_companion_help_says_what_happens_without_the_optional_limits(capsys: pytest.CaptureFixture[str]) -> None:
    from companion.commands import companion

    with pytest.raises(SystemExit):
        companion.main(["--help"])
    text = " ".join(capsys.readouterr().out.split())
    assert "OFFBOARD (default: no limit)" in text
    assert "decisions.jsonl here (default: no logs are written)" in text
