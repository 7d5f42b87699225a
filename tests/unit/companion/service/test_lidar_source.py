"""The UDP LiDAR source over real loopback sockets: order, gaps, garbage, one pinned sensor,
frames that do not continue the stream, authentication."""

from __future__ import annotations

import socket
import time
from collections.abc import Iterator

import numpy as np
import pytest

from companion.core import wire
from companion.core.errors import ConfigError
from companion.service.lidar_guard import RESTART_GAP, parse_source
from companion.service.lidar_source import UdpLidarSource, parse_udp_url

KEY = bytes(range(32))
PERIOD_US = 33_333


class Sender:
    """One sending socket: one source address, as a sensor has."""

    def __init__(self, dest: tuple[str, int]) -> None:
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.sock.bind(("127.0.0.1", 0))
        self.dest = dest
        self.port = self.sock.getsockname()[1]

    def send(self, data: bytes) -> None:
        self.sock.sendto(data, self.dest)

    def close(self) -> None:
        self.sock.close()


@pytest.fixture()
def source() -> Iterator[UdpLidarSource]:
    """A source that pins the first sender of a valid frame at once (the default waits for 3)."""
    src = UdpLidarSource("udp:127.0.0.1:0", confirm_frames=1)
    yield src
    src.close()


@pytest.fixture()
def sensor(source: UdpLidarSource) -> Iterator[Sender]:
    s = Sender(source.sock.getsockname())
    yield s
    s.close()


def _frame(seq: int, stamp_us: int | None = None, key: bytes | None = None, auth_us: int | None = None,
           value: float = 2.5) -> bytes:
    stamp = seq * PERIOD_US if stamp_us is None else stamp_us
    return wire.encode(np.full((5, 216), value), seq, stamp, 0.1, key=key, auth_us=auth_us)


def _drain(src: UdpLidarSource, timeout_s: float = 0.3) -> list:
    out = []
    while (rf := src.poll(timeout_s)) is not None:
        out.append(rf)
    return out


def test_frames_in_order_with_gap_counted(source: UdpLidarSource, sensor: Sender) -> None:
    for seq in (1, 2, 5):
        sensor.send(_frame(seq))
    got = [source.poll(1.0) for _ in range(3)]
    assert [g.frame.sequence for g in got] == [1, 2, 5]
    assert [g.gap for g in got] == [1, 1, 3]
    assert source.stats.missing == 2 and source.stats.gaps == 1


def test_out_of_order_and_duplicates_dropped(source: UdpLidarSource, sensor: Sender) -> None:
    for seq in (10, 9, 10, 11):
        sensor.send(_frame(seq))
    got = [source.poll(1.0) for _ in range(2)]
    assert [g.frame.sequence for g in got] == [10, 11]
    assert source.stats.out_of_order == 2


def test_garbage_truncated_and_corrupt_are_counted_not_raised(source: UdpLidarSource, sensor: Sender) -> None:
    good = _frame(1)
    corrupt = bytearray(good)
    corrupt[100] ^= 0xFF
    for bad in (b"", b"\x00" * 7, b"hello world" * 10, good[:-10], bytes(corrupt), good + b"x"):
        sensor.send(bad)
    sensor.send(_frame(2))
    got = source.poll(1.0)
    assert got is not None and got.frame.sequence == 2
    assert source.stats.decode_errors == 6


def test_poll_times_out(source: UdpLidarSource) -> None:
    assert source.poll(0.05) is None


def test_url_and_source_validation() -> None:
    assert parse_udp_url("udp:0.0.0.0:14600") == ("0.0.0.0", 14600)
    with pytest.raises(ConfigError, match=r"lidar\.url"):
        parse_udp_url("tcp:1.2.3.4:5")
    assert parse_source("192.168.1.201") == ("192.168.1.201", None)
    assert parse_source("127.0.0.1:2368") == ("127.0.0.1", 2368)
    for bad in ("lidar.local", "1.2.3.4:0", "1.2.3.4:x", "::1", ""):
        with pytest.raises(ConfigError, match=r"lidar\.source"):
            parse_source(bad)


# -- one sensor ------------------------------------------------------------------------------
def test_the_first_sensor_is_pinned_and_strangers_are_dropped_unparsed(source: UdpLidarSource,
                                                                      sensor: Sender) -> None:
    stranger = Sender(sensor.dest)
    try:
        sensor.send(_frame(0))
        assert source.poll(1.0).frame.sequence == 0
        for seq in range(1, 21):  # a spoofer beside the real stream: an empty world, later sequences
            stranger.send(_frame(seq + 100, value=5.0))
            stranger.send(b"junk")
            sensor.send(_frame(seq))
        got = _drain(source)
        assert [g.frame.sequence for g in got] == list(range(1, 21))
        assert all(np.all(g.frame.ranges_m == 2.5) for g in got)
        assert source.stats.lidar_foreign == 40 and source.stats.decode_errors == 0
    finally:
        stranger.close()


def test_the_pin_moves_only_after_the_sensor_fell_silent() -> None:
    src = UdpLidarSource("udp:127.0.0.1:0", repin_silent_s=0.2)
    old, new = Sender(src.sock.getsockname()), Sender(src.sock.getsockname())
    try:
        for seq in (48, 49, 50):  # three valid frames and no one else: pinned
            old.send(_frame(seq))
        rf = src.poll(1.0)
        assert rf.frame.sequence == 50 and rf.gap == 1 and src.pin.pinned == ("127.0.0.1", old.port)
        new.send(_frame(0))  # a second sender while the first is live: dropped
        assert src.poll(0.1) is None and src.stats.lidar_foreign == 1
        time.sleep(0.25)  # the sensor's driver restarted on another port, sequence back to 0
        for seq in (0, 1, 2):
            new.send(_frame(seq))
        rf = src.poll(1.0)
        assert rf.frame.sequence == 2 and rf.gap == RESTART_GAP and src.stats.lidar_repins == 1
        old.send(_frame(51))  # the old address is now the stranger
        assert src.poll(0.1) is None and src.stats.lidar_foreign == 2
    finally:
        old.close()
        new.close()
        src.close()


def test_a_configured_source_is_the_only_one_believed() -> None:
    other = Sender(("127.0.0.1", 9))
    src = UdpLidarSource("udp:127.0.0.1:0", source=("127.0.0.1", other.port + 1 if other.port < 65535 else 1))
    sensor = Sender(src.sock.getsockname())
    other.dest = src.sock.getsockname()
    try:
        assert sensor.port != src.pin.port
        sensor.send(_frame(0))
        other.send(_frame(0))
        assert src.poll(0.2) is None and src.stats.lidar_foreign == 2
    finally:
        other.close()
        sensor.close()
        src.close()


def test_two_senders_and_no_pin_means_no_frames_rather_than_the_first_heard() -> None:
    """A spoofer already sending when the sensor starts: neither is believed (the companion
    then holds for want of LiDAR) until one of them has been silent for repin_silent_s."""
    src = UdpLidarSource("udp:127.0.0.1:0", repin_silent_s=0.2)
    spoofer, sensor = Sender(src.sock.getsockname()), Sender(src.sock.getsockname())
    try:
        for seq in range(10):
            spoofer.send(_frame(seq + 1000, value=5.0))
            sensor.send(_frame(seq))
        assert _drain(src, 0.1) == [] and src.pin.pinned is None
        assert src.stats.lidar_contended >= 18 and src.stats.frames == 0
        time.sleep(0.25)  # the spoofer gives up
        for seq in range(10, 14):
            sensor.send(_frame(seq))
        assert [g.frame.sequence for g in _drain(src, 0.2)] == [12, 13]
        assert src.pin.pinned == ("127.0.0.1", sensor.port)
    finally:
        spoofer.close()
        sensor.close()
        src.close()


def test_a_slow_sender_is_still_pinned() -> None:
    """uav-sim in lockstep sends one frame per lockstep timeout until one is answered: frames
    further apart than repin_silent_s still count toward the pin."""
    src = UdpLidarSource("udp:127.0.0.1:0", repin_silent_s=0.1)
    sensor = Sender(src.sock.getsockname())
    try:
        for seq in range(3):
            time.sleep(0.15)
            sensor.send(_frame(seq))
        assert [g.frame.sequence for g in _drain(src, 0.3)] == [2]
    finally:
        sensor.close()
        src.close()


# -- frames that do not continue the stream ----------------------------------------------------
def test_one_far_sequence_jump_does_not_lock_the_sensor_out(source: UdpLidarSource, sensor: Sender) -> None:
    sensor.send(_frame(0))
    sensor.send(_frame(1 << 30, stamp_us=PERIOD_US))  # from the sensor's own address (spoofed)
    for seq in range(1, 31):
        sensor.send(_frame(seq))
    got = _drain(source)
    assert [g.frame.sequence for g in got] == list(range(31))
    assert source.stats.out_of_order == 1 and source.stats.lidar_resyncs == 0


@pytest.mark.parametrize("stamp_us", [1, 2**63, 5 * PERIOD_US + 10_000_000])
def test_a_capture_stamp_off_the_stream_is_dropped(source: UdpLidarSource, sensor: Sender, stamp_us: int) -> None:
    for seq in range(5):
        sensor.send(_frame(seq))
    sensor.send(_frame(5, stamp_us=stamp_us))  # 1 us, far future, 10 s ahead of one frame period
    for seq in range(6, 20):
        sensor.send(_frame(seq))
    got = _drain(source)
    assert [g.frame.sequence for g in got] == [0, 1, 2, 3, 4, *range(6, 20)]
    assert source.stats.out_of_order == 1


def test_a_restarted_sensor_on_the_same_port_is_followed_after_confirmation(source: UdpLidarSource,
                                                                           sensor: Sender) -> None:
    for seq in range(100, 110):
        sensor.send(_frame(seq))
    assert len(_drain(source)) == 10
    time.sleep(0.3)  # the driver restarts: silence, then sequence and stamps from 0
    for seq in range(0, 6):
        sensor.send(_frame(seq))
    got = _drain(source)
    # three frames confirm the new stream; the third is its first accepted frame
    assert [g.frame.sequence for g in got] == [2, 3, 4, 5]
    assert got[0].gap == RESTART_GAP and [g.gap for g in got[1:]] == [1, 1, 1]
    assert source.stats.lidar_resyncs == 1 and source.stats.out_of_order == 2


def test_a_burst_of_a_fake_stream_beside_the_live_one_is_never_adopted(source: UdpLidarSource,
                                                                       sensor: Sender) -> None:
    sensor.send(_frame(0))
    for seq in range(1, 30):  # a fake stream from the sensor's address, ahead of the real one
        sensor.send(_frame(seq + 10_000, stamp_us=(seq + 10_000) * PERIOD_US))
        sensor.send(_frame(seq))
    got = _drain(source)
    assert [g.frame.sequence for g in got] == list(range(30))
    assert source.stats.lidar_resyncs == 0 and source.stats.out_of_order == 29


# -- authentication ---------------------------------------------------------------------------
@pytest.fixture()
def keyed() -> Iterator[tuple[UdpLidarSource, Sender]]:
    src = UdpLidarSource("udp:127.0.0.1:0", key=KEY, confirm_frames=1)
    s = Sender(src.sock.getsockname())
    yield src, s
    s.close()
    src.close()


def test_with_a_key_only_fresh_authenticated_frames_pass(keyed: tuple[UdpLidarSource, Sender]) -> None:
    src, sensor = keyed
    now = time.time_ns() // 1000
    first = _frame(0, key=KEY, auth_us=now)
    sensor.send(_frame(0))  # version 1: unauthenticated
    sensor.send(_frame(0, key=bytes(32), auth_us=now))  # another key
    forged = bytearray(_frame(0, key=KEY, auth_us=now))
    forged[200] ^= 1
    sensor.send(bytes(forged))  # altered after signing
    sensor.send(first)
    sensor.send(first)  # replayed
    sensor.send(_frame(1, key=KEY, auth_us=now - 10))  # older authentication time
    sensor.send(_frame(1, key=KEY, auth_us=now - 5_000_000))  # outside the window
    sensor.send(_frame(1, key=KEY, auth_us=now + 1000))
    got = _drain(src)
    assert [g.frame.sequence for g in got] == [0, 1]
    st = src.stats
    assert (st.lidar_unauthenticated, st.lidar_bad_mac, st.lidar_replayed) == (1, 2, 3)
    assert st.decode_errors == 0


def test_unauthenticated_frames_cannot_pin_a_keyed_source(keyed: tuple[UdpLidarSource, Sender]) -> None:
    src, sensor = keyed
    stranger = Sender(sensor.dest)
    try:
        stranger.send(_frame(0))  # heard first, but not authenticated: no pin
        sensor.send(_frame(0, key=KEY))
        assert src.poll(1.0).frame.sequence == 0 and src.pin.pinned == ("127.0.0.1", sensor.port)
        stranger.send(_frame(1, key=KEY))  # even a valid frame from another address is foreign
        assert src.poll(0.1) is None and src.stats.lidar_foreign == 1
    finally:
        stranger.close()


def test_without_a_key_an_authenticated_frame_is_refused_with_its_reason(source: UdpLidarSource,
                                                                         sensor: Sender) -> None:
    sensor.send(_frame(0, key=KEY))
    assert source.poll(0.2) is None
    assert source.stats.lidar_unauthenticated == 1 and source.stats.frames == 0


# -- configuration ----------------------------------------------------------------------------
def test_lidar_config_defaults_and_bounds() -> None:
    from companion.service.config import CompanionConfig

    cfg = CompanionConfig.load()
    assert cfg.lidar.url == "udp:127.0.0.1:14600" and cfg.lidar.source is None and cfg.lidar.key is None
    for field, bad in (("source", "lidar.local"), ("url", "udp:127.0.0.1:70000"), ("repin_silent_s", float("nan")),
                       ("replay_window_s", float("inf")), ("max_sequence_jump", 0), ("max_frame_interval_s", -1.0)):
        with pytest.raises(ConfigError, match=rf"lidar\.{field}"):
            CompanionConfig.load(overrides={"lidar": {field: bad}})


def test_bad_lidar_flags_exit_2_naming_them(tmp_path, capsys) -> None:
    from companion.commands.companion import main

    assert main(["--lidar-source", "lidar.local", "--goal", "1,1,-2"]) == 2
    assert "lidar.source" in capsys.readouterr().err
    key = tmp_path / "lidar.key"
    key.write_bytes(KEY)
    key.chmod(0o644)
    assert main(["--lidar-key", str(key), "--lidar", "udp:127.0.0.1:0", "--goal", "1,1,-2"]) == 2
    err = capsys.readouterr().err
    assert "--lidar-key" in err and "world-readable" in err
