"""The UDP LiDAR source over a real loopback socket: order, gaps, garbage."""

from __future__ import annotations

import socket

import numpy as np
import pytest

from companion.core import wire
from companion.core.errors import ConfigError
from companion.lidar_source import UdpLidarSource, parse_udp_url


@pytest.fixture()
def source():
    src = UdpLidarSource("udp:127.0.0.1:0")
    yield src
    src.close()


def _send(src: UdpLidarSource, data: bytes) -> None:
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.sendto(data, src.sock.getsockname())


def _frame(seq: int) -> bytes:
    return wire.encode(np.full((5, 216), 2.5), seq, seq * 33_333, 0.1)


def test_frames_in_order_with_gap_counted(source: UdpLidarSource) -> None:
    for seq in (1, 2, 5):
        _send(source, _frame(seq))
    got = [source.poll(1.0) for _ in range(3)]
    assert [g.frame.sequence for g in got] == [1, 2, 5]
    assert [g.gap for g in got] == [1, 1, 3]
    assert source.stats.missing == 2 and source.stats.gaps == 1


def test_out_of_order_and_duplicates_dropped(source: UdpLidarSource) -> None:
    for seq in (10, 9, 10, 11):
        _send(source, _frame(seq))
    got = [source.poll(1.0) for _ in range(2)]
    assert [g.frame.sequence for g in got] == [10, 11]
    assert source.stats.out_of_order == 2


def test_garbage_truncated_and_corrupt_are_counted_not_raised(source: UdpLidarSource) -> None:
    good = _frame(1)
    corrupt = bytearray(good)
    corrupt[100] ^= 0xFF
    for bad in (b"", b"\x00" * 7, b"hello world" * 10, good[:-10], bytes(corrupt), good + b"x"):
        _send(source, bad)
    _send(source, _frame(2))
    got = source.poll(1.0)
    assert got is not None and got.frame.sequence == 2
    assert source.stats.decode_errors == 6


def test_poll_times_out(source: UdpLidarSource) -> None:
    assert source.poll(0.05) is None


def test_url_validation() -> None:
    assert parse_udp_url("udp:0.0.0.0:14600") == ("0.0.0.0", 14600)
    with pytest.raises(ConfigError, match=r"lidar\.url"):
        parse_udp_url("tcp:1.2.3.4:5")
