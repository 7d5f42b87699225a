"""The tlog we write is read back by pymavlink like any QGroundControl log."""

from __future__ import annotations

from pathlib import Path

from companion.core.mavlink import mavlink2, mavutil
from companion.service.tlog import TlogWriter


def test_tlog_round_trip_with_pymavlink(tmp_path: Path) -> None:
    path = tmp_path / "f.tlog"
    w = TlogWriter(path)
    mav = mavlink2.MAVLink(None, srcSystem=1, srcComponent=191)
    for i in range(5):
        msg = mavlink2.MAVLink_heartbeat_message(18, 8, 0, i, 4, 3)
        w.write(msg.pack(mav), stamp_s=1000.0 + i)
    att = mavlink2.MAVLink_attitude_message(1234, 0.1, 0.2, 0.3, 0, 0, 0)
    w.write(att.pack(mav), stamp_s=1010.0)
    w.close()
    log = mavutil.mavlink_connection(str(path))
    msgs = []
    while (m := log.recv_match()) is not None:
        msgs.append(m)
    assert [m.get_type() for m in msgs] == ["HEARTBEAT"] * 5 + ["ATTITUDE"]
    assert msgs[3].custom_mode == 3
    assert abs(msgs[-1].yaw - 0.3) < 1e-6
    assert abs(msgs[-1]._timestamp - 1010.0) < 1e-6
