"""A standard ``.tlog``: each MAVLink frame preceded by a big-endian uint64 of µs since
the epoch, both directions, as QGroundControl and pymavlink's ``mavlogdump.py`` read it."""

from __future__ import annotations

import struct
import threading
import time
from pathlib import Path
from typing import BinaryIO


class TlogWriter:
    def __init__(self, path: Path) -> None:
        self.path = Path(path)
        self.path.parent.mkdir(parents=True, exist_ok=True)
        self._f: BinaryIO | None = open(self.path, "wb")  # noqa: SIM115 - closed in close()
        self._lock = threading.Lock()
        self.frames = 0

    def write(self, frame: bytes, stamp_s: float | None = None) -> None:
        if not frame:
            return
        t = time.time() if stamp_s is None else stamp_s
        with self._lock:
            if self._f is None:
                return
            self._f.write(struct.pack(">Q", int(t * 1e6)) + bytes(frame))
            self.frames += 1

    def flush(self) -> None:
        with self._lock:
            if self._f is not None:
                self._f.flush()

    def close(self) -> None:
        with self._lock:
            if self._f is not None:
                self._f.close()
                self._f = None
