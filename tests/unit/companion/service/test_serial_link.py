"""A serial ``--connect`` URL (``/dev/ttyACM0,921600``) reaches pymavlink's serial path:
pyserial is in the flight install, and the companion's link talks MAVLink over a pty pair
(the standard library's stand-in for a USB or UART port)."""

from __future__ import annotations

import os
import select
import threading
import time

import pytest

os.environ["MAVLINK20"] = "1"

from pymavlink.dialects.v20 import common as mav

from companion.core import px4
from companion.core.errors import LinkError
from companion.service.link import MavlinkLink


def test_pyserial_is_importable_as_pymavlink_needs_it() -> None:
    import serial  # noqa: F401 - pymavlink's mavserial imports it on a serial URL


def test_the_link_speaks_mavlink_over_a_serial_port() -> None:
    master, slave = os.openpty()
    port = os.ttyname(slave)
    link = MavlinkLink(f"{port},115200")
    stop = threading.Event()
    heard: list[mav.MAVLink_message] = []

    def autopilot() -> None:  # the other end of the cable: a PX4 heartbeat at 10 Hz, and listen
        enc = mav.MAVLink(None, srcSystem=1, srcComponent=1)
        dec = mav.MAVLink(None)
        hb = mav.MAVLink_heartbeat_message(mav.MAV_TYPE_QUADROTOR, mav.MAV_AUTOPILOT_PX4,
                                           mav.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, px4.AUTO_LOITER,
                                           mav.MAV_STATE_STANDBY, 3)
        t_end = time.monotonic() + 10.0
        while not stop.is_set() and time.monotonic() < t_end:
            os.write(master, hb.pack(enc))
            if select.select([master], [], [], 0.1)[0]:
                for m in dec.parse_buffer(os.read(master, 4096)) or []:
                    heard.append(m)

    t = threading.Thread(target=autopilot, daemon=True)
    t.start()
    try:
        assert link.conn.__class__.__name__ == "mavserial"
        link.start()
        st = link.wait_heartbeat(5.0)
        assert (st.sysid, st.compid, st.mode) == (1, 1, "AUTO.LOITER")
        deadline = time.monotonic() + 3.0
        while time.monotonic() < deadline and not any(m.get_type() == "HEARTBEAT" for m in heard):
            time.sleep(0.05)
        ours = [m for m in heard if m.get_type() == "HEARTBEAT"]
        assert ours and ours[0].get_srcComponent() == px4.ONBOARD_COMPID  # and the companion's own goes out
    finally:
        stop.set()
        t.join(timeout=2)
        link.close()
        os.close(master)
        os.close(slave)


def test_a_missing_serial_port_is_a_clear_error() -> None:
    with pytest.raises(LinkError, match=r"--connect '/dev/ttyNOPE9,921600'"):
        MavlinkLink("/dev/ttyNOPE9,921600")
