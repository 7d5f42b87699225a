"""A lockstep flight repeats: the same episode flown twice by the real uav-sim --lockstep and
companion processes makes the same decisions on the same inputs, frame for frame — the scan, the
LOCAL_POSITION_NED sample (the one of the frame's own tick), the goal, the action."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from simulator.flight import fly

#: a decisions-log row's inputs and outputs (its wall-clock fields, t_s and latency_ms, differ)
DECISION_FIELDS = ("seq", "stamp_us", "scan_crc32", "yaw_ned_rad", "state_ms", "position_ned_m",
                   "state_velocity_ned_m_s", "goal_ned_m", "action", "velocity_ned_m_s", "shield_correction_m_s",
                   "shield_sectors", "watchdog", "invalid_rays", "gap")


def decisions(log_dir: Path) -> list[dict]:
    rows = [json.loads(line) for line in (log_dir / "decisions.jsonl").read_text().splitlines()]
    return [{k: r[k] for k in DECISION_FIELDS} for r in rows]


@pytest.mark.slow
def test_the_same_episode_flown_twice_in_lockstep_makes_the_same_decisions(tmp_path: Path) -> None:
    # scenario a, instance 0, episode 2: goal-shield reaches the goal in 15 s of simulation
    flights = [fly("a", 0, 2, policy="goal-shield", log_dir=tmp_path / f"flight{i}", timeout_s=180)
               for i in range(2)]
    for f in flights:
        assert f.sim["outcome"] == "goal" and f.companion_rc == 0, f
    a, b = (decisions(tmp_path / f"flight{i}") for i in range(2))
    assert len(a) > 300 and all(r["state_ms"] == r["stamp_us"] // 1000 for r in a)  # the frame's own state
    assert len(a) == len(b)
    for i, (ra, rb) in enumerate(zip(a, b, strict=True)):
        assert ra == rb, (i, {k: (ra[k], rb[k]) for k in DECISION_FIELDS if ra[k] != rb[k]})
    for key in ("decisions", "path_length_m", "final_position_enu_m", "sim_time_s"):
        assert flights[0].sim[key] == flights[1].sim[key], key
