"""Error hierarchy of the simulator package."""

from __future__ import annotations

from companion.core.errors import CompanionError, ConfigError


class SimulatorError(CompanionError):
    """Base of every error the simulator raises on purpose."""


class ScenarioError(ConfigError, SimulatorError):
    """A scenario name or parameter is unknown or out of bounds."""


class SamplingError(SimulatorError):
    """A scenario could not be sampled (too many obstacles for the space)."""
