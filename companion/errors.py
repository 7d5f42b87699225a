"""Error hierarchy of the companion service (the roots live in :mod:`companion.core.errors`)."""

from __future__ import annotations

from companion.core.errors import CompanionError, ConfigError


class LinkError(CompanionError):
    """The MAVLink link failed or the autopilot does not answer."""


class PolicyLoadError(CompanionError):
    """Weights are missing, malformed, or do not match the observation spec."""


class SensorError(CompanionError):
    """A sensor frame is malformed or inconsistent with the expected geometry."""


__all__ = ["CompanionError", "ConfigError", "LinkError", "PolicyLoadError", "SensorError"]
