"""uav-sim's --controller flag and config field: parsed, checked (exit 2 naming it), given to the World."""

from __future__ import annotations

import pytest

from companion.core.errors import ConfigError
from simulator.commands import uav_sim
from simulator.px4.sim_config import SimConfig
from simulator.px4.sim_loop import SimRunner


def test_bad_controller_flag_exits_2_naming_it(capsys: pytest.CaptureFixture[str]) -> None:
    with pytest.raises(SystemExit) as exc:
        uav_sim.main(["--controller", "pid"])
    assert exc.value.code == 2
    assert "--controller" in capsys.readouterr().err


def test_bad_controller_in_config_names_the_field() -> None:
    with pytest.raises(ConfigError, match="controller"):
        SimConfig.load(None, {"controller": "pid"})


def test_controller_flag_reaches_the_world() -> None:
    args = uav_sim.build_parser().parse_args(["--controller", "dsl-pid", "--mavlink", "udpout:127.0.0.1:9",
                                               "--lidar-out", "127.0.0.1:9"])
    cfg = SimConfig.load(None, uav_sim.overrides_from_args(args))
    assert cfg.controller == "dsl-pid"
    assert SimConfig.load(None, {}).controller == "cascaded"
    runner = SimRunner(cfg)
    try:
        assert runner.world.controller == "dsl-pid"
    finally:
        runner.links.close()
        runner.lidar.close()
        runner.world.close()
