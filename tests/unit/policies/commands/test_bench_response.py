"""``uav-bench response``: JSON alone on stdout with ``--json -`` (the table on stderr), bad names exit 2."""

from __future__ import annotations

import io
import json

import pytest

from policies.commands import uav_bench


def test_response_json_on_stdout_table_on_stderr(capsys: pytest.CaptureFixture[str]) -> None:
    out = io.StringIO()
    assert uav_bench.main(["response", "--controller", "cascaded", "--json", "-"], out=out) == 0
    result = json.loads(out.getvalue())
    assert set(result["rows"]) == {"cascaded/decision", "cascaded/tick"}
    assert result["rows"]["cascaded/decision"] == result["rows"]["cascaded/tick"]
    assert set(result["reference"]) == {"gpd-240hz", "gpd-30hz"}
    assert "cascaded/decision" in capsys.readouterr().err


def test_response_refuses_an_unknown_controller(capsys: pytest.CaptureFixture[str]) -> None:
    assert uav_bench.main(["response", "--controller", "cascaded,pid"]) == 2
    assert "--controller" in capsys.readouterr().err
