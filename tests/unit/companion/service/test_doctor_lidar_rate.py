"""companion doctor's LiDAR rate: a known-rate stream reads as its rate, even when part of it
was queued in the socket and read in a burst (a loaded machine: 33.6 and 57.6 frames/s were
reported for a 30 Hz stream)."""

from __future__ import annotations

import socket
import threading
import time

import numpy as np
import pytest

from companion.core import wire
from companion.core.spec import LIDAR
from companion.service.doctor import _lidar_listen, stream_rate_hz


def _free_port() -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def test_stream_rate_counts_frames_over_their_stamps() -> None:
    assert stream_rate_hz([k / 30 for k in range(61)]) == pytest.approx(30.0)
    assert stream_rate_hz([k / 30 for k in range(0, 61, 2)]) == pytest.approx(15.0)  # every other one lost
    assert stream_rate_hz([]) == 0.0 and stream_rate_hz([1.0]) == 0.0 and stream_rate_hz([2.0, 1.0]) == 0.0


def test_a_30_hz_stream_read_partly_in_a_burst_reads_30_frames_per_s() -> None:
    port = _free_port()
    out: dict = {}
    listener = threading.Thread(target=_lidar_listen, args=(f"udp:127.0.0.1:{port}", 2.5, out, threading.Event()))
    listener.start()
    ranges = np.full((LIDAR.n_layers, LIDAR.rays_per_layer), 3.0)
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as tx:
        time.sleep(0.4)  # the listener has bound its socket
        for k in range(60):  # the first second's frames at once (the backlog), then the next at 30 Hz
            if k >= 30:
                time.sleep(1 / 30)
            tx.sendto(wire.encode(ranges, k, int(k * 1e6 / 30), 0.0), ("127.0.0.1", port))
    listener.join(timeout=10)
    assert out["frames"] >= 55, out  # (the source may hold back the first frames of a new stream)
    assert out["rate_hz"] == pytest.approx(30.0, rel=0.01), out
