"""The flight-companion service and its pure shared core (:mod:`companion.core`)."""

from __future__ import annotations

__version__ = "0.1.0"
