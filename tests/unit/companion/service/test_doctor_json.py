"""companion doctor --json -: stdout is the JSON document alone; the human table goes to stderr."""

from __future__ import annotations

import io
import json
import socket

import pytest

from companion.service.doctor import main


def _free_port() -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def test_json_to_stdout_is_one_document(capsys: pytest.CaptureFixture[str]) -> None:
    out = io.StringIO()
    rc = main(["--connect", f"udp:127.0.0.1:{_free_port()}", "--duration", "0.5", "--heartbeat-timeout", "0.5",
               "--json", "-"], out=out)
    checks = json.loads(out.getvalue())  # nobody answers: a failure, reported as JSON alone
    assert rc == 1 and any(c["status"] == "fail" for c in checks)
    assert "doctor: FAIL" in capsys.readouterr().err
