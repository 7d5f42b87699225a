"""``--result-json``: checked before the flight; a write that fails after it keeps the flight's
exit code (the outcome is printed either way)."""

from __future__ import annotations

from pathlib import Path

import pytest

from companion.commands import companion as cli
from companion.core import warmup
from companion.service import control, lidar_source, link, policy


class _Closable:
    def __init__(self, *args, **kwargs) -> None:
        pass

    def start(self) -> None:
        pass

    def close(self) -> None:
        pass


def test_a_result_file_that_cannot_be_written_after_the_flight_keeps_its_exit_code(
        tmp_path: Path, monkeypatch: pytest.MonkeyPatch, capsys: pytest.CaptureFixture[str]) -> None:
    result = tmp_path / "out" / "result.json"

    class _Flight:
        def __init__(self, *args, **kwargs) -> None:
            pass

        def run(self) -> control.FlightResult:
            result.mkdir(parents=True)  # the path turns into a directory during the flight
            return control.FlightResult("collision", "hit an obstacle", 12, 3.0)

    monkeypatch.setattr(policy, "load_policy", lambda *a, **k: object())
    monkeypatch.setattr(warmup, "warm_up", lambda: 0.0)
    monkeypatch.setattr(lidar_source, "UdpLidarSource", _Closable)
    monkeypatch.setattr(link, "MavlinkLink", _Closable)
    monkeypatch.setattr(control, "Companion", _Flight)
    monkeypatch.setattr(cli.signal, "signal", lambda *a: None)  # keep pytest's SIGTERM handler
    rc = cli.main(["--goal", "1,1,-2", "--policy", "goal-shield", "--result-json", str(result)])
    captured = capsys.readouterr()
    assert rc == 3  # the collision's code, not a write error's
    assert "outcome=collision" in captured.out
    assert "--result-json" in captured.err and "Traceback" not in captured.err
