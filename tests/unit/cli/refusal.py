"""The check every bad-input case makes: exit 2, one line naming the flag, no traceback."""

from __future__ import annotations

from collections.abc import Callable

import pytest


def assert_refused(entry: Callable, argv: list[str], flag: str, capsys: pytest.CaptureFixture[str]) -> None:
    try:
        rc = entry(argv)
    except SystemExit as exc:  # argparse's own refusals
        rc = exc.code
    captured = capsys.readouterr()
    assert rc == 2, captured.err
    assert flag in captured.err, captured.err
    assert "Traceback" not in captured.err + captured.out
    lines = [line for line in captured.err.splitlines() if line.strip()]
    assert len(lines) == 1, captured.err  # one line, not a usage block or a stack
