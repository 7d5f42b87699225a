"""``companion doctor``: is this autopilot link (and LiDAR stream) fit for the companion?

    companion doctor                                  # the companion's defaults: udp:127.0.0.1:14540
    companion doctor --connect udp:0.0.0.0:14540 --lidar udp:127.0.0.1:14600   # PX4 on another host
    companion doctor --connect /dev/ttyACM0,921600 --lidar udp:0.0.0.0:14600 --json -

Listens for ``--duration`` seconds as the companion would (MAVLink 2, onboard computer
191, heartbeat at 1 Hz) and reports, each with a status and — for every problem — the PX4
parameter or setting that fixes it:

* heartbeat: an autopilot answers; its ids and type (PX4 expected: the companion uses PX4
  custom modes);
* ATTITUDE and LOCAL_POSITION_NED rates: the watchdogs zero the velocity when either is
  older than ``watchdog.state_zero_s`` (100 ms), so each must arrive at twice that rate
  (>= 20 Hz) or the companion hovers on its own watchdog — a failure, with the PX4 setting
  that raises the rate; and whether the local position is valid;
* offboard readiness: COM_OF_LOSS_T (offboard-loss timeout) and COM_OBL_RC_ACT (what the
  vehicle does then), read with PARAM_REQUEST_READ and decoded by their type (PX4 sends
  integers bytewise in the float field);
* signing: whether the autopilot signs, and whether its frames verify with ``--signing-key``;
* the LiDAR stream on ``--lidar``: frames per second, decode errors, gaps (checked whether
  or not an autopilot answered).

Exit code 0 when nothing failed (warnings allowed), 1 otherwise, 2 on bad arguments.
"""

from __future__ import annotations

import json
import math
import sys
import threading
import time
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Any

from companion.core import cli_args
from companion.core.errors import ConfigError
from companion.core.mavlink import mavlink2, mavutil
from companion.service.config import WatchdogConfig
from companion.service.params import decode_param_value

OK, WARN, FAIL = "ok", "warn", "fail"
#: two samples per state watchdog window: one late sample must not zero the velocity
MIN_STATE_HZ = 2.0 / WatchdogConfig().state_zero_s
MIN_LIDAR_HZ = 25.0
PARAMS = ("COM_OF_LOSS_T", "COM_OBL_RC_ACT")
OBL_ACTIONS = {0: "Hold (RC off) / Position", 1: "Altitude", 2: "Manual", 3: "Return", 4: "Land",
               5: "Hold", 6: "Terminate", 7: "Disarm"}


@dataclass(frozen=True)
class Check:
    name: str
    status: str
    detail: str
    fix: str = ""


@dataclass
class _Seen:
    heartbeat: Any = None
    counts: dict[str, int] | None = None
    first: dict[str, float] | None = None
    last: dict[str, float] | None = None
    local_position: Any = None
    params: dict[str, float | int] | None = None
    signed: int = 0
    unsigned: int = 0
    sig_rejects: int = 0

    def __post_init__(self) -> None:
        self.counts, self.first, self.last, self.params = {}, {}, {}, {}

    def rate_hz(self, t: str) -> float:
        n = self.counts.get(t, 0)
        if n < 2:
            return 0.0
        span = self.last[t] - self.first[t]
        return (n - 1) / span if span > 0 else 0.0


def _is_autopilot(m) -> bool:
    return m.autopilot != mavlink2.MAV_AUTOPILOT_INVALID and m.type not in (
        mavlink2.MAV_TYPE_GCS, mavlink2.MAV_TYPE_ONBOARD_CONTROLLER)


def _listen(conn, seen: _Seen, duration_s: float, heartbeat_timeout_s: float) -> None:
    """Read the link; heartbeat at 1 Hz; ask for the parameters once the autopilot is known."""
    next_hb = 0.0
    asked = False
    t_end: float | None = None
    deadline = time.monotonic() + heartbeat_timeout_s
    while True:
        now = time.monotonic()
        if t_end is None and now > deadline:
            return
        if t_end is not None and now > t_end:
            return
        if now >= next_hb:
            conn.mav.heartbeat_send(mavlink2.MAV_TYPE_ONBOARD_CONTROLLER, mavlink2.MAV_AUTOPILOT_INVALID,
                                    0, 0, mavlink2.MAV_STATE_ACTIVE)
            next_hb = now + 1.0
        try:
            m = conn.recv_match(blocking=True, timeout=0.05)
        except Exception:  # hostile bytes on the link: the doctor keeps listening
            continue
        if m is None:
            continue
        t = m.get_type()
        if t == "BAD_DATA":
            if "signature" in str(getattr(m, "reason", "")).lower():
                seen.sig_rejects += 1
            continue
        if seen.heartbeat is None:
            if t == "HEARTBEAT" and _is_autopilot(m):
                seen.heartbeat = m
                t_end = time.monotonic() + duration_s
            else:
                continue
        if (m.get_srcSystem(), m.get_srcComponent()) != (seen.heartbeat.get_srcSystem(),
                                                         seen.heartbeat.get_srcComponent()):
            continue
        header = getattr(m, "_header", None)
        if t != "HEARTBEAT" and header is not None:
            if getattr(header, "incompat_flags", 0) & mavlink2.MAVLINK_IFLAG_SIGNED:
                seen.signed += 1
            else:
                seen.unsigned += 1
        seen.counts[t] = seen.counts.get(t, 0) + 1
        seen.first.setdefault(t, now)
        seen.last[t] = now
        if t == "LOCAL_POSITION_NED":
            seen.local_position = m
        elif t == "PARAM_VALUE":
            name = m.param_id if isinstance(m.param_id, str) else m.param_id.decode(errors="replace")
            seen.params[name.rstrip("\x00")] = decode_param_value(m.param_value, m.param_type)
        if not asked:
            asked = True
            for name in PARAMS:
                conn.mav.param_request_read_send(m.get_srcSystem(), m.get_srcComponent(), name.encode(), -1)


def stream_rate_hz(stamps_s: list[float]) -> float:
    """Frames per second of a stream from the sender's stamps of the frames received: frames
    after the first over the span of their stamps, so lost frames lower it. Not from the times
    they were read: datagrams queued while this thread waited (a loaded machine, the socket
    bound before the first read) were read in a burst and counted into a shorter span —
    33.6 and 57.6 frames/s for a 30 Hz stream. 0 below two frames or for a span that is not
    positive (the sender's clock restarted)."""
    if len(stamps_s) < 2:
        return 0.0
    span = stamps_s[-1] - stamps_s[0]
    return (len(stamps_s) - 1) / span if span > 0 else 0.0


def _lidar_listen(url: str, duration_s: float, out: dict[str, Any], stop: threading.Event,
                  key: bytes | None = None) -> None:
    from companion.service.lidar_source import UdpLidarSource

    try:
        src = UdpLidarSource(url, key=key)
    except ConfigError as exc:
        out["error"] = str(exc)
        return
    try:
        stamps: list[float] = []
        n = invalid = rays = 0
        t_end = time.monotonic() + duration_s
        while time.monotonic() < t_end and not stop.is_set():
            rf = src.poll(0.05)
            if rf is None:
                continue
            n += 1
            stamps.append(rf.frame.stamp_us * 1e-6)
            r = rf.frame.ranges_m
            invalid += int((r != r).sum())
            rays += r.size
        out.update(frames=n, rate_hz=stream_rate_hz(stamps),
                   invalid_fraction=invalid / rays if rays else 0.0, **{
                       k: v for k, v in asdict(src.stats).items() if k != "frames"})
    finally:
        src.close()


def diagnose(seen: _Seen, lidar: dict[str, Any] | None, url: str, lidar_url: str | None,
             signing: bool, duration_s: float) -> list[Check]:
    """Turn what was seen into checks (pure: unit-testable without a link)."""
    hb = seen.heartbeat
    if hb is None:
        return [Check("heartbeat", FAIL, f"no autopilot HEARTBEAT on {url}",
                      "check the URL: PX4 SITL sends its offboard link to UDP 14540 (udp:127.0.0.1:14540 on its machine, udp:0.0.0.0:14540 from another host); "
                      "on hardware enable MAVLink on the TELEM port the companion uses "
                      "(MAV_1_CONFIG = TELEM 2, SER_TEL2_BAUD = 921600) or use the USB port"),
                *_lidar_checks(lidar, lidar_url, duration_s)]
    return [*_autopilot_checks(seen, hb, signing, duration_s), *_lidar_checks(lidar, lidar_url, duration_s)]


def offboard_loss_action(act: float | None) -> Check:
    """COM_OBL_RC_ACT against docs/px4.md: 5 (Hold) is the recommendation, and Return (3) or
    Land (4) also end the flight safely without anyone on the sticks; 0-2 hand the vehicle to a
    pilot mode (Position, Altitude, Manual), 6-7 cut the motors."""
    if act is None:
        return Check("offboard loss action", WARN, "COM_OBL_RC_ACT not answered",
                     "check COM_OBL_RC_ACT in a ground station (5 = Hold, docs/px4.md)")
    what = OBL_ACTIONS.get(int(act), f"value {act:g}")
    status = OK if int(act) in (5, 4, 3) else WARN
    return Check("offboard loss action", status, f"COM_OBL_RC_ACT = {int(act)} ({what})",
                 "" if status == OK else "set COM_OBL_RC_ACT = 5 (Hold; docs/px4.md), or 4 (Land) / 3 (Return)")


def _autopilot_checks(seen: _Seen, hb: Any, signing: bool, duration_s: float) -> list[Check]:
    checks: list[Check] = []
    ids = f"sysid {hb.get_srcSystem()} compid {hb.get_srcComponent()}, MAV_TYPE {hb.type}"
    if hb.autopilot == mavlink2.MAV_AUTOPILOT_PX4:
        checks.append(Check("heartbeat", OK, f"PX4 autopilot, {ids}"))
    else:
        checks.append(Check("heartbeat", WARN, f"autopilot type {hb.autopilot} (not PX4), {ids}",
                            "the companion speaks PX4 custom modes (OFFBOARD, AUTO.LOITER); other "
                            "autopilots need a mode mapping"))
    for t in ("ATTITUDE", "LOCAL_POSITION_NED"):
        hz = seen.rate_hz(t)
        fix = (f"stream {t} at >= {MIN_STATE_HZ:g} Hz: set MAV_n_MODE = Onboard on the companion's link "
               f"(e.g. MAV_1_MODE = Onboard: ATTITUDE 100 Hz, LOCAL_POSITION_NED 30 Hz), or in the PX4 shell "
               f"`mavlink stream -d /dev/ttyS2 -s {t} -r 50` (in etc/extras.txt to keep it), "
               "or send MAV_CMD_SET_MESSAGE_INTERVAL")
        if hz >= MIN_STATE_HZ:
            checks.append(Check(f"rate {t}", OK, f"{hz:.1f} Hz"))
        elif seen.counts.get(t, 0) == 0:
            checks.append(Check(f"rate {t}", FAIL, f"{t} never arrived in {duration_s:g} s", fix))
        else:
            checks.append(Check(f"rate {t}", FAIL, f"{hz:.1f} Hz: slower than the companion's "
                                f"{1e3 * WatchdogConfig().state_zero_s:.0f} ms state watchdog needs "
                                f"(>= {MIN_STATE_HZ:g} Hz); it would hover on zero velocity", fix))
    lp = seen.local_position
    if lp is None:
        checks.append(Check("local position", FAIL, "no LOCAL_POSITION_NED: no local position estimate",
                            "EKF2 needs a position source: GPS (EKF2_GPS_CTRL) or vision / flow "
                            "(EKF2_EV_CTRL, EKF2_OF_CTRL); offboard velocity control needs it"))
    elif not all(math.isfinite(v) for v in (lp.x, lp.y, lp.z, lp.vx, lp.vy, lp.vz)):
        checks.append(Check("local position", FAIL, "LOCAL_POSITION_NED holds NaN/inf",
                            "the estimator has not converged; wait for EKF2 or fix its position source"))
    else:
        checks.append(Check("local position", OK, f"NED ({lp.x:.2f}, {lp.y:.2f}, {lp.z:.2f}) m"))
    loss = seen.params.get("COM_OF_LOSS_T")
    if loss is None:
        checks.append(Check("offboard loss timeout", WARN, "COM_OF_LOSS_T not answered",
                            "the parameter protocol did not answer on this link; check COM_OF_LOSS_T <= 1 s "
                            "in a ground station"))
    elif loss <= 1.0:
        checks.append(Check("offboard loss timeout", OK, f"COM_OF_LOSS_T = {loss:g} s"))
    else:
        checks.append(Check("offboard loss timeout", WARN, f"COM_OF_LOSS_T = {loss:g} s: the vehicle keeps "
                            "the last velocity this long after the companion stops", "set COM_OF_LOSS_T to 0.5-1.0 s"))
    checks.append(offboard_loss_action(seen.params.get("COM_OBL_RC_ACT")))
    if signing:
        if seen.sig_rejects and not seen.signed:
            checks.append(Check("signing", FAIL, f"{seen.sig_rejects} autopilot frames refused: unsigned or "
                                "another key", "enable signing on PX4 (MAV_SIGN_CFG = 1) with this key "
                                "(provisioned by SETUP_SIGNING), or drop --signing-key"))
        elif seen.sig_rejects:
            checks.append(Check("signing", WARN, f"{seen.signed} signed frames verified, {seen.sig_rejects} refused",
                                "another sender on the link is not signing with this key"))
        else:
            checks.append(Check("signing", OK, f"on: {seen.signed} autopilot frames verified"))
    elif seen.signed:
        checks.append(Check("signing", FAIL, "the autopilot signs its frames but no --signing-key was given: "
                            "it will refuse the companion's setpoints", "pass --signing-key FILE (the same key)"))
    else:
        checks.append(Check("signing", OK, "off (enable with --signing-key on both ends where others can "
                            "reach the link)"))
    return checks


def _lidar_checks(lidar: dict[str, Any] | None, lidar_url: str | None, duration_s: float) -> list[Check]:
    checks: list[Check] = []
    if lidar_url is not None:
        lidar = lidar or {}
        if "error" in lidar:
            checks.append(Check("lidar", FAIL, lidar["error"], "free the port or pick another --lidar URL"))
        elif lidar.get("frames", 0) == 0 and _rejected(lidar):
            checks.append(Check("lidar", FAIL, f"every LiDAR frame on {lidar_url} refused in {duration_s:g} s: "
                                f"{_rejected_text(lidar)}",
                                "the stream's key and the companion's --lidar-key must be the same file (uav-sim "
                                "--lidar-key); without a key the companion takes unauthenticated frames only"))
        elif lidar.get("frames", 0) == 0:
            checks.append(Check("lidar", FAIL, f"no LiDAR datagrams on {lidar_url} in {duration_s:g} s",
                                "point the LiDAR driver at this host:port (uav-sim: --lidar-out) and check "
                                "firewalls; the companion expects ULD1 datagrams (docs/protocol.md)"))
        else:
            hz = lidar.get("rate_hz", 0.0)
            detail = (f"{hz:.1f} frames/s, {lidar.get('decode_errors', 0)} decode errors, "
                      f"{lidar.get('missing', 0)} frames missing, {100 * lidar.get('invalid_fraction', 0):.1f} % "
                      "invalid rays")
            if _rejected(lidar):
                detail += f"; refused: {_rejected_text(lidar)}"
            bad = hz < MIN_LIDAR_HZ or lidar.get("decode_errors", 0) > 0 or _rejected(lidar) > 0
            checks.append(Check("lidar", WARN if bad else OK, detail,
                                "" if not bad else f"the policy decides per frame and expects ~30 Hz "
                                f"(>= {MIN_LIDAR_HZ:g}) of well-formed frames"))
    return checks


_REJECTS = {"lidar_unauthenticated": "unauthenticated (or authenticated with no key set)",
            "lidar_bad_mac": "bad MAC", "lidar_replayed": "replayed or stale"}


def _rejected(lidar: dict[str, Any]) -> int:
    return sum(int(lidar.get(k, 0)) for k in _REJECTS)


def _rejected_text(lidar: dict[str, Any]) -> str:
    return ", ".join(f"{lidar[k]} {what}" for k, what in _REJECTS.items() if lidar.get(k))


def run(url: str, lidar_url: str | None, duration_s: float, heartbeat_timeout_s: float,
        signing_key: bytes | None, lidar_key: bytes | None = None) -> list[Check]:
    try:
        conn = mavutil.mavlink_connection(url, source_system=1, source_component=191, dialect="common")
    except Exception as exc:  # pymavlink raises bare OSError/SerialException/ValueError
        return [Check("connect", FAIL, f"cannot open {url!r}: {exc}", "check the URL and the device/port")]
    if signing_key is not None:
        from companion.core.signing import enable_signing

        enable_signing(conn.mav, signing_key, sign_outgoing=True)
    lidar: dict[str, Any] = {}
    stop = threading.Event()
    th = None
    if lidar_url is not None:
        th = threading.Thread(target=_lidar_listen, args=(lidar_url, duration_s + 0.5, lidar, stop, lidar_key),
                              daemon=True)
        th.start()
    seen = _Seen()
    try:
        _listen(conn, seen, duration_s, heartbeat_timeout_s)
    finally:
        stop.set()
        if th is not None:
            th.join(timeout=3.0)
        conn.close()
    return [*diagnose(seen, lidar if lidar_url else None, url, lidar_url, signing_key is not None, duration_s),
            crc_check()]


def crc_check() -> Check:
    """Whether pymavlink computes the MAVLink CRC-16 in C (fastcrc) or byte by byte in Python."""
    from companion.core.mavlink import mavlink2

    if "fast" in mavlink2.x25crc.__name__:
        return Check("mavlink crc", OK, "fastcrc (C)")
    return Check("mavlink crc", WARN, "pure-Python CRC: every MAVLink message packed or parsed costs "
                                      "~25-40 us more", "pip install fastcrc (a dependency of this package)")


def main(argv: list[str] | None = None, out=None) -> int:
    out = out or sys.stdout
    first, _, rest = __doc__.partition("\n\n")
    ap = cli_args.ArgumentParser(prog="companion doctor", description=first, epilog=rest)
    ap.add_argument("--connect", default="udp:127.0.0.1:14540",
                    help="autopilot link (pymavlink URL), the companion's default: loopback, where a SITL on this "
                         "machine sends; udp:0.0.0.0:14540 listens on every interface (PX4 on another host)")
    ap.add_argument("--lidar", default=None, help="also check the LiDAR stream on udp:HOST:PORT")
    ap.add_argument("--duration", type=cli_args.finite_float, default=3.0,
                    help="seconds to measure after the first heartbeat (0.5-600)")
    ap.add_argument("--heartbeat-timeout", type=cli_args.finite_float, default=10.0,
                    help="seconds to wait for the autopilot (0.1-3600)")
    ap.add_argument("--signing-key", type=Path, help="MAVLink 2 signing key file")
    ap.add_argument("--lidar-key", type=Path, metavar="FILE",
                    help="the LiDAR stream's key (as the companion's --lidar-key): frames are checked as it "
                         "checks them, and ones that fail count as rejected (default: unauthenticated frames)")
    ap.add_argument("--json", metavar="PATH", help="also write the checks as JSON ('-' = stdout)")
    args = ap.parse_args(argv)
    try:
        from companion.service.lidar_guard import parse_udp_url

        cli_args.mavlink_url(args.connect, "--connect")
        if args.lidar is not None:
            try:
                parse_udp_url(args.lidar)
            except ConfigError as exc:
                raise ConfigError(f"--lidar: {str(exc).partition(': ')[2]}") from exc
        if args.json is not None and args.json != "-":
            cli_args.output_file(args.json, "--json")
        if not (0.1 <= args.heartbeat_timeout <= 3600):
            raise ConfigError("--heartbeat-timeout: must lie within 0.1-3600 s")
        from companion.core.signing import load_signing_key

        key = None if args.signing_key is None else load_signing_key(args.signing_key, "--signing-key")
        if args.lidar_key is not None and args.lidar is None:
            raise ConfigError("--lidar-key: needs --lidar (the stream to check)")
        lidar_key = None if args.lidar_key is None else load_signing_key(args.lidar_key, "--lidar-key")
        if not (0.5 <= args.duration <= 600):
            raise ConfigError("--duration: must lie within 0.5-600 s")
    except ConfigError as exc:
        print(f"companion doctor: {exc}", file=sys.stderr)
        return 2
    checks = run(args.connect, args.lidar, args.duration, args.heartbeat_timeout, key, lidar_key)
    report = sys.stderr if args.json == "-" else out  # stdout then carries the JSON document alone
    for c in checks:
        print(f"{c.status.upper():4s}  {c.name:24s} {c.detail}", file=report)
        if c.fix:
            print(f"      {'':22s} -> {c.fix}", file=report)
    failed = any(c.status == FAIL for c in checks)
    print(f"doctor: {'FAIL' if failed else 'all checks passed'} "
          f"({sum(c.status == WARN for c in checks)} warnings)", file=report)
    if args.json:
        payload = json.dumps([asdict(c) for c in checks], indent=2)
        if args.json == "-":
            print(payload, file=out)
        else:
            try:  # checked at start; a failure now must not hide the verdict
                Path(args.json).write_text(payload + "\n")
            except OSError as exc:
                print(f"companion doctor: --json: cannot write {args.json}: {exc.strerror or exc}", file=sys.stderr)
    return 1 if failed else 0
