"""``uav-soak``: a long hardware-in-the-loop run of back-to-back episodes, with the checks
a companion computer has to pass before it flies for real.

    uav-soak --minutes 30 --out runs/soak

``uav-sim`` runs in real time (``--episodes 0 --goal-mission``: every outcome is followed by
a reset to the next seed's start and goal) and ``companion`` flies it (``--flights 0 --goal
mission --takeoff``), both as separate processes over loopback UDP, exactly as ``uav-fly``
starts them. Every ``--sample-s`` the resident memory (``VmRSS``) of both processes is
sampled. At the end both are stopped (SIGTERM, then SIGINT to the simulator, which writes
its summary) and the run passes when:

* no process crashed and neither log holds a traceback or a handler/control-loop error;
* resident memory grew by at most ``--max-rss-growth-mb`` (20 MB) after the warm-up, for
  each process (the largest sample after warm-up minus the first one after it);
* at most ``--max-late-fraction`` (1 %) of the simulator's physics ticks ran late (more
  than one tick behind the wall clock).

``--out DIR`` gets ``soak.json`` (the report), ``memory.csv`` (the samples), the two
processes' logs and their own summaries. Exit code 0 when every check passes. A process that
exits early has the tail of its log printed. Ctrl-C or SIGTERM stops both processes and
writes what was measured so far, marked ``"partial": true`` in ``soak.json`` (exit 130).
"""

from __future__ import annotations

import argparse
import csv
import json
import os
import signal
import subprocess
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

from companion.core import cli_args
from companion.core.errors import ConfigError
from simulator.flight import EPISODE_SCENARIOS, _exe, free_udp_port

#: log lines that mean something went wrong inside a process (the soak's "no exception")
ERROR_MARKERS = ("Traceback (most recent call last)", "event=crashed", "event=handler_error",
                 "event=control_loop_error")


def _die_with_parent() -> None:
    """In the child, before exec (Linux): SIGTERM when uav-soak dies, even by SIGKILL, so that a
    killed soak leaves no uav-sim or companion behind (``prctl(PR_SET_PDEATHSIG)``; elsewhere
    nothing). The children run in sessions of their own, so the terminal's Ctrl-C reaches
    uav-soak alone and it stops them in order."""
    if not sys.platform.startswith("linux"):
        return
    import ctypes

    pr_set_pdeathsig = 1
    ctypes.CDLL(None, use_errno=True).prctl(pr_set_pdeathsig, signal.SIGTERM, 0, 0, 0)


def rss_mb(pid: int) -> float | None:
    """Resident set size of ``pid`` in MiB (Linux ``/proc``); None once it is gone, or while it
    is still being exec'd (VmRSS reads 0 then, which made the first sample a bogus "start 0.0")."""
    try:
        for line in Path(f"/proc/{pid}/status").read_text().splitlines():
            if line.startswith("VmRSS:"):
                kib = int(line.split()[1])
                return kib / 1024.0 if kib > 0 else None
    except (OSError, ValueError, IndexError):
        return None
    return None


def _stop(proc: subprocess.Popen, sig: int, wait_s: float) -> None:
    if proc.poll() is None:
        proc.send_signal(sig)
        try:
            proc.wait(timeout=wait_s)
        except subprocess.TimeoutExpired:
            proc.kill()
            proc.wait()


def _errors(log: Path) -> list[str]:
    try:
        lines = log.read_text(errors="replace").splitlines()
    except OSError:
        return []
    return [ln for ln in lines if any(m in ln for m in ERROR_MARKERS)]


def log_tail(log: Path, lines: int = 8) -> list[str]:
    """The last non-empty ``lines`` of a process's log: why it ended, when it ended early."""
    try:
        text = log.read_text(errors="replace").splitlines()
    except OSError:
        return []
    return [ln for ln in text if ln.strip()][-lines:]


def memory_growth(samples: list[tuple[float, float | None]], warmup_s: float) -> dict[str, Any]:
    """RSS at the end of warm-up, the most after it, and the growth between them (MiB)."""
    after = [(t, v) for t, v in samples if t >= warmup_s and v is not None]
    if not after:
        return {"warm_mb": None, "max_mb": None, "end_mb": None, "growth_mb": None}
    warm = after[0][1]
    top = max(v for _, v in after)
    return {"warm_mb": warm, "max_mb": top, "end_mb": after[-1][1], "growth_mb": top - warm}


def soak(minutes: float, out: Path, scenario: str = "a", instance: int = 0, episode_seed: int = 0,
         warmup_s: float = 120.0, sample_s: float = 5.0, max_rss_growth_mb: float = 20.0,
         max_late_fraction: float = 0.01, extra_sim: list[str] | None = None,
         extra_companion: list[str] | None = None) -> dict[str, Any]:
    out.mkdir(parents=True, exist_ok=True)
    mav_port, lidar_port = free_udp_port(), free_udp_port()
    sim_json, comp_json = out / "sim-summary.json", out / "companion-result.json"
    for f in (sim_json, comp_json):
        f.unlink(missing_ok=True)
    sim_cmd = [*_exe("uav-sim"), "--scenario", scenario, "--instance", str(instance), "--episode-seed",
               str(episode_seed), "--episodes", "0", "--goal-mission", "--mavlink", f"udpout:127.0.0.1:{mav_port}",
               "--lidar-out", f"127.0.0.1:{lidar_port}", "--outcome-json", str(sim_json), "--log-level", "WARNING",
               *(extra_sim or [])]
    comp_cmd = [*_exe("companion"), "--connect", f"udpin:127.0.0.1:{mav_port}", "--lidar",
                f"udp:127.0.0.1:{lidar_port}", "--goal", "mission", "--takeoff", "--flights", "0",
                "--result-json", str(comp_json), "--log-level", "WARNING", *(extra_companion or [])]
    env = {**os.environ, "MAVLINK20": "1"}
    sim_log, comp_log = out / "uav-sim.log", out / "companion.log"
    samples: dict[str, list[tuple[float, float | None]]] = {"uav-sim": [], "companion": []}
    interrupted = False
    progress = cli_args.ProgressLine("uav-soak", "flying", minutes * 60.0, "s", interval_s=60.0)
    # the children get their own session: a terminal's Ctrl-C reaches uav-soak alone, which stops
    # them in order (companion first, then uav-sim, which writes its summary)
    with open(sim_log, "w") as s_err, open(comp_log, "w") as c_out:
        comp = subprocess.Popen(comp_cmd, stdout=c_out, stderr=subprocess.STDOUT, env=env, start_new_session=True,
                                preexec_fn=_die_with_parent)
        sim = subprocess.Popen(sim_cmd, stdout=s_err, stderr=subprocess.STDOUT, env=env, start_new_session=True,
                               preexec_fn=_die_with_parent)
        t0 = time.monotonic()
        end = t0 + minutes * 60.0
        try:
            while (now := time.monotonic()) < end and sim.poll() is None and comp.poll() is None:
                for name, proc in (("uav-sim", sim), ("companion", comp)):
                    samples[name].append((now - t0, rss_mb(proc.pid)))
                progress.update(now - t0, note=f"({out})")
                time.sleep(min(sample_s, max(0.0, end - time.monotonic())))
        except KeyboardInterrupt:
            interrupted = True
        finally:
            early = {name: p.returncode for name, p in (("uav-sim", sim), ("companion", comp))
                     if p.poll() is not None}
            wall = time.monotonic() - t0
            _stop(comp, signal.SIGTERM, 15.0)
            _stop(sim, signal.SIGINT, 15.0)
    with open(out / "memory.csv", "w", newline="") as f:
        w = csv.writer(f)
        w.writerow(["t_s", "uav_sim_rss_mb", "companion_rss_mb"])
        for (t, a), (_, b) in zip(samples["uav-sim"], samples["companion"], strict=True):
            w.writerow([f"{t:.1f}", "" if a is None else f"{a:.2f}", "" if b is None else f"{b:.2f}"])
    sim_sum = json.loads(sim_json.read_text()) if sim_json.exists() else {}
    comp_res = json.loads(comp_json.read_text()) if comp_json.exists() else {}
    # "start": the first sample a whole sample period in (t = 0 is the fork, before the interpreter
    # has loaded anything), then warm-up, growth and end
    first = {name: next(((t, v) for t, v in s if t >= sample_s and v is not None), (None, None))
             for name, s in samples.items()}
    memory = {name: {"start_t_s": first[name][0], "start_mb": first[name][1], **memory_growth(s, warmup_s)}
              for name, s in samples.items()}
    errors = {"uav-sim": _errors(sim_log), "companion": _errors(comp_log)}
    late = sim_sum.get("late_tick_fraction")
    checks = {
        "ran_to_the_end": not early and not interrupted,
        "no_errors": not any(errors.values()) and not (sim_sum.get("timing") or {}).get("handler_errors")
        and not any(rc != 0 for rc in early.values()),
        "memory": all(m["growth_mb"] is not None and m["growth_mb"] <= max_rss_growth_mb for m in memory.values()),
        "late_ticks": late is not None and late <= max_late_fraction,
    }
    report = {
        "wall_s": wall, "warmup_s": warmup_s, "scenario": scenario, "instance": instance,
        "episodes": sim_sum.get("episodes"), "flights": comp_res.get("flights"),
        "late_tick_fraction": late, "ticks": sim_sum.get("ticks"), "late_ticks": (sim_sum.get("timing") or {}).get(
            "late_ticks"), "max_lag_ms": (sim_sum.get("timing") or {}).get("max_lag_ms"),
        "real_time_factor": sim_sum.get("real_time_factor"), "memory": memory,
        "errors": {k: v[:20] for k, v in errors.items()}, "exited_early": early,
        "log_tails": {name: log_tail(log) for name, log in (("uav-sim", sim_log), ("companion", comp_log))
                      if name in early},
        "partial": interrupted,
        "limits": {"max_rss_growth_mb": max_rss_growth_mb, "max_late_fraction": max_late_fraction},
        "checks": checks, "passed": all(checks.values()),
    }
    (out / "soak.json").write_text(json.dumps(report, indent=2) + "\n")
    return report


def _positive(text: str) -> float:
    value = cli_args.finite_float(text)
    if value <= 0:
        raise argparse.ArgumentTypeError(f"must be > 0, got {text}")
    return value


def main(argv: list[str] | None = None) -> int:
    ap = cli_args.ArgumentParser(prog="uav-soak", description=__doc__)
    ap.add_argument("--minutes", type=_positive, default=30.0, help="how long to fly")
    ap.add_argument("--out", type=Path, help="report directory (default: a temporary one, printed)")
    ap.add_argument("--scenario", default="a", choices=EPISODE_SCENARIOS, metavar="SCENARIO",
                    help=f"one of: {', '.join(EPISODE_SCENARIOS)} (uav-fly's: uav-sim's scenarios with an episode)")
    ap.add_argument("--instance", type=cli_args.non_negative_int, default=0, help="static layout seed")
    ap.add_argument("--episode-seed", type=cli_args.non_negative_int, default=0,
                    help="first episode's seed; then +1 each")
    ap.add_argument("--warmup-s", type=cli_args.non_negative_float, default=120.0,
                    help="memory growth counts from here; shorter than the run")
    ap.add_argument("--sample-s", type=_positive, default=5.0, help="memory sample period, s")
    ap.add_argument("--max-rss-growth-mb", type=cli_args.non_negative_float, default=20.0,
                    help="the memory check: most RSS growth after warm-up, per process, MiB")
    ap.add_argument("--max-late-fraction", type=cli_args.fraction, default=0.01,
                    help="the late-tick check: most fraction of physics ticks more than one tick late")
    args = ap.parse_args(argv)
    if args.warmup_s >= args.minutes * 60.0:  # after every flag's own check, so it masks none
        ap.error(f"argument --warmup-s: must be shorter than the run ({args.minutes * 60.0:g} s), got {args.warmup_s:g}")
    out = args.out or Path(tempfile.mkdtemp(prefix="uav-soak-"))
    try:
        cli_args.output_dir(out, "--out")
        with cli_args.stop_on_sigterm():
            r = soak(args.minutes, out, args.scenario, args.instance, args.episode_seed, args.warmup_s,
                     args.sample_s, args.max_rss_growth_mb, args.max_late_fraction)
    except (FileNotFoundError, ConfigError) as exc:
        print(f"uav-soak: {exc}", file=sys.stderr)
        return 2
    for name, tail in r["log_tails"].items():
        print(f"uav-soak: {name} exited early (exit {r['exited_early'][name]}); the end of its log "
              f"{out / (name + '.log')}:", file=sys.stderr)
        for line in tail:
            print(f"    {line}", file=sys.stderr)
    ep = r["episodes"] or {}
    print(f"episodes: {ep.get('finished', 0)} {ep.get('outcomes', {})}  wall: {r['wall_s']:.0f} s")
    def fmt(v: float | None) -> str:
        return "n/a" if v is None else f"{v:.1f}"

    for name, m in r["memory"].items():
        at = "" if m["start_t_s"] is None else f" (at {m['start_t_s']:.0f} s)"
        print(f"{name}: rss start{at} {fmt(m['start_mb'])} MiB, after warm-up {fmt(m['warm_mb'])}, "
              f"end {fmt(m['end_mb'])}, growth {fmt(m['growth_mb'])} MiB")
    late = r["late_tick_fraction"]
    print(f"late ticks: {r['late_ticks']} of {r['ticks']} ({'n/a' if late is None else f'{late:.3%}'}), "
          f"max lag {r['max_lag_ms'] or 0:.1f} ms")
    print("checks: " + ", ".join(f"{k}={'ok' if v else 'FAIL'}" for k, v in r["checks"].items()))
    print(f"report: {out / 'soak.json'}")
    if r["partial"]:
        print(f"uav-soak: interrupted after {r['wall_s']:.0f} s; both processes stopped, the partial report "
              f"(what was measured so far) is {out / 'soak.json'}, the samples {out / 'memory.csv'}", file=sys.stderr)
        return 130
    return 0 if r["passed"] else 1


if __name__ == "__main__":
    raise SystemExit(main())
