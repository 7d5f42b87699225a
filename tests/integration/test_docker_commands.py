"""The Docker images run the same install script as CI, and the compose file's two command
lines fly a simulated episode: checked here by running exactly those command lines as local
processes (no container engine needed), with the service names mapped to loopback."""

from __future__ import annotations

import json
import re
from pathlib import Path

import pytest

from simulator.flight import free_udp_port

from .hil import finish, spawn

yaml = pytest.importorskip("yaml")
pytestmark = pytest.mark.slow
REPO = Path(__file__).resolve().parents[2]


def test_dockerfile_installs_with_the_ci_script() -> None:
    dockerfile = (REPO / "docker" / "Dockerfile").read_text()
    assert "RUN tools/install.sh" in dockerfile
    assert "tools/install.sh test" in (REPO / ".ci" / "run").read_text()
    assert "tools/install.sh test" in (REPO / "README.md").read_text()


def test_compose_command_lines_fly_an_episode(tmp_path: Path) -> None:
    services = yaml.safe_load((REPO / "docker" / "compose.yaml").read_text())["services"]
    mav, lidar = free_udp_port(), free_udp_port()

    def local(args: list[str]) -> list[str]:
        out = []
        for a in args:
            a = a.replace("companion:14540", f"127.0.0.1:{mav}").replace("0.0.0.0:14540", f"127.0.0.1:{mav}")
            a = a.replace("companion:14600", f"127.0.0.1:{lidar}").replace("0.0.0.0:14600", f"127.0.0.1:{lidar}")
            out.append(re.sub(r"^/tmp/", str(tmp_path) + "/", a))
        return out

    comp = spawn("companion", *local(services["companion"]["command"]), "--result-json", str(tmp_path / "r.json"),
                 log=tmp_path / "companion.log")
    sim = spawn("uav-sim", *local(services["sim"]["command"]), log=tmp_path / "sim.log")
    rc = finish(comp, sim)
    outcome = json.loads((tmp_path / "outcome.json").read_text())
    result = json.loads((tmp_path / "r.json").read_text())
    # the flight ran end to end with the shipped weights: a documented outcome on both sides
    assert outcome["outcome"] in ("goal", "collision", "timeout"), outcome
    assert (rc, result["outcome"]) in {(0, "goal"), (3, "collision"), (4, "timeout")}, (rc, result)
    assert (tmp_path / "flight" / "flight.tlog").stat().st_size > 0
