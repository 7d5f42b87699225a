"""``companion doctor`` against the real uav-sim: all green, and each problem named with its fix."""

from __future__ import annotations

import os
import subprocess
from pathlib import Path

import pytest

from companion.service.doctor import _Seen, diagnose
from simulator.flight import free_udp_port

from .hil import BIN, spawn, stop

pytestmark = pytest.mark.slow


def _doctor(tmp_path: Path, *sim_args: str, doctor_args: tuple[str, ...] = (),
            no_autopilot: bool = False) -> tuple[int, str]:
    mav, lidar = free_udp_port(), free_udp_port()
    sim_mav = free_udp_port() if no_autopilot else mav  # the sim's MAVLink elsewhere: nobody answers
    sim = spawn("uav-sim", "--scenario", "a", "--mavlink", f"udpout:127.0.0.1:{sim_mav}",
                "--lidar-out", f"127.0.0.1:{lidar}", "--log-level", "WARNING", *sim_args, log=tmp_path / "sim.log")
    try:  # its own process, as on a vehicle: the rates it measures are not the test runner's
        r = subprocess.run([str(BIN / "companion"), "doctor", "--connect", f"udpin:127.0.0.1:{mav}", "--lidar",
                            f"udp:127.0.0.1:{lidar}", "--duration", "2", "--heartbeat-timeout", "30", *doctor_args],
                           capture_output=True, text=True, timeout=90, env={**os.environ, "MAVLINK20": "1"})
    finally:
        stop(sim)
    return r.returncode, r.stdout


@pytest.mark.ci  # the slow group's representative in the default run
def test_doctor_reports_all_green_against_uav_sim(tmp_path: Path) -> None:
    # PX4's default offboard-loss action (COM_OBL_RC_ACT 0, Position mode) is a pilot's mode: the
    # doctor warns on it (below); with docs/px4.md's setting, Hold, every check passes
    config = tmp_path / "sim.toml"
    config.write_text("[autopilot.params]\nCOM_OBL_RC_ACT = 5\n")
    rc, text = _doctor(tmp_path, "--config", str(config))
    assert rc == 0, text
    lines = [ln for ln in text.splitlines() if ln[:4].strip() in ("OK", "WARN", "FAIL")]
    assert len(lines) == 9 and all(ln.startswith("OK") for ln in lines), text
    assert "OK    mavlink crc" in text and "fastcrc" in text
    assert "all checks passed" in text


def test_doctor_warns_on_px4s_default_offboard_loss_action(tmp_path: Path) -> None:
    _rc, text = _doctor(tmp_path)
    warn = [ln for ln in text.splitlines() if ln.startswith("WARN")]
    assert len(warn) == 1 and "COM_OBL_RC_ACT" in warn[0], text
    assert "FAIL" not in text, text


def test_doctor_names_a_missing_stream_and_its_px4_fix(tmp_path: Path) -> None:
    rc, text = _doctor(tmp_path, "--stream-rate", "LOCAL_POSITION_NED=0")
    assert rc == 1, text
    assert "FAIL  rate LOCAL_POSITION_NED" in text and "never arrived" in text
    assert "MAV_1_MODE = Onboard" in text
    assert "FAIL  local position" in text and "EKF2" in text
    assert "OK    rate ATTITUDE" in text


def test_doctor_sees_a_signing_autopilot_without_our_key(tmp_path: Path) -> None:
    key = tmp_path / "k"
    key.write_text("ab" * 32)
    os.chmod(key, 0o600)
    rc, text = _doctor(tmp_path, "--signing-key", str(key))
    assert rc == 1 and "FAIL  signing" in text and "--signing-key" in text, text
    rc, text = _doctor(tmp_path, "--signing-key", str(key), doctor_args=("--signing-key", str(key)))
    assert rc == 0 and "OK    signing" in text and "verified" in text, text


def test_crc_check_warns_on_the_pure_python_crc(monkeypatch: pytest.MonkeyPatch) -> None:
    from companion.core.mavlink import mavlink2
    from companion.service.doctor import crc_check

    assert crc_check().status == "ok"
    monkeypatch.setattr(mavlink2, "x25crc", mavlink2._x25crc_slow)
    c = crc_check()
    assert c.status == "warn" and "fastcrc" in c.fix


def test_a_state_stream_slower_than_the_watchdogs_need_fails_with_the_px4_setting(tmp_path: Path) -> None:
    rc, text = _doctor(tmp_path, "--stream-rate", "ATTITUDE=12")
    assert rc == 1, text
    line = next(ln for ln in text.splitlines() if "rate ATTITUDE" in ln)
    assert line.startswith("FAIL") and "100 ms state watchdog" in line, text
    assert "MAV_n_MODE = Onboard" in text and "mavlink stream" in text
    assert "OK    rate LOCAL_POSITION_NED" in text


def test_integer_parameters_are_read_as_px4_encodes_them(tmp_path: Path) -> None:
    """COM_OBL_RC_ACT is INT32: PX4 (and uav-sim) send its bytes in the float field; read as a
    float it was always 0."""
    cfg = tmp_path / "sim.toml"
    cfg.write_text("[autopilot.params]\nCOM_OBL_RC_ACT = 5\nCOM_OF_LOSS_T = 0.8\n")
    rc, text = _doctor(tmp_path, "--config", str(cfg))
    assert rc == 0, text
    assert "COM_OBL_RC_ACT = 5 (Hold)" in text and "COM_OF_LOSS_T = 0.8 s" in text, text


def test_no_autopilot_still_reports_the_lidar(tmp_path: Path) -> None:
    # the LiDAR is listened to for --duration from the start (the sim takes seconds to come up)
    rc, text = _doctor(tmp_path, no_autopilot=True, doctor_args=("--heartbeat-timeout", "11", "--duration", "10"))
    assert rc == 1, text
    assert "FAIL  heartbeat" in text
    assert "OK    lidar" in text and "frames/s" in text, text


def test_no_autopilot_is_one_failure_with_the_ports_to_check() -> None:
    (c,) = diagnose(_Seen(), None, "udp:0.0.0.0:14540", None, False, 3.0)
    assert c.status == "fail" and "14540" in c.fix and "MAV_1_CONFIG" in c.fix


def test_diagnose_without_an_autopilot_keeps_the_lidar_check() -> None:
    lidar = {"frames": 90, "rate_hz": 30.0, "decode_errors": 0, "missing": 0, "invalid_fraction": 0.0}
    checks = diagnose(_Seen(), lidar, "udp:0.0.0.0:14540", "udp:0.0.0.0:14600", False, 3.0)
    assert [(c.name, c.status) for c in checks] == [("heartbeat", "fail"), ("lidar", "ok")]


def test_the_lidar_key_checks_an_authenticated_stream_and_names_a_mismatch(tmp_path: Path) -> None:
    key, other = tmp_path / "lidar.key", tmp_path / "other.key"
    key.write_bytes(bytes(range(32)))
    other.write_bytes(bytes(range(1, 33)))
    key.chmod(0o600)
    other.chmod(0o600)
    rc, text = _doctor(tmp_path, "--lidar-key", str(key), doctor_args=("--lidar-key", str(key)))
    assert "OK    lidar" in text and "refused" not in text, text
    rc, text = _doctor(tmp_path, "--lidar-key", str(key), doctor_args=("--lidar-key", str(other)))
    assert rc == 1 and "FAIL  lidar" in text and "bad MAC" in text and "--lidar-key" in text, text
    rc, text = _doctor(tmp_path, "--lidar-key", str(key))  # no key: authenticated frames are refused
    assert rc == 1 and "FAIL  lidar" in text and "unauthenticated (or authenticated with no key set)" in text, text


def test_diagnose_reports_refused_frames_beside_good_ones() -> None:
    lidar = {"frames": 90, "rate_hz": 30.0, "decode_errors": 0, "missing": 0, "invalid_fraction": 0.0,
             "lidar_bad_mac": 4}
    (c,) = [c for c in diagnose(_Seen(), lidar, "udp:0.0.0.0:14540", "udp:0.0.0.0:14600", False, 3.0)
            if c.name == "lidar"]
    assert c.status == "warn" and "refused: 4 bad MAC" in c.detail
