"""The LiDAR datagram (companion.core.wire): version 1 as before, version 2 authenticated."""

from __future__ import annotations

import struct
import zlib

import numpy as np
import pytest

from companion.core import wire
from companion.core.spec import LIDAR

KEY = bytes(range(32))
NOW_US = 1_797_000_000_000_000


def _ranges() -> np.ndarray:
    r = np.linspace(0.2, 4.9, LIDAR.n_layers * LIDAR.rays_per_layer).reshape(LIDAR.n_layers, LIDAR.rays_per_layer)
    r[0, 0], r[1, 1], r[2, 2] = np.inf, np.nan, 7.0
    return r


def _roundtrip_equal(a: wire.LidarFrame, b: wire.LidarFrame) -> None:
    assert (a.sequence, a.stamp_us, a.yaw_ned_rad, a.layer_pitch_deg) == (b.sequence, b.stamp_us, b.yaw_ned_rad,
                                                                          b.layer_pitch_deg)
    np.testing.assert_array_equal(a.ranges_m, b.ranges_m)


def test_version_1_layout_is_unchanged() -> None:
    data = wire.encode(_ranges(), 7, 123_456, 0.5)
    assert len(data) == 2202  # header, 5 layer pitches, 5 x 216 ranges, CRC-32
    assert data[:5] == b"ULD1\x01"
    assert struct.unpack_from("<I", data, 2198)[0] == zlib.crc32(data[:2198])
    f = wire.decode(data)
    assert f.auth_us is None and f.sequence == 7 and f.stamp_us == 123_456
    assert np.isinf(f.ranges_m[0, 0]) and np.isnan(f.ranges_m[1, 1]) and np.isinf(f.ranges_m[2, 2])


def test_version_2_round_trip_carries_the_same_scan() -> None:
    v1 = wire.decode(wire.encode(_ranges(), 9, 300_000, -1.25))
    data = wire.encode(_ranges(), 9, 300_000, -1.25, key=KEY, auth_us=NOW_US)
    assert len(data) == 2226  # the same with the 28-byte auth trailer in place of the CRC
    assert data[4] == wire.VERSION_AUTH
    assert data[2198] == wire.key_id(KEY) and data[2199:2202] == b"\x00\x00\x00"
    assert struct.unpack_from("<Q", data, 2202)[0] == NOW_US
    v2 = wire.decode(data, key=KEY)
    _roundtrip_equal(v1, v2)
    assert v2.auth_us == NOW_US


def test_every_altered_byte_of_a_version_2_frame_is_refused() -> None:
    data = wire.encode(_ranges(), 1, 2, 0.0, key=KEY, auth_us=NOW_US)
    for i in [*range(8, 28), 100, 1500, 2197, 2198, 2200, 2202, 2209, 2210, 2225]:
        bad = bytearray(data)
        bad[i] ^= 0x01
        with pytest.raises(wire.LidarDecodeError) as e:
            wire.decode(bytes(bad), key=KEY)
        assert e.value.reason in ("bad_mac", "malformed"), i
    with pytest.raises(wire.LidarDecodeError):
        wire.decode(data[:-1], key=KEY)
    with pytest.raises(wire.LidarDecodeError):
        wire.decode(data + b"\x00", key=KEY)


def test_another_key_is_refused_as_bad_mac() -> None:
    data = wire.encode(_ranges(), 1, 2, 0.0, key=KEY, auth_us=NOW_US)
    other = bytes(reversed(KEY))
    with pytest.raises(wire.LidarDecodeError, match=r"key id|tag") as e:
        wire.decode(data, key=other)
    assert e.value.reason == "bad_mac"
    # a forger who copies our key id still needs the tag
    forged = bytearray(wire.encode(_ranges(), 1, 2, 0.0, key=other, auth_us=NOW_US))
    forged[2198] = wire.key_id(KEY)
    with pytest.raises(wire.LidarDecodeError, match="tag") as e:
        wire.decode(bytes(forged), key=KEY)
    assert e.value.reason == "bad_mac"


def test_versions_are_not_mixed() -> None:
    with pytest.raises(wire.LidarDecodeError) as e:
        wire.decode(wire.encode(_ranges(), 1, 2, 0.0), key=KEY)
    assert e.value.reason == "unauthenticated"
    with pytest.raises(wire.LidarDecodeError, match="--lidar-key") as e:
        wire.decode(wire.encode(_ranges(), 1, 2, 0.0, key=KEY))
    assert e.value.reason == "no_key"
    # a version-1 frame relabelled as version 2 (or back) fails the size check, never decodes
    v1 = bytearray(wire.encode(_ranges(), 1, 2, 0.0))
    v1[4] = 2
    with pytest.raises(wire.LidarDecodeError):
        wire.decode(bytes(v1), key=KEY)


def test_bad_key_lengths_are_refused_when_encoding() -> None:
    with pytest.raises(ValueError, match="32 bytes"):
        wire.encode(_ranges(), 1, 2, 0.0, key=b"short")


def test_replay_window() -> None:
    w = wire.ReplayWindow(2.0)
    w.check(NOW_US, now_us=NOW_US)
    for replay in (NOW_US, NOW_US - 1):
        with pytest.raises(wire.LidarDecodeError) as e:
            w.check(replay, now_us=NOW_US + 10)
        assert e.value.reason == "replayed"
    w.check(NOW_US + 1, now_us=NOW_US)
    with pytest.raises(wire.LidarDecodeError) as e:
        w.check(NOW_US + 2_000_002, now_us=NOW_US)  # from too far ahead of our clock
    assert e.value.reason == "stale"
    assert w.last_us == NOW_US + 1  # a refused time does not move the window
    with pytest.raises(wire.LidarDecodeError) as e:
        wire.ReplayWindow(2.0).check(NOW_US - 2_000_001, now_us=NOW_US)  # a recording, first heard
    assert e.value.reason == "stale"
    for bad in (0.0, -1.0, float("nan"), float("inf")):
        with pytest.raises(ValueError):
            wire.ReplayWindow(bad)
