"""MAVLink 2 signing over real processes: uav-sim refuses unsigned, forged and replayed
commands; a signed companion flies a signed sim to the goal."""

from __future__ import annotations

import os
import socket
from pathlib import Path

from pymavlink.dialects.v20 import common as mav

from companion.core.signing import enable_signing
from simulator.flight import fly, free_udp_port

from .conftest import read_json

KEY = bytes(range(32))
ARMED = mav.MAV_MODE_FLAG_SAFETY_ARMED


def _key_file(tmp_path: Path, key: bytes = KEY) -> Path:
    p = tmp_path / "signing.key"
    p.write_text(key.hex() + "\n")
    os.chmod(p, 0o600)
    return p


def _arm_frame(packer: mav.MAVLink, arm: bool) -> bytes:
    msg = packer.command_long_encode(1, 1, mav.MAV_CMD_COMPONENT_ARM_DISARM, 0, 1.0 if arm else 0.0,
                                     0, 0, 0, 0, 0, 0)
    return msg.pack(packer)


def _armed(client) -> bool:
    hb = client.wait_heartbeat(3.0)
    assert hb is not None, "no heartbeat from the sim"
    return bool(hb.base_mode & ARMED)


def test_sim_accepts_only_correctly_signed_fresh_commands(client, start_sim, tmp_path) -> None:
    key = _key_file(tmp_path)
    outcome = tmp_path / "outcome.json"
    sim = start_sim("--scenario", "empty", "--mavlink", f"udpout:127.0.0.1:{client.port}", "--lidar-out",
                    f"127.0.0.1:{free_udp_port()}", "--outcome-json", str(outcome), "--signing-key", str(key))
    enable_signing(client.conn.mav, KEY, sign_outgoing=True)
    assert client.wait_heartbeat() is not None  # the sim's frames verify with our key
    (sim_addr,) = client.conn.clients
    attacker = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    try:
        unsigned = mav.MAVLink(None, srcSystem=255, srcComponent=190)
        forged = mav.MAVLink(None, srcSystem=255, srcComponent=190)
        enable_signing(forged, bytes(32), sign_outgoing=True)
        for packer in (unsigned, forged):
            attacker.sendto(_arm_frame(packer, True), sim_addr)
        assert client.recv("COMMAND_ACK", 1.0) is None
        assert not _armed(client)

        ack, _ = client.command(mav.MAV_CMD_COMPONENT_ARM_DISARM, 1)
        assert ack is not None and ack.result == mav.MAV_RESULT_ACCEPTED
        assert _armed(client)
        # a genuine signed DISARM, captured and sent once: accepted (the ACK goes to its sender)
        disarm = _arm_frame(client.conn.mav, False)
        attacker.sendto(disarm, sim_addr)
        attacker.settimeout(2.0)
        assert attacker.recv(65535)  # COMMAND_ACK
        client.pump(0.5)
        assert not _armed(client)
        ack, _ = client.command(mav.MAV_CMD_COMPONENT_ARM_DISARM, 1)
        assert ack is not None and ack.result == mav.MAV_RESULT_ACCEPTED
        # ... and replayed later: refused, the vehicle stays armed
        attacker.sendto(disarm, sim_addr)
        attacker.settimeout(1.0)
        try:
            reply = attacker.recv(65535)
        except TimeoutError:
            reply = None
        assert reply is None
        client.pump(0.5)
        assert _armed(client)
    finally:
        attacker.close()
    sim.stop()
    rejects = read_json(outcome)["input_rejects"]
    assert rejects.get("bad_signature", 0) >= 3, rejects


def test_signed_companion_flies_a_signed_sim_to_the_goal(tmp_path: Path) -> None:
    key = str(_key_file(tmp_path))
    out = fly("a", 0, 2, policy="goal-shield", timeout_s=180,
              extra_sim=["--signing-key", key], extra_companion=["--signing-key", key])
    assert out.sim["outcome"] == "goal", out
    assert out.companion_rc == 0
    assert out.sim["input_rejects"].get("bad_signature", 0) == 0, out.sim


def test_world_readable_key_stops_both_processes_at_start(tmp_path: Path) -> None:
    import subprocess
    import sys

    key = _key_file(tmp_path)
    os.chmod(key, 0o644)
    for module in ("simulator.commands.uav_sim", "companion.commands.companion"):
        r = subprocess.run([sys.executable, "-m", module, "--signing-key", str(key)], capture_output=True,
                           text=True, timeout=60)
        assert r.returncode == 2, (module, r.stderr)
        assert "world-readable" in r.stderr and "chmod 600" in r.stderr, r.stderr
