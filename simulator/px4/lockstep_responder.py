"""A minimal stand-in companion for lockstep runs, benchmarks and tests.

It answers every LiDAR frame at once with a SET_POSITION_TARGET_LOCAL_NED whose
``time_boot_ms`` is the frame's ``stamp_us // 1000`` (the lockstep answer rule). In
``echo`` mode the setpoint is zero velocity; in ``fly`` mode it also arms, takes off,
prestreams, switches to OFFBOARD and flies straight at ``--goal-ned`` at 0.6 m/s (no
avoidance: it is a load generator, not a policy). Commands are sent only just before
an answer, telemetry is drained before each decision, and the script moves on only on
what simulation time orders (COMMAND_ACK, EXTENDED_SYS_STATE, LOCAL_POSITION_NED; HEARTBEAT only
to begin), so a lockstep run with this responder is deterministic.

    python -m simulator.px4.lockstep_responder --mode fly --goal-ned 0 3.5 -2
"""

from __future__ import annotations

import argparse
import contextlib
import json
import logging
import math
import os
import select
import socket
import sys
import time
from pathlib import Path

import numpy as np

os.environ["MAVLINK20"] = "1"
from companion.core import px4, wire
from companion.core.cli_args import host_port
from companion.core.mavlink import mavlink2, mavutil

log = logging.getLogger(__name__)
MASK_VELOCITY_YAW = px4.TYPE_MASK_VELOCITY_YAW  # 0x9C7
MASK_VELOCITY_ONLY = MASK_VELOCITY_YAW | 0x400  # yaw ignored as well
PRESTREAM_S = 1.2
SPEED_M_S = 0.6


class Responder:
    def __init__(self, lidar: str, mavlink: str, mode: str, goal_ned: np.ndarray | None) -> None:
        address = host_port(lidar, 0)
        if address is None:
            raise ValueError(f"lidar: expected HOST:PORT, got {lidar!r}")
        self.lidar = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.lidar.bind(address)
        self.lidar.setblocking(False)
        self.conn = mavutil.mavlink_connection(mavlink, source_system=1, source_component=px4.ONBOARD_COMPID,
                                               dialect="common")
        self.mode = mode
        self.goal_ned = goal_ned
        self.phase = "wait_heartbeat"
        self.position_ned = np.zeros(3)
        self.custom_mode = 0
        self.armed = False
        self.heartbeat_seen = False
        self.accepted: set[int] = set()  # commands acknowledged MAV_RESULT_ACCEPTED
        self.landed_state = 0
        self.outcome: str | None = None
        self.frames = 0
        self.decode_errors = 0
        self.arrivals: list[float] = []
        self.counts: dict[str, int] = {}
        self.prestream_from_s: float | None = None
        self.sent_at_s: float = -1.0

    def drain(self) -> None:
        while True:
            msg = self.conn.recv_match(blocking=False)
            if msg is None:
                return
            t = msg.get_type()
            self.counts[t] = self.counts.get(t, 0) + 1
            if msg.get_srcSystem() != 1 or msg.get_srcComponent() != 1:
                continue
            if t == "HEARTBEAT":
                self.heartbeat_seen = True
                self.custom_mode = int(msg.custom_mode)
                self.armed = bool(msg.base_mode & mavlink2.MAV_MODE_FLAG_SAFETY_ARMED)
            elif t == "COMMAND_ACK" and msg.result == mavlink2.MAV_RESULT_ACCEPTED:
                self.accepted.add(int(msg.command))
            elif t == "EXTENDED_SYS_STATE":
                self.landed_state = int(msg.landed_state)
            elif t == "LOCAL_POSITION_NED":
                self.position_ned = np.array([msg.x, msg.y, msg.z])
            elif t == "STATUSTEXT":
                text = msg.text if isinstance(msg.text, str) else msg.text.decode(errors="replace")
                if text.startswith("Episode "):
                    self.outcome = text

    def _command(self, command: int, *params: float) -> None:
        p = [*params, *[0.0] * 7][:7]
        self.conn.mav.command_long_send(1, 1, command, 0, *p)

    def _decide(self, sim_s: float) -> tuple[np.ndarray, float | None]:
        """Advance the fly script one frame; returns (velocity NED, yaw or None)."""
        if self.mode != "fly":
            return np.zeros(3), None
        retry = sim_s - self.sent_at_s > 1.0  # a lost command is sent again after 1 s of sim time
        ph = self.phase
        if ph == "wait_heartbeat" and self.heartbeat_seen:
            self.phase = "arm"
        elif ph == "arm":
            if mavlink2.MAV_CMD_COMPONENT_ARM_DISARM in self.accepted:
                self.phase = "takeoff"
            elif retry:
                self._command(mavlink2.MAV_CMD_COMPONENT_ARM_DISARM, 1)
                self.sent_at_s = sim_s
        elif ph == "takeoff":
            if mavlink2.MAV_CMD_NAV_TAKEOFF in self.accepted:
                self.phase = "climb"
            elif retry:
                self._command(mavlink2.MAV_CMD_NAV_TAKEOFF, 0, 0, 0, math.nan, math.nan, math.nan, math.nan)
                self.sent_at_s = sim_s
        in_air = self.landed_state == mavlink2.MAV_LANDED_STATE_IN_AIR  # the takeoff has ended
        if self.phase in ("takeoff", "climb") and in_air and self.position_ned[2] < -1.0:
            self.phase, self.prestream_from_s = "prestream", sim_s
        elif ph == "prestream" and sim_s - self.prestream_from_s >= PRESTREAM_S:
            if mavlink2.MAV_CMD_DO_SET_MODE in self.accepted:
                self.phase = "offboard"
            elif retry:
                main, sub = px4.split_custom_mode(px4.OFFBOARD)
                self._command(mavlink2.MAV_CMD_DO_SET_MODE, mavlink2.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, main, sub)
                self.sent_at_s = sim_s
        if self.phase == "offboard" and self.goal_ned is not None:
            d = self.goal_ned - self.position_ned
            n = float(np.linalg.norm(d))
            return (d / n * min(SPEED_M_S, n) if n > 1e-6 else np.zeros(3)), None
        return np.zeros(3), None

    def on_frame(self, data: bytes) -> None:
        try:
            frame = wire.decode(data)
        except wire.LidarDecodeError:
            self.decode_errors += 1
            return
        self.frames += 1
        self.arrivals.append(time.monotonic())
        self.drain()
        v, _ = self._decide(frame.stamp_us / 1e6)
        vn, ve, vd = (float(c) for c in v)
        self.conn.mav.set_position_target_local_ned_send(
            (frame.stamp_us // 1000) & 0xFFFFFFFF, 1, 1, mavlink2.MAV_FRAME_LOCAL_NED, MASK_VELOCITY_ONLY,
            0.0, 0.0, 0.0, vn, ve, vd, 0.0, 0.0, 0.0, 0.0, 0.0)

    def run(self, duration_s: float, stop_on_outcome: bool) -> None:
        end = time.monotonic() + duration_s
        mav_sock = self.conn.port
        while time.monotonic() < end:
            ready, _, _ = select.select([self.lidar, mav_sock], [], [], 0.05)
            if mav_sock in ready:
                self.drain()
            if self.lidar in ready:
                while True:
                    try:
                        data = self.lidar.recv(65535)
                    except BlockingIOError:
                        break
                    self.on_frame(data)
            if stop_on_outcome and self.outcome is not None:
                return

    def report(self) -> dict:
        gaps = np.diff(self.arrivals) * 1e3 if len(self.arrivals) > 2 else np.zeros(1)
        return {"frames": self.frames, "decode_errors": self.decode_errors, "phase": self.phase,
                "outcome_text": self.outcome, "frame_gap_ms_p50": float(np.percentile(gaps, 50)),
                "frame_gap_ms_p99": float(np.percentile(gaps, 99)), "frame_gap_ms_max": float(gaps.max()),
                "messages": self.counts}


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="lockstep_responder", description=__doc__.splitlines()[0])
    ap.add_argument("--lidar", default="127.0.0.1:14600", help="HOST:PORT to bind for the LiDAR stream")
    ap.add_argument("--mavlink", default="udpin:127.0.0.1:14540", help="pymavlink URL of the autopilot link")
    ap.add_argument("--mode", choices=("echo", "fly"), default="echo")
    ap.add_argument("--goal-ned", type=float, nargs=3, metavar=("N", "E", "D"), help="fly mode: where to go")
    ap.add_argument("--duration-s", type=float, default=60.0, help="wall seconds before giving up")
    ap.add_argument("--stop-on-outcome", action="store_true", help="exit when uav-sim announces the outcome")
    ap.add_argument("--report-json", type=Path, help="write frame and message statistics here")
    ap.add_argument("--ready-file", type=Path, help="touched once both sockets are bound")
    args = ap.parse_args(argv)
    logging.basicConfig(level=logging.INFO, stream=sys.stderr)
    from companion.core.warmup import warm_up

    warm_up()  # the decoder's kernel, before the first frame the simulator waits on
    r = Responder(args.lidar, args.mavlink, args.mode, None if args.goal_ned is None else np.array(args.goal_ned))
    if args.ready_file:
        args.ready_file.touch()
    with contextlib.suppress(KeyboardInterrupt):  # SIGINT is how the bench stops it
        r.run(args.duration_s, args.stop_on_outcome)
    report = r.report()
    if args.report_json:
        args.report_json.write_text(json.dumps(report, indent=2) + "\n")
    log.info("event=responder_done %s", json.dumps({k: v for k, v in report.items() if k != "messages"}))
    return 0


if __name__ == "__main__":
    sys.exit(main())
