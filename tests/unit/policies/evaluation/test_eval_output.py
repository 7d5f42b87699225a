"""What uav-eval shows a reader: --json - alone on stdout, summary.md per transport, real defaults."""

from __future__ import annotations

import csv
import io
import json
import subprocess
import sys
from dataclasses import asdict
from pathlib import Path

import pytest

from policies.commands.uav_eval import main
from policies.evaluation.report import markdown_table, mcnemar_line, mcnemar_rows, summarize, write_rows
from policies.evaluation.runs import Row


def _rows() -> list[Row]:
    out = []
    for transport in ("inprocess", "mavlink"):
        for seed, outcome in enumerate(["goal", "goal", "collision", "goal"]):
            out.append(Row("m", transport, "a", 0, seed, outcome, 8.0, 300, 2, 0.5))
        out.append(Row("m", transport, "b", 0, 0, "timeout" if transport == "mavlink" else "goal", 9.0, 1000, 0, 0.5))
    return out


def test_summary_md_has_a_transport_column_and_an_average_per_transport() -> None:
    md = markdown_table(summarize(_rows()))
    header = md.splitlines()[0]
    assert header.startswith("| scenario | method | transport | episodes |")
    averages = [line for line in md.splitlines() if line.startswith("| **average**")]
    assert len(averages) == 2  # one per (method, transport), never mixed
    assert any("| inprocess |" in a and "**87.50**" in a for a in averages)  # (75 + 100) / 2
    assert any("| mavlink |" in a and "**37.50**" in a for a in averages)  # (75 + 0) / 2
    assert "±" not in md  # one instance: no spread to show


def test_average_of_no_successes_has_no_warning() -> None:
    rows = [Row("m", "inprocess", "a", 0, 0, "collision", 3.0, 100, 0, 0.5)]
    with warnings_as_errors():
        md = markdown_table(summarize(rows))
    assert "| nan |" in md


class warnings_as_errors:  # noqa: N801 - a context manager named for what it does
    def __enter__(self) -> None:
        import warnings

        self._ctx = warnings.catch_warnings()
        self._ctx.__enter__()
        warnings.simplefilter("error")

    def __exit__(self, *exc: object) -> None:
        self._ctx.__exit__(*exc)


def test_mcnemar_line_says_what_the_counts_are() -> None:
    rows = [Row("x", "inprocess", "a", 0, s, "goal", 8.0, 1, 0, 0.1) for s in range(5)]
    rows += [Row("y", "inprocess", "a", 0, s, "goal" if s else "collision", 8.0, 1, 0, 0.1) for s in range(5)]
    (t,) = mcnemar_rows(rows)
    line = mcnemar_line(t)
    assert "of 5 matched episodes only x reached the goal in 1, only y in 0" in line


def test_json_to_stdout_is_one_document_and_nothing_else(tmp_path: Path,
                                                          capsys: pytest.CaptureFixture[str]) -> None:
    csv_path = tmp_path / "episodes.csv"
    write_rows(csv_path, _rows())
    out = io.StringIO()
    assert main(["--from-csv", str(csv_path), "--json", "-", "--no-progress"], out=out) == 0
    doc = json.loads(out.getvalue())  # the whole of stdout parses
    assert {r["transport"] for r in doc["summary"]} == {"inprocess", "mavlink"} and doc["agreement"]
    err = capsys.readouterr().err
    assert "agreement m a" in err and "transport" in err  # the tables went to stderr


def test_help_shows_real_defaults() -> None:
    text = subprocess.run([sys.executable, "-m", "policies.commands.uav_eval", "--help"], capture_output=True,
                          text=True, check=True).stdout
    flat = " ".join(text.split())
    assert "(default: a,b,c,d)" in flat and "(default: 100)" in flat and "(default: 3)" in flat
    assert "(default: None)" not in flat


def test_uav_episode_json_to_stdout_is_one_document(capsys: pytest.CaptureFixture[str]) -> None:
    from policies.commands.uav_episode import main as episode_main

    out = io.StringIO()
    assert episode_main(["--scenario", "empty", "--episode-seed", "0", "--json", "-"], out=out) == 0
    doc = json.loads(out.getvalue())
    assert doc["episodes"][0]["outcome"] == "goal"
    assert "outcome=goal" in capsys.readouterr().err
    with pytest.raises(SystemExit) as exc:
        episode_main(["--log-level", "LOUD"])
    assert exc.value.code == 2 and "--log-level" in capsys.readouterr().err


@pytest.mark.slow
def test_controller_option_labels_the_rows_and_reaches_the_env(tmp_path: Path) -> None:
    out = io.StringIO()
    args = ["--methods", "goal-shield", "--scenarios", "a", "--instances", "1", "--episodes", "2",
            "--workers", "1", "--no-progress", "--json", "-"]
    assert main([*args, "--controller", "dsl-pid"], out=out) == 0
    (dsl,) = json.loads(out.getvalue())
    assert dsl["method"] == "goal-shield@dsl-pid" and dsl["controller"] == "dsl-pid"
    out = io.StringIO()
    assert main(args, out=out) == 0
    (cas,) = json.loads(out.getvalue())
    assert cas["method"] == "goal-shield" and cas["controller"] == "cascaded"
    assert dsl["path_length_m"] != cas["path_length_m"]  # another vehicle flew the same episodes


@pytest.mark.parametrize("module", ["simulator.commands.uav_sim", "companion.commands.companion", "policies.commands.uav_eval"])
def test_help_never_prints_a_none_default(module: str) -> None:
    text = subprocess.run([sys.executable, "-m", module, "--help"], capture_output=True, text=True,
                          check=True).stdout
    assert "(default: None)" not in text and "(default: False)" not in text


def test_doctor_help_states_its_description_once_and_companion_help_names_doctor() -> None:
    doctor = subprocess.run([sys.executable, "-m", "companion.commands.companion", "doctor", "--help"], capture_output=True,
                            text=True, check=True).stdout
    assert doctor.count("is this autopilot link") == 1
    comp = subprocess.run([sys.executable, "-m", "companion.commands.companion", "--help"], capture_output=True, text=True,
                          check=True).stdout
    assert "companion doctor" in comp


def test_collisions_are_reported_by_what_they_hit_and_survive_the_csv(tmp_path: Path) -> None:
    from policies.evaluation.report import read_rows

    rows = [Row("m", "inprocess", "a", 0, s, "collision", 3.0, 100, 0, 0.5, 0.0, kind)
            for s, kind in enumerate(["altitude", "altitude", "obstacle"])]
    rows += [Row("m", "inprocess", "b", 0, 0, "goal", 8.0, 300, 0, 0.5, 0.0)]  # NaN would not compare equal
    path = tmp_path / "episodes.csv"
    with open(path, "w", newline="") as f:
        w = csv.DictWriter(f, fieldnames=list(asdict(rows[0])))
        w.writeheader()
        w.writerows(asdict(r) for r in rows)
    assert read_rows([path]) == rows
    summary = summarize(rows)
    assert {s["scenario"]: s["collision_kinds"] for s in summary} == {
        "a": {"altitude": 2 / 3, "obstacle": 1 / 3}, "b": {}}
    md = markdown_table(summary)
    assert "collisions of m (inprocess), by what they hit, of its 4 episodes: altitude 50.00 %, obstacle 25.00 %" in md
    old = tmp_path / "old.csv"  # a CSV written before the column existed
    old.write_text("\n".join(",".join(line.split(",")[:-1]) for line in path.read_text().splitlines()) + "\n")
    assert {r.collision_kind for r in read_rows([old]) if r.outcome == "collision"} == {""}
    assert summarize(read_rows([old]))[0]["collision_kinds"] == {"unknown": 1.0}


def test_an_episode_that_leaves_the_band_records_the_altitude_kind() -> None:
    import numpy as np

    from policies.evaluation.rollout import run_episode
    from simulator.world.env import UAVNavEnv

    class Climb:
        name = "climb"

        def reset(self) -> None:
            pass

        def act(self, obs: dict) -> np.ndarray:
            return np.array([0.0, 0.0, 1.0], np.float32)

    env = UAVNavEnv(scenario="empty", split="test")
    r = run_episode(env, Climb(), 0, 0)
    env.close()
    assert (r.outcome, r.collision_kind) == ("collision", "altitude")


def test_a_second_uav_eval_on_the_same_out_is_refused_while_the_first_runs(
        tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    from companion.core.cli_args import DirectoryHold

    csv_path = tmp_path / "episodes.csv"
    write_rows(csv_path, _rows())
    out_dir = tmp_path / "out"
    out_dir.mkdir()
    (out_dir / "summary.md").write_text("the first run's\n")
    # another process holds it, as a first uav-eval still running would
    holder = subprocess.Popen([sys.executable, "-c", (
        "import sys; from pathlib import Path; from companion.core.cli_args import DirectoryHold; "
        f"h = DirectoryHold(Path({str(out_dir)!r}), '--out'); print('held', flush=True); sys.stdin.read()")],
        stdin=subprocess.PIPE, stdout=subprocess.PIPE, text=True)
    try:
        assert holder.stdout is not None and holder.stdout.readline().strip() == "held"
        args = ["--from-csv", str(csv_path), "--out", str(out_dir), "--no-progress"]
        assert main(args, out=io.StringIO()) == 2
        err = capsys.readouterr().err
        assert "--out" in err and "being written by another command" in err
        assert (out_dir / "summary.md").read_text() == "the first run's\n"  # nothing overwritten
    finally:
        holder.communicate("")
    assert main(args, out=io.StringIO()) == 0  # released when that process ended
    assert (out_dir / "summary.md").read_text() != "the first run's\n"
    hold = DirectoryHold(out_dir, "--out")  # and this one's own hold was released when main returned
    hold.release()
