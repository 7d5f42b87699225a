"""uav-train config: Table 2 defaults, TOML + overrides, errors that name the field."""

from __future__ import annotations

import json
import tomllib
from pathlib import Path

import pytest

from companion.core.config_file import config_to_toml
from companion.core.errors import ConfigError
from companion.core.spec import REWARD
from policies.commands.uav_train import main
from policies.training.config import TrainConfig, load_config
from policies.training.curriculum import stage_at


def test_defaults_are_table_2() -> None:
    cfg = TrainConfig()
    assert (cfg.gamma, cfg.gae_lambda, cfg.clip_range) == (0.99, 0.95, 0.2)
    assert cfg.n_steps * cfg.n_envs == 19_200
    assert (cfg.learning_rate, cfg.ent_coef, cfg.batch_size) == (2.5e-4, 0.015, 256)
    assert (cfg.vf_coef, cfg.max_grad_norm) == (0.5, 0.5)


def test_toml_and_overrides(tmp_path: Path) -> None:
    f = tmp_path / "c.toml"
    f.write_text('n_epochs = 7\nvariant = "no-stack"\n[curriculum]\nbeta_start = 0.5\n')
    cfg = load_config(f, ["n_epochs=2", "evaluation.scenarios=[\"a\"]"])
    assert cfg.n_epochs == 2 and cfg.variant == "no-stack" and not cfg.frame_stack
    assert cfg.curriculum.beta_start == 0.5 and cfg.evaluation.scenarios == ("a",)


def test_resolved_config_round_trips_through_toml() -> None:
    cfg = load_config(None, ["variant=\"no-shield\"", "n_epochs=3"])
    again = TrainConfig(**tomllib.loads(config_to_toml(cfg)))
    assert again == cfg and not again.shield


@pytest.mark.parametrize(("override", "field"), [
    ("n_epoch=3", "train.n_epoch: unknown key"),
    ("curriculum.beta_start=1.5", "train.curriculum.beta_start"),
    ("batch_size=0", "train.batch_size"),
    ("variant=\"huge\"", "train.variant"),
    ("rollout_steps=1001", "rollout_steps"),
])
def test_bad_values_name_the_field(override: str, field: str) -> None:
    with pytest.raises(ConfigError, match=field.replace(".", r"\.")):
        load_config(None, [override])


def test_frozen() -> None:
    cfg = TrainConfig()
    with pytest.raises(ValueError):
        cfg.n_epochs = 1  # type: ignore[misc]


def test_cli_describe_and_bad_key(capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["--describe"]) == 0
    assert json.loads(capsys.readouterr().out) == {"total_params": 2_749_223, "actor_params": 2_156_838}
    assert main(["--describe", "--set", "no_such_key=1"]) == 2
    assert "train.no_such_key: unknown key" in capsys.readouterr().err


def test_curriculum_schedule() -> None:
    c = TrainConfig().curriculum
    total = 1_000_000
    s0 = stage_at(c, 0, total)
    assert (s0.label, s0.scenario, s0.instance, s0.beta) == ("1", "curriculum-1", 0, 0.3)
    s = stage_at(c, 150_000, total)
    assert (s.label, s.scenario, s.instance) == ("2a", "curriculum-2a", None)
    assert s.beta == pytest.approx(0.3 + 0.7 * 0.15 / 0.4)
    assert stage_at(c, 250_000, total).scenario == "curriculum-2b"
    assert stage_at(c, 400_000, total).scenario == "curriculum-2c"
    assert stage_at(c, 400_000, total).beta == pytest.approx(1.0)
    end = stage_at(c, total, total)
    assert (end.label, end.scenario, end.beta) == ("3", "curriculum-3", 1.0)


def test_curriculum_beta_held_through_stage_one() -> None:
    c = TrainConfig(curriculum={"beta_start": 0.1, "beta_ramp_begin": 0.1,
                                "beta_ramp_fraction": 0.45}).curriculum
    total = 1_000_000
    assert stage_at(c, 0, total).beta == pytest.approx(0.1)
    assert stage_at(c, 99_999, total).beta == pytest.approx(0.1)
    assert stage_at(c, 275_000, total).beta == pytest.approx(0.1 + 0.9 * 0.5)
    assert stage_at(c, 450_000, total).beta == pytest.approx(1.0)
    with pytest.raises(ConfigError, match=r"train\.curriculum: .*beta_ramp_begin must come before"):
        load_config(overrides=["curriculum.beta_ramp_begin=0.5", "curriculum.beta_ramp_fraction=0.4"])


def test_response_spread_reaches_the_training_envs_only_when_set() -> None:
    from policies.training.train import env_kwargs

    assert "response_spread" not in env_kwargs(TrainConfig())  # the nominal vehicle: envs as before
    assert env_kwargs(TrainConfig(response_spread=1.0))["response_spread"] == 1.0
    with pytest.raises(ConfigError, match=r"train\.response_spread"):
        load_config(overrides=["response_spread=1.5"])


def test_collision_reward_reaches_the_training_envs_only_when_changed() -> None:
    import gymnasium as gym

    from policies.training.train import env_kwargs

    assert "collision_reward" not in env_kwargs(TrainConfig())  # the paper's -150: envs as before
    cfg = load_config(Path("policies/configs/scratch-collision.toml"))
    env = gym.make("UAVNav-v0", **env_kwargs(cfg))
    assert env.unwrapped.reward_params.collision_reward == cfg.collision_reward == -500.0
    env.close()
    for bad in ("collision_reward=0", "collision_reward=nan"):
        with pytest.raises(ConfigError, match=r"train\.collision_reward"):
            load_config(overrides=[bad])



def test_vertical_progress_gain_reaches_the_training_envs_only_when_set() -> None:
    import gymnasium as gym

    from policies.training.train import env_kwargs

    assert "vertical_progress_gain" not in env_kwargs(TrainConfig())  # the paper's reward: envs as before
    cfg = load_config(Path("policies/configs/scratch-vertical.toml"))
    env = gym.make("UAVNav-v0", **env_kwargs(cfg))
    assert env.unwrapped.reward_params.vertical_progress_gain == cfg.vertical_progress_gain == 400.0
    env.close()
    for bad in ("vertical_progress_gain=-1", "vertical_progress_gain=nan"):
        with pytest.raises(ConfigError, match=r"train\.vertical_progress_gain"):
            load_config(overrides=[bad])


def test_detour_progress_reaches_the_training_envs_only_when_set() -> None:
    import gymnasium as gym

    from policies.training.train import env_kwargs

    assert "detour_progress" not in env_kwargs(TrainConfig())  # the paper's progress term
    cfg = load_config(Path("policies/configs/scratch-detour.toml"))
    env = gym.make("UAVNav-v0", **env_kwargs(cfg))
    assert env.unwrapped.config.detour_progress is True
    env.reset(seed=0)
    assert env.unwrapped.detour_m() >= 0.0
    env.close()
    with pytest.raises(ConfigError, match=r"train\.detour_progress"):
        load_config(overrides=["detour_progress=maybe"])


def test_detour_clearance_reaches_the_envs_reward_and_opens_gaps() -> None:
    """A smaller clearance opens the gaps of b's instance 1 that the shield passes only slowly,
    so its start's detour shrinks; the clearance travels only with ``detour_progress``."""
    import gymnasium as gym

    from policies.training.train import env_kwargs

    assert "detour_clearance_m" not in env_kwargs(TrainConfig(detour_clearance_m=0.16))
    detours = {}
    for clearance in (None, 0.16):
        overrides = ["detour_progress=true"] + ([f"detour_clearance_m={clearance}"] if clearance else [])
        cfg = load_config(overrides=overrides)
        kwargs = env_kwargs(cfg) | {"scenario": "b", "instance": 1, "split": "test"}
        env = gym.make("UAVNav-v0", **kwargs)
        assert env.unwrapped.reward_params.detour_clearance_m == cfg.detour_clearance_m
        env.reset(seed=3)
        detours[clearance] = env.unwrapped.detour_m()
        env.close()
    assert REWARD.detour_clearance_m == pytest.approx(0.232)
    assert 0.0 <= detours[0.16] < detours[None]
    for bad in ("detour_clearance_m=-0.1", "detour_clearance_m=nan"):
        with pytest.raises(ConfigError, match=r"train\.detour_clearance_m"):
            load_config(overrides=[bad])


@pytest.mark.parametrize("path", sorted(Path("policies/configs").glob("*.toml")), ids=lambda p: p.name)
def test_every_shipped_config_loads(path: Path) -> None:
    """The recipes the docs name load with the command they are for: uav-pretrain's
    (pretrain*.toml, critic-fit.toml), else uav-train's."""
    from policies.training.pretrain_config import load_pretrain_config

    if path.name.startswith("pretrain") or path.name == "critic-fit.toml":
        assert load_pretrain_config(path, []).model_dump()
    else:
        assert load_config(path).total_timesteps > 0
