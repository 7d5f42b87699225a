"""``uav-eval``: metrics on a synthetic episode list, McNemar by hand, and worker-count invariance."""

from __future__ import annotations

import csv
import io
import json
from pathlib import Path

import pytest

from policies.commands.uav_eval import main
from policies.evaluation.report import mcnemar_rows, summarize
from policies.evaluation.runs import CHUNK_SHARE, MAX_CHUNK, Row, plan_calls
from policies.evaluation.stats import compare_success, mcnemar_exact


@pytest.mark.parametrize("b, c, p", [
    (58, 63, 0.7163),     # the paper's discordant pair
    (0, 0, 1.0),
    (0, 5, 0.0625),       # 2 * (1/2)^5
    (1, 9, 0.021484375),  # 2 * (1 + 10) / 2^10
    (3, 3, 1.0),
])
def test_mcnemar_exact_against_hand_computed_values(b: int, c: int, p: float) -> None:
    assert mcnemar_exact(b, c) == pytest.approx(p, abs=5e-5)
    assert mcnemar_exact(c, b) == pytest.approx(p, abs=5e-5)


def test_mcnemar_refuses_negative_counts() -> None:
    with pytest.raises(ValueError, match="non-negative"):
        mcnemar_exact(-1, 3)


def _row(method: str, scenario: str, instance: int, seed: int, outcome: str, path: float = 8.0) -> Row:
    return Row(method, "inprocess", scenario, instance, seed, outcome, path, 300, 2, 0.5)


def test_summary_is_mean_and_std_over_instances() -> None:
    rows = [_row("m", "a", 0, s, o) for s, o in enumerate(["goal", "goal", "collision", "timeout"])]
    rows += [_row("m", "a", 1, s, o, path=10.0) for s, o in enumerate(["goal", "goal", "goal", "goal"])]
    (s,) = summarize(rows)
    assert s["episodes"] == 8 and s["instances"] == 2
    assert s["success_rate"] == pytest.approx(0.75)        # mean of 0.5 and 1.0
    assert s["success_std"] == pytest.approx(0.25)
    assert s["collision_rate"] == pytest.approx(0.125)
    assert s["timeout_rate"] == pytest.approx(0.125)
    assert s["path_length_m"] == pytest.approx((8.0 * 2 + 10.0 * 4) / 6)  # successes only
    assert s["decision_ms_p50"] == pytest.approx(0.5)


def test_mcnemar_rows_match_episodes_by_scenario_instance_and_seed() -> None:
    a = [_row("x", "a", 0, s, "goal") for s in range(6)]
    b = [_row("y", "a", 0, s, "goal" if s < 2 else "collision") for s in range(6)]
    b.append(_row("y", "a", 0, 99, "goal"))  # unmatched: ignored
    (t,) = mcnemar_rows(a + b)
    assert (t["first"], t["second"], t["matched"], t["only_first"], t["only_second"]) == ("x", "y", 6, 4, 0)
    assert t["p_value"] == pytest.approx(0.125)
    assert compare_success("x", "y", {1: True}, {1: True}).p_value == 1.0


@pytest.mark.slow
def test_one_worker_and_two_give_identical_episodes(tmp_path: Path) -> None:
    def run(workers: int, *extra: str) -> list[dict]:
        out = tmp_path / f"w{workers}{'-'.join(extra)}"
        args = ["--methods", "goal-shield,apf", "--scenarios", "empty,a", "--instances", "1",
                "--episodes", "2", "--workers", str(workers), "--out", str(out), "--no-progress", *extra]
        assert main(args, out=io.StringIO()) == 0
        with open(out / "episodes.csv") as f:
            rows = list(csv.DictReader(f))
        for r in rows:
            r.pop("decision_ms")  # wall-clock
        summary = json.loads((out / "summary.json").read_text())
        assert {t["first"] for t in summary["mcnemar"]} == {"apf"}
        assert "| **average** | apf |" in (out / "summary.md").read_text()
        return rows

    one, two = run(1), run(2)
    assert len(one) == 8
    assert one == two
    # re-summarising the CSV gives the same summary, without flying
    out = tmp_path / "again"
    assert main(["--from-csv", str(tmp_path / "w1" / "episodes.csv"), "--out", str(out), "--no-progress"],
                out=io.StringIO()) == 0
    a = json.loads((tmp_path / "w1" / "summary.json").read_text())
    b = json.loads((out / "summary.json").read_text())
    assert a["summary"] == b["summary"] and a["mcnemar"] == b["mcnemar"]
    assert b["from_csv"] == [str(tmp_path / "w1" / "episodes.csv")]
    assert not (out / "episodes.csv").exists()  # the merge names its inputs instead of copying them
    pytest.importorskip("ray")
    assert run(2, "--ray", "local") == one


def test_unreachable_ray_cluster_is_a_clear_error(capsys: pytest.CaptureFixture[str]) -> None:
    pytest.importorskip("ray")
    rc = main(["--methods", "goal-shield", "--scenarios", "empty", "--instances", "1", "--episodes", "1",
               "--ray", "127.0.0.1:1", "--no-progress"], out=io.StringIO())
    assert rc == 2
    assert "--ray 127.0.0.1:1" in capsys.readouterr().err


def test_ray_auto_without_a_cluster_says_so_in_uav_evals_terms() -> None:
    """A fresh process (a cluster that an earlier test started in this one would be found). The
    progress bar is on: the error is all of stderr, with no bar drawn before it."""
    import os
    import subprocess
    import sys
    from pathlib import Path

    pytest.importorskip("ray")
    env = {k: v for k, v in os.environ.items() if k != "RAY_ADDRESS"}
    proc = subprocess.run([str(Path(sys.executable).parent / "uav-eval"), "--methods", "goal-shield", "--scenarios",
                           "empty", "--instances", "1", "--episodes", "1", "--ray", "auto"],
                          capture_output=True, text=True, env=env, timeout=120)
    if proc.returncode == 0:
        pytest.skip("a Ray cluster runs on this machine")
    assert proc.returncode == 2, proc.stderr
    assert proc.stderr.strip() == ("uav-eval: --ray auto: no Ray cluster runs on this machine (start one with "
                                   "ray start --head, or use --ray local or --ray HOST:PORT)"), proc.stderr


def test_learned_variants_load_their_own_weights_and_no_shield_flies_without_it(
        tmp_path: Path, capsys: pytest.CaptureFixture[str], monkeypatch: pytest.MonkeyPatch) -> None:
    from companion.core.errors import PolicyLoadError
    from policies.evaluation.methods import make_policy
    from policies.net.network import ActorNet, NetworkSpec
    from policies.runtime.runner import WEIGHTS_DIR
    from policies.training.export import export_actor

    # a missing file is a clear error before any worker starts
    rc = main(["--methods", "ppo", "--weights", str(tmp_path / "none.safetensors"), "--scenarios", "a",
               "--instances", "1", "--episodes", "1", "--no-progress"], out=io.StringIO())
    assert rc == 2 and "uav-eval: --methods ppo --weights: policy weights missing" in capsys.readouterr().err
    import policies.runtime.runner

    assert (WEIGHTS_DIR / "no-lstm.safetensors").exists()  # shipped: the ablations load by name
    monkeypatch.setattr(policies.runtime.runner, "WEIGHTS_DIR", tmp_path)  # a checkout without them
    with pytest.raises(PolicyLoadError, match=r"uav-pretrain .*variant=.*no-lstm"):  # names its command
        make_policy("no-lstm")
    monkeypatch.undo()
    proposed = export_actor(ActorNet(NetworkSpec.for_variant("proposed")).eval(), tmp_path / "p.safetensors")
    with pytest.raises(PolicyLoadError, match="expected 'ppo'"):  # a file of another variant is refused
        make_policy("ppo", str(proposed))
    for variant in ("ppo", "no-shield"):
        path = export_actor(ActorNet(NetworkSpec.for_variant(variant)).eval(), tmp_path / f"{variant}.safetensors")
        out = tmp_path / variant
        assert main(["--methods", variant, "--weights", str(path), "--scenarios", "a", "--instances", "1",
                     "--episodes", "1", "--workers", "1", "--out", str(out), "--no-progress"], out=io.StringIO()) == 0
        with open(out / "episodes.csv") as f:
            (row,) = list(csv.DictReader(f))
        assert row["method"] == variant and row["outcome"] in ("goal", "collision", "timeout")
        if variant == "no-shield":
            assert int(row["shield_activations"]) == 0


@pytest.mark.parametrize("variant", ["proposed", "no-stack", "no-lstm", "no-shield", "ppo"])
def test_every_shipped_variant_loads_by_name_with_its_training_record(variant: str) -> None:
    from policies.evaluation.methods import make_policy
    from policies.net.network import NetworkSpec

    policy = make_policy(variant)
    assert policy.name == variant and policy.frames == NetworkSpec.for_variant(variant).frames
    # the shipped policy and its ablations clone the privileged cost-to-go planner; the ppo
    # baseline's network the goal-shield controller
    teacher = "goal-shield" if variant == "ppo" else "cost-to-go"
    assert policy.metadata["pretrain"]["expert"] == teacher and "training" in policy.metadata
    # each fine-tuned by (Recurrent)PPO from that clone (for all but the proposed policy the
    # critic refitted first by uav-pretrain fit=critic, then uav-train)
    assert policy.metadata["training"]["ppo_steps"] == policy.metadata["training_steps"] > 0


def test_mavlink_transport_flies_the_variants_as_the_companion_runs_them(
        capsys: pytest.CaptureFixture[str]) -> None:
    from policies.evaluation.runs import _companion_args
    from policies.runtime.runner import WEIGHTS_DIR

    assert _companion_args("goal-shield", None) == ("goal-shield", None, [])
    assert _companion_args("proposed", "w.safetensors") == ("proposed", "w.safetensors", [])
    assert _companion_args("no-lstm", None) == ("proposed", str(WEIGHTS_DIR / "no-lstm.safetensors"), [])
    assert _companion_args("no-shield", "x.safetensors") == ("proposed", "x.safetensors", ["--no-shield"])
    rc = main(["--methods", "apf", "--transport", "mavlink", "--scenarios", "a", "--instances", "1",
               "--episodes", "1", "--no-progress"], out=io.StringIO())
    assert rc == 2 and "not apf" in capsys.readouterr().err  # refused before any process starts


def test_backend_option_reaches_the_runner_and_the_companion(capsys: pytest.CaptureFixture[str]) -> None:
    from policies.evaluation import runs

    (row,) = runs._inprocess_chunk("proposed", "empty", 0, [0], None, None, "torch")
    assert row.outcome in ("goal", "collision", "timeout")
    assert runs._WORKER_CACHE[("policy", "proposed", None, "torch")].backend == "torch"
    with pytest.raises(SystemExit):
        main(["--methods", "proposed", "--backend", "int4"], out=io.StringIO())
    assert "invalid choice: 'int4'" in capsys.readouterr().err


@pytest.mark.parametrize(("workers", "instances", "episodes"), [(1, 1, 150), (2, 1, 150), (2, 3, 500), (3, 2, 7)])
def test_chunks_cover_every_episode_once_and_shrink_to_single_episodes(workers: int, instances: int,
                                                                        episodes: int) -> None:
    calls = plan_calls(["inprocess"], ["proposed", "apf"], ["a", "d"], instances, episodes, workers)
    covered = [(c[1], c[2], c[3], s) for c in calls for s in c[4]]
    expected = [(m, sc, i, s) for m in ("proposed", "apf") for sc in ("a", "d") for i in range(instances)
                for s in range(episodes)]
    assert covered == expected  # in order, each once; a chunk is one (method, scenario, instance)
    sizes = [len(c[4]) for c in calls]
    assert max(sizes) <= MAX_CHUNK and sizes[-1] == 1
    # guided self-scheduling: no chunk is more than its share of what was still to plan
    remaining = len(expected)
    for size in sizes:
        assert size <= max(1, -(-remaining // (CHUNK_SHARE * workers)))
        remaining -= size


@pytest.mark.slow
def test_uav_bench_scaling_alternates_worker_counts_on_identical_episodes(capsys: pytest.CaptureFixture[str]) -> None:
    from policies.commands import uav_bench

    assert uav_bench.main(["scaling", "--methods", "goal-shield", "--scenarios", "empty", "--episodes", "3",
                       "--rounds", "2", "--json", "-"]) == 0
    r = json.loads(capsys.readouterr().out)
    assert [(x["round"], x["workers"]) for x in r["runs"]] == [(0, 1), (0, 2), (1, 2), (1, 1)]
    assert r["identical_episodes"] and r["episodes"] == 3 and len(r["speedups"]) == 2
    assert [min(x["processes"], 2) for x in r["runs"]] == [x["processes"] for x in r["runs"]]
    assert r["runs"][0]["processes"] == r["runs"][3]["processes"] == 1  # a fresh pool of its size each run
    assert r["speedup_median"] > 0 and r["compute_speedup"] > 0
    assert uav_bench.main(["scaling", "--workers", "1"]) == 2
    assert uav_bench.main(["scaling", "--methods", "nonsense", "--episodes", "1", "--rounds", "1"]) == 2
    assert "nonsense" in capsys.readouterr().err


@pytest.mark.slow
def test_uav_bench_startup_times_a_fresh_process(capsys: pytest.CaptureFixture[str]) -> None:
    from policies.commands import uav_bench

    assert uav_bench.main(["startup", "--rounds", "2", "--json", "-"]) == 0
    r = json.loads(capsys.readouterr().out)
    assert r["backend"] == "sparse-int16" and r["rounds"] == len(r["runs"]) == 2
    assert r["imported"] == []  # the flight path never pulls in torch or onnx
    for run in r["runs"]:
        assert 0 < run["policy_s"] < run["total_s"]
        assert run["total_s"] == pytest.approx(run["import_s"] + run["policy_s"] + run["env_s"])
    assert r["total_max_s"] >= r["total_p50_s"] > 0
    assert uav_bench.main(["startup", "--method", "no-such-policy", "--rounds", "1"]) == 2
    assert "unknown policy 'no-such-policy'" in capsys.readouterr().err
    with pytest.raises(SystemExit) as exc:
        uav_bench.main(["startup", "--rounds", "0"])
    assert exc.value.code == 2 and "--rounds" in capsys.readouterr().err


def test_any_shipped_actor_is_a_method_by_its_name(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    """proposed-scratch (policies/weights/proposed-scratch.safetensors, a `proposed` network) flies
    under its own name: rows, summary and McNemar beside the shipped `proposed` need no relabelling."""
    from policies.evaluation.methods import make_policy, shipped_networks

    assert {"proposed", "proposed-scratch"} <= set(shipped_networks())
    assert make_policy("proposed-scratch").spec.variant == "proposed"
    out = tmp_path / "eval"
    assert main(["--methods", "proposed-scratch,proposed", "--scenarios", "a", "--instances", "1", "--episodes", "2",
                 "--workers", "1", "--out", str(out), "--no-progress"], out=io.StringIO()) == 0
    with open(out / "episodes.csv", newline="") as f:
        assert sorted({r["method"] for r in csv.DictReader(f)}) == ["proposed", "proposed-scratch"]
    mc = json.loads((out / "summary.json").read_text())["mcnemar"]
    assert mc and {(t["first"], t["second"]) for t in mc} <= {("proposed", "proposed-scratch"), ("proposed-scratch", "proposed")}
    assert main(["--methods", "proposed-scatch"], out=io.StringIO()) == 2
    assert "proposed-scratch" in capsys.readouterr().err  # the known names include it
