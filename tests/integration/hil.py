"""Helpers for tests that run the real ``uav-sim`` and ``companion`` processes on loopback.

Every process gets free ports, a hard timeout, and is killed when the test ends.
"""

from __future__ import annotations

import os
import socket
import subprocess
import sys
import threading
import time
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path

os.environ["MAVLINK20"] = "1"

from pymavlink import mavutil

from simulator.flight import free_udp_port as free_port

BIN = Path(sys.executable).parent


def spawn(name: str, *args: str, log: Path | None = None) -> subprocess.Popen:
    out = open(log, "w") if log else subprocess.DEVNULL  # noqa: SIM115 - owned by the process
    return subprocess.Popen([str(BIN / name), *args], stdout=out, stderr=subprocess.STDOUT,
                            env={**os.environ, "MAVLINK20": "1"})


def stop(p: subprocess.Popen, timeout_s: float = 5.0) -> None:
    if p.poll() is None:
        p.terminate()
        try:
            p.wait(timeout=timeout_s)
        except subprocess.TimeoutExpired:
            p.kill()
            p.wait()


def finish(companion: subprocess.Popen, sim: subprocess.Popen, timeout_s: float = 240.0) -> int:
    """Wait for the companion to end its run and the sim to exit after it; stop both whatever
    happens. Returns the companion's exit code."""
    try:
        rc = companion.wait(timeout=timeout_s)
        sim.wait(timeout=30)
    finally:
        stop(companion)
        stop(sim)
    return rc


async def until(check, timeout_s: float, every_s: float = 0.1):
    """Poll the coroutine function ``check`` until it returns a truthy value; that value, or None
    (for the MAVSDK tests)."""
    import asyncio

    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        value = await check()
        if value:
            return value
        await asyncio.sleep(every_s)
    return None


def mavlink_msgid(datagram: bytes) -> int | None:
    """The message id of the first MAVLink frame in ``datagram`` (v2 or v1), or None."""
    if len(datagram) >= 10 and datagram[0] == 0xFD:
        return datagram[7] | datagram[8] << 8 | datagram[9] << 16
    if len(datagram) >= 6 and datagram[0] == 0xFE:
        return datagram[5]
    return None


class _UdpRelay:
    """A loopback UDP socket on a free port whose thread hands each datagram to ``_on_datagram``."""

    def __init__(self) -> None:
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.sock.bind(("127.0.0.1", 0))
        self.sock.settimeout(0.05)
        self.port = int(self.sock.getsockname()[1])
        self._stop = threading.Event()
        self._t = threading.Thread(target=self._run, daemon=True)

    def _run(self) -> None:
        while not self._stop.is_set():
            try:
                data, addr = self.sock.recvfrom(65535)
            except (TimeoutError, OSError):
                continue
            self._on_datagram(data, addr)

    def _on_datagram(self, data: bytes, addr: tuple[str, int]) -> None:
        raise NotImplementedError

    def close(self) -> None:
        self._stop.set()
        self._t.join(timeout=1.0)
        self.sock.close()


class LidarRelay(_UdpRelay):
    """Sits between uav-sim's LiDAR stream and the companion: forwards, drops, or injects."""

    def __init__(self, target_port: int) -> None:
        super().__init__()
        self.target = ("127.0.0.1", target_port)
        self.forwarding = True
        self.forwarded = 0
        #: optional hook: datagram in, datagrams out (drop, corrupt, reorder, duplicate)
        self.mutate = None
        self.last: bytes | None = None
        self._t.start()

    def _on_datagram(self, data: bytes, addr: tuple[str, int]) -> None:
        self.last = data
        if self.forwarding:
            out = [data] if self.mutate is None else self.mutate(data)
            for d in out:
                self.sock.sendto(d, self.target)
            self.forwarded += 1

    def inject(self, data: bytes) -> None:
        self.sock.sendto(data, self.target)


#: message ids the link relay decodes to record what passed (HEARTBEAT, LOCAL_POSITION_NED,
#: COMMAND_LONG, SET_POSITION_TARGET_LOCAL_NED)
_WATCHED = {0, 32, 76, 84}


class LossyLink(_UdpRelay):
    """A UDP relay for the MAVLink link: sim (udpout) → relay → companion (udpin), replies back.

    Each datagram is dropped with probability ``drop``; with probability ``reorder`` it is
    held back and sent after the next one (so pairs swap order). Seeded: a run is repeatable
    up to thread timing. ``block``: MAVLink message ids never passed on to the companion
    (set it mid-flight to starve it of, say, its vehicle state).

    ``px4_heartbeats``: pass the autopilot's HEARTBEAT to the companion only on PX4's timing,
    a constant 1 Hz stream (PX4-Autopilot ``src/modules/mavlink/streams/HEARTBEAT.hpp``,
    ``const_rate()``): a heartbeat arriving less than 0.9 s after the previous one passed
    (an extra one sent on a mode or arming change) is dropped.

    What passed is recorded with its ``time.monotonic()``: :attr:`heartbeats` (time, custom
    mode, armed) as forwarded to the companion, :attr:`setpoints` (times of the companion's
    SET_POSITION_TARGET_LOCAL_NED), :attr:`commands` (time, command, param1-3, the vehicle's
    altitude from its last LOCAL_POSITION_NED, param7)."""

    def __init__(self, companion_port: int, drop: float = 0.1, reorder: float = 0.1, seed: int = 0,
                 px4_heartbeats: bool = False) -> None:
        import random

        from pymavlink.dialects.v20 import common as mavlink2

        super().__init__()
        self.companion = ("127.0.0.1", companion_port)
        self.sim: tuple[str, int] | None = None
        self.drop, self.reorder = drop, reorder
        self.rng = random.Random(seed)
        self.counts = {"in": 0, "dropped": 0, "reordered": 0, "blocked": 0, "extra_heartbeats": 0}
        self.block: set[int] = set()
        self.px4_heartbeats = px4_heartbeats
        self._last_hb = -1e9
        self._held: dict[tuple[str, int], bytes] = {}
        self._parsers = {d: mavlink2.MAVLink(None) for d in ("up", "down")}
        for p in self._parsers.values():
            p.robust_parsing = True
        self.altitude_m = 0.0
        self.heartbeats: list[tuple[float, int, bool]] = []
        self.setpoints: list[float] = []
        self.commands: list[tuple[float, int, float, float, float, float, float]] = []
        self._t.start()

    def _decode(self, data: bytes, way: str) -> list:
        try:
            return [m for m in self._parsers[way].parse_buffer(data) or [] if m.get_type() != "BAD_DATA"]
        except Exception:  # a cut or hostile frame is the test's business, not the relay's
            return []

    def _on_datagram(self, data: bytes, addr: tuple[str, int]) -> None:
        import time as _time

        now = _time.monotonic()
        if addr != self.companion:
            self.sim = addr
            dest = self.companion
        elif self.sim is not None:
            dest = self.sim
        else:
            return
        self.counts["in"] += 1
        msgid = mavlink_msgid(data)
        if dest == self.companion and self.block and msgid in self.block:
            self.counts["blocked"] += 1
            return
        msgs = self._decode(data, "down" if dest == self.companion else "up") if msgid in _WATCHED else []
        if dest == self.companion and msgid == 0 and self.px4_heartbeats and msgs \
                and msgs[0].get_srcComponent() == 1:
            if now - self._last_hb < 0.9:
                self.counts["extra_heartbeats"] += 1
                return
            self._last_hb = now
        if self.rng.random() < self.drop:
            self.counts["dropped"] += 1
            return
        for m in msgs:
            t = m.get_type()
            if t == "HEARTBEAT" and m.get_srcComponent() == 1:
                self.heartbeats.append((now, int(m.custom_mode), bool(m.base_mode & 128)))
            elif t == "LOCAL_POSITION_NED":
                self.altitude_m = -float(m.z)
            elif t == "SET_POSITION_TARGET_LOCAL_NED":
                self.setpoints.append(now)
            elif t == "COMMAND_LONG":
                self.commands.append((now, int(m.command), float(m.param1), float(m.param2), float(m.param3),
                                      self.altitude_m, float(m.param7)))
        held = self._held.pop(dest, None)
        if held is None and self.rng.random() < self.reorder:
            self._held[dest] = data
            self.counts["reordered"] += 1
            return
        self.sock.sendto(data, dest)
        if held is not None:
            self.sock.sendto(held, dest)

    def offboard_requests(self) -> list[tuple[float, float]]:
        """(time, the vehicle's altitude) of each DO_SET_MODE OFFBOARD the companion sent."""
        return [(t, alt) for t, cmd, _p1, main, _sub, alt, _p7 in self.commands if cmd == 176 and int(main) == 6]


class Gcs:
    """A second pymavlink client on uav-sim's --gcs link (a pilot's ground station)."""

    def __init__(self, port: int) -> None:
        self.conn = mavutil.mavlink_connection(f"udpin:127.0.0.1:{port}", source_system=255,
                                               source_component=190, dialect="common")

    def heartbeat(self, timeout_s: float = 20.0):
        deadline = time.monotonic() + timeout_s
        while time.monotonic() < deadline:
            m = self.conn.recv_match(type="HEARTBEAT", blocking=True, timeout=0.5)
            if m is not None and m.get_srcSystem() == 1 and m.get_srcComponent() == 1:
                return m
        raise AssertionError("no autopilot heartbeat on the GCS link")

    def wait_mode(self, custom_mode: int, timeout_s: float) -> float:
        t0 = time.monotonic()
        while time.monotonic() - t0 < timeout_s:
            m = self.conn.recv_match(type="HEARTBEAT", blocking=True, timeout=0.5)
            if m is not None and m.get_srcComponent() == 1 and m.custom_mode == custom_mode:
                return time.monotonic() - t0
        raise AssertionError(f"mode 0x{custom_mode:08X} not seen within {timeout_s} s")

    def drain(self) -> None:
        """Discard what is queued, so the next message read is a fresh one."""
        while self.conn.recv_match(blocking=False) is not None:
            pass

    def set_mode(self, custom_mode: int) -> None:
        main, sub = (custom_mode >> 16) & 0xFF, (custom_mode >> 24) & 0xFF
        self.conn.mav.command_long_send(1, 1, 176, 0, 1, main, sub, 0, 0, 0, 0)

    def close(self) -> None:
        self.conn.close()


@contextmanager
def hil(tmp: Path, scenario: str = "empty", companion_args: tuple[str, ...] = (), lockstep: bool = False,
        goal: str | None = None, sim_args: tuple[str, ...] = (),
        lossy_link: dict | None = None) -> Iterator[dict]:
    """uav-sim + a LiDAR relay + companion (--takeoff) + a GCS client, all on free ports.

    ``lossy_link``: put a :class:`LossyLink` (these kwargs) between the sim and the companion."""
    mav, lidar_comp, gcs_port = free_port(), free_port(), free_port()
    relay = LidarRelay(lidar_comp)
    gcs = Gcs(gcs_port)
    lossy = LossyLink(mav, **lossy_link) if lossy_link is not None else None
    sim_target = lossy.port if lossy is not None else mav
    sim = spawn("uav-sim", "--scenario", scenario, "--mavlink", f"udpout:127.0.0.1:{sim_target}",
                "--gcs", f"udpout:127.0.0.1:{gcs_port}", "--lidar-out", f"127.0.0.1:{relay.port}",
                "--outcome-json", str(tmp / "outcome.json"), "--log-level", "INFO",
                *(["--lockstep"] if lockstep else []), *sim_args, log=tmp / "sim.log")
    comp = spawn("companion", "--connect", f"udpin:127.0.0.1:{mav}", "--lidar", f"udp:127.0.0.1:{lidar_comp}",
                 "--takeoff", "--log-dir", str(tmp / "logs"), "--result-json", str(tmp / "result.json"),
                 *([f"--goal={goal}"] if goal else []), *companion_args, log=tmp / "companion.log")
    try:
        yield {"sim": sim, "companion": comp, "relay": relay, "gcs": gcs, "tmp": tmp, "lossy": lossy,
               "companion_port": mav}
    finally:
        stop(comp)
        stop(sim)
        relay.close()
        gcs.close()
        if lossy is not None:
            lossy.close()
