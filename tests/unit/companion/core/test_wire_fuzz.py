"""Fuzzing the authenticated LiDAR decoder (wire version 2): random bytes, cut frames, bit
flips, trailing junk and frames under other keys raise only ``LidarDecodeError``, and no
altered frame passes the tag. ``FUZZ_EXAMPLES`` cases (300 by default), as tests/unit/test_fuzz.py."""

from __future__ import annotations

import os

import numpy as np
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from companion.core import wire

N = int(os.environ.get("FUZZ_EXAMPLES", "300"))
FUZZ = settings(max_examples=N, deadline=None, suppress_health_check=[HealthCheck.too_slow])
KEY = bytes(range(32, 64))
GOOD = wire.encode(np.full((5, 216), 2.0), 7, 1000, 0.0, key=KEY, auth_us=1_797_000_000_000_000)


@FUZZ
@given(data=st.binary(max_size=5000), flips=st.lists(st.integers(0, 2225), min_size=1, max_size=8),
       other=st.binary(min_size=32, max_size=32))
def test_authenticated_decoder_refuses_cleanly_and_only_passes_the_genuine_frame(data: bytes, flips: list[int],
                                                                                 other: bytes) -> None:
    mutated = bytearray(GOOD)
    for k in flips:
        mutated[k % len(mutated)] ^= 0x5A
    forged = wire.encode(np.full((5, 216), 9.0), 8, 2000, 0.0, key=other, auth_us=1_797_000_000_000_001)
    v1 = wire.encode(np.full((5, 216), 9.0), 8, 2000, 0.0)
    for blob in (data, GOOD[: len(data) % len(GOOD)], GOOD + data[:1] if data else GOOD + b"\x00", forged, v1):
        try:
            wire.decode(blob, key=KEY)
        except wire.LidarDecodeError:
            continue
        raise AssertionError(f"accepted a frame that is not the genuine one ({len(blob)} bytes)")
    try:
        frame = wire.decode(bytes(mutated), key=KEY)
    except wire.LidarDecodeError:
        return
    assert bytes(mutated) == GOOD and frame.sequence == 7  # flips that cancel out leave the frame genuine
