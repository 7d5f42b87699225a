"""``uav-ship``: a run's best actor becomes a shipped weights file that keeps its provenance."""

from __future__ import annotations

import json
from pathlib import Path

import pytest
import torch

from policies.commands.uav_ship import main
from policies.net.network import ActorNet, NetworkSpec
from policies.runtime.runner import PolicyRunner
from policies.training.export import export_actor


def _run(tmp: Path, variant: str = "ppo", steps: int = 307200) -> Path:
    run = tmp / "run"
    torch.manual_seed(0)
    export_actor(ActorNet(NetworkSpec.for_variant(variant)), run / "best.safetensors", training_steps=steps,
                 evaluation={"success_rate": 0.8125, "steps": steps}, extra={"config": {"lr": 3e-5}, "run_dir": str(run)})
    (run / "evaluations.json").write_text(json.dumps([{"steps": 153600, "success_rate": 0.79},
                                                      {"steps": steps, "success_rate": 0.8125}]))
    return run


def test_the_shipped_file_loads_and_carries_the_warm_start_and_the_run(tmp_path: Path) -> None:
    run = _run(tmp_path)
    to = tmp_path / "weights" / "ppo.safetensors"
    torch.manual_seed(1)
    export_actor(ActorNet(NetworkSpec.for_variant("ppo")), to, extra={
        "pretrain": {"expert": "goal-shield", "rounds": 3}, "training": {"method": "DAgger clone"}})
    cf = tmp_path / "cf"
    cf.mkdir()
    (cf / "config.json").write_text(json.dumps({"fit": "critic"}))
    (cf / "rounds.json").write_text(json.dumps([{"round": 0, "validation": {"success_rate": 0.76}}]))
    assert main(["--run", str(run), "--to", str(to), "--warm-start", str(cf), "--command", "uav-train ..."]) == 0
    runner = PolicyRunner.load(to, expected_variant="ppo")
    for k, v in PolicyRunner.load(run / "best.safetensors").actor.state_dict().items():
        assert torch.equal(runner.actor.state_dict()[k], v), k
    meta = runner.metadata
    assert meta["pretrain"] == {"expert": "goal-shield", "rounds": 3}
    t = meta["training"]
    assert t["warm_start"] == {"method": "DAgger clone"} and t["warm_start_validation"] == 0.76
    assert t["ppo_steps"] == 307200 and t["ppo_config"] == {"lr": 3e-5}
    assert t["ppo_validation"] == [{"steps": 153600, "success_rate": 0.79}, {"steps": 307200, "success_rate": 0.8125}]
    assert t["commands"] == ["uav-train ..."] and t["critic_fit"]["config"] == {"fit": "critic"}
    assert "config" not in meta and "run_dir" not in meta


def test_a_run_of_another_variant_or_an_altered_actor_is_refused(tmp_path: Path,
                                                                   capsys: pytest.CaptureFixture[str]) -> None:
    run = _run(tmp_path)
    other = tmp_path / "no-lstm.safetensors"
    export_actor(ActorNet(NetworkSpec.for_variant("no-lstm")), other)
    assert main(["--run", str(run), "--to", str(other)]) == 2
    assert "'ppo'" in capsys.readouterr().err
    data = bytearray((run / "best.safetensors").read_bytes())
    data[-1] ^= 1
    (run / "best.safetensors").write_bytes(bytes(data))
    assert main(["--run", str(run), "--to", str(tmp_path / "new.safetensors")]) == 2
    assert "SHA-256" in capsys.readouterr().err
    assert not (tmp_path / "new.safetensors").exists()


def test_a_from_scratch_run_ships_with_a_null_warm_start(tmp_path: Path) -> None:
    run = _run(tmp_path, variant="proposed", steps=844800)
    to = tmp_path / "weights" / "proposed-scratch.safetensors"
    assert main(["--run", str(run), "--to", str(to), "--from-scratch", "--command", "uav-train --config x.toml"]) == 0
    meta = json.loads(to.with_suffix(".json").read_text())
    assert "warm_start" in meta["training"] and meta["training"]["warm_start"] is None
    assert meta["training"]["method"].startswith("RecurrentPPO from random initialisation")
    assert meta["training"]["ppo_steps"] == 844800 and "replaces" not in meta["training"]
    assert main(["--run", str(run), "--to", str(to), "--from-scratch"]) == 0  # again: it replaces, not starts from, it
    again = json.loads(to.with_suffix(".json").read_text())["training"]
    assert again["warm_start"] is None and again["replaces"]["sha256"] == meta["sha256"]
    cf = tmp_path / "cf"
    cf.mkdir()
    assert main(["--run", str(run), "--to", str(to), "--from-scratch", "--warm-start", str(cf)]) == 2


def test_an_actor_the_run_kept_ships_in_place_of_its_best(tmp_path: Path,
                                                          capsys: pytest.CaptureFixture[str]) -> None:
    run = _run(tmp_path, variant="proposed", steps=844800)
    torch.manual_seed(7)
    kept = run / "actors" / "actor_000768000.safetensors"
    export_actor(ActorNet(NetworkSpec.for_variant("proposed")), kept, training_steps=768000,
                 evaluation={"success_rate": 0.75, "steps": 768000}, extra={"config": {"lr": 3e-5}})
    to = tmp_path / "weights" / "proposed-scratch.safetensors"
    assert main(["--run", str(run), "--actor", str(kept), "--to", str(to), "--from-scratch"]) == 0
    runner = PolicyRunner.load(to, expected_variant="proposed")
    for k, v in PolicyRunner.load(kept).actor.state_dict().items():
        assert torch.equal(runner.actor.state_dict()[k], v), k
    t = runner.metadata["training"]
    assert t["ppo_steps"] == 768000 and t["ppo_actor"] == str(kept)
    assert len(t["ppo_validation"]) == 2  # the run's own validations, whichever actor ships
    before = to.read_bytes()
    outside = tmp_path / "elsewhere.safetensors"
    outside.write_bytes(kept.read_bytes())
    for bad, says in ((outside, "not one of the run's kept actors"), (run / "actors" / "nope.safetensors", "not a file")):
        assert main(["--run", str(run), "--actor", str(bad), "--to", str(to), "--from-scratch"]) == 2
        err = capsys.readouterr().err
        assert "--actor" in err and says in err
    assert to.read_bytes() == before  # nothing written
