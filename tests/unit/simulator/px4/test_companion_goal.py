"""uav-sim logs each episode's goal as ``companion --goal`` takes it (local NED), and the README's
manual flight quotes the value for its episode."""

from __future__ import annotations

import re
from pathlib import Path

import numpy as np

from companion.core import frames
from simulator.px4.sim_loop import companion_goal
from simulator.world.scenarios import resolve, sample_episode, sample_layout

README = Path(__file__).resolve().parents[4] / "README.md"


def _goal(scenario: str, instance: int, seed: int) -> np.ndarray:
    cfg = resolve(scenario)
    return sample_episode(cfg, sample_layout(cfg, instance, "test"), instance, seed, "test").goal_enu_m


def test_the_logged_goal_is_the_enu_goal_in_ned() -> None:
    enu = _goal("a", 0, 7)
    ned = np.array([float(v) for v in companion_goal(enu).split(",")])
    np.testing.assert_allclose(ned, frames.enu_to_ned(enu), atol=1e-5)
    assert companion_goal(np.array([0.0, 0.0, 2.0])) == "0,0,-2"  # no "-0"


def test_the_readme_quotes_the_goal_of_its_episode() -> None:
    text = README.read_text()
    assert "uav-sim --scenario a --instance 0 --episode-seed 7" in text
    quoted = re.search(r"companion_goal_ned=([-\d.,]+)`", text).group(1)
    assert quoted == companion_goal(_goal("a", 0, 7))
    passed = re.search(r"companion --connect \S+ --goal=([-\d.,]+) ", text).group(1)
    np.testing.assert_allclose([float(v) for v in passed.split(",")],
                               [float(v) for v in quoted.split(",")], atol=0.01)
