"""uav-bench train: the work count behind its FLOP/s, and a tiny run of both set-ups."""

from __future__ import annotations

import io
import json

import pytest

from policies.commands.uav_bench import main
from policies.net.netspec import NetworkSpec
from policies.training.bench import forward_macs, train_table, update_flop

TINY = ["--set", "rollout_steps=128", "--set", "n_envs=2", "--set", "batch_size=64",
        "--set", "evaluation.every_updates=1", "--set", 'evaluation.scenarios=["a"]',
        "--set", "evaluation.instances=[0]", "--set", "evaluation.episode_seeds=[0]",
        "--set", "evaluation.max_steps=20", "--set", "max_episode_steps=50"]


def test_forward_macs_match_the_papers_actor_pass() -> None:
    macs = forward_macs(NetworkSpec())
    # conv 2->32 3x5 on 5x36 outputs, conv 32->64 3x3 on 5x18, MLP 5,775->256->256
    assert macs["encoder"] == 32 * 5 * 36 * 2 * 15 + 64 * 5 * 18 * 32 * 9 + 5775 * 256 + 256 * 256
    assert macs["actor"] == 4 * 256 * 512 + 256 * 256 + 256 * 3
    # the paper's 7.9 MFLOP actor pass: 2 FLOP per multiply-accumulate
    assert 2 * (macs["encoder"] + macs["actor"]) / 1e6 == pytest.approx(7.9, abs=0.05)
    # one 19,200-sample update of 3 epochs, forward and backward: ~1.6 TFLOP
    assert update_flop(NetworkSpec(), 19_200, 3) / 1e12 == pytest.approx(1.58, abs=0.02)


@pytest.mark.slow
def test_tiny_run_of_ours_and_stock(capsys: pytest.CaptureFixture[str]) -> None:
    buf = io.StringIO()
    assert main(["train", "--updates", "1", "--json", "-", *TINY], out=buf) == 0
    err = capsys.readouterr().err  # each run takes minutes at the default size: a line per update
    assert "uav-bench train: ours then stock, 1 update of 128 env steps each" in err, err
    assert "uav-bench train: ours: update 1/1 done" in err and "uav-bench train: stock: update 1/1 done" in err, err
    result = json.loads(buf.getvalue())
    ours, stock = result["runs"]
    assert (ours["name"], stock["name"]) == ("ours", "stock")
    assert ours["parameters"] == stock["parameters"] == 2_749_223
    for r in (ours, stock):
        assert r["env_steps"] == 128 and r["updates"] == 1 and r["env_steps_per_s"] > 0
        assert r["update_flop"] == update_flop(NetworkSpec(), 128, 3)
    assert ours["evaluations"] == 1 and stock["evaluations"] == 0
    assert result["ratio_env_steps_per_s"] == pytest.approx(
        ours["env_steps_per_s"] / stock["env_steps_per_s"])


def test_interrupted_says_nothing_was_written(capsys: pytest.CaptureFixture[str],
                                              monkeypatch: pytest.MonkeyPatch) -> None:
    import policies.training.bench

    def stopped(*args, **kwargs):
        raise KeyboardInterrupt

    monkeypatch.setattr(policies.training.bench, "bench_train", stopped)
    assert main(["train", "--updates", "1"]) == 130
    err = capsys.readouterr().err
    assert err.strip() == ("uav-bench train: interrupted; nothing written (the comparison needs both runs "
                           "whole: try fewer --updates, or --no-stock)"), err


def test_bad_updates_and_config(capsys: pytest.CaptureFixture[str], tmp_path) -> None:
    with pytest.raises(SystemExit) as exc:
        main(["train", "--updates", "0"])
    assert exc.value.code == 2 and "--updates" in capsys.readouterr().err
    assert main(["train", "--config", str(tmp_path / "nope.toml")]) == 2
    assert "--config" in capsys.readouterr().err
    assert main(["train", "--set", "no_such=1", "--updates", "1"]) == 2
    assert "train.no_such" in capsys.readouterr().err


def test_the_bench_records_the_vec_env_and_precision_it_ran(capsys: pytest.CaptureFixture[str]) -> None:
    buf, table = io.StringIO(), io.StringIO()
    assert main(["train", "--updates", "1", "--no-stock", "--json", "-", *TINY, "--set", 'vec_env="grouped"',
                 "--set", 'update_precision="bfloat16"'], out=buf) == 0
    result = json.loads(buf.getvalue())
    assert (result["vec_env"], result["env_processes"], result["update_precision"]) == ("grouped", 2, "bfloat16")
    assert isinstance(result["peak"]["bfloat16_instructions"], list)
    assert [r["name"] for r in result["runs"]] == ["ours"] and result["runs"][0]["env_steps"] == 128
    train_table(result, table)
    assert "vec_env grouped (2 processes), update precision bfloat16" in table.getvalue()
