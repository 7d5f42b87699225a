"""uav-plot checkpoints: picking a run's saved actors and flying them on the test episodes."""

from __future__ import annotations

from pathlib import Path

import pytest
import torch

from companion.core.errors import CompanionError
from policies.commands.uav_plot import main
from policies.evaluation.checkpoints import saved_actors, select
from policies.net.network import ActorNet, NetworkSpec
from policies.training.export import export_actor


def test_select_spreads_evenly_with_both_ends() -> None:
    actors = [(k * 1000, Path(f"a{k}")) for k in range(20)]
    picked = select(actors, 7)
    assert len(picked) == 7 and picked[0] == actors[0] and picked[-1] == actors[-1]
    steps = [s for s, _ in picked]
    assert steps == sorted(steps) and len(set(steps)) == 7
    assert select(actors[:3], 7) == actors[:3]
    assert select(actors, 1) == [actors[-1]]
    with pytest.raises(CompanionError, match="--count"):
        select(actors, 0)


def test_saved_actors_refuses_an_empty_or_missing_dir(tmp_path: Path) -> None:
    with pytest.raises(CompanionError, match="--actors: not a directory"):
        saved_actors(tmp_path / "nope")
    with pytest.raises(CompanionError, match="keep_actors"):
        saved_actors(tmp_path)


@pytest.mark.slow
def test_checkpoints_flown_and_plotted(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    actors = tmp_path / "actors"
    for steps in (19_200, 38_400):
        torch.manual_seed(steps)
        export_actor(ActorNet(NetworkSpec()).eval(), actors / f"actor_{steps:09d}.safetensors",
                     training_steps=steps)
    out = tmp_path / "ckpt.png"
    js = tmp_path / "ckpt.json"
    assert main(["checkpoints", "--actors", str(actors), "--scenarios", "a", "--instances", "1",
                 "--episodes", "2", "--workers", "1", "--json", str(js), "--out", str(out)]) == 0
    assert out.stat().st_size > 10_000
    import json

    results = json.loads(js.read_text())
    assert [r["steps"] for r in results] == [19_200, 38_400]
    for r in results:
        assert r["episodes"] == 2 and 0.0 <= r["success_rate"] <= 1.0
        assert r["shield_correction_reward_mean"] <= 0.0  # a penalty
    assert "19200" in capsys.readouterr().out


def test_summary_counts_altitude_exits_among_the_collisions() -> None:
    from policies.evaluation.checkpoints import summarise
    from policies.evaluation.runs import Row

    rows = [Row("proposed", "inprocess", "a", 0, s, outcome, 3.0, 100, 1, 0.5, 0.2, kind)
            for s, (outcome, kind) in enumerate([("collision", "altitude"), ("collision", "obstacle"),
                                                 ("timeout", ""), ("goal", "")])]
    r = summarise(1_000, Path("actor.safetensors"), rows)
    assert (r.collision_rate, r.altitude_exit_rate, r.timeout_rate, r.success_rate) == (0.5, 0.25, 0.25, 0.25)
