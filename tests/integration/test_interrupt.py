"""Stopping a long command: Ctrl-C (SIGINT to the terminal's process group) or SIGTERM stops
``uav-eval`` within seconds, leaves no worker (or flight process) behind and keeps the episodes
it finished."""

from __future__ import annotations

import contextlib
import csv
import json
import os
import signal
import subprocess
import sys
import threading
import time
from pathlib import Path

import pytest

BIN = Path(sys.executable).parent


def _group_alive(pgid: int) -> bool:
    try:
        os.killpg(pgid, 0)
    except ProcessLookupError:
        return False
    return True


def _start_eval(out: Path, transport: str) -> subprocess.Popen[str]:
    return subprocess.Popen(
        [str(BIN / "uav-eval"), "--methods", "goal-shield", "--scenarios", "a", "--instances", "1",
         "--episodes", "40", "--workers", "2", "--transport", transport, "--out", str(out)],
        stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, start_new_session=True)


class _Stderr:
    """Collects a process's stderr on a thread (tqdm redraws with carriage returns, not lines)."""

    def __init__(self, proc: subprocess.Popen[str]) -> None:
        self.text = ""
        self._thread = threading.Thread(target=self._pump, args=(proc,), daemon=True)
        self._thread.start()

    def _pump(self, proc: subprocess.Popen[str]) -> None:
        while chunk := proc.stderr.read(1):
            self.text += chunk

    def done(self) -> str:
        self._thread.join(timeout=10)
        return self.text


def _wait_for_episodes(proc: subprocess.Popen[str], err: _Stderr, n: int, timeout_s: float) -> None:
    """Wait until the progress bar on stderr shows ``n`` finished episodes."""
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        if any(f" {k}/40 " in err.text for k in range(n, 41)):
            return
        if proc.poll() is not None:
            pytest.fail(f"uav-eval ended early: {err.text[-2000:]}")
        time.sleep(0.2)
    pytest.fail(f"no {n} episodes in {timeout_s} s: {err.text[-2000:]}")


@pytest.mark.parametrize(("sig", "transport"), [
    (signal.SIGINT, "inprocess"),
    pytest.param(signal.SIGTERM, "inprocess", marks=pytest.mark.slow),
    pytest.param(signal.SIGINT, "mavlink", marks=pytest.mark.slow),
])
def test_uav_eval_stops_on_interrupt_and_keeps_finished_episodes(tmp_path: Path, sig: int, transport: str) -> None:
    out = tmp_path / "eval"
    proc = _start_eval(out, transport)
    pgid = proc.pid
    stderr = _Stderr(proc)
    try:
        _wait_for_episodes(proc, stderr, 2, timeout_s=240)
        t0 = time.monotonic()
        if sig == signal.SIGINT:
            os.killpg(pgid, signal.SIGINT)  # what a terminal's Ctrl-C does
        else:
            proc.send_signal(signal.SIGTERM)  # kill PID: the parent only
        proc.wait(timeout=30)
        stopped_s = time.monotonic() - t0
        err = stderr.done()
    finally:
        if _group_alive(pgid):
            os.killpg(pgid, signal.SIGKILL)
    assert proc.returncode == 130, err
    assert stopped_s < 15, stopped_s
    assert "Traceback" not in err, err
    assert "uav-eval: interrupted after" in err and "episodes.partial.csv" in err, err
    deadline = time.monotonic() + 10
    while _group_alive(pgid) and time.monotonic() < deadline:  # workers, uav-sim, companion
        time.sleep(0.2)
    assert not _group_alive(pgid), subprocess.run(["ps", "-o", "pid,args", "-g", str(pgid)],
                                                  capture_output=True, text=True).stdout
    with open(out / "episodes.partial.csv", newline="") as f:
        rows = list(csv.DictReader(f))
    assert 2 <= len(rows) < 40
    assert {r["outcome"] for r in rows} <= {"goal", "collision", "timeout", "aborted"}
    assert not (out / "episodes.csv").exists()  # a partial run is not passed off as a whole one


def test_uav_train_stopped_says_where_it_can_continue_from(tmp_path: Path) -> None:
    """Stopped before its first update: no traceback, exit 130, and it says no resume state exists
    yet and when the first is written (the README's resume command would otherwise fail unexplained)."""
    run = tmp_path / "run"
    sets = ["n_envs=2", "rollout_steps=4000", "total_timesteps=8000", "evaluation.every_updates=100",
            'curriculum.stage1_scenario="empty"', "curriculum.stage2_scenarios=[]", "curriculum.stage_ends=[1.0]",
            'curriculum.stage3_scenario="empty"']
    proc = subprocess.Popen([str(BIN / "uav-train"), "--out", str(run), "--no-progress",
                             *[a for s in sets for a in ("--set", s)]],
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, start_new_session=True)
    try:
        deadline = time.monotonic() + 120
        while not (run / "config.json").is_file() and time.monotonic() < deadline:  # training has begun
            time.sleep(0.2)
        time.sleep(2.0)
        os.killpg(proc.pid, signal.SIGINT)
        _, err = proc.communicate(timeout=60)
    finally:
        if _group_alive(proc.pid):
            os.killpg(proc.pid, signal.SIGKILL)
    assert proc.returncode == 130, err
    assert "Traceback" not in err, err
    assert "uav-train: stopped. No resume state yet" in err and "4,000 steps" in err, err


def _wait_for_text(proc: subprocess.Popen[str], err: _Stderr, text: str, timeout_s: float) -> None:
    deadline = time.monotonic() + timeout_s
    while text not in err.text:
        if proc.poll() is not None:
            pytest.fail(f"ended early (rc {proc.returncode}): {err.text[-2000:]}")
        if time.monotonic() > deadline:
            pytest.fail(f"no {text!r} in {timeout_s} s: {err.text[-2000:]}")
        time.sleep(0.2)


def test_uav_pretrain_reports_progress_and_stops_saying_what_it_kept(tmp_path: Path) -> None:
    """Its first lines come before any data is collected (a round runs for minutes), and Ctrl-C
    in round 1 ends it without a traceback, saying that no round was kept yet."""
    run = tmp_path / "pretrain"
    sets = ["n_envs=1", "steps_per_round=[100000]", "expert_fraction=[1.0]", "epochs_per_round=[1]",
            "validation=false", 'scenario="empty"']
    proc = subprocess.Popen([str(BIN / "uav-pretrain"), "--out", str(run), *[a for s in sets for a in ("--set", s)]],
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, start_new_session=True)
    err = _Stderr(proc)
    try:
        _wait_for_text(proc, err, "uav-pretrain: round 1/1: collecting 0/100,000 steps", timeout_s=120)
        assert f"writing {run}" in err.text
        time.sleep(1.0)
        os.killpg(proc.pid, signal.SIGINT)
        proc.wait(timeout=60)
        text = err.done()
    finally:
        if _group_alive(proc.pid):
            os.killpg(proc.pid, signal.SIGKILL)
    assert proc.returncode == 130, text
    assert "Traceback" not in text, text
    assert "uav-pretrain: stopped in round 1 of 1; nothing kept but" in text, text


def test_companion_stopped_twice_shuts_down_once_and_names_the_cut_off_flight(tmp_path: Path) -> None:
    """Ctrl-C reaches the companion, then a SIGTERM while it closes the link (as uav-soak's stop
    after the terminal's Ctrl-C did): no traceback, exit 130, and the flight it cut off is named."""
    from .hil import free_port, spawn, stop

    mav, lidar = free_port(), free_port()
    sim = spawn("uav-sim", "--scenario", "a", "--instance", "0", "--episode-seed", "7", "--episodes", "0",
                "--goal-mission", "--lockstep", "--mavlink", f"udpout:127.0.0.1:{mav}", "--lidar-out",
                f"127.0.0.1:{lidar}", log=tmp_path / "sim.log")
    log = tmp_path / "comp.log"
    comp = spawn("companion", "--connect", f"udpin:127.0.0.1:{mav}", "--lidar", f"udp:127.0.0.1:{lidar}",
                 "--goal", "mission", "--takeoff", "--flights", "0", log=log)
    try:
        deadline = time.monotonic() + 180
        while "flight=1 " not in log.read_text() and time.monotonic() < deadline:
            assert comp.poll() is None, log.read_text()[-3000:]
            time.sleep(0.2)
        assert "flight=1 " in log.read_text(), log.read_text()[-3000:]
        comp.send_signal(signal.SIGINT)
        time.sleep(0.01)  # uav-soak's SIGTERM follows the terminal's SIGINT at once
        comp.send_signal(signal.SIGTERM)
        rc = comp.wait(timeout=30)
    finally:
        stop(comp)
        stop(sim)
    text = log.read_text()
    assert rc == 130, text[-3000:]
    assert "Traceback" not in text, text[-3000:]
    assert "stopped in flight 2 (not counted)" in text, text[-3000:]


def test_uav_soak_stopped_writes_a_partial_report_and_leaves_no_traceback(tmp_path: Path) -> None:
    """Ctrl-C on uav-soak: its progress line came first, both processes are stopped in order, what
    was measured so far is written (marked partial), and the companion's log holds no traceback."""
    out = tmp_path / "soak"
    proc = subprocess.Popen([str(BIN / "uav-soak"), "--minutes", "5", "--warmup-s", "1", "--sample-s", "1",
                             "--out", str(out)], stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                            start_new_session=True, env={**os.environ, "MAVLINK20": "1"})
    err = _Stderr(proc)
    try:
        _wait_for_text(proc, err, "uav-soak: flying 0/300 s", timeout_s=60)
        time.sleep(10.0)  # both processes up and flying (they log at WARNING: nothing to wait on)
        os.killpg(proc.pid, signal.SIGINT)  # the terminal's Ctrl-C
        proc.wait(timeout=60)
        text = err.done()
    finally:
        if _group_alive(proc.pid):
            os.killpg(proc.pid, signal.SIGKILL)
    assert proc.returncode == 130, text
    assert "Traceback" not in text and "uav-soak: interrupted after" in text, text
    rep = json.loads((out / "soak.json").read_text())
    assert rep["partial"] and not rep["passed"] and not rep["checks"]["ran_to_the_end"]
    assert len((out / "memory.csv").read_text().splitlines()) >= 3
    for log in ("companion.log", "uav-sim.log"):
        assert "Traceback" not in (out / log).read_text(), (out / log).read_text()[-3000:]


def test_uav_soak_reports_why_a_process_ended_early(tmp_path: Path) -> None:
    from simulator.commands.uav_soak import soak

    r = soak(0.5, tmp_path, warmup_s=1.0, sample_s=0.5, extra_sim=["--speed", "0"])  # uav-sim refuses it
    assert "uav-sim" in r["exited_early"] and not r["checks"]["no_errors"] and not r["passed"]
    assert any("--speed" in line for line in r["log_tails"]["uav-sim"]), r["log_tails"]


def test_uav_bench_scaling_reports_progress_and_stops_on_interrupt(tmp_path: Path) -> None:
    proc = subprocess.Popen([str(BIN / "uav-bench"), "scaling", "--methods", "goal-shield", "--episodes", "40",
                             "--rounds", "2", "--json", "-"],
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, start_new_session=True)
    err = _Stderr(proc)
    try:
        _wait_for_text(proc, err, "uav-bench scaling: 2 rounds of 40 episodes on 1 and on 2 workers: 0/160 episodes",
                       timeout_s=120)
        time.sleep(3.0)
        os.killpg(proc.pid, signal.SIGINT)
        proc.wait(timeout=30)
        out = proc.stdout.read()
        text = err.done()
    finally:
        if _group_alive(proc.pid):
            os.killpg(proc.pid, signal.SIGKILL)
    assert proc.returncode == 130, text
    assert "Traceback" not in text and "uav-bench scaling: interrupted, workers stopped" in text, text
    assert out == ""  # progress and messages on stderr: stdout is the JSON's alone


def test_uav_soak_killed_leaves_no_process_behind(tmp_path: Path) -> None:
    """SIGKILL on uav-soak (nothing of it runs to stop its children): uav-sim and the companion,
    each in a session of its own, still end, on the parent-death signal."""
    out = tmp_path / "soak"
    proc = subprocess.Popen([str(BIN / "uav-soak"), "--minutes", "5", "--warmup-s", "1", "--sample-s", "1",
                             "--out", str(out)], stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                            start_new_session=True, env={**os.environ, "MAVLINK20": "1"})
    err = _Stderr(proc)
    children: list[int] = []
    try:
        _wait_for_text(proc, err, "uav-soak: flying 0/300 s", timeout_s=60)
        children = [int(p) for p in Path(f"/proc/{proc.pid}/task/{proc.pid}/children").read_text().split()]
        assert len(children) == 2, children
        proc.kill()
        proc.wait(timeout=10)
        deadline = time.monotonic() + 20
        while any(Path(f"/proc/{c}").exists() and "zombie" not in _state(c) for c in children) \
                and time.monotonic() < deadline:
            time.sleep(0.2)
    finally:
        for c in children:
            with contextlib.suppress(ProcessLookupError):
                os.kill(c, signal.SIGKILL)
    assert not [c for c in children if Path(f"/proc/{c}").exists() and "zombie" not in _state(c)], children


def _state(pid: int) -> str:
    try:
        return next(ln for ln in Path(f"/proc/{pid}/status").read_text().splitlines() if ln.startswith("State:"))
    except (OSError, StopIteration):
        return "gone zombie"
