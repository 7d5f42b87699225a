"""uav-fly flies every scenario its --help offers (the arena's episodes, the large worlds' missions),
and refuses the ones it does not offer."""

from __future__ import annotations

import re
import subprocess
import sys

import pytest

from simulator.commands.uav_fly import main
from simulator.flight import EPISODE_SCENARIOS, MISSION_SCENARIOS, fly
from simulator.world.large_world import LARGE_PRESETS
from simulator.world.scenarios import MIXTURES, PRESETS


def _offered() -> tuple[list[str], list[str]]:
    text = subprocess.run([sys.executable, "-m", "simulator.commands.uav_fly", "--help"], capture_output=True, text=True,
                          check=True).stdout
    flat = " ".join(text.split())
    (names,) = re.findall(r"--scenario SCENARIO one of: ([a-z0-9, -]+?) \(uav", flat)
    (large,) = re.findall(r"or a large world, ([a-z0-9, -]+?) \(a mission\)", flat)
    return [n.strip() for n in names.split(",")], [n.strip() for n in large.split(",")]


def test_help_offers_exactly_the_scenarios_uav_sim_flies(capsys: pytest.CaptureFixture[str]) -> None:
    episodes, missions = _offered()
    assert sorted(episodes) == EPISODE_SCENARIOS == sorted(set(PRESETS) - {"empty"})
    assert sorted(missions) == MISSION_SCENARIOS == sorted(LARGE_PRESETS)
    # a mixture draws its scenario per episode, and uav-sim's empty is free flight: neither is one episode
    for mixture in [*MIXTURES, "empty"]:
        with pytest.raises(SystemExit) as exc:
            main(["--scenario", mixture])
        assert exc.value.code == 2 and "--scenario" in capsys.readouterr().err


@pytest.mark.slow
@pytest.mark.parametrize("scenario", EPISODE_SCENARIOS)
def test_every_offered_scenario_flies_to_an_outcome(scenario: str, tmp_path) -> None:
    out = fly(scenario, 0, 7, policy="goal-shield", log_dir=tmp_path)
    assert out.sim.get("outcome") in ("goal", "collision", "timeout"), out
    assert out.companion_line.startswith("outcome="), out.companion_line
