"""The companion against PX4's timing: the real uav-sim and companion with a link relay that
passes the autopilot's HEARTBEAT only as PX4 sends it (1 Hz, no extra one on a mode or arming
change), with and without 10 % of datagrams lost each way.

The 20-flight measurements (docs/reliability.md) run when ``UAV_PX4_RUNS`` is set:

    UAV_PX4_RUNS=20 .venv/bin/python -m pytest -q tests/integration/test_companion_px4_timing.py -k runs -s
"""

from __future__ import annotations

import itertools
import json
import math
import os
import time
from pathlib import Path

import pytest

from companion.core import px4

from .hil import hil

pytestmark = pytest.mark.slow

GOAL = "4.5,0,-2"  # the fault matrix's flight: 4.5 m north of the empty arena's centre, 2 m up
TAKEOFF_DONE_FRACTION = 0.9
MAV_CMD_COMPONENT_ARM_DISARM, MAV_CMD_NAV_TAKEOFF = 400, 22


def _flight(tmp: Path, drop: float, seed: int, timeout_s: float = 120.0, goal: str = GOAL,
            extra: tuple[str, ...] = ()) -> dict:
    """One takeoff-to-goal flight through a PX4-timed relay; what both ends and the relay saw."""
    tmp.mkdir(parents=True, exist_ok=True)
    with hil(tmp, goal=goal, companion_args=("--policy", "goal-shield", *extra),
             lossy_link={"drop": drop, "reorder": 0.0, "seed": seed, "px4_heartbeats": True}) as h:
        rc = h["companion"].wait(timeout=timeout_s)
        lossy = h["lossy"]
        result = json.loads((tmp / "result.json").read_text())
        return {"rc": rc, "result": result, "offboard_requests": lossy.offboard_requests(),
                "commands": list(lossy.commands), "heartbeats": list(lossy.heartbeats),
                "counts": dict(lossy.counts), "log": (tmp / "companion.log").read_text()}


def _check_px4_timing(f: dict) -> None:
    """What every PX4-timed flight must show, whatever its outcome."""
    hb = [t for t, _mode, _armed in f["heartbeats"]]
    assert all(b - a >= 0.85 for a, b in itertools.pairwise(hb)), "the relay passed a non-periodic heartbeat"
    target = f["result"]["stats"]["takeoff_target_alt_m"]
    for _t, alt in f["offboard_requests"]:  # never asked for OFFBOARD before the takeoff completed
        assert alt >= TAKEOFF_DONE_FRACTION * target, (alt, target)
    cmds = f["commands"]
    arms = [c for c in cmds if c[1] == MAV_CMD_COMPONENT_ARM_DISARM and c[2] == 1.0]
    takeoffs = [c for c in cmds if c[1] == MAV_CMD_NAV_TAKEOFF]
    # re-sent at a 1 s pace with bounded tries, never every tick
    for same in (arms, takeoffs, [c for c in cmds if c[1] == 176 and int(c[3]) == 6]):
        assert all(b[0] - a[0] >= 0.9 for a, b in itertools.pairwise(same)), same
    assert len(arms) <= 3 and len(takeoffs) <= 3, (arms, takeoffs)


@pytest.mark.ci  # the slow group's representative in the default run
def test_takeoff_to_goal_with_1hz_heartbeats(tmp_path: Path) -> None:
    f = _flight(tmp_path, drop=0.0, seed=0)
    assert (f["rc"], f["result"]["outcome"]) == (0, "goal"), f["result"]
    _check_px4_timing(f)
    assert len(f["offboard_requests"]) == 1  # asked once, accepted (the stream was there)
    (_t, alt), target = f["offboard_requests"][0], f["result"]["stats"]["takeoff_target_alt_m"]
    assert target == pytest.approx(2.0) and alt >= 0.9 * target
    assert "event=takeoff_complete" in f["log"]


def test_takeoff_alt_goes_out_amsl_and_is_flown(tmp_path: Path) -> None:
    """--takeoff-alt 2.3 (above MIS_TAKEOFF_ALT's 2 m): NAV_TAKEOFF's param 7 is AMSL on PX4, so the
    companion adds HOME_POSITION's altitude; the vehicle climbs to 2.3 m before OFFBOARD."""
    f = _flight(tmp_path, drop=0.0, seed=0, goal="4.5,0,-2.3", extra=("--takeoff-alt", "2.3"))
    assert (f["rc"], f["result"]["outcome"]) == (0, "goal"), f["result"]
    _check_px4_timing(f)
    (takeoff,) = [c for c in f["commands"] if c[1] == MAV_CMD_NAV_TAKEOFF]
    assert takeoff[6] == pytest.approx(488.0 + 2.3, abs=0.01)  # uav-sim's home is 488 m AMSL
    assert f["result"]["stats"]["takeoff_target_alt_m"] == pytest.approx(2.3)
    (_t, alt), = f["offboard_requests"]
    assert 0.9 * 2.3 <= alt <= 2.5, alt


def _takeover(tmp: Path, delay_s: float, drop: float = 0.0, seed: int = 0) -> dict:
    """A ground station switches to Hold ``delay_s`` into OFFBOARD; when the first heartbeat
    showing Hold reached the companion and when its setpoints stopped, by the relay's clock."""
    tmp.mkdir(parents=True, exist_ok=True)
    with hil(tmp, goal=GOAL, companion_args=("--policy", "goal-shield"),
             lossy_link={"drop": drop, "reorder": 0.0, "seed": seed, "px4_heartbeats": True}) as h:
        gcs, lossy = h["gcs"], h["lossy"]
        gcs.heartbeat()
        gcs.wait_mode(px4.OFFBOARD, 40.0)
        time.sleep(delay_s)
        t_switch = time.monotonic()
        gcs.set_mode(px4.AUTO_LOITER)
        rc = h["companion"].wait(timeout=10)
        result = json.loads((tmp / "result.json").read_text())
        hbs, setpoints = list(lossy.heartbeats), list(lossy.setpoints)
    t_shown = next(t for t, mode, _a in hbs if t > t_switch and mode != px4.OFFBOARD)
    last = max(setpoints)
    return {"rc": rc, "outcome": result["outcome"], "shown_s": t_shown - t_switch, "stop_after_shown_s": last - t_shown,
            "setpoints_after_shown": sum(t > t_shown for t in setpoints), "stop_after_switch_s": last - t_switch}


@pytest.mark.ci  # the slow group's representative in the default run
def test_takeover_is_honoured_on_the_heartbeat_that_shows_it(tmp_path: Path) -> None:
    """A ground station switches to Hold: the companion's setpoints stop on the first 1 Hz
    heartbeat that shows Hold, so within one heartbeat period (+ one control tick) of the switch."""
    r = _takeover(tmp_path, 1.3)
    print(f"takeover: {r}")
    assert (r["rc"], r["outcome"]) == (5, "yielded"), r
    assert r["stop_after_shown_s"] <= 0.1 and r["setpoints_after_shown"] <= 2, r
    assert r["stop_after_switch_s"] <= 1.0 + 0.15, r


RUNS = int(os.environ.get("UAV_PX4_RUNS", "0"))


@pytest.mark.skipif(RUNS <= 0, reason="the 20-flight measurement: set UAV_PX4_RUNS=20 (about 8 min per condition)")
@pytest.mark.parametrize("drop", [0.0, 0.1], ids=["1hz", "loss10"])
def test_runs_takeoff_success_over_px4_timed_flights(tmp_path: Path, drop: float) -> None:
    flights = []
    for seed in range(RUNS):
        f = _flight(tmp_path / f"run{seed}", drop=drop, seed=seed)
        _check_px4_timing(f)
        flights.append(f)
    goals = sum(f["rc"] == 0 and f["result"]["outcome"] == "goal" for f in flights)
    alts = [alt for f in flights for _t, alt in f["offboard_requests"]]
    targets = [f["result"]["stats"]["takeoff_target_alt_m"] for f in flights]
    summary = {"drop": drop, "runs": RUNS, "goals": goals, "outcomes": [f["result"]["outcome"] for f in flights],
               "offboard_request_alt_min_m": min(alts, default=math.nan),
               "offboard_request_alt_max_m": max(alts, default=math.nan),
               "takeoff_target_alt_m": sorted(set(targets)),
               "arm_commands_max": max(sum(c[1] == 400 for c in f["commands"]) for f in flights),
               "dropped": sum(f["counts"]["dropped"] for f in flights),
               "extra_heartbeats_dropped": sum(f["counts"]["extra_heartbeats"] for f in flights)}
    print(json.dumps(summary))
    out = os.environ.get("UAV_PX4_RUNS_OUT")
    if out:
        Path(out).mkdir(parents=True, exist_ok=True)
        (Path(out) / f"px4-runs-{'loss10' if drop else '1hz'}.json").write_text(json.dumps(summary, indent=2))
    assert goals >= math.ceil(0.95 * RUNS), summary


@pytest.mark.skipif(RUNS <= 0, reason="the takeover measurement: set UAV_PX4_RUNS=20 (about 5 min per condition)")
@pytest.mark.parametrize("drop", [0.0, 0.1], ids=["1hz", "loss10"])
def test_runs_takeover_bound(tmp_path: Path, drop: float) -> None:
    """The switch lands at RUNS phases spread over one heartbeat period. With loss, the
    heartbeat that shows the switch may be lost: one more period."""
    runs = [_takeover(tmp_path / f"run{i}", 1.0 + i / RUNS, drop, seed=i) for i in range(RUNS)]
    summary = {"drop": drop, "runs": RUNS, "yielded": sum(r["outcome"] == "yielded" for r in runs),
               **{f"{k}_max": max(r[k] for r in runs) for k in ("shown_s", "stop_after_shown_s",
                                                               "setpoints_after_shown", "stop_after_switch_s")},
               "stop_after_switch_s_median": sorted(r["stop_after_switch_s"] for r in runs)[RUNS // 2]}
    print(json.dumps(summary))
    out = os.environ.get("UAV_PX4_RUNS_OUT")
    if out:
        Path(out).mkdir(parents=True, exist_ok=True)
        name = "px4-runs-takeover.json" if not drop else "px4-runs-takeover-loss10.json"
        (Path(out) / name).write_text(json.dumps({"summary": summary, "runs": runs}, indent=2))
    assert summary["yielded"] == RUNS, runs
    periods = 1 if not drop else 2
    assert summary["stop_after_shown_s_max"] <= 0.1 and summary["stop_after_switch_s_max"] <= periods + 0.15, summary
