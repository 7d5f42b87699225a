"""The LiDAR UDP stream: one :mod:`companion.core.wire` datagram per decision period
(version 1, or version 2 authenticated with a key: ``docs/protocol.md``)."""

from __future__ import annotations

import logging
import os
import socket
import time

import numpy as np

from companion.core import frames, wire
from companion.core.cli_args import host_port
from companion.core.errors import ConfigError
from companion.core.logcount import worth_logging
from companion.core.signing import load_signing_key
from simulator.world.lidar import AnalyticLidar
from simulator.world.obstacles import ObstacleField
from simulator.world.perturb import LidarPerturbation

log = logging.getLogger(__name__)


def parse_host_port(text: str, field: str = "lidar_out") -> tuple[str, int]:
    address = host_port(text)
    if address is None:
        raise ConfigError(f"{field}: expected HOST:PORT, got {text!r}")
    return address


class LidarStream:
    """Scans at the vehicle pose and sends the frame; ``sequence`` counts frames sent.

    ``faults`` (optional) corrupts each scan before it is encoded, from the stream
    :meth:`reseed` starts for each episode. ``key_file`` (optional): authenticate every
    datagram (version 2) with that key, stamped with the wall clock, strictly increasing."""

    def __init__(self, target: str, lidar: AnalyticLidar, faults: LidarPerturbation | None = None,
                 key_file: str | os.PathLike[str] | None = None) -> None:
        self.key = load_signing_key(key_file, "links.lidar_key") if key_file is not None else None
        self._auth_us = 0
        host, port = parse_host_port(target)
        try:
            self.dest = (socket.gethostbyname(host), port)
        except OSError as exc:
            raise ConfigError(f"lidar_out: cannot resolve {host!r}: {exc}") from exc
        self.lidar = lidar
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.sock.bind(("127.0.0.1" if self.dest[0].startswith("127.") else "0.0.0.0", 0))
        self.sock.setblocking(False)
        self.sequence = 0
        self.send_errors = 0
        self.faults = faults if faults is not None and faults.active else None
        self._fault_rng = LidarPerturbation.rng(0, 0)

    def reseed(self, episode_seed: int, instance: int) -> None:
        """Start the fault stream of episode (``episode_seed``, ``instance``)."""
        self._fault_rng = LidarPerturbation.rng(episode_seed, instance)

    def send(self, position_enu_m: np.ndarray, yaw_enu_rad: float, obstacles: ObstacleField,
             stamp_us: int) -> bytes:
        """Capture and send one frame stamped ``stamp_us`` (simulation time); returns it."""
        ranges = self.lidar.scan(position_enu_m, yaw_enu_rad, obstacles)
        if self.faults is not None:
            ranges = self.faults.apply(ranges, self._fault_rng)
        auth_us = None
        if self.key is not None:  # strictly increasing, so a receiver's replay check never refuses ours
            auth_us = self._auth_us = max(time.time_ns() // 1000, self._auth_us + 1)
        data = wire.encode(ranges, self.sequence, stamp_us, frames.yaw_enu_to_ned(yaw_enu_rad), key=self.key,
                           auth_us=auth_us)
        self.sequence = (self.sequence + 1) & 0xFFFFFFFF
        try:
            self.sock.sendto(data, self.dest)
        except OSError as exc:
            self.send_errors += 1
            if worth_logging(self.send_errors, 10000):
                log.warning("event=lidar_send_failed dest=%s count=%d error=%s", self.dest, self.send_errors, exc)
        return data

    def close(self) -> None:
        self.sock.close()
