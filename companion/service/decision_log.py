"""One JSON line per decision: time, action, command, shield, latency, watchdog state."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np


class DecisionLog:
    def __init__(self, path: Path) -> None:
        self.path = Path(path)
        self.path.parent.mkdir(parents=True, exist_ok=True)
        self._f = open(self.path, "w", buffering=1 << 16)  # noqa: SIM115 - closed in close()
        self.rows = 0

    def write(self, **row) -> None:
        out = {k: (np.round(v, 5).tolist() if isinstance(v, np.ndarray) else v) for k, v in row.items()}
        self._f.write(json.dumps(out) + "\n")
        self.rows += 1

    def close(self) -> None:
        if not self._f.closed:
            self._f.close()
