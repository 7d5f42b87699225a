"""Bad input on the command line of the flight commands (companion, companion doctor, uav-sim,
uav-fly, uav-soak, uav-sim-bench): exit 2, one line naming the flag, no traceback, checked before a link opens, a world
is built or a process starts. Each case calls the command's ``main(argv)`` in-process."""

from __future__ import annotations

import os
from collections.abc import Callable
from pathlib import Path

import pytest

from companion.commands import companion as companion_cli
from simulator.commands import uav_fly, uav_sim, uav_sim_bench, uav_soak

from .refusal import assert_refused

BINARY = b"\x00\x01\x02\xffnot text"
#: nothing answers here: a case that got past its checks would wait on this link, not fly
QUIET = ["--connect", "udpin:127.0.0.1:0", "--lidar", "udp:127.0.0.1:0"]
GOAL = ["--goal", "1,1,-2"]


@pytest.fixture(scope="module")
def files(tmp_path_factory: pytest.TempPathFactory) -> dict[str, str]:
    root = tmp_path_factory.mktemp("bad-flight-input")
    binary = root / "binary.bin"
    binary.write_bytes(BINARY)
    binary.chmod(0o600)
    a_file = root / "a-file"
    a_file.write_text("x\n")
    tomls = {
        "unknown_key": "[mission]\nbogus = 1\n",
        "inf_hold": "[watchdog]\nlidar_hold_s = inf\n",
        "nan_heartbeat": "[watchdog]\nheartbeat_lost_s = nan\n",
        "far_goal": "[mission]\ngoal_ned_m = [1e9, 0.0, -2.0]\n",
        "sim_unknown_key": "[timing]\nbogus = 1\n",
        "sim_nan_param": "[autopilot.params]\nMPC_XY_VEL_MAX = nan\n",
    }
    out = {"binary": str(binary), "dir": str(root), "file": str(a_file),
           "missing": str(root / "missing" / "nothing.here"), "under_file": str(a_file / "x.json")}
    for name, text in tomls.items():
        (root / f"{name}.toml").write_text(text)
        out[name] = str(root / f"{name}.toml")
    return out


C, S, F, K, B = companion_cli.main, uav_sim.main, uav_fly.main, uav_soak.main, uav_sim_bench.main

#: (command, its main, argv with {placeholders}, the flag the message must name)
CASES: list[tuple[str, Callable, list[str], str]] = [
    # companion: goals
    ("companion", C, ["--goal", "nan,0,-2"], "--goal"),
    ("companion", C, ["--goal", "inf,0,-2"], "--goal"),
    ("companion", C, ["--goal", "1e9,0,-2"], "--goal"),
    ("companion", C, ["--goal", "1,1,3"], "--goal"),  # below the origin
    ("companion", C, ["--goal", "1,2"], "--goal"),
    ("companion", C, ["--config", "{far_goal}"], "--config"),
    ("companion", C, ["--goal", "mission", "--geofence-radius", "0"], "--geofence-radius"),
    ("companion", C, ["--goal", "mission", "--geofence-radius", "nan"], "--geofence-radius"),
    ("companion", C, ["--goal", "20,0,-2", "--geofence-radius", "10"], "--goal"),
    # companion: the config file
    ("companion", C, ["--config", "{binary}"], "--config"),
    ("companion", C, ["--config", "{dir}"], "--config"),
    ("companion", C, ["--config", "{missing}"], "--config"),
    ("companion", C, ["--config", "{unknown_key}"], "--config"),
    ("companion", C, ["--config", "{inf_hold}"], "--config"),
    ("companion", C, ["--config", "{nan_heartbeat}"], "--config"),
    # companion: links, ports and levels
    ("companion", C, [*GOAL, "--lidar", "udp:127.0.0.1:99999"], "--lidar"),
    ("companion", C, [*GOAL, "--lidar", "tcp:127.0.0.1:14600"], "--lidar"),
    ("companion", C, [*GOAL, "--connect", "udpout:127.0.0.1:70000"], "--connect"),
    ("companion", C, [*GOAL, "--connect", "bogus:127.0.0.1:14540"], "--connect"),
    ("companion", C, [*GOAL, "--connect", "/dev/ttyACM0,fast"], "--connect"),
    ("companion", C, [*GOAL, "--lidar-source", "1.2.3"], "--lidar-source"),
    # companion: the shield's extensions
    ("companion", C, [*GOAL, "--shield-closing-horizon", "3"], "--shield-closing-horizon"),
    ("companion", C, [*GOAL, "--shield-repulsion", "nan"], "--shield-repulsion"),
    ("companion", C, [*GOAL, "--no-shield", "--shield-repulsion", "0.5"], "--shield-repulsion"),
    ("companion", C, [*GOAL, "--log-level", "LOUD"], "--log-level"),
    # companion: paths
    ("companion", C, [*GOAL, *QUIET, "--log-dir", "{file}"], "--log-dir"),
    ("companion", C, [*GOAL, *QUIET, "--log-dir", "{under_file}"], "--log-dir"),
    ("companion", C, [*GOAL, *QUIET, "--result-json", "{dir}"], "--result-json"),
    ("companion", C, [*GOAL, *QUIET, "--result-json", "{under_file}"], "--result-json"),
    ("companion", C, [*GOAL, *QUIET, "--weights", "{missing}"], "--weights"),
    ("companion", C, [*GOAL, *QUIET, "--weights", "{dir}"], "--weights"),
    ("companion", C, [*GOAL, *QUIET, "--weights", "{binary}"], "--weights"),
    ("companion", C, [*GOAL, *QUIET, "--signing-key", "{missing}"], "--signing-key"),
    ("companion", C, [*GOAL, *QUIET, "--signing-key", "{dir}"], "--signing-key"),
    ("companion", C, [*GOAL, *QUIET, "--signing-key", "{binary}"], "--signing-key"),
    ("companion", C, [*GOAL, *QUIET, "--lidar-key", "{missing}"], "--lidar-key"),
    ("companion", C, [*GOAL, *QUIET, "--lidar-key", "{binary}"], "--lidar-key"),
    # companion: numbers and options that do nothing
    ("companion", C, [*GOAL, "--takeoff", "--takeoff-alt", "nan"], "--takeoff-alt"),
    ("companion", C, [*GOAL, "--takeoff", "--takeoff-alt", "50"], "--takeoff-alt"),
    ("companion", C, [*GOAL, "--takeoff-alt", "2"], "--takeoff-alt"),
    ("companion", C, [*GOAL, "--max-flight-s", "inf"], "--max-flight-s"),
    ("companion", C, [*GOAL, "--max-flight-s", "-1"], "--max-flight-s"),
    ("companion", C, [*GOAL, "--flights", "-1"], "--flights"),
    ("companion", C, [*GOAL, "--flights", "3"], "--flights"),
    ("companion", C, [*GOAL, "--policy", "goal-shield", "--weights", "{file}"], "--weights"),
    ("companion", C, [*GOAL, "--policy", "goal-shield", "--backend", "onnx"], "--backend"),
    ("companion", C, [*GOAL, "--backend", "abacus"], "--backend"),
    ("companion", C, [*GOAL, "--on-goal", "fly-away"], "--on-goal"),
    # companion doctor
    ("doctor", C, ["doctor", "--connect", "udpout:127.0.0.1:99999"], "--connect"),
    ("doctor", C, ["doctor", "--connect", "nope:1.2.3.4:5"], "--connect"),
    ("doctor", C, ["doctor", "--lidar", "udp:127.0.0.1:99999"], "--lidar"),
    ("doctor", C, ["doctor", "--duration", "nan"], "--duration"),
    ("doctor", C, ["doctor", "--duration", "0"], "--duration"),
    ("doctor", C, ["doctor", "--heartbeat-timeout", "inf"], "--heartbeat-timeout"),
    ("doctor", C, ["doctor", "--heartbeat-timeout", "-1"], "--heartbeat-timeout"),
    ("doctor", C, ["doctor", "--signing-key", "{missing}"], "--signing-key"),
    ("doctor", C, ["doctor", "--signing-key", "{dir}"], "--signing-key"),
    ("doctor", C, ["doctor", "--json", "{dir}"], "--json"),
    ("doctor", C, ["doctor", "--json", "{under_file}"], "--json"),
    # uav-sim
    ("uav-sim", S, ["--config", "{binary}"], "--config"),
    ("uav-sim", S, ["--config", "{dir}"], "--config"),
    ("uav-sim", S, ["--config", "{missing}"], "--config"),
    ("uav-sim", S, ["--config", "{sim_unknown_key}"], "--config"),
    ("uav-sim", S, ["--config", "{sim_nan_param}"], "--config"),
    ("uav-sim", S, ["--outcome-json", "{dir}"], "--outcome-json"),
    ("uav-sim", S, ["--outcome-json", "{under_file}"], "--outcome-json"),
    ("uav-sim", S, ["--mavlink", "udpout:127.0.0.1:99999"], "--mavlink"),
    ("uav-sim", S, ["--mavlink", "tcp:1.2.3.4:5"], "--mavlink"),
    ("uav-sim", S, ["--gcs", "udpout:127.0.0.1:0"], "--gcs"),
    ("uav-sim", S, ["--lidar-out", "127.0.0.1:99999"], "--lidar-out"),
    ("uav-sim", S, ["--speed", "inf"], "--speed"),
    ("uav-sim", S, ["--speed", "0"], "--speed"),
    ("uav-sim", S, ["--lidar-noise", "nan"], "--lidar-noise"),
    ("uav-sim", S, ["--lidar-dropout", "1.5"], "--lidar-dropout"),
    ("uav-sim", S, ["--lockstep-timeout-s", "-1"], "--lockstep-timeout-s"),
    ("uav-sim", S, ["--stream-rate", "ATTITUDE=inf"], "--stream-rate"),
    ("uav-sim", S, ["--episodes", "-1"], "--episodes"),
    ("uav-sim", S, ["--instance", "x"], "--instance"),
    ("uav-sim", S, ["--scenario", "zz"], "--scenario"),
    ("uav-sim", S, ["--signing-key", "{missing}"], "--signing-key"),
    ("uav-sim", S, ["--lidar-key", "{dir}"], "--lidar-key"),
    ("uav-sim", S, ["--log-level", "LOUD"], "--log-level"),
    # uav-fly
    ("uav-fly", F, ["--scenario", "zz"], "--scenario"),
    ("uav-fly", F, ["--instance", "-1"], "--instance"),
    ("uav-fly", F, ["--episode-seed", "x"], "--episode-seed"),
    ("uav-fly", F, ["--weights", "{missing}"], "--weights"),
    ("uav-fly", F, ["--policy", "goal-shield", "--weights", "{file}"], "--weights"),
    ("uav-fly", F, ["--log-dir", "{file}"], "--log-dir"),
    ("uav-fly", F, ["--timeout-s", "nan"], "--timeout-s"),
    ("uav-fly", F, ["--timeout-s", "0"], "--timeout-s"),
    ("uav-fly", F, ["--mission", "--scenario", "a"], "--mission"),
    ("uav-fly", F, ["--mission", "--timeout-s", "0.5"], "--timeout-s"),
    # uav-soak: checked before either process starts; --warmup-s's check (against the run's
    # length) comes after every flag's own, so it masks none of them
    ("uav-soak", K, ["--scenario", "zz"], "--scenario"),
    ("uav-soak", K, ["--scenario", "zz", "--minutes", "0.1"], "--scenario"),
    ("uav-soak", K, ["--minutes", "0"], "--minutes"),
    ("uav-soak", K, ["--minutes", "nan"], "--minutes"),
    ("uav-soak", K, ["--minutes", "0.1"], "--warmup-s"),
    ("uav-soak", K, ["--instance", "-1"], "--instance"),
    ("uav-soak", K, ["--max-late-fraction", "2"], "--max-late-fraction"),
    ("uav-soak", K, ["--max-rss-growth-mb", "-1"], "--max-rss-growth-mb"),
    ("uav-soak", K, ["--out", "{file}"], "--out"),
    ("uav-soak", K, ["--scenarioo", "a"], "--scenarioo"),
    # uav-sim-bench: before either uav-sim process starts
    ("uav-sim-bench", B, ["--scenario", "zz", "--seconds", "1"], "--scenario"),
    ("uav-sim-bench", B, ["--seconds", "nan"], "--seconds"),
    ("uav-sim-bench", B, ["--instance", "-1"], "--instance"),
    ("uav-sim-bench", B, ["--episode-seed", "x"], "--episode-seed"),
    ("uav-sim-bench", B, ["--json", "{under_file}"], "--json"),
    ("uav-sim-bench", B, ["--scenarioo", "a"], "--scenarioo"),
]


@pytest.mark.parametrize("name, entry, argv, flag", CASES, ids=[f"{c[0]} {' '.join(c[2])}" for c in CASES])
def test_bad_flight_input_exits_2_naming_the_flag(name: str, entry: Callable, argv: list[str], flag: str,
                                                  files: dict[str, str],
                                                  capsys: pytest.CaptureFixture[str]) -> None:
    assert_refused(entry, [a.format(**files) for a in argv], flag, capsys)


def test_the_matrix_is_large_enough() -> None:
    assert len(CASES) >= 40 and {c[0] for c in CASES} == {"companion", "doctor", "uav-sim", "uav-fly", "uav-soak",
                                                             "uav-sim-bench"}


def test_sim_outcome_json_on_a_directory_leaves_no_tmp(files: dict[str, str], tmp_path: Path) -> None:
    from simulator.world.episode import write_outcome

    target = tmp_path / "out.json"
    target.mkdir()
    assert uav_sim.main(["--outcome-json", str(target)]) == 2
    with pytest.raises(OSError):  # the write itself, should the directory appear after the start
        write_outcome(target, {"outcome": "goal"})
    assert sorted(os.listdir(tmp_path)) == ["out.json"]


@pytest.mark.parametrize("flag", ["--lidar", "--connect"])
def test_a_port_in_use_is_one_line_naming_the_flag(flag: str, capsys: pytest.CaptureFixture[str]) -> None:
    import socket

    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as taken:
        taken.bind(("127.0.0.1", 0))
        busy = f"{'udp' if flag == '--lidar' else 'udpin'}:127.0.0.1:{taken.getsockname()[1]}"
        ports = {"--lidar": "udp:127.0.0.1:0", "--connect": "udpin:127.0.0.1:0", flag: busy}
        rc = companion_cli.main([*GOAL, "--policy", "goal-shield", "--lidar", ports["--lidar"],
                                 "--connect", ports["--connect"]])
    err = capsys.readouterr().err
    assert rc == 2 and flag in err and "in use" in err and "Traceback" not in err, err
