"""The belief base: which beliefs exist, and how telemetry, the map and the operator feed them.

What it is for: the seed's "belief base as the current abstract state".  Beliefs are a flat map of
names to JSON-able values (``companion.executive.types.Beliefs``); plans' context conditions read them.
``BELIEFS`` is the catalogue the plan-library validator checks names against (a typo in a context
condition is a load error, not a plan that silently never applies).

Consumes: vehicle state snapshots (anything with the ``mavlink_bridge`` ``VehicleStateView`` fields,
read by attribute with defaults), map summaries, operator state.  Produces: dicts of belief changes
for ``BeliefUpdate`` events, and a short summary for zenoh and the run folder.
"""

from __future__ import annotations

import math
from typing import Any

from companion.executive.types import Beliefs

# name -> what it means (units in the name)
BELIEFS: dict[str, str] = {
    "armed": "the vehicle is armed",
    "airborne": "the vehicle is flying (not on the ground)",
    "landed": "the vehicle is on the ground",
    "mode": "PX4 flight mode name, e.g. OFFBOARD, AUTO.LOITER",
    "link_ok": "the MAVLink link to the autopilot is alive",
    "position_ned_m": "[north, east, down] local NED metres",
    "altitude_m": "height above the home point, metres (-down)",
    "yaw_rad": "heading, radians",
    "battery_remaining": "battery fraction 0..1",
    "operative_mode": "free_flight | approach | contact",
    "map_version": "version of the occupancy map (increments on every update)",
    "map_unknown_fraction": "fraction of the map volume still unknown",
    "operator_control": "true while an operator has taken over (sliding autonomy)",
    "paused": "true while the mission is paused by the operator",
    "last_failure": "reason of the last failed primitive",
    "approached": "name of the surface the vehicle last approached",
    "inspected": "name of the object last inspected",
    "scanned": "name of the surface last scanned",
    "circled": "name of the object last circled",
}


def initial_beliefs() -> Beliefs:
    return Beliefs({"armed": False, "airborne": False, "landed": True, "mode": "", "link_ok": False,
                    "position_ned_m": [0.0, 0.0, 0.0], "altitude_m": 0.0, "yaw_rad": 0.0,
                    "battery_remaining": 1.0, "operative_mode": "free_flight", "map_version": 0,
                    "map_unknown_fraction": 1.0, "operator_control": False, "paused": False,
                    "last_failure": "", "approached": "", "inspected": "", "scanned": "", "circled": ""})


def _r(x: Any, nd: int = 2) -> float:
    try:
        v = float(x)
    except (TypeError, ValueError):
        return 0.0
    return round(v, nd) if math.isfinite(v) else 0.0


def from_vehicle_state(state: Any, airborne_alt_m: float = 0.3) -> dict:
    """Belief changes from a bridge state snapshot (``VehicleStateView`` or anything alike).

    Positions are rounded to 0.1 m so that hovering does not flood the engine with belief events.
    """
    out: dict = {}
    pos = getattr(state, "position_ned_m", None)
    if pos is not None:
        p = [_r(pos[0], 1), _r(pos[1], 1), _r(pos[2], 1)]
        out["position_ned_m"] = p
        out["altitude_m"] = _r(-p[2], 1)
    armed = getattr(state, "armed", None)
    if armed is not None:
        out["armed"] = bool(armed)
    landed = getattr(state, "landed_state", None)
    name = str(getattr(landed, "name", landed) or "").upper()
    on_ground = "ON_GROUND" in name
    in_air = any(k in name for k in ("IN_AIR", "TAKEOFF", "TAKING_OFF", "LANDING"))
    if in_air or on_ground:
        out["airborne"] = bool(in_air)
        out["landed"] = bool(on_ground)
    elif pos is not None and armed is not None:
        # landed state unknown: armed and above the take-off height threshold counts as flying
        out["airborne"] = bool(armed) and -float(pos[2]) > airborne_alt_m
        out["landed"] = not out["airborne"]
    mode = getattr(state, "mode", None)
    if mode is not None:
        out["mode"] = str(mode)
    yaw = getattr(state, "yaw_rad", None)
    if yaw is not None:
        out["yaw_rad"] = _r(yaw, 1)
    batt = getattr(state, "battery", None)
    rem = getattr(batt, "remaining", None) if batt is not None else None
    if rem is None:
        rem = getattr(state, "battery_remaining", None)
    if rem is not None:
        out["battery_remaining"] = _r(rem, 2)
    link = getattr(state, "link_ok", None)
    if link is not None:
        out["link_ok"] = bool(link)
    return out


def summary(beliefs: Beliefs) -> dict:
    """What an operator wants to see at a glance."""
    keys = ("airborne", "armed", "mode", "position_ned_m", "battery_remaining", "operative_mode",
            "map_version", "operator_control", "paused", "last_failure")
    return {"version": beliefs.version, **{k: beliefs.get(k) for k in keys}}


__all__ = ["BELIEFS", "from_vehicle_state", "initial_beliefs", "summary"]
