"""Where a MAVLink message came from, and where a reply goes (shared by the handlers)."""

from __future__ import annotations

from dataclasses import dataclass


@dataclass(frozen=True)
class Source:
    """Where a message came from: link index, UDP address, and its MAVLink ids."""

    link: int
    address: tuple[str, int]
    system: int
    component: int


@dataclass(frozen=True)
class Outgoing:
    """A reply; ``to`` None means every link (and every peer on it)."""

    msg: object
    to: Source | None
