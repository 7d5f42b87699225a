"""Mission items → local NED waypoints (pure; the companion's ``--goal mission``).

Items are MISSION_ITEM_INT fields. Global frames carry latitude/longitude in degE7 and an
altitude above mean sea level (``GLOBAL``, ``GLOBAL_INT``) or above home
(``GLOBAL_RELATIVE_ALT``, ``..._INT``); they need the home position (HOME_POSITION: its
geodetic position and its local NED coordinates). ``LOCAL_NED`` items carry x, y in metres
× 1e4 and z in metres, already local.

Commands: NAV_WAYPOINT and the NAV_LOITER_* items become waypoints (NAV_WAYPOINT's param2,
the acceptance radius, is kept when positive); NAV_LAND becomes the final waypoint, flown
and then landed; NAV_RETURN_TO_LAUNCH a waypoint at home at the previous item's altitude;
NAV_TAKEOFF and DO_* items are skipped (the companion takes off by itself with --takeoff).

:class:`Geofence` is the reach every goal must lie in (the companion's ``--goal`` and each
mission waypoint): a vertical cylinder about the local frame's origin. :func:`refusal` says
why a mission may not be flown (an item whose position is not finite, a waypoint outside the
fence), so that none of its items becomes a goal.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from companion.core.frames import geodetic_to_ned

# MAVLink ids (common.xml), so this module needs no pymavlink
FRAME_GLOBAL, FRAME_LOCAL_NED, FRAME_MISSION, FRAME_GLOBAL_RELATIVE_ALT = 0, 1, 2, 3
FRAME_GLOBAL_INT, FRAME_GLOBAL_RELATIVE_ALT_INT = 5, 6
NAV_WAYPOINT, NAV_LOITER_UNLIM, NAV_LOITER_TURNS, NAV_LOITER_TIME = 16, 17, 18, 19
NAV_RETURN_TO_LAUNCH, NAV_LAND, NAV_TAKEOFF, NAV_LOITER_TO_ALT = 20, 21, 22, 31
_WAYPOINTS = {NAV_WAYPOINT, NAV_LOITER_UNLIM, NAV_LOITER_TURNS, NAV_LOITER_TIME, NAV_LOITER_TO_ALT}


@dataclass(frozen=True)
class MissionItem:
    """One MISSION_ITEM_INT's fields (x, y: degE7 in global frames, metres x 1e4 in local ones);
    uav-sim stores its mission as these too."""

    seq: int
    frame: int
    command: int
    param1: float
    param2: float
    param3: float
    param4: float
    x: int
    y: int
    z: float
    current: int = 0
    autocontinue: int = 1


@dataclass(frozen=True)
class Home:
    lat_deg: float
    lon_deg: float
    alt_amsl_m: float
    ned_m: tuple[float, float, float]


@dataclass(frozen=True)
class Waypoint:
    seq: int
    ned_m: tuple[float, float, float]
    acceptance_m: float | None = None
    land: bool = False


def _position(it: MissionItem, home: Home | None) -> tuple[float, float, float] | str:
    if it.frame == FRAME_LOCAL_NED:
        return (it.x / 1e4, it.y / 1e4, float(it.z))
    if it.frame in (FRAME_GLOBAL, FRAME_GLOBAL_INT, FRAME_GLOBAL_RELATIVE_ALT, FRAME_GLOBAL_RELATIVE_ALT_INT):
        if home is None:
            return "global item but no HOME_POSITION yet"
        alt = float(it.z) + (home.alt_amsl_m if it.frame in (FRAME_GLOBAL_RELATIVE_ALT,
                                                              FRAME_GLOBAL_RELATIVE_ALT_INT) else 0.0)
        ned = geodetic_to_ned(it.x / 1e7, it.y / 1e7, alt, home.lat_deg, home.lon_deg, home.alt_amsl_m)
        hn, he, hd = home.ned_m
        return (float(ned[0]) + hn, float(ned[1]) + he, float(ned[2]) + hd)
    return f"frame {it.frame} not supported"


def waypoints(items: list[MissionItem], home: Home | None) -> tuple[list[Waypoint], list[str]]:
    """The waypoints to fly, in order, and one note per item skipped."""
    out: list[Waypoint] = []
    notes: list[str] = []
    for it in items:
        if it.command == NAV_RETURN_TO_LAUNCH:
            if home is None:
                notes.append(f"item {it.seq}: RTL but no HOME_POSITION")
                continue
            down = out[-1].ned_m[2] if out else home.ned_m[2] - 2.0
            out.append(Waypoint(it.seq, (home.ned_m[0], home.ned_m[1], down)))
            continue
        if it.command not in _WAYPOINTS and it.command != NAV_LAND:
            notes.append(f"item {it.seq}: command {it.command} skipped")
            continue
        pos = _position(it, home)
        if isinstance(pos, str):
            notes.append(f"item {it.seq}: {pos}")
            continue
        if not all(math.isfinite(v) for v in pos):
            if it.command == NAV_LAND and out:  # land where the last waypoint was (NaN lat/lon)
                pos = out[-1].ned_m
            else:
                notes.append(f"item {it.seq}: non-finite position")
                continue
        if it.command == NAV_LAND:
            down = out[-1].ned_m[2] if out else pos[2]
            out.append(Waypoint(it.seq, (pos[0], pos[1], down), land=True))
            break
        acc = float(it.param2) if it.command == NAV_WAYPOINT and math.isfinite(it.param2) and it.param2 > 0 else None
        out.append(Waypoint(it.seq, pos, acc))
    return out, notes


@dataclass(frozen=True)
class Geofence:
    """A goal must be finite, within ``radius_m`` horizontally of the local origin and between
    ``min_alt_m`` and ``max_alt_m`` above it (NED: altitude = -down). ``prefix`` is where the
    settings ``geofence_radius_m``, ``geofence_min_alt_m``, ``geofence_max_alt_m`` live, for the
    messages."""

    radius_m: float
    min_alt_m: float
    max_alt_m: float
    prefix: str = "mission."

    def check(self, ned_m: tuple[float, float, float] | np.ndarray) -> str | None:
        """None when ``ned_m`` may be flown to, else why not (naming the value and the fence)."""
        n, e, d = (float(v) for v in ned_m)
        shown = f"({n:g}, {e:g}, {d:g})"
        if not all(math.isfinite(v) for v in (n, e, d)):
            return f"{shown} is not finite"
        dist = math.hypot(n, e)
        if dist > self.radius_m:
            return (f"{shown} is {dist:.4g} m from the origin, outside the geofence radius "
                    f"{self.radius_m:g} m ({self.prefix}geofence_radius_m)")
        if not self.min_alt_m <= -d <= self.max_alt_m:
            return (f"{shown} is {-d:.4g} m above the origin, outside the geofence's "
                    f"{self.min_alt_m:g}-{self.max_alt_m:g} m ({self.prefix}geofence_min_alt_m / "
                    f"{self.prefix}geofence_max_alt_m)")
        return None


def refusal(items: list[MissionItem], wps: list[Waypoint], home: Home | None, fence: Geofence) -> str | None:
    """Why this mission may not be flown, or None: an item that would be a waypoint but has a
    non-finite position (other than the NaN of a NAV_LAND "land here"), or a waypoint outside
    ``fence``. The whole mission is refused: flying the rest would skip a point the ground
    station asked for."""
    for it in items:
        if it.command not in _WAYPOINTS:
            continue
        pos = _position(it, home)
        if not isinstance(pos, str) and not all(math.isfinite(v) for v in pos):
            return f"mission item {it.seq}: position {tuple(pos)} is not finite"
    for w in wps:
        why = fence.check(w.ned_m)
        if why is not None:
            return f"mission item {w.seq}: {why}"
    return None


def index_for_current(wps: list[Waypoint], current_seq: int) -> int:
    """The waypoint to fly when the autopilot's current item is ``current_seq``: the first at
    or after it (a skipped DO_* item current means its next waypoint)."""
    for i, w in enumerate(wps):
        if w.seq >= current_seq:
            return i
    return max(len(wps) - 1, 0)


def as_array(w: Waypoint) -> np.ndarray:
    return np.asarray(w.ned_m, dtype=np.float64)
