"""The pickle-free resume directory: save -> load restores policy, Adam state, step count and
TrainState exactly; training continues as if never interrupted; bad files are refused."""

from __future__ import annotations

import csv
import dataclasses
import json
import pickle
import shutil
from pathlib import Path
from typing import Any

import gymnasium as gym
import numpy as np
import pytest
import torch
from stable_baselines3.common.base_class import BaseAlgorithm
from stable_baselines3.common.monitor import Monitor
from stable_baselines3.common.vec_env import DummyVecEnv

import policies.training.train_state as ts
from companion.core.errors import ConfigError, PolicyLoadError
from policies.commands.uav_train import main
from policies.net.model import algorithm_class, build_model, observation_space, variant_spec
from policies.runtime.runner import WEIGHTS_DIR, PolicyRunner
from policies.training.config import TrainConfig, ent_coef_at, load_config, ppo_kwargs
from policies.training.train import ScaleReward, adapt_resumed, make_vec_env, train
from policies.training.train_state import (
    TrainState,
    load_train_state,
    read_train_state_meta,
    save_train_state,
    state_path,
)

from .tiny_config import TINY

STATE = TrainState(best_score=[0.5, -0.25, 3.0], best_steps=64,
                   evaluations=[{"steps": 64, "success_rate": 0.5, "per_scenario_success": {"empty": 0.5}}])


def _cfg(*extra: str) -> TrainConfig:
    return load_config(None, [*TINY, "total_timesteps=128", *extra])


def _trained(cfg: TrainConfig, steps: int = 128) -> BaseAlgorithm:
    torch.set_num_threads(1)
    model = build_model(variant_spec(cfg.variant), make_vec_env(cfg), seed=cfg.seed, **ppo_kwargs(cfg))
    model.learn(steps)
    return model


def _same_policy(a: BaseAlgorithm, b: BaseAlgorithm) -> None:
    sa, sb = a.policy.state_dict(), b.policy.state_dict()
    assert sa.keys() == sb.keys()
    for k in sa:
        assert torch.equal(sa[k], sb[k]), k


def _same_optimizer(a: BaseAlgorithm, b: BaseAlgorithm) -> None:
    oa, ob = a.policy.optimizer.state_dict(), b.policy.optimizer.state_dict()
    assert oa["param_groups"] == ob["param_groups"]
    assert oa["state"].keys() == ob["state"].keys() and len(oa["state"]) == 25
    for i, entry in oa["state"].items():
        assert entry.keys() == ob["state"][i].keys() == {"step", "exp_avg", "exp_avg_sq"}
        for k, v in entry.items():
            assert torch.equal(v, ob["state"][i][k]), (i, k)


@pytest.fixture(scope="module")
def saved(tmp_path_factory: pytest.TempPathFactory) -> tuple[BaseAlgorithm, TrainConfig, Path]:
    cfg = _cfg()
    model = _trained(cfg)
    out = save_train_state(model, STATE, cfg, tmp_path_factory.mktemp("ts") / "resume")
    return model, cfg, out


def _copy(out: Path, tmp_path: Path) -> Path:
    return Path(shutil.copytree(out, tmp_path / "copy"))


def test_round_trip_restores_parameters_optimizer_steps_and_state(saved: Any) -> None:
    model, cfg, out = saved
    assert sorted(p.name for p in out.iterdir()) == sorted(ts.FILES)
    loaded, state, cfg2 = load_train_state(out, make_vec_env(cfg))
    _same_policy(model, loaded)
    _same_optimizer(model, loaded)
    assert float(loaded.policy.optimizer.state_dict()["state"][0]["step"]) >= 2 * 2  # updates x epochs
    assert loaded.num_timesteps == model.num_timesteps == 128
    assert state == STATE and cfg2 == cfg
    meta = json.loads((out / "train_state.json").read_text())
    assert meta["variant"] == "proposed" and meta["obs_version"] == "obs-v1"
    assert meta["curriculum"]["scenario"] == "empty"
    # the shared extractor is stored once and restored under all three names
    aliases = meta["policy"]["aliases"]
    assert aliases["pi_features_extractor.conv1.weight"] == "features_extractor.conv1.weight"
    assert meta["policy"]["parameters"] == 2_749_223


def test_deterministic_actions_match_with_lstm_state_carried(saved: Any) -> None:
    model, cfg, out = saved
    loaded, _, _ = load_train_state(out, make_vec_env(cfg))
    space = observation_space(2)
    rng = np.random.default_rng(7)
    states: list[Any] = [None, None]
    for t in range(6):
        obs = {"lidar": rng.uniform(0, 1, (2, *space["lidar"].shape)).astype(np.float32),
               "state": rng.normal(0, 1, (2, *space["state"].shape)).astype(np.float32)}
        start = np.array([t == 0, t == 3], dtype=bool)
        outs = []
        for i, m in enumerate((model, loaded)):
            action, states[i] = m.predict(obs, state=states[i], episode_start=start, deterministic=True)
            outs.append(action)
        np.testing.assert_array_equal(outs[0], outs[1])
        for h0, h1 in zip(states[0], states[1], strict=True):
            np.testing.assert_array_equal(h0, h1)
    assert np.abs(states[0][0]).max() > 0.0  # the LSTM state did carry something


def test_training_continues_as_if_never_interrupted(tmp_path: Path) -> None:
    cfg = _cfg("total_timesteps=192")
    original = _trained(cfg)
    out = save_train_state(original, STATE, cfg, tmp_path / "resume")
    loaded, _, _ = load_train_state(out, make_vec_env(cfg))
    fresh_adam, _, _ = load_train_state(out, make_vec_env(cfg))
    fresh_adam.policy.optimizer.state.clear()
    before = {k: v.clone() for k, v in original.policy.state_dict().items()}
    for m in (original, loaded, fresh_adam):  # same seeds, same env reset: same rollout
        m.set_random_seed(123)
        m._last_obs = None
        m.learn(64, reset_num_timesteps=False)
        assert m.num_timesteps == 192
    _same_policy(original, loaded)
    _same_optimizer(original, loaded)
    w = "mlp_extractor.policy_net.0.weight"
    assert not torch.equal(before[w], loaded.policy.state_dict()[w])  # it did learn
    assert not torch.equal(fresh_adam.policy.state_dict()[w], loaded.policy.state_dict()[w])


@pytest.mark.parametrize("damage", ["flip", "truncate", "delete"])
def test_corrupt_or_missing_tensor_file_is_refused(saved: Any, tmp_path: Path, damage: str) -> None:
    _, cfg, out = saved
    copy = _copy(out, tmp_path)
    target = copy / ("policy.safetensors" if damage == "flip" else "optimizer.safetensors")
    data = bytearray(target.read_bytes())
    if damage == "flip":
        data[len(data) // 2] ^= 0xFF
        target.write_bytes(bytes(data))
    elif damage == "truncate":
        target.write_bytes(bytes(data[: len(data) // 3]))
    else:
        target.unlink()
    match = "missing" if damage == "delete" else r"sha256 .* does not match"
    with pytest.raises(PolicyLoadError, match=match):
        load_train_state(copy, make_vec_env(cfg))


def test_changed_obs_version_is_refused(saved: Any, tmp_path: Path,
                                        monkeypatch: pytest.MonkeyPatch) -> None:
    _, cfg, out = saved
    monkeypatch.setattr(ts, "OBSERVATION", dataclasses.replace(ts.OBSERVATION, version="obs-v2"))
    with pytest.raises(PolicyLoadError, match=r"obs_version='obs-v1' but this code builds .*'obs-v2'"):
        load_train_state(out, make_vec_env(cfg))
    monkeypatch.undo()
    copy = _copy(out, tmp_path)
    meta = json.loads((copy / "train_state.json").read_text())
    (copy / "train_state.json").write_text(json.dumps({**meta, "obs_version": "obs-v0"}))
    with pytest.raises(PolicyLoadError, match="obs_version='obs-v0'"):
        load_train_state(copy, make_vec_env(cfg))


def test_variant_or_env_count_mismatch_is_refused(saved: Any) -> None:
    _, _, out = saved
    other = _cfg("variant=\"no-shield\"")
    with pytest.raises(ConfigError, match=r"train\.variant: 'no-shield' requested .* 'proposed'"):
        load_train_state(out, make_vec_env(other), cfg=other)
    with pytest.raises(ConfigError, match=r"train\.n_envs"):
        load_train_state(out, make_vec_env(_cfg("n_envs=4")))


def test_loading_unpickles_nothing(saved: Any, monkeypatch: pytest.MonkeyPatch) -> None:
    model, cfg, out = saved
    venv = make_vec_env(cfg)

    def refuse(*_: Any, **__: Any) -> Any:
        raise AssertionError("unpickling during load_train_state")

    for owner, name in ((pickle, "load"), (pickle, "loads"), (torch, "load")):
        monkeypatch.setattr(owner, name, refuse)
    loaded, _, _ = load_train_state(out, venv)
    _same_policy(model, loaded)


def test_save_refuses_a_directory_it_did_not_write(saved: Any, tmp_path: Path) -> None:
    model, cfg, _ = saved
    (tmp_path / "notes.txt").write_text("keep me")
    with pytest.raises(ConfigError, match="not a train-state directory"):
        save_train_state(model, STATE, cfg, tmp_path)
    assert (tmp_path / "notes.txt").read_text() == "keep me"


def test_sb3_zip_conversion_round_trips(saved: Any, tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    model, cfg, _ = saved
    run = tmp_path / "run"
    zip_path = run / "checkpoints" / "ckpt_000000128.zip"
    zip_path.parent.mkdir(parents=True)
    (run / "config.json").write_text(cfg.model_dump_json())
    model.save(zip_path)
    STATE.save(state_path(zip_path))
    out = tmp_path / "converted"
    assert main(["--convert-checkpoint", str(zip_path), "--out", str(out), "--log-level", "WARNING"]) == 0
    from_zip = algorithm_class(variant_spec("proposed")).load(zip_path, device="cpu")
    loaded, state, cfg2 = load_train_state(out, make_vec_env(cfg))
    _same_policy(from_zip, loaded)
    _same_optimizer(from_zip, loaded)
    assert loaded.num_timesteps == 128 and state == STATE and cfg2 == cfg
    assert json.loads((out / "train_state.json").read_text())["source"] == str(zip_path)
    # a second conversion into the same folder is refused before anything is written
    before = {f.name: f.read_bytes() for f in out.iterdir()}
    assert main(["--convert-checkpoint", str(zip_path), "--out", str(out), "--log-level", "WARNING"]) == 2
    assert "--out: exists and is not empty" in capsys.readouterr().err
    assert {f.name: f.read_bytes() for f in out.iterdir()} == before
    # a config that disagrees with the zip's hyperparameters is refused, naming the field
    (run / "config.json").write_text(cfg.model_copy(update={"n_epochs": 5}).model_dump_json())
    assert main(["--convert-checkpoint", str(zip_path), "--out", str(tmp_path / "x"),
                 "--log-level", "WARNING"]) == 2
    assert not (tmp_path / "x").exists()


def test_uav_train_writes_resume_dir_and_resumes_from_it(tmp_path: Path) -> None:
    run = tmp_path / "run"
    sets = [*TINY, "total_timesteps=128"]  # no export_path: the best actor stays in the run
    flags = ["--no-progress", "--log-level", "WARNING"]
    shipped = WEIGHTS_DIR / "proposed.safetensors"
    before = shipped.stat().st_mtime_ns, shipped.read_bytes()
    assert main(["--out", str(run), *flags, *[a for s in sets for a in ("--set", s)]]) == 0
    assert (shipped.stat().st_mtime_ns, shipped.read_bytes()) == before  # never replaced by a run
    assert PolicyRunner.load(run / "best.safetensors").metadata["training_steps"] == 128
    assert read_train_state_meta(run / "best-resume")["num_timesteps"] == 128  # resumable best
    meta = json.loads((run / "resume" / "train_state.json").read_text())
    assert meta["num_timesteps"] == 128 and meta["source"].endswith("ckpt_000000128.zip")
    assert len(meta["train_state"]["evaluations"]) == 1  # the final evaluation came first
    assert not [p for p in run.iterdir() if p.name.startswith(".resume")]  # no temp dirs left

    committed = Path(shutil.copytree(run / "resume", tmp_path / "weights" / "proposed-train"))
    assert main(["--resume", str(committed), "--out", str(run), *flags,
                 "--set", "total_timesteps=192"]) == 0
    meta = json.loads((run / "resume" / "train_state.json").read_text())
    assert meta["num_timesteps"] == 192 and meta["config"]["total_timesteps"] == 192
    assert meta["config"]["n_envs"] == 2  # the rest came from the saved config
    assert len(meta["train_state"]["evaluations"]) == 2  # history carried over
    assert (run / "checkpoints" / "ckpt_000000192.zip").is_file()
    # the resumed run continued the training curve rather than truncating it (SB3 does)
    with (run / "logs" / "progress.csv").open() as f:
        steps = [int(float(r["time/total_timesteps"])) for r in csv.DictReader(f)]
    assert steps == [64, 128, 128, 192, 192]  # each run's rollouts, then its last update's row
    assert main(["--resume", str(tmp_path / "nowhere"), *flags]) == 2



def test_resuming_under_a_new_reward_scale_rescales_the_critic_and_resets_log_std(saved: Any) -> None:
    _, cfg, out = saved
    new_cfg = _cfg("reward_scale=0.01", "warm_start_log_std=-1.5", "target_kl=0.02")
    assert ppo_kwargs(new_cfg)["target_kl"] == 0.02
    venv = make_vec_env(new_cfg)
    assert isinstance(venv, ScaleReward) and venv.scale == 0.01
    try:
        loaded, _, _ = load_train_state(out, venv, cfg=new_cfg)
        w0 = loaded.policy.value_net.weight.detach().clone()
        b0 = loaded.policy.value_net.bias.detach().clone()
        std0 = loaded.policy.log_std.detach().clone()
        assert loaded.num_timesteps > 0  # a run in progress: its log-std is its own
        adapt_resumed(loaded, new_cfg, cfg.model_dump(mode="json"))
        assert torch.allclose(loaded.policy.value_net.weight, w0 * 0.01)
        assert torch.allclose(loaded.policy.value_net.bias, b0 * 0.01)
        assert torch.equal(loaded.policy.log_std, std0)
        loaded.num_timesteps = 0  # a uav-pretrain warm start: the log-std is set
        adapt_resumed(loaded, new_cfg, new_cfg.model_dump(mode="json"))  # same scale: head untouched
        assert torch.allclose(loaded.policy.value_net.weight, w0 * 0.01)
        assert torch.equal(loaded.policy.log_std, torch.full_like(std0, -1.5))
    finally:
        venv.close()


class _ConstantReward(gym.Env):
    observation_space = gym.spaces.Box(-1.0, 1.0, (1,))
    action_space = gym.spaces.Box(-1.0, 1.0, (1,))

    def reset(self, *, seed: int | None = None, options: dict | None = None):
        return np.zeros(1, dtype=np.float32), {}

    def step(self, action):
        return np.zeros(1, dtype=np.float32), 2.0, False, False, {}


def test_scale_reward_scales_what_ppo_sees_only() -> None:
    venv = ScaleReward(DummyVecEnv([lambda: Monitor(_ConstantReward())] * 2), 0.01)
    venv.reset()
    for _ in range(3):
        _, rewards, _, _ = venv.step(np.zeros((2, 1), dtype=np.float32))
        assert np.allclose(rewards, 0.02)
    assert venv.envs[0].get_episode_rewards() == [] and venv.envs[0].rewards == [2.0, 2.0, 2.0]


def test_resumed_progress_csv_drops_rows_logged_past_the_checkpoint(tmp_path: Path) -> None:
    from policies.training.train import ResumableCSV

    path = tmp_path / "progress.csv"
    path.write_text("time/total_timesteps,train/loss\n64,1.0\n128,0.5\n192,0.25\n")  # died after 192
    out = ResumableCSV(str(path), resume_steps=128)  # ... but its last checkpoint was 128
    out.write({"time/total_timesteps": 192, "train/loss": 0.3, "rollout/success_rate": 0.9},
              {k: () for k in ("time/total_timesteps", "train/loss", "rollout/success_rate")})
    out.close()
    rows = list(csv.DictReader(path.open()))
    assert [(r["time/total_timesteps"], r["train/loss"]) for r in rows] == \
        [("64", "1.0"), ("128", "0.5"), ("192", "0.3")]
    assert rows[2]["rollout/success_rate"] == "0.9" and rows[0]["rollout/success_rate"] == ""


@pytest.mark.slow
@pytest.mark.parametrize("validate_warm_start", [True, False])
def test_a_warm_start_is_validated_first_and_stays_best_unless_beaten(tmp_path: Path,
                                                                      validate_warm_start: bool) -> None:
    cfg = _cfg()
    torch.set_num_threads(1)
    start = save_train_state(build_model(variant_spec(cfg.variant), make_vec_env(cfg), seed=cfg.seed,
                                         **ppo_kwargs(cfg)), TrainState(), cfg, tmp_path / "warm")  # step 0
    run = tmp_path / "run"
    assert main(["--resume", str(start), "--out", str(run), "--no-progress", "--log-level", "WARNING",
                 "--set", "total_timesteps=64", "--set", f"evaluation.warm_start={str(validate_warm_start).lower()}"]) == 0
    evals = json.loads((run / "evaluations.json").read_text())
    assert [e["steps"] for e in evals] == ([0, 64] if validate_warm_start else [64])
    best = PolicyRunner.load(run / "best.safetensors").metadata
    state = json.loads((run / "resume" / "train_state.json").read_text())["train_state"]
    if validate_warm_start:  # the update has to beat the warm start's score to replace it
        scores = [[e["success_rate"], -e["collision_rate"], e["mean_return"]] for e in evals]
        assert best["training_steps"] == state["best_steps"] == (64 if scores[1] > scores[0] else 0)
    else:
        assert best["training_steps"] == 64


def test_init_log_std_sets_a_fresh_models_spread_and_leaves_a_resumed_one(tmp_path: Path) -> None:
    seen: list[torch.Tensor] = []

    def grab(model: Any) -> None:
        seen.append(model.policy.log_std.detach().clone())

    cfg = _cfg("total_timesteps=64", "init_log_std=-1.0")
    train(cfg, tmp_path / "run", progress=False, on_model=grab)
    assert torch.equal(seen[0], torch.full_like(seen[0], -1.0))  # before the first rollout
    trained = read_train_state_meta(tmp_path / "run" / "resume")["num_timesteps"]
    assert trained == 64
    train(_cfg("total_timesteps=128", "init_log_std=0.5"), tmp_path / "run",
          resume=tmp_path / "run" / "resume", progress=False, on_model=grab)
    assert not torch.equal(seen[1], torch.full_like(seen[1], 0.5))  # a resumed model keeps its own
    assert load_config(None, ["init_log_std=-1"]).init_log_std == -1.0
    with pytest.raises(ConfigError, match="init_log_std"):
        load_config(None, ["init_log_std=nan"])


def test_init_log_std_vertical_sets_the_vertical_actions_spread_alone(tmp_path: Path) -> None:
    seen: list[torch.Tensor] = []

    def grab(model: Any) -> None:
        seen.append(model.policy.log_std.detach().clone())

    train(_cfg("total_timesteps=64", "init_log_std_vertical=-1.5"), tmp_path / "a", progress=False, on_model=grab)
    train(_cfg("total_timesteps=64", "init_log_std=-0.5", "init_log_std_vertical=-2"), tmp_path / "b",
          progress=False, on_model=grab)
    assert seen[0].tolist() == [0.0, 0.0, -1.5]  # (x, y) keep SB3's 0, sigma 1; z sigma 0.22
    assert seen[1].tolist() == [-0.5, -0.5, -2.0]
    for bad in ("init_log_std_vertical=nan", "init_log_std_vertical=3"):
        with pytest.raises(ConfigError, match="init_log_std_vertical"):
            load_config(None, [bad])


def test_sde_exploration_trains_resumes_and_keeps_its_spread_matrix(tmp_path: Path) -> None:
    seen: list[torch.Tensor] = []

    def grab(model: Any) -> None:
        seen.append(model.policy.log_std.detach().clone())
        assert model.use_sde and model.sde_sample_freq == 8

    sde = ("exploration=\"sde\"", "sde_sample_freq=8", "init_log_std=-1.35", "init_log_std_vertical=-3")
    train(_cfg("total_timesteps=64", *sde), tmp_path / "run", progress=False, on_model=grab)
    assert seen[0].shape == (256, 3)  # gSDE: a weight per pi-head unit and action
    assert torch.equal(seen[0][:, :2], torch.full((256, 2), -1.35)) and torch.equal(seen[0][:, 2], torch.full((256,), -3.0))
    train(_cfg("total_timesteps=128", *sde), tmp_path / "run", resume=tmp_path / "run" / "resume",
          progress=False, on_model=grab)
    assert read_train_state_meta(tmp_path / "run" / "resume")["num_timesteps"] == 128
    assert seen[1].shape == (256, 3) and not torch.equal(seen[1], seen[0])  # resumed the trained matrix
    actor = PolicyRunner.load(tmp_path / "run" / "latest.safetensors")  # the flight path loads it
    assert actor.metadata["network"]["exploration"] == "sde"
    with pytest.raises(ConfigError, match=r"train\.exploration: 'gaussian' requested .* 'sde'"):
        load_train_state(tmp_path / "run" / "resume", make_vec_env(_cfg()), cfg=_cfg())


def test_sde_config_fields_are_checked_and_reach_ppo() -> None:
    with pytest.raises(ConfigError, match="sde_sample_freq"):
        load_config(None, ["sde_sample_freq=0"])
    with pytest.raises(ConfigError, match="exploration"):
        load_config(None, ["exploration=\"pink\""])
    assert "sde_sample_freq" not in ppo_kwargs(load_config(None, []))  # the Gaussian run's PPO is SB3's
    cfg = load_config(None, ["exploration=\"sde\"", "sde_sample_freq=30"])
    assert ppo_kwargs(cfg)["sde_sample_freq"] == 30 and cfg.network_spec().exploration == "sde"
    held = load_config(None, ["exploration=\"held\"", "sde_sample_freq=30"])
    assert ppo_kwargs(held)["sde_sample_freq"] == 30 and held.network_spec().log_std_shape == (1, 3)
    with pytest.raises(ConfigError, match="exploration: 'held' needs a recurrent variant"):
        load_config(None, ["exploration=\"held\"", "variant=\"no-lstm\""])


@pytest.mark.parametrize("extra", [("init_log_std=-1.0",), ("exploration=\"held\"", "init_log_std=-1.0"),
                                   ("exploration=\"sde\"", "init_log_std=-1.35")])
def test_the_rollouts_action_spread_is_logged(tmp_path: Path, extra: tuple[str, ...]) -> None:
    train(_cfg("total_timesteps=64", *extra), tmp_path / "run", progress=False)
    with (tmp_path / "run" / "logs" / "progress.csv").open() as f:
        row = next(csv.DictReader(f))
    spread = [float(row[f"rollout/action_std_{a}"]) for a in "xyz"]
    if "sde" not in extra[0]:  # the Gaussian, held or not: exp(log_std), the same at every decision
        assert spread == pytest.approx([np.exp(-1.0)] * 3, rel=1e-5)
    else:  # gSDE: the pi head's output norm (~3.9 at a fresh network) x exp(-1.35), about 1
        assert all(0.5 < s < 2.0 for s in spread)


def test_a_linear_learning_rate_follows_the_run_s_step_count_across_a_resume(tmp_path: Path) -> None:
    sched = ("learning_rate=0.001", "learning_rate_final=0.0001")
    assert ppo_kwargs(_cfg(*sched))["learning_rate"](0.5) == pytest.approx(5.5e-4)
    assert ppo_kwargs(_cfg())["learning_rate"] == 0.001  # unset: the constant (TINY sets 0.001)
    with pytest.raises(ConfigError, match="learning_rate_final"):
        _cfg("learning_rate_final=-0.1")
    run = tmp_path / "run"
    train(_cfg("total_timesteps=128", *sched), run, progress=False)
    train(_cfg("total_timesteps=256", *sched), run, resume=run / "resume", progress=False)
    with (run / "logs" / "progress.csv").open() as f:
        rows = [(int(float(r["time/total_timesteps"])), float(r["train/learning_rate"]))
                for r in csv.DictReader(f) if r["train/learning_rate"]]
    # SB3 sets each update's rate from the budget left after its rollout, 1 - steps / total, the
    # total being the config's (on the resume 256, not the resumed call's remainder), and logs it
    # in the next rollout's row: the update after step 64 of 128 (0.5 left), after 192 of 256 (0.25);
    # each run's last update (after step 128 of 128, 256 of 256: none left, the final rate) in the
    # row the run ends with
    assert [s for s, _ in rows] == [128, 128, 256, 256]
    assert [lr for _, lr in rows] == pytest.approx([1e-4 + 9e-4 * 0.5, 1e-4, 1e-4 + 9e-4 * 0.25, 1e-4])


def test_the_last_update_and_the_final_validation_reach_progress_csv(tmp_path: Path) -> None:
    train(_cfg(), tmp_path / "run", progress=False)  # 128 steps: two rollouts, two updates
    with (tmp_path / "run" / "logs" / "progress.csv").open() as f:
        rows = list(csv.DictReader(f))
    # a row per rollout, then the run's last: the second update's train/* and the final validation
    assert [int(r["time/total_timesteps"]) for r in rows] == [64, 128, 128]
    assert rows[1]["train/value_loss"] and rows[2]["train/value_loss"]  # the first update's, then the second's
    assert rows[1]["train/value_loss"] != rows[2]["train/value_loss"]
    assert not rows[1]["eval/success_rate"] and float(rows[2]["eval/success_rate"]) >= 0.0
    evals = json.loads((tmp_path / "run" / "evaluations.json").read_text())
    assert [e["steps"] for e in evals] == [128]
    assert float(rows[2]["eval/success_rate"]) == pytest.approx(evals[0]["success_rate"])


def test_an_entropy_schedule_sets_each_update_s_coefficient_by_the_run_s_step_count(tmp_path: Path) -> None:
    sched = ("ent_coef=0.02", "ent_coef_final=0.0")
    assert ent_coef_at(_cfg(*sched), 64) == pytest.approx(0.01)  # half of total_timesteps=128
    assert ent_coef_at(_cfg(*sched), 1_000) == 0.0  # past the budget: held at the final value
    assert ent_coef_at(_cfg("ent_coef=0.02"), 64) == 0.02  # unset: the constant
    with pytest.raises(ConfigError, match="ent_coef_final"):
        _cfg("ent_coef_final=-0.1")
    run = tmp_path / "run"
    seen: list[float] = []
    model_box: list[BaseAlgorithm] = []
    train(_cfg(*sched), run, progress=False, on_model=model_box.append)
    seen.append(model_box[-1].ent_coef)
    train(_cfg("total_timesteps=256", *sched), run, resume=run / "resume", progress=False,
          on_model=model_box.append)
    seen.append(model_box[-1].ent_coef)
    with (run / "logs" / "progress.csv").open() as f:
        rows = [(int(float(r["time/total_timesteps"])), float(r["train/ent_coef"]))
                for r in csv.DictReader(f) if r.get("train/ent_coef")]
    # set after each rollout, before its update: steps 64 and 128 of 128, then 192 and 256 of 256
    # on the resume (the config's total), the rows of the runs' rollouts and last updates
    by_step = dict(rows)
    assert by_step[64] == pytest.approx(0.01) and by_step[128] == pytest.approx(0.0)
    assert by_step[192] == pytest.approx(0.02 * 0.25) and by_step[256] == pytest.approx(0.0)
    assert seen == [0.0, 0.0]  # the models' coefficient when their last update ran
