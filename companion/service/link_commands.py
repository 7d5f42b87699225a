"""The link's commands: COMMAND_LONG, parameter reads and mission-protocol messages out.

Nothing here waits for an answer: the acks and PARAM_VALUEs arrive through
:class:`~companion.service.link_telemetry.Telemetry`, and the caller paces its tries
(:class:`~companion.service.pacing.CommandTries`, the setup sequencer, the mission client).
"""

from __future__ import annotations

from companion.service.link_connection import LinkConnection
from companion.service.link_telemetry import Telemetry


class AutopilotCommands:
    """Commands to the autopilot that ``telemetry`` has found, through ``connection``."""

    def __init__(self, connection: LinkConnection, telemetry: Telemetry) -> None:
        self.connection = connection
        self.telemetry = telemetry

    def send_command(self, command: int, params: tuple[float, ...], confirmation: int = 0) -> None:
        """One COMMAND_LONG (params padded with zeros to seven), not waited on."""
        p = (list(params) + [0.0] * 7)[:7]
        self.connection.send("command_long", *self.telemetry.target(), command, confirmation, *p)

    def request_param(self, name: str) -> None:
        """PARAM_REQUEST_READ by name; the answer lands in the telemetry's ``params``."""
        self.connection.send("param_request_read", *self.telemetry.target(), name.encode(), -1)

    def send_item_reached(self, seq: int) -> None:
        """MISSION_ITEM_REACHED(seq), broadcast (the message has no target): the companion flying
        the mission in OFFBOARD reached item ``seq``, as PX4's navigator reports it in AUTO.MISSION
        (PX4-Autopilot src/modules/mavlink/mavlink_mission.cpp, ``send_mission_item_reached``)."""
        self.connection.send("mission_item_reached", int(seq))

    def send_mission(self, name: str, *fields) -> None:
        """A mission-protocol message to the autopilot: ``send_mission("mission_request_list", 0)``
        sends MISSION_REQUEST_LIST(target, mission_type 0)."""
        self.connection.send(name, *self.telemetry.target(), *fields)
