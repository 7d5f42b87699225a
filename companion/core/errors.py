"""The error hierarchy of every package (pure Python, no dependencies)."""

from __future__ import annotations

from collections.abc import Callable
from typing import Any


class CompanionError(Exception):
    """Base of every error this project raises on purpose."""


class ConfigError(CompanionError, ValueError):
    """A configuration value is missing, unknown or out of bounds; the message names it."""

    @classmethod
    def from_validation(cls, exc: Any, root: str, origin: Callable[[tuple], str] | None = None) -> ConfigError:
        """Turn a pydantic ``ValidationError`` into one line per bad field, e.g.
        ``env.guidance_beta: Input should be less than or equal to 1``. ``origin(loc)``, when
        given, says where a field's value came from (`` (in --config FILE)``), appended."""
        lines = []
        for err in exc.errors():
            loc_parts = tuple(err.get("loc", ()))
            loc = ".".join(str(p) for p in loc_parts)
            where = f"{root}.{loc}" if loc else root
            msg = str(err.get("msg", "invalid")).removeprefix("Value error, ")
            if err.get("type") == "extra_forbidden":
                msg = "unknown key"
            lines.append(f"{where}: {msg}{origin(loc_parts) if origin else ''}")
        return cls("; ".join(lines) or f"{root}: invalid configuration")


class LinkError(CompanionError):
    """The MAVLink link failed or the autopilot does not answer."""


class PolicyLoadError(CompanionError):
    """Weights are missing, malformed, or do not match the observation spec."""

