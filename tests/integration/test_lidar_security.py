"""Hostile senders at the companion's LiDAR port during a real HIL flight (uav-sim, the LiDAR
relay of ``hil.py`` and the companion as processes on loopback): scans of an empty world from
foreign ports beside the real stream, replayed and sequence-jumping frames from the sensor's
own (spoofed) address, a flood. The flight must end at its goal, fly only the real sensor's
frames, and the companion's result must count the drops. Then the same with ``--lidar-key``
on both sides, against unauthenticated, forged and replayed frames."""

from __future__ import annotations

import json
import os
import random
import socket
import threading
import time
from collections.abc import Callable
from pathlib import Path

import numpy as np
import pytest

from companion.core import wire
from simulator.flight import episode_goal_ned

from .hil import hil

SCENARIO, INSTANCE, SEED = "a", 0, 7  # the shipped policy reaches this goal without the attackers
GOAL = ",".join(f"{v:.4f}" for v in episode_goal_ned(SCENARIO, INSTANCE, SEED, "test"))
SIM_ARGS = ("--instance", str(INSTANCE), "--episode-seed", str(SEED), "--exit-after-episode")


class Attackers:
    """Bounded hostile senders on loopback (they stop by themselves after ``max_s``).

    ``spoof``: from a foreign port, 30 Hz, the real stream's next sequence numbers with an
    obstacle-free scan; ``inject``: every ~0.3 s, through the relay's own socket (the pinned
    address: a sender forging the sensor's source address) ``make_injected`` frames; ``flood``:
    from 4 foreign ports, ~2 kHz of valid-looking frames and junk."""

    def __init__(self, h: dict, dest_port: int, make_spoof: Callable[[wire.LidarFrame], bytes],
                 make_injected: Callable[[wire.LidarFrame, list[bytes]], list[bytes]], max_s: float = 90.0) -> None:
        self.h, self.dest = h, ("127.0.0.1", dest_port)
        self.make_spoof, self.make_injected = make_spoof, make_injected
        self.sent = {"spoofed": 0, "injected": 0, "flood": 0}
        self.history: list[bytes] = []  # real datagrams seen by the relay, oldest first
        self._done = threading.Event()
        self._t_end = time.monotonic() + max_s
        self._threads = [threading.Thread(target=f, daemon=True) for f in (self._spoof, self._flood)]

    def record(self, data: bytes) -> list[bytes]:
        """The relay's mutate hook: keep the real frames, forward them unchanged."""
        self.history.append(data)
        return [data]

    def start(self) -> None:
        for t in self._threads:
            t.start()

    def stop(self) -> None:
        self._done.set()
        for t in self._threads:
            t.join(timeout=2.0)

    def _running(self) -> bool:
        return not self._done.is_set() and time.monotonic() < self._t_end

    def _latest(self) -> wire.LidarFrame | None:
        last = self.h["relay"].last
        if last is None:
            return None
        try:
            return wire.decode(last, key=None if last[4] == wire.VERSION else KEY)
        except wire.LidarDecodeError:
            return None

    def _spoof(self) -> None:
        with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
            n = 0
            while self._running():
                f = self._latest()
                if f is not None:
                    s.sendto(self.make_spoof(f), self.dest)
                    self.sent["spoofed"] += 1
                    if n % 10 == 0:
                        for d in self.make_injected(f, self.history):
                            self.h["relay"].inject(d)
                            self.sent["injected"] += 1
                n += 1
                time.sleep(1 / 30)

    def _flood(self) -> None:
        rng = random.Random(11)
        socks = [socket.socket(socket.AF_INET, socket.SOCK_DGRAM) for _ in range(4)]
        try:
            while self._running():
                f = self._latest()
                for _ in range(20):
                    blob = self.make_spoof(f) if f is not None and rng.random() < 0.5 else rng.randbytes(64)
                    rng.choice(socks).sendto(blob, self.dest)
                    self.sent["flood"] += 1
                time.sleep(0.01)
        finally:
            for s in socks:
                s.close()


KEY = bytes(range(100, 132))


def _empty_world(f: wire.LidarFrame, key: bytes | None = None) -> bytes:
    """The next frame of the real stream, but nothing in sight (+1 us on the stamp marks it)."""
    return wire.encode(np.full_like(f.ranges_m, np.inf), f.sequence + 1, f.stamp_us + 1, f.yaw_ned_rad, key=key)


def _fly(tmp: Path, make_spoof, make_injected, keyed: bool) -> tuple[int, dict, dict, list[dict], Attackers]:
    key_args: tuple[str, ...] = ()
    if keyed:
        key_file = tmp / "lidar.key"
        key_file.write_bytes(KEY)
        os.chmod(key_file, 0o600)
        key_args = ("--lidar-key", str(key_file))
    with hil(tmp, scenario=SCENARIO, goal=GOAL, sim_args=(*SIM_ARGS, *key_args), companion_args=key_args) as h:
        lidar_port = h["relay"].target[1]
        att = Attackers(h, lidar_port, make_spoof, make_injected)
        h["relay"].mutate = att.record
        _wait_for_pin(tmp / "companion.log", h["relay"].port)
        att.start()  # from before takeoff to the end: the whole flight (real time, ~20 s)
        try:
            rc = h["companion"].wait(timeout=120)
        finally:
            att.stop()
        h["sim"].wait(timeout=30)
        result = json.loads((tmp / "result.json").read_text())
        outcome = json.loads((tmp / "outcome.json").read_text())
        rows = [json.loads(line) for line in (tmp / "logs" / "decisions.jsonl").read_text().splitlines()]
    return rc, result, outcome, rows, att


def _wait_for_pin(log: Path, relay_port: int, timeout_s: float = 60.0) -> None:
    """Until the companion logs that it believes the relay (the real sensor's path)."""
    line = f"event=lidar_source address=127.0.0.1:{relay_port} "
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        if log.exists() and line in log.read_text():
            return
        time.sleep(0.05)
    raise AssertionError(f"the companion never pinned the sensor; log tail: {log.read_text()[-2000:]}")


def _real_frames(att: Attackers, key: bytes | None) -> set[tuple[int, int]]:
    return {(f.sequence, f.stamp_us) for f in (wire.decode(d, key=key) for d in att.history)}


def test_hostile_lidar_senders_during_a_flight_change_nothing(tmp_path: Path) -> None:
    def injected(f: wire.LidarFrame, history: list[bytes]) -> list[bytes]:
        old = history[-30:-27] if len(history) > 30 else []  # three frames from a second ago, in a burst
        return [wire.encode(f.ranges_m, f.sequence + (1 << 30), f.stamp_us + 1, f.yaw_ned_rad),  # far jump
                wire.encode(np.full_like(f.ranges_m, np.inf), f.sequence + 1, 1, f.yaw_ned_rad),  # 1 us stamp
                *old]

    rc, result, outcome, rows, att = _fly(tmp_path, _empty_world, injected, keyed=False)
    st = result["stats"]
    assert (rc, result["outcome"], outcome["outcome"]) == (0, "goal", "goal"), (result, outcome)
    assert att.sent["spoofed"] > 100 and att.sent["flood"] > 5000 and att.sent["injected"] > 20, att.sent
    # every row flown or answered is a real frame: none of the spoofed (+1 us) or injected ones
    real = _real_frames(att, None)
    assert all((r["seq"], r["stamp_us"]) in real for r in rows)
    ok = [r for r in rows if r["watchdog"] == "ok"]
    assert len(ok) >= 0.9 * len(rows), {w: sum(r["watchdog"] == w for r in rows) for w in ("ok", "stale")}
    # the drops are counted: foreign senders unparsed, injected frames as not continuing the stream
    # (the senders run on a little after the companion's last read, and a flood overflows the
    # socket's buffer: the kernel drops some datagrams before anyone counts them)
    print(json.dumps({"stats": st, "sent": att.sent, "rows": len(rows), "ok": len(ok)}))
    assert st["lidar_foreign"] >= 0.3 * (att.sent["spoofed"] + att.sent["flood"]), (st, att.sent)
    assert st["out_of_order"] >= att.sent["injected"] * 0.7, (st, att.sent)
    assert st["lidar_resyncs"] == 0 and st["lidar_repins"] == 0, st


@pytest.mark.slow
def test_with_a_lidar_key_only_the_authenticated_sensor_is_flown(tmp_path: Path) -> None:
    def injected(f: wire.LidarFrame, history: list[bytes]) -> list[bytes]:
        forged = bytearray(_empty_world(f, KEY))
        forged[100] ^= 1
        return [_empty_world(f),  # version 1 from the sensor's own address: unauthenticated
                wire.encode(f.ranges_m, f.sequence + 1, f.stamp_us + 1, f.yaw_ned_rad, key=bytes(32)),  # another key
                bytes(forged),  # altered after signing
                *history[-3:-1]]  # replayed: authentic, but old

    rc, result, outcome, rows, att = _fly(tmp_path, _empty_world, injected, keyed=True)
    st = result["stats"]
    assert (rc, result["outcome"], outcome["outcome"]) == (0, "goal", "goal"), (result, outcome)
    real = _real_frames(att, KEY)
    assert all((r["seq"], r["stamp_us"]) in real for r in rows)
    print(json.dumps({"stats": st, "sent": att.sent, "rows": len(rows)}))
    n = att.sent["injected"] // 5
    assert n > 5, att.sent
    assert st["lidar_unauthenticated"] >= 0.7 * n and st["lidar_bad_mac"] >= 1.4 * n, st
    assert st["lidar_replayed"] >= 1.4 * n, st
    assert st["lidar_foreign"] >= 0.3 * (att.sent["spoofed"] + att.sent["flood"]), (st, att.sent)
