"""The flight companion: the contract shared with the simulator and training (:mod:`companion.core`),
the service (:mod:`companion.service`) and the ``companion`` command (:mod:`companion.commands`)."""

from __future__ import annotations

__version__ = "0.1.0"
