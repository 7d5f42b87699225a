"""companion doctor's checks: the LiDAR rate of a known-rate stream, even when part of it was
queued in the socket and read in a burst (a loaded machine: 33.6 and 57.6 frames/s were reported
for a 30 Hz stream), and the offboard-loss action against docs/px4.md."""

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


@pytest.mark.parametrize(("value", "status"), [(5, "ok"), (4, "ok"), (3, "ok"), (0, "warn"), (1, "warn"),
                                               (2, "warn"), (6, "warn"), (7, "warn"), (None, "warn")])
def test_offboard_loss_action_passes_what_docs_px4_recommends(value: int | None, status: str) -> None:
    from companion.service.doctor import offboard_loss_action

    check = offboard_loss_action(value)
    assert check.status == status, check
    if status == "warn" and value is not None:
        assert "COM_OBL_RC_ACT = 5 (Hold" in check.fix


def test_doctor_listens_where_the_companion_does_by_default(monkeypatch: pytest.MonkeyPatch,
                                                            capsys: pytest.CaptureFixture[str]) -> None:
    """Both on loopback (the safe default; docs/px4.md says how to listen on every interface)."""
    from companion.commands import companion as companion_cli
    from companion.service import doctor
    from companion.service.config import LinkConfig

    urls = []
    monkeypatch.setattr(doctor, "run", lambda url, *a: urls.append(url) or [])
    doctor.main([])
    assert urls == [LinkConfig().connect] == ["udp:127.0.0.1:14540"]
    capsys.readouterr()
    with pytest.raises(SystemExit):
        companion_cli.main(["--help"])
    assert "companion doctor [options]" in capsys.readouterr().out.splitlines()[0]  # the usage line names it
