"""Fixtures for the uav-sim integration tests: the real process on free loopback ports (``start_sim``)
and a small thread-safe pymavlink client with hard timeouts (``client``)."""

from __future__ import annotations

import collections
import json
import math
import os
import signal
import socket
import subprocess
import sys
import threading
import time
from pathlib import Path

os.environ.setdefault("MAVLINK20", "1")
from pymavlink import mavutil
from pymavlink.dialects.v20 import common as mav

REPO = Path(__file__).resolve().parents[3]
START_TIMEOUT_S = 30.0  # first start compiles nothing (numba cache) but imports pybullet: generous on 2 busy cores


class SimProcess:
    """A running ``uav-sim`` (``python -m simulator.commands.uav_sim``); ``stop`` always ends it."""

    def __init__(self, args: list[str], log_path: Path) -> None:
        self.log_path = log_path
        self._log = open(log_path, "w")  # noqa: SIM115 - closed in stop()
        self.proc = subprocess.Popen([sys.executable, "-m", "simulator.commands.uav_sim", *args], cwd=REPO,
                                     stdout=subprocess.DEVNULL, stderr=self._log)

    def alive(self) -> bool:
        return self.proc.poll() is None

    def stop(self, sig: int = signal.SIGTERM, timeout_s: float = 15.0) -> int:
        if self.proc.poll() is None:
            self.proc.send_signal(sig)
            try:
                self.proc.wait(timeout=timeout_s)
            except subprocess.TimeoutExpired:
                self.proc.kill()
                self.proc.wait(timeout=5)
        self._log.close()
        return self.proc.returncode

    def log(self) -> str:
        if not self._log.closed:
            self._log.flush()
        return self.log_path.read_text()


class Client:
    """pymavlink GCS-side client bound to a free loopback port (the sim's ``udpout`` target), or
    on ``url`` (any pymavlink URL, e.g. ``udpin:0.0.0.0:14540`` where PX4 SITL sends)."""

    def __init__(self, sysid: int = 255, compid: int = 190, url: str = "udpin:127.0.0.1:0") -> None:
        self.conn = mavutil.mavlink_connection(url, source_system=sysid, source_component=compid,
                                               dialect="common")
        self.port = self.conn.port.getsockname()[1]
        # ~200 messages a second arrive; a test that looks away for a second must not lose an ack
        self.conn.port.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, 8 << 20)
        self.lock = threading.Lock()
        self._stream: threading.Thread | None = None
        self._stop = threading.Event()
        self.last_heartbeat = None
        self.statustexts: list[str] = []
        self.inbox: collections.deque = collections.deque(maxlen=5000)  # what recv() read past

    def seen(self, msg_type: str):
        """The latest message of ``msg_type`` read so far, or None."""
        return next((m for m in reversed(self.inbox) if m.get_type() == msg_type), None)

    def close(self) -> None:
        self.stop_stream()
        self.conn.close()

    def send(self, fn, *args) -> None:
        with self.lock:
            fn(*args)

    def recv(self, types, timeout_s: float, cond=lambda m: True):
        """The next message of ``types`` satisfying ``cond``, or None after ``timeout_s``."""
        deadline = time.monotonic() + timeout_s
        types = [types] if isinstance(types, str) else list(types)
        while (remaining := deadline - time.monotonic()) > 0:
            m = self.conn.recv_match(blocking=True, timeout=min(remaining, 0.1))
            if m is None:
                continue
            t = m.get_type()
            self.inbox.append(m)
            if t == "HEARTBEAT" and (m.get_srcSystem(), m.get_srcComponent()) == (1, 1):
                self.last_heartbeat = m
            if t == "STATUSTEXT":
                self.statustexts.append(m.text)
            if t in types and cond(m):
                return m
        return None

    def pump(self, seconds: float) -> None:
        """Keep reading (heartbeats, STATUSTEXTs) for ``seconds``; use instead of sleeping."""
        self.recv("__none__", seconds)

    def drain(self) -> None:
        """Read what is queued, so the next ``recv`` sees fresh data."""
        while (m := self.conn.recv_match(blocking=False)) is not None:
            if m.get_type() == "HEARTBEAT" and (m.get_srcSystem(), m.get_srcComponent()) == (1, 1):
                self.last_heartbeat = m
            if m.get_type() == "STATUSTEXT":
                self.statustexts.append(m.text)

    def wait_heartbeat(self, timeout_s: float = START_TIMEOUT_S, cond=lambda m: True):
        # the autopilot's own (1/1): a companion's (1/191) can arrive here too, forwarded
        m = self.recv("HEARTBEAT", timeout_s, lambda m: (m.get_srcSystem(), m.get_srcComponent()) == (1, 1) and cond(m))
        if m is not None and self.conn.target_system == 0:
            self.conn.target_system, self.conn.target_component = 1, 1
        return m

    def command(self, command: int, *params: float, timeout_s: float = 2.0, target=(1, 1)):
        """COMMAND_LONG; returns (ack, seconds until it came) or (None, timeout)."""
        p = [*params, *[0.0] * 7][:7]
        self.drain()
        t0 = time.monotonic()
        self.send(self.conn.mav.command_long_send, target[0], target[1], command, 0, *p)
        ack = self.recv("COMMAND_ACK", timeout_s, lambda m: m.command == command)
        return ack, time.monotonic() - t0

    def set_mode(self, mode: int, timeout_s: float = 2.0):
        return self.command(mav.MAV_CMD_DO_SET_MODE, 1, (mode >> 16) & 0xFF, (mode >> 24) & 0xFF, timeout_s=timeout_s)

    def wait_mode(self, mode: int, timeout_s: float):
        return self.wait_heartbeat(timeout_s, lambda m: m.custom_mode == mode)

    def position(self, timeout_s: float = 2.0):
        """A fresh LOCAL_POSITION_NED (queued ones are skipped)."""
        self.drain()
        return self.recv("LOCAL_POSITION_NED", timeout_s)

    def setpoint(self, vn=0.0, ve=0.0, vd=0.0, mask=0xDC7, time_boot_ms=0, target=(1, 1)) -> None:
        self.send(self.conn.mav.set_position_target_local_ned_send, time_boot_ms, target[0], target[1],
                  mav.MAV_FRAME_LOCAL_NED, mask, 0.0, 0.0, 0.0, vn, ve, vd, 0.0, 0.0, 0.0, 0.0, 0.0)

    def start_stream(self, vn=0.0, ve=0.0, vd=0.0, hz: float = 20.0) -> None:
        """Stream a velocity setpoint from a thread until :meth:`stop_stream`."""
        self.stop_stream()
        self._stop.clear()
        self.stream_velocity = (vn, ve, vd)

        def loop() -> None:
            while not self._stop.wait(1.0 / hz):
                self.setpoint(*self.stream_velocity)

        self._stream = threading.Thread(target=loop, daemon=True)
        self._stream.start()

    def stop_stream(self) -> float:
        """Stop streaming; returns when the last setpoint went out (monotonic)."""
        if self._stream is not None:
            self._stop.set()
            self._stream.join(timeout=2.0)
            self._stream = None
        return time.monotonic()

    def arm_and_take_off(self, altitude_timeout_s: float = 25.0) -> None:
        ack, _ = self.command(mav.MAV_CMD_COMPONENT_ARM_DISARM, 1)
        assert ack is not None and ack.result == mav.MAV_RESULT_ACCEPTED, ack
        ack, _ = self.command(mav.MAV_CMD_NAV_TAKEOFF, 0, 0, 0, math.nan, math.nan, math.nan, math.nan)
        assert ack is not None and ack.result == mav.MAV_RESULT_ACCEPTED, ack
        # the vehicle was in AUTO.LOITER before the takeoff too: a LOITER heartbeat counts only after
        # one that shows the takeoff (PX4's 1 Hz heartbeats; the takeoff takes ~3 s)
        assert self.wait_mode(0x02040000, 5.0) is not None, "no heartbeat showed AUTO.TAKEOFF"
        assert self.wait_mode(0x03040000, altitude_timeout_s) is not None, "takeoff never reached AUTO.LOITER"


def read_json(path: Path, timeout_s: float = 10.0) -> dict:
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        if path.exists():
            return json.loads(path.read_text())
        time.sleep(0.05)
    raise AssertionError(f"{path} never appeared")


# -- fixtures ------------------------------------------------------------------------
import pytest  # noqa: E402


@pytest.fixture
def client():
    c = Client()
    yield c
    c.close()


@pytest.fixture
def make_client():
    """``make_client(sysid=…)`` → another Client (a second link, another GCS); closed at teardown."""
    made: list[Client] = []

    def make(sysid: int = 255, compid: int = 190) -> Client:
        made.append(Client(sysid, compid))
        return made[-1]

    yield make
    for c in made:
        c.close()


@pytest.fixture
def start_sim(tmp_path):
    """``start_sim(*args)`` → SimProcess; stopped at teardown. Its log tail goes to the captured
    output, which pytest shows when the test failed."""
    procs: list[SimProcess] = []

    def start(*args: str) -> SimProcess:
        p = SimProcess(list(args), tmp_path / f"uav-sim-{len(procs)}.log")
        procs.append(p)
        return p

    yield start
    for p in procs:
        p.stop()
        print(f"--- {p.log_path} (tail) ---\n" + "\n".join(p.log().splitlines()[-30:]))
