"""PyBullet, imported without the ``pybullet build time: ...`` line its C extension writes to
stderr on import (every command that builds a world printed it). Import ``p`` from here."""

from __future__ import annotations

import os
import sys


def _import_quietly():
    try:
        fd = sys.stderr.fileno()
    except (AttributeError, ValueError, OSError):  # no real stderr (a captured stream): nothing to hide
        import pybullet

        return pybullet
    sys.stderr.flush()
    saved = os.dup(fd)
    try:
        with open(os.devnull, "w") as null:
            os.dup2(null.fileno(), fd)
            try:
                import pybullet
            finally:
                os.dup2(saved, fd)
    finally:
        os.close(saved)
    return pybullet


p = _import_quietly()
