"""A hostile peer at the companion's LiDAR port during one real-time HIL flight, measured.

    .venv/bin/python tools/lidar_attack.py --attack spoof --seed 7
    .venv/bin/python tools/lidar_attack.py --attack jump --seed 7

Runs uav-sim, the LiDAR relay and the companion of ``tests/integration/hil.py`` on loopback
(scenario a, instance 0, the shipped policy) and, from a foreign UDP port:

* ``spoof``: from the moment the companion believes the sensor (``--early``: from before
  the sim's first frame, so the spoofer is heard first) to the end, 30 Hz scans of an empty
  world, numbered as the real stream's next frame;
* ``jump``: one otherwise valid datagram with sequence 2**30, 1 s into OFFBOARD;
* ``none``: no attacker (the baseline).

``--key``: both processes with ``--lidar-key`` (the attacker has no key). Prints one JSON line: the companion's exit code and outcome, the sim's outcome, how many
decisions the companion made on frames that were not the real sensor's, and its LiDAR counters.
The attacker uses only the version-1 calls of ``companion.core.wire``, so without ``--key``
the script also measures a checkout that predates the link security (``PYTHONPATH=<it>``).
"""

from __future__ import annotations

import argparse
import contextlib
import json
import socket
import subprocess
import sys
import tempfile
import threading
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from companion.core import px4, wire
from simulator.flight import episode_goal_ned
from tests.integration.hil import hil


def _wait_for_pin(log: Path, relay_port: int, timeout_s: float = 60.0) -> None:
    """Until the companion logs that it believes the relay; a checkout without the pin logs no
    such line: then until the companion is in OFFBOARD's prestream (the sensor heard by then)."""
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        text = log.read_text() if log.exists() else ""
        if f"event=lidar_source address=127.0.0.1:{relay_port} " in text or "to=prestream" in text:
            return
        time.sleep(0.05)


def _decode(data: bytes, key: bytes | None) -> wire.LidarFrame:
    return wire.decode(data) if key is None else wire.decode(data, key=key)


def run(attack: str, seed: int, policy: str, early: bool = False, keyed: bool = False) -> dict:
    goal = ",".join(f"{v:.4f}" for v in episode_goal_ned("a", 0, seed, "test"))
    history: list[bytes] = []
    sent = {"n": 0}
    done = threading.Event()
    with tempfile.TemporaryDirectory(prefix="lidar-attack-") as d:
        tmp = Path(d)
        key = bytes(range(7, 39)) if keyed else None
        key_args: tuple[str, ...] = ()
        if key is not None:
            (tmp / "lidar.key").write_bytes(key)
            (tmp / "lidar.key").chmod(0o600)
            key_args = ("--lidar-key", str(tmp / "lidar.key"))
        with hil(tmp, scenario="a", goal=goal, companion_args=("--policy", policy, *key_args),
                 sim_args=("--instance", "0", "--episode-seed", str(seed), "--exit-after-episode", *key_args)) as h:
            relay, dest = h["relay"], h["relay"].target
            relay.mutate = lambda data: (history.append(data), [data])[1]

            def spoof() -> None:
                with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
                    t_end = time.monotonic() + 120.0
                    while not done.is_set() and time.monotonic() < t_end:
                        if history:
                            f = _decode(history[-1], key)
                            seq, stamp, yaw = f.sequence + 1, f.stamp_us + 1, f.yaw_ned_rad
                        else:  # --early: already sending before the sensor's first frame
                            seq, stamp, yaw = sent["n"], sent["n"] * 33_333 + 1, 0.0
                        s.sendto(wire.encode(np.full((5, 216), np.inf), seq, stamp, yaw), dest)
                        sent["n"] += 1
                        time.sleep(1 / 30)

            t = None
            if attack == "spoof":
                if not early:
                    _wait_for_pin(tmp / "companion.log", relay.port)
                t = threading.Thread(target=spoof, daemon=True)
                t.start()
            elif attack == "jump":
                h["gcs"].heartbeat()
                h["gcs"].wait_mode(px4.OFFBOARD, 60.0)
                time.sleep(1.0)
                f = _decode(history[-1], key)
                with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
                    s.sendto(wire.encode(f.ranges_m, 1 << 30, f.stamp_us, f.yaw_ned_rad), dest)
                sent["n"] = 1
            try:
                rc = h["companion"].wait(timeout=150)
            finally:
                done.set()
                if t is not None:
                    t.join(timeout=2)
            # with --exit-after-episode the sim ends at the outcome; a held vehicle has none yet:
            # then hil() stops it and the outcome JSON says "aborted"
            with contextlib.suppress(subprocess.TimeoutExpired):
                h["sim"].wait(timeout=30)
        result = json.loads((tmp / "result.json").read_text())
        outcome = json.loads((tmp / "outcome.json").read_text())
        real = {(f.sequence, f.stamp_us) for f in (_decode(d, key) for d in history)}
        rows = [json.loads(line) for line in (tmp / "logs" / "decisions.jsonl").read_text().splitlines()]
    lidar_keys = ("frames", "decode_errors", "out_of_order", "gaps", "missing", "lidar_foreign",
                  "lidar_unauthenticated", "lidar_contended", "lidar_resyncs", "lidar_repins")
    return {"attack": attack, "seed": seed, "early": early, "keyed": keyed, "sent": sent["n"], "companion_rc": rc, "outcome": result["outcome"],
            "reason": result["reason"], "sim_outcome": outcome["outcome"],
            "collision_kind": outcome.get("collision_kind"), "decisions": len(rows),
            "decisions_on_foreign_frames": sum((r["seq"], r["stamp_us"]) not in real for r in rows),
            "lidar": {k: result["stats"][k] for k in lidar_keys if k in result["stats"]}}


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="lidar_attack", description=__doc__,
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--attack", choices=("none", "spoof", "jump"), default="spoof")
    ap.add_argument("--seed", type=int, default=7, help="scenario a episode seed")
    ap.add_argument("--policy", choices=("proposed", "goal-shield"), default="proposed")
    ap.add_argument("--early", action="store_true", help="spoof from the sim's first frame on (race the sensor)")
    ap.add_argument("--key", action="store_true", help="uav-sim and companion with --lidar-key")
    args = ap.parse_args(argv)
    print(json.dumps(run(args.attack, args.seed, args.policy, args.early, args.key)), flush=True)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
