"""The mission benchmark: its library (policies/evaluation/missions.py) and ``uav-missions``."""

from __future__ import annotations

import io
import json

import pytest

from policies.baselines.goal_shield import GoalShieldPolicy
from policies.commands import uav_missions
from policies.evaluation.missions import (
    MissionRow,
    agreement,
    mavlink_row,
    plan,
    run_chunk,
    run_mavlink_chunk,
    run_mission,
    summarize,
    table,
)
from simulator.world.large_world import LargeWorldConfig
from simulator.world.mission_env import MissionEnv


def _row(outcome: str, legs_completed: int, legs_begun: int, seed: int = 0, transport: str = "inprocess",
         path: float = 60.0) -> MissionRow:
    return MissionRow("m", transport, "large-a", 0, seed, outcome, 3, legs_begun, legs_completed, "", path, 50.0,
                      100.0, 3000, 0.5)


def test_plan_spreads_n_missions_over_the_instances_and_every_method_gets_the_same() -> None:
    calls = plan(["proposed", "goal-shield"], ["large-a", "large-d"], instances=2, missions=5, workers=2)
    per = {}
    for _fn, method, scenario, missions, *_ in calls:
        per.setdefault((method, scenario), []).extend(missions)
    assert set(per) == {(m, s) for m in ("proposed", "goal-shield") for s in ("large-a", "large-d")}
    for v in per.values():
        assert v == [(0, 0), (1, 0), (0, 1), (1, 1), (0, 2)]


def test_plan_gives_every_transport_the_same_missions() -> None:
    calls = plan(["proposed"], ["large-a"], instances=2, missions=3, workers=1, transports=["inprocess", "mavlink"])
    by = {}
    for fn, _m, _sc, missions, *_ in calls:
        by.setdefault(fn, []).extend(missions)
    assert by == {run_chunk: [(0, 0), (1, 0), (0, 1)], run_mavlink_chunk: [(0, 0), (1, 0), (0, 1)]}


def test_a_mavlink_row_is_read_from_uav_sims_mission_outcome() -> None:
    sim = {"scenario": "large-a", "instance": 1, "mission_seed": 4, "outcome": "collision", "legs_total": 3,
           "legs_completed": 1, "decisions": 2400, "path_length_m": 31.5, "straight_line_m": 62.0,
           "legs": [{"leg": 0, "outcome": "goal", "time_s": 50.0}, {"leg": 1, "outcome": "collision", "time_s": 30.0}]}
    r = mavlink_row("proposed", sim, 0.4)
    assert (r.transport, r.scenario, r.instance, r.seed, r.outcome) == ("mavlink", "large-a", 1, 4, "collision")
    assert (r.legs, r.legs_begun, r.legs_completed, r.leg_outcomes) == (3, 2, 1, "goal,collision")
    assert (r.time_s, r.steps, r.decision_ms, r.path_length_m) == (80.0, 2400, 0.4, 31.5)
    # a flight that never produced an outcome is a row too, and disagrees with any in-process one
    lost = mavlink_row("proposed", {"scenario": "large-a", "instance": 0, "mission_seed": 0, "outcome": "unknown"},
                       float("nan"))
    assert (lost.outcome, lost.legs_begun, lost.legs_completed) == ("unknown", 0, 0)


def test_summary_counts_missions_legs_and_the_path_ratio() -> None:
    rows = [_row("goal", 3, 3, 0, path=60.0), _row("goal", 3, 3, 1, path=70.0), _row("collision", 1, 2, 2),
            _row("timeout", 0, 1, 3), _row("geofence", 2, 3, 4)]
    (s,) = summarize(rows)
    assert s["missions"] == 5 and s["success_rate"] == pytest.approx(0.4)
    assert s["legs_begun"] == 12 and s["leg_success_rate"] == pytest.approx(9 / 12)
    assert s["legs_completed_rate"] == pytest.approx(9 / 15)
    assert (s["collision_rate"], s["timeout_rate"], s["geofence_rate"]) == pytest.approx((0.2, 0.2, 0.2))
    assert s["path_ratio"] == pytest.approx((60 / 50 + 70 / 50) / 2)
    assert "| m | inprocess | large-a | 5 | 40.0 % | 75.0 % of 12 |" in table([s])
    a = agreement([_row("goal", 3, 3, 0), _row("goal", 3, 3, 0, transport="mavlink"),
                   _row("goal", 3, 3, 1), _row("collision", 2, 3, 1, transport="mavlink")])
    assert a == [{"method": "m", "scenario": "large-a", "missions": 2, "agreement": 0.5,
                  "success": {"inprocess": 1.0, "mavlink": 0.5}, "only": {"inprocess": 1, "mavlink": 0},
                  "mcnemar_p": 1.0}]
    # eight missions only in-process completes, none only over MAVLink: p = 2 / 2**8
    rows = [r for k in range(8) for r in (_row("goal", 3, 3, k), _row("collision", 1, 2, k, transport="mavlink"))]
    (a,) = agreement(rows)
    assert a["only"] == {"inprocess": 8, "mavlink": 0} and a["mcnemar_p"] == pytest.approx(2 / 256)


def test_goal_shield_flies_a_mission_of_an_empty_world_to_its_end() -> None:
    env = MissionEnv(scenario=LargeWorldConfig(name="large-empty", density_of="empty"), split="test")
    try:
        row = run_mission(env, GoalShieldPolicy(), 0, 4)
    finally:
        env.close()
    assert row.outcome == "goal" and row.legs_completed == row.legs_begun == 3
    assert row.leg_outcomes == "goal,goal,goal"
    assert 0.95 < row.path_length_m / row.straight_line_m < 1.1


def test_json_dash_prints_only_json() -> None:
    out = io.StringIO()
    rc = uav_missions.main(["--methods", "goal-shield", "--scenarios", "large-a", "--missions", "1", "--instances",
                            "1", "--workers", "1", "--json", "-", "--no-progress"], out=out)
    assert rc == 0
    rows = json.loads(out.getvalue())
    assert len(rows) == 1 and rows[0]["method"] == "goal-shield" and rows[0]["missions"] == 1
    assert {"success_rate", "leg_success_rate", "collision_rate", "timeout_rate", "path_ratio"} <= set(rows[0])


@pytest.mark.parametrize("argv,flag", [
    (["--missions", "0"], "--missions"),
    (["--missions", "x"], "--missions"),
    (["--instances", "0"], "--instances"),
    (["--workers", "0"], "--workers"),
    (["--scenarios", "a"], "--scenarios"),
    (["--scenarios", ""], "--scenarios"),
    (["--methods", "nope"], "--methods"),
    (["--methods", ""], "--methods"),
    (["--weights", "/nonexistent/w.safetensors"], "--weights"),
    (["--yaw-mode", "spin"], "--yaw-mode"),
    (["--transport", "carrier-pigeon"], "--transport"),
    (["--transport", ""], "--transport"),
    (["--transport", "mavlink", "--methods", "proposed,rrt-dwa"], "--transport"),
    (["--transport", "inprocess,mavlink", "--methods", "proposed", "--yaw-mode", "hold"], "--yaw-mode"),
    (["--json", "{file}/x.json"], "--json"),
    (["--out", "{file}"], "--out"),
])
def test_bad_input_exits_2_naming_the_flag(argv: list[str], flag: str, capsys: pytest.CaptureFixture,
                                           tmp_path) -> None:
    file = tmp_path / "a-file"
    file.write_text("")
    argv = [a.replace("{file}", str(file)) for a in argv]
    with pytest.raises(SystemExit) as e:
        raise SystemExit(uav_missions.main([*argv, "--no-progress"], out=io.StringIO()))
    assert e.value.code == 2
    err = capsys.readouterr().err
    assert flag in err and "Traceback" not in err
