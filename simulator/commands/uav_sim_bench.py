"""``uav-sim-bench``: how well uav-sim keeps time, with a stand-in companion attached.

Two runs, each a real uav-sim process plus :mod:`simulator.px4.lockstep_responder` in ``fly``
mode (arm, take off, OFFBOARD, fly at the goal, answer every LiDAR frame) on free
loopback ports:

- real time (``--speed 1``): the late-tick fraction (ticks more than one physics tick
  behind the wall clock), the worst lag, the LiDAR frame gaps the responder saw, and
  the telemetry rates it received;
- lockstep: the real-time factor (simulated seconds per wall second) and how many
  frames went unanswered within the timeout.

Numbers only; nothing here passes or fails. ``--json`` writes them.
"""

from __future__ import annotations

import argparse
import json
import os
import signal
import socket
import subprocess
import sys
import tempfile
import time
from pathlib import Path

from companion.core import cli_args
from companion.core.errors import ConfigError
from simulator.flight import EPISODE_SCENARIOS, episode_goal_ned, free_udp_port


def run_pair(args: argparse.Namespace, lockstep: bool, workdir: Path) -> dict:
    mav_port, lidar_port = free_udp_port(), free_udp_port()
    tag = "lockstep" if lockstep else "realtime"
    outcome, report = workdir / f"{tag}_outcome.json", workdir / f"{tag}_responder.json"
    goal = list(episode_goal_ned(args.scenario, args.instance, args.episode_seed, "test"))
    responder = subprocess.Popen(
        [sys.executable, "-m", "simulator.px4.lockstep_responder", "--mode", "fly", "--goal-ned", *map(str, goal),
         "--lidar", f"127.0.0.1:{lidar_port}", "--mavlink", f"udpin:127.0.0.1:{mav_port}",
         "--duration-s", str(args.seconds + 30), "--report-json", str(report)],
        stderr=subprocess.DEVNULL)
    sim_cmd = [sys.executable, "-m", "simulator.commands.uav_sim", "--scenario", args.scenario, "--instance",
               str(args.instance), "--episode-seed", str(args.episode_seed), "--mavlink",
               f"udpout:127.0.0.1:{mav_port}", "--lidar-out", f"127.0.0.1:{lidar_port}", "--outcome-json",
               str(outcome), "--log-level", "WARNING"]
    sim_cmd += ["--lockstep", "--exit-after-episode"] if lockstep else ["--speed", "1"]
    sim = subprocess.Popen(sim_cmd, stderr=subprocess.DEVNULL)
    try:
        try:
            sim.wait(timeout=args.seconds + (30 if lockstep else 5))
        except subprocess.TimeoutExpired:
            sim.send_signal(signal.SIGTERM)
            sim.wait(timeout=15)
    finally:
        if sim.poll() is None:
            sim.kill()
        responder.send_signal(signal.SIGINT)
        try:
            responder.wait(timeout=10)
        except subprocess.TimeoutExpired:
            responder.kill()
    out = json.loads(outcome.read_text()) if outcome.exists() else {}
    rep = json.loads(report.read_text()) if report.exists() else {}
    wall = out.get("wall_time_s") or 1.0
    rates = {k: round(v / wall, 1) for k, v in sorted(rep.get("messages", {}).items())}
    t = out.get("timing", {})
    return {"mode": tag, "outcome": out.get("outcome"), "sim_time_s": out.get("sim_time_s"), "wall_time_s": wall,
            "real_time_factor": out.get("real_time_factor"), "ticks": out.get("ticks"),
            "late_ticks": t.get("late_ticks"), "late_tick_fraction": out.get("late_tick_fraction"),
            "max_lag_ms": t.get("max_lag_ms"), "resyncs": t.get("resyncs"),
            "lockstep_answered": t.get("lockstep_answered"), "lockstep_timeouts": t.get("lockstep_timeouts"),
            "lidar_frames": t.get("lidar_frames"), "frame_gap_ms_p50": rep.get("frame_gap_ms_p50"),
            "frame_gap_ms_p99": rep.get("frame_gap_ms_p99"), "received_hz": rates}


def sleep_overshoot(seconds: float = 3.0, period_s: float = 1.0 / 240.0) -> dict:
    """The machine's own timing floor: how often a bare wait of one physics tick wakes more
    than one tick late (what uav-sim's late-tick count cannot do better than)."""
    import select

    import numpy as np

    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind(("127.0.0.1", 0))
        over = []
        for _ in range(int(seconds / period_s)):
            t = time.monotonic()
            select.select([s], [], [], period_s)
            over.append(time.monotonic() - t - period_s)
    o = np.array(over)
    return {"late_fraction": float((o > period_s).mean()), "p99_ms": float(np.percentile(o, 99) * 1e3)}


def main(argv: list[str] | None = None) -> int:
    ap = cli_args.ArgumentParser(prog="uav-sim-bench", description=__doc__.splitlines()[0])
    ap.add_argument("--seconds", type=cli_args.non_negative_float, default=20.0,
                    help="wall length of the real-time run, s")
    ap.add_argument("--scenario", default="a", choices=EPISODE_SCENARIOS, metavar="SCENARIO",
                    help=f"one of: {', '.join(EPISODE_SCENARIOS)} (uav-fly's: uav-sim's scenarios with an episode)")
    ap.add_argument("--instance", type=cli_args.non_negative_int, default=0, help="static layout seed")
    ap.add_argument("--episode-seed", type=cli_args.non_negative_int, default=7,
                    help="start, goal and moving obstacles (test split)")
    ap.add_argument("--only", choices=("realtime", "lockstep"), help="run one of the two (default: both)")
    ap.add_argument("--json", type=Path, help="write the results here (default: printed only)")
    args = ap.parse_args(argv)
    if args.json is not None:
        try:
            cli_args.output_file(args.json, "--json")
        except ConfigError as exc:
            print(f"uav-sim-bench: {exc}", file=sys.stderr)
            return 2
    os.environ["MAVLINK20"] = "1"
    results = []
    with tempfile.TemporaryDirectory(prefix="uav-sim-bench-") as tmp:
        for lockstep in (False, True):
            if args.only and args.only != ("lockstep" if lockstep else "realtime"):
                continue
            t0 = time.monotonic()
            results.append(run_pair(args, lockstep, Path(tmp)))
            results[-1]["bench_wall_s"] = round(time.monotonic() - t0, 2)
    rows = [("mode", "outcome", "sim s", "wall s", "RTF", "late ticks", "late %", "max lag ms", "timeouts",
             "gap p50/p99 ms")]
    for r in results:
        def f(v, fmt="{:.2f}"):
            return "-" if v is None else fmt.format(v)
        rows.append((r["mode"], str(r["outcome"]), f(r["sim_time_s"]), f(r["wall_time_s"]),
                     f(r["real_time_factor"]), f(r["late_ticks"], "{}") + "/" + f(r["ticks"], "{}"),
                     f(None if r["late_tick_fraction"] is None else 100 * r["late_tick_fraction"], "{:.2f}"),
                     f(r["max_lag_ms"], "{:.1f}"), f(r["lockstep_timeouts"], "{}"),
                     f(r["frame_gap_ms_p50"], "{:.1f}") + "/" + f(r["frame_gap_ms_p99"], "{:.1f}")))
    widths = [max(len(row[i]) for row in rows) for i in range(len(rows[0]))]
    for row in rows:
        sys.stdout.write("  ".join(c.ljust(w) for c, w in zip(row, widths, strict=True)) + "\n")
    for r in results:
        sys.stdout.write(f"{r['mode']} telemetry received (Hz): {r['received_hz']}\n")
    floor = sleep_overshoot()
    sys.stdout.write(f"machine floor: a bare 1-tick wait wakes > 1 tick late {100 * floor['late_fraction']:.2f} % "
                     f"of the time (p99 overshoot {floor['p99_ms']:.1f} ms)\n")
    results.append({"mode": "sleep_floor", **floor})
    if args.json:
        args.json.write_text(json.dumps(results, indent=2) + "\n")
    return 0


if __name__ == "__main__":
    sys.exit(main())
