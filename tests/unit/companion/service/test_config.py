"""Companion config: defaults, TOML, overrides, and errors that name the field."""

from __future__ import annotations

from pathlib import Path

import pytest

from companion.commands.companion import main
from companion.core.errors import ConfigError
from companion.service.config import CompanionConfig


def test_defaults_are_px4_conventions() -> None:
    cfg = CompanionConfig()
    assert cfg.link.source_component == 191
    assert cfg.lidar.url.endswith(":14600")
    assert (cfg.watchdog.lidar_zero_s, cfg.watchdog.lidar_hold_s, cfg.watchdog.heartbeat_lost_s) == (0.1, 1.0, 3.0)
    assert cfg.mission.prestream_s >= 1.0


def test_toml_and_overrides(tmp_path: Path) -> None:
    f = tmp_path / "c.toml"
    f.write_text('[watchdog]\nlidar_zero_s = 0.2\n[mission]\non_goal = "land"\n')
    cfg = CompanionConfig.load(f, {"mission": {"goal_ned_m": (1.0, 2.0, -2.0)}})
    assert cfg.watchdog.lidar_zero_s == 0.2
    assert cfg.mission.on_goal == "land"
    assert cfg.mission.goal_ned_m == (1.0, 2.0, -2.0)


@pytest.mark.parametrize(
    ("toml", "field"),
    [("[watchdog]\nlidar_zero_s = -1\n", "companion.watchdog.lidar_zero_s"),
     ("[mission]\nonn_goal = 'hold'\n", "companion.mission.onn_goal: unknown key"),
     ("[watchdog]\nlidar_zero_s = 1.0\n", "lidar_zero_s must be below lidar_hold_s"),
     ("[bogus]\nx = 1\n", "companion.bogus: unknown key"),
     ("[mission]\nflights = 0\n", "back-to-back flights start from the ground and need takeoff")],
)
def test_bad_config_names_the_field(tmp_path: Path, toml: str, field: str) -> None:
    f = tmp_path / "c.toml"
    f.write_text(toml)
    with pytest.raises(ConfigError, match=field):
        CompanionConfig.load(f)


def test_cli_reports_config_error_and_exits_2(tmp_path: Path, capsys) -> None:
    f = tmp_path / "c.toml"
    f.write_text("[link]\ncommand_retries = 0\n")
    assert main(["--config", str(f)]) == 2
    assert "companion.link.command_retries" in capsys.readouterr().err


def test_cli_missing_weights_is_a_clear_error(tmp_path: Path, capsys) -> None:
    rc = main(["--weights", str(tmp_path / "nope.safetensors"), "--connect", "udpin:127.0.0.1:0",
               "--lidar", "udp:127.0.0.1:0"])
    assert rc == 2
    assert "nope.safetensors" in capsys.readouterr().err


def test_missing_config_file(tmp_path: Path) -> None:
    with pytest.raises(ConfigError, match="no such file"):
        CompanionConfig.load(tmp_path / "missing.toml")


def test_the_shield_extensions_build_the_shields_parameters() -> None:
    from companion.core.spec import SHIELD

    cfg = CompanionConfig.load(overrides={"policy": {"shield_closing_horizon_s": 0.5, "shield_repulsion": 0.25}})
    p = cfg.policy.shield_params()
    assert (p.closing_horizon_s, p.repulsion, p.decision_period_s) == (0.5, 0.25, SHIELD.decision_period_s)
    assert CompanionConfig().policy.shield_params() == SHIELD


def test_shield_extensions_without_the_shield_are_refused() -> None:
    with pytest.raises(ConfigError, match="--shield-repulsion"):
        CompanionConfig.load(overrides={"policy": {"shield": False, "shield_repulsion": 0.5}})


def test_unset_the_shield_is_the_one_the_weights_were_trained_with() -> None:
    trained = {"shield_closing_horizon_s": 0.25, "shield_repulsion": 1.0}
    p = CompanionConfig().policy.shield_params(trained)
    assert (p.closing_horizon_s, p.repulsion) == (0.25, 1.0)
    set_one = CompanionConfig.load(overrides={"policy": {"shield_closing_horizon_s": 0.5}}).policy
    assert (set_one.shield_params(trained).closing_horizon_s, set_one.shield_params(trained).repulsion) == (0.5, 0.0)
    paper = CompanionConfig.load(overrides={"policy": {"shield_repulsion": 0.0}}).policy.shield_params(trained)
    assert (paper.closing_horizon_s, paper.repulsion) == (0.0, 0.0)
