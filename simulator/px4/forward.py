"""Forwarding between uav-sim's MAVLink links, as PX4's MAV_x_FORWARD does it.

Imitates PX4-Autopilot ``src/modules/mavlink/mavlink_main.cpp`` (``Mavlink::handle_message``,
``Mavlink::forward_message``) and ``mavlink_receiver.cpp`` (``component_was_seen``):

* a message received on a link whose ``MAV_<n>_FORWARD`` is 1 is offered to every other link
  whose ``MAV_<n>_FORWARD`` is 1;
* SETUP_SIGNING is never forwarded (the MAVLink signing spec's rule);
* a message addressed to the autopilot itself (target system 1 *and* component 1) is kept;
* HEARTBEAT is forwarded only while ``MAV_HB_FORW_EN`` is 1 (PX4's default);
* a link passes the message on only if it has seen the target: for a broadcast (target system
  0, or a message without a target) any component at all, for system S component 0 any
  component of S, otherwise that very component. A link "sees" every system/component it
  has received a message from.

The frame goes out byte for byte as it came in (the sender's ids, sequence and signature).
uav-sim's links are ``--mavlink`` (link 0) and ``--gcs`` (link 1); both forward by default,
as PX4 SITL starts its GCS and offboard links with ``-f``
(ROMFS/px4fmu_common/init.d-posix/px4-rc.mavlink). Frames claiming the autopilot's own ids
are never forwarded (the handler refuses them too).
"""

from __future__ import annotations

import logging
from collections.abc import Iterable

from simulator.px4.modes import AUTOPILOT_COMPID, AUTOPILOT_SYSID
from simulator.px4.params import ParamStore

log = logging.getLogger(__name__)
HEARTBEAT_ID = 0
SETUP_SIGNING_ID = 256
MAX_SEEN = 64  # PX4 keeps a small fixed table of components per link too


def message_target(msg) -> tuple[int, int]:
    """(target_system, target_component) of a pymavlink message; 0 where it has none."""
    return int(getattr(msg, "target_system", 0) or 0), int(getattr(msg, "target_component", 0) or 0)


class SeenComponents:
    """The systems/components one link has received messages from."""

    def __init__(self) -> None:
        self._seen: set[tuple[int, int]] = set()

    def note(self, system: int, component: int) -> None:
        if len(self._seen) < MAX_SEEN or (system, component) in self._seen:
            self._seen.add((system, component))

    def was_seen(self, system: int, component: int) -> bool:
        if system == 0:
            return bool(self._seen)
        return any(s == system and (component == 0 or c == component) for s, c in self._seen)


class Forwarder:
    """Decides which other links a received message goes to (see the module doc)."""

    def __init__(self, params: ParamStore | None, n_links: int) -> None:
        self.params = params
        self.seen = [SeenComponents() for _ in range(n_links)]
        self.forwarded = 0

    def forwarding_on(self, link: int) -> bool:
        if self.params is None:
            return False
        name = f"MAV_{link}_FORWARD"
        return self.params.spec(name) is not None and int(self.params[name]) == 1

    def targets(self, msg, link: int) -> Iterable[int]:
        """Links (other than ``link``) that should get ``msg``, received on ``link``."""
        system, component = msg.get_srcSystem(), msg.get_srcComponent()
        self.seen[link].note(system, component)
        if (system, component) == (AUTOPILOT_SYSID, AUTOPILOT_COMPID) or not self.forwarding_on(link):
            return ()
        if msg.get_msgId() == SETUP_SIGNING_ID:
            return ()
        tsys, tcomp = message_target(msg)
        if (tsys, tcomp) == (AUTOPILOT_SYSID, AUTOPILOT_COMPID):
            return ()
        if msg.get_msgId() == HEARTBEAT_ID and not int(self.params["MAV_HB_FORW_EN"]):
            return ()
        out = [i for i in range(len(self.seen))
               if i != link and self.forwarding_on(i) and self.seen[i].was_seen(tsys, tcomp)]
        self.forwarded += len(out)
        return out
