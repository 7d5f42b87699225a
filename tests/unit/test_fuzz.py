"""Fuzzing the three input surfaces with hypothesis: uav-sim's MAVLink handlers, the
companion's MAVLink handler (with and without signing), and the LiDAR decoder. Random bytes,
cut and oversized frames, valid frames with random field values (NaN, inf, extremes) and
wrong target ids: nothing raises out of a handler, and nothing not addressed to the process
(or unsigned, with signing on) changes its state. ``FUZZ_EXAMPLES`` cases per surface (300 by default).

A longer run: ``FUZZ_EXAMPLES=20000 python -m pytest tests/unit/test_fuzz.py -s``.
"""

from __future__ import annotations

import math
import os
import struct

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

os.environ.setdefault("MAVLINK20", "1")
import contextlib

from companion.core import wire
from companion.core.mavlink import mavlink2 as mav
from companion.core.signing import enable_signing
from simulator.px4.autopilot import Autopilot, VehicleSample
from simulator.px4.commands import MessageHandler
from simulator.px4.input_rejects import RejectLog
from simulator.px4.mavlink_io import new_parser, parse_datagram
from simulator.px4.mavlink_types import Source
from simulator.px4.params import ParamStore
from simulator.px4.telemetry import Telemetry

N = int(os.environ.get("FUZZ_EXAMPLES", "300"))
FUZZ = settings(max_examples=N, deadline=None, suppress_health_check=[HealthCheck.too_slow,
                                                                       HealthCheck.function_scoped_fixture])
GCS = Source(0, ("127.0.0.1", 5000), 255, 190)

floats = st.one_of(st.floats(allow_nan=True, allow_infinity=True, width=32),
                   st.sampled_from([0.0, -0.0, 1e38, -1e38, math.nan, math.inf, -math.inf, 400.0, 176.0]))
ints = st.integers(-(2**31), 2**31 - 1)


def _handler() -> MessageHandler:
    sample = VehicleSample(np.zeros(3), np.zeros(3), 0.0, 0.0, 0.0)
    params = ParamStore({"MIS_TAKEOFF_ALT": 2.0})
    ap = Autopilot(params, sample)
    ap.update(0.0, sample)
    return MessageHandler(ap, params, Telemetry(ap), RejectLog(), 488.0)


def _state(h: MessageHandler) -> tuple:
    return (h.ap.armed, h.ap.mode, len(h.mission.items), h.mission.current, h.mission.version,
            tuple((spec.name, value) for _i, spec, value in h.params.items()), h.ap.stream.count)


def _message(kind: str, target: tuple[int, int], f: list[float], i: list[int]):
    ts, tc = target
    if kind == "command_long":
        return mav.MAVLink_command_long_message(ts, tc, int(abs(i[0]) % 65536), 0, *f[:7])
    if kind == "command_int":
        return mav.MAVLink_command_int_message(ts, tc, int(abs(i[1]) % 256), int(abs(i[0]) % 65536), 0, 0,
                                               *f[:4], i[2], i[3], f[4])
    if kind == "setpoint":
        return mav.MAVLink_set_position_target_local_ned_message(int(abs(i[0])) % 2**32, ts, tc,
                                                                 int(abs(i[1]) % 256), int(abs(i[2]) % 65536),
                                                                 *f[:11])
    if kind == "set_mode":
        return mav.MAVLink_set_mode_message(ts, int(abs(i[0]) % 256), int(abs(i[1])) % 2**32)
    if kind == "param_set":
        return mav.MAVLink_param_set_message(ts, tc, b"COM_OF_LOSS_T", f[0], int(abs(i[0]) % 256))
    if kind == "mission_count":
        return mav.MAVLink_mission_count_message(ts, tc, int(abs(i[0]) % 65536), int(abs(i[1]) % 256))
    if kind == "mission_item":
        return mav.MAVLink_mission_item_int_message(ts, tc, int(abs(i[0]) % 65536), int(abs(i[1]) % 256),
                                                    int(abs(i[2]) % 65536), 0, 1, *f[:4], i[3], i[4], f[4], 0)
    if kind == "mission_set_current":
        return mav.MAVLink_mission_set_current_message(ts, tc, int(abs(i[0]) % 65536))
    return mav.MAVLink_mission_request_int_message(ts, tc, int(abs(i[0]) % 65536), int(abs(i[1]) % 256))


KINDS = ["command_long", "command_int", "setpoint", "set_mode", "param_set", "mission_count", "mission_item",
         "mission_set_current", "mission_request"]


@FUZZ
@given(kind=st.sampled_from(KINDS), f=st.lists(floats, min_size=11, max_size=11),
       i=st.lists(ints, min_size=5, max_size=5), target=st.tuples(st.integers(0, 255), st.integers(0, 255)))
def test_sim_handler_survives_any_field_values(kind, f, i, target) -> None:
    h = _handler()
    msg = _message(kind, target, f, i)
    packer = mav.MAVLink(None, srcSystem=255, srcComponent=190)
    try:
        buf = msg.pack(packer)
    except (struct.error, OverflowError, ValueError):
        return  # not encodable as MAVLink: cannot be sent either
    msgs, _errors = parse_datagram(new_parser(), buf)
    before = _state(h)
    for m in msgs:
        h.handle(m, GCS, 1.0)  # must not raise
    for_us = target[0] in (0, 1) and (target[1] in (0, 1) or kind == "set_mode")
    if not for_us:
        assert _state(h) == before, (kind, target)


@FUZZ
@given(data=st.binary(max_size=400), cut=st.integers(0, 300))
def test_sim_parser_survives_random_and_cut_bytes(data, cut) -> None:
    h = _handler()
    valid = mav.MAVLink_command_long_message(1, 1, 400, 0, 1, 0, 0, 0, 0, 0, 0).pack(
        mav.MAVLink(None, srcSystem=255, srcComponent=190))
    for blob in (data, valid[:cut], valid + data, data + valid, valid * 40):
        msgs, _ = parse_datagram(new_parser(), blob)
        for m in msgs:
            h.handle(m, GCS, 1.0)


@FUZZ
@given(data=st.binary(max_size=300), kind=st.sampled_from(KINDS), f=st.lists(floats, min_size=11, max_size=11),
       i=st.lists(ints, min_size=5, max_size=5))
def test_nothing_unsigned_or_forged_passes_a_signing_parser(data, kind, f, i) -> None:
    parser = new_parser()
    enable_signing(parser, bytes(range(32)), sign_outgoing=False)
    forger = mav.MAVLink(None, srcSystem=255, srcComponent=190)
    enable_signing(forger, bytes(32), sign_outgoing=True)
    plain = mav.MAVLink(None, srcSystem=255, srcComponent=190)
    blobs = [data]
    with contextlib.suppress(struct.error, OverflowError, ValueError):
        blobs += [_message(kind, (1, 1), f, i).pack(forger), _message(kind, (1, 1), f, i).pack(plain)]
    for blob in blobs:
        msgs, _ = parse_datagram(parser, blob)
        assert all(m.get_type() == "HEARTBEAT" for m in msgs), [m.get_type() for m in msgs]


@pytest.fixture(scope="module")
def link():
    from companion.service.link import MavlinkLink

    lk = MavlinkLink("udpout:127.0.0.1:9")  # never started: messages go to its telemetry directly
    yield lk
    lk.close()


@FUZZ
@given(kind=st.sampled_from(["attitude", "local", "heartbeat", "home", "ack", "statustext", "mission_current",
                             "mission_item"]),
       f=st.lists(floats, min_size=10, max_size=10), i=st.lists(ints, min_size=5, max_size=5),
       src=st.tuples(st.integers(0, 255), st.integers(0, 255)))
def test_companion_handler_survives_and_ignores_strangers(link, kind, f, i, src) -> None:
    lk = link
    lk.state.sysid, lk.state.compid = 1, 1
    ms = {"attitude": lambda: mav.MAVLink_attitude_message(0, *f[:6]),
          "local": lambda: mav.MAVLink_local_position_ned_message(0, *f[:6]),
          "heartbeat": lambda: mav.MAVLink_heartbeat_message(abs(i[0]) % 256, abs(i[1]) % 256, 0,
                                                             abs(i[2]) % 2**32, 0, 3),
          "home": lambda: mav.MAVLink_home_position_message(i[0], i[1], i[2], *f[:3], [1, 0, 0, 0], 0, 0, 0, 0),
          "ack": lambda: mav.MAVLink_command_ack_message(abs(i[0]) % 65536, abs(i[1]) % 256, 0, 0, 1, 191),
          "statustext": lambda: mav.MAVLink_statustext_message(abs(i[0]) % 256, bytes(abs(x) % 256 for x in i) * 10),
          "mission_current": lambda: mav.MAVLink_mission_current_message(abs(i[0]) % 65536, abs(i[1]) % 65536, 0, 0),
          "mission_item": lambda: mav.MAVLink_mission_item_int_message(1, 191, abs(i[0]) % 65536, 0, 16, 0, 1,
                                                                       *f[:4], i[1], i[2], f[4], 0)}
    try:
        buf = ms[kind]().pack(mav.MAVLink(None, srcSystem=src[0], srcComponent=src[1]))
    except (struct.error, OverflowError, ValueError):
        return
    before = (lk.state.position_ned_m.copy(), lk.state.yaw_ned_rad, lk.state.custom_mode)
    for m in mav.MAVLink(None).parse_buffer(buf) or []:
        lk.telemetry.handle(m)
    st_ = lk.state
    assert np.all(np.isfinite(st_.position_ned_m)) and math.isfinite(st_.yaw_ned_rad)
    if src != (1, 1):  # nothing from anyone but the autopilot moves its state, its mode included
        assert np.array_equal(before[0], st_.position_ned_m) and before[1] == st_.yaw_ned_rad
        assert before[2] == st_.custom_mode


@pytest.fixture(scope="module")
def signed_link():
    from companion.service.link import MavlinkLink

    lk = MavlinkLink("udpout:127.0.0.1:9", signing_key=bytes(range(32)))  # never started
    yield lk
    lk.close()


@FUZZ
@given(kind=st.sampled_from(["attitude", "local", "heartbeat", "ack", "mission_current"]),
       f=st.lists(floats, min_size=6, max_size=6), i=st.lists(ints, min_size=3, max_size=3),
       forged=st.booleans())
def test_signing_companion_ignores_unsigned_and_forged_frames_from_the_autopilot_ids(
        signed_link, kind, f, i, forged) -> None:
    """With signing on, frames carrying the autopilot's own ids (1, 1) but unsigned or signed
    with another key move nothing: not its position, attitude, mode, liveness or acks."""
    lk = signed_link
    lk.state.sysid, lk.state.compid = 1, 1
    packer = mav.MAVLink(None, srcSystem=1, srcComponent=1)
    if forged:
        enable_signing(packer, bytes(32), sign_outgoing=True)
    ms = {"attitude": lambda: mav.MAVLink_attitude_message(0, *f[:6]),
          "local": lambda: mav.MAVLink_local_position_ned_message(0, *f[:6]),
          "heartbeat": lambda: mav.MAVLink_heartbeat_message(mav.MAV_TYPE_QUADROTOR, mav.MAV_AUTOPILOT_PX4,
                                                             abs(i[0]) % 256, abs(i[1]) % 2**32, 0, 3),
          "ack": lambda: mav.MAVLink_command_ack_message(abs(i[0]) % 65536, abs(i[1]) % 256, 0, 0, 1, 191),
          "mission_current": lambda: mav.MAVLink_mission_current_message(abs(i[0]) % 65536, abs(i[1]) % 65536, 0, 0)}
    try:
        buf = ms[kind]().pack(packer)
    except (struct.error, OverflowError, ValueError):
        return
    st_ = lk.state
    before = (st_.position_ned_m.copy(), st_.yaw_ned_rad, st_.custom_mode, st_.heartbeat_time,
              st_.attitude_time, st_.position_time, st_.mission_current, lk.acks())
    for m in lk.conn.mav.parse_buffer(buf) or []:
        lk.telemetry.handle(m)
    after = (st_.position_ned_m, st_.yaw_ned_rad, st_.custom_mode, st_.heartbeat_time,
             st_.attitude_time, st_.position_time, st_.mission_current, lk.acks())
    assert np.array_equal(before[0], after[0]) and before[1:] == after[1:], kind


@FUZZ
@given(data=st.binary(max_size=12000), flips=st.lists(st.integers(0, 11000), max_size=8))
def test_lidar_decoder_refuses_cleanly(data, flips) -> None:
    good = wire.encode(np.full((5, 216), 2.0), 7, 1000, 0.0)
    blobs = [data, good[: len(data) % len(good)], good + data]
    mutated = bytearray(good)
    for k in flips:
        mutated[k % len(mutated)] ^= 0xA5
    blobs.append(bytes(mutated))
    for blob in blobs:
        try:
            frame = wire.decode(blob)
        except wire.LidarDecodeError:
            continue
        assert frame.ranges_m.shape == (5, 216)  # only a consistent frame gets through

