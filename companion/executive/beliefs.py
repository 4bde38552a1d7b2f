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
from dataclasses import dataclass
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
    # vehicle health (docs/faults.md: what the plan library's reactions do about each)
    "home_ned_m": "[north, east, down] of the autopilot's home, local NED metres",
    "position_valid": "the autopilot has a valid position estimate: fresh LOCAL_POSITION_NED and GPS healthy",
    "telemetry_fresh": "heartbeat, attitude and status streams of the autopilot are all younger than the timeout",
    "telemetry_age_s": "age of the oldest of those streams, seconds (0 while fresh, else rounded to 0.5 s; "
                       "above --speed 1 divided by the speed, as the timeout is)",
    "battery_low": "the battery is below the low threshold (charge fraction, or pack voltage under load)",
    "tracking_failures": "motion primitives in a row that failed for tracking (the vehicle left its e_max tube)",
    "tracking_ok": "fewer than the allowed tracking failures (a weak motor, a gust the vehicle cannot hold)",
    "autopilot_rebooted": "the autopilot restarted in the last 30 s (its time since boot went back)",
}


REBOOT_MEMORY_S = 30.0     # how long autopilot_rebooted stays true after a restart was noticed


@dataclass(frozen=True, slots=True)
class HealthLimits:
    """Thresholds of the vehicle-health beliefs (companion config ``executive``)."""

    telemetry_timeout_s: float = 1.5       # vehicle seconds without a stream before it counts as stale
    battery_low_fraction: float = 0.2      # charge fraction below which the battery is low
    battery_low_cell_v: float = 3.5        # cell voltage (under load) below which it is low (0: not used)
    max_tracking_failures: int = 2         # tracking failures tolerated before tracking_ok is false


def initial_beliefs() -> Beliefs:
    return Beliefs({"armed": False, "airborne": False, "landed": True, "mode": "", "link_ok": False,
                    "position_ned_m": [0.0, 0.0, 0.0], "altitude_m": 0.0, "yaw_rad": 0.0,
                    "battery_remaining": 1.0, "operative_mode": "free_flight", "map_version": 0,
                    "map_unknown_fraction": 1.0, "operator_control": False, "paused": False,
                    "last_failure": "", "approached": "", "inspected": "", "scanned": "", "circled": "",
                    "home_ned_m": [0.0, 0.0, 0.0], "position_valid": True, "telemetry_fresh": True,
                    "telemetry_age_s": 0.0, "battery_low": False, "tracking_failures": 0, "tracking_ok": True,
                    "autopilot_rebooted": False})


def _r(x: Any, nd: int = 2) -> float:
    try:
        v = float(x)
    except (TypeError, ValueError):
        return 0.0
    return round(v, nd) if math.isfinite(v) else 0.0


def from_vehicle_state(state: Any, airborne_alt_m: float = 0.3, *, now_s: float | None = None,
                       limits: HealthLimits = HealthLimits(), speed: float = 1.0, cells: int = 0,
                       since_s: float | None = None) -> dict:
    """Belief changes from a bridge state snapshot (``VehicleStateView`` or anything alike).

    Positions are rounded to 0.1 m so that hovering does not flood the engine with belief events.  With
    ``now_s`` (the clock the snapshot's ``*_time_s`` fields are on) the health beliefs are derived too.
    """
    out: dict = {}
    if now_s is not None:
        out.update(health_beliefs(state, now_s, limits, speed, cells, since_s=since_s))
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


def _age(now_s: float, t: Any) -> float:
    try:
        return max(0.0, now_s - float(t)) if t is not None else math.inf
    except (TypeError, ValueError):
        return math.inf


def cells_of(max_voltage_v: float) -> int:
    """The LiPo cell count of a pack whose highest voltage seen is ``max_voltage_v`` (a full cell is 4.2 V)."""
    return max(1, math.ceil(max_voltage_v / 4.25)) if math.isfinite(max_voltage_v) and max_voltage_v > 0 else 0


def health_beliefs(state: Any, now_s: float, limits: HealthLimits = HealthLimits(), speed: float = 1.0,
                   cells: int = 0, *, since_s: float | None = None) -> dict:
    """position_valid, telemetry_fresh / telemetry_age_s, battery_low and home_ned_m from a state snapshot.

    Freshness is that of the attitude and status streams on a live link (heartbeats are the link's own
    watch, ``link_ok``).  ``speed``: vehicle seconds per wall second; ``asv sim`` keeps its stream rates in
    wall time, so above 1 the timeout is that many times longer in vehicle time.  ``cells``: the pack's cell
    count (``cells_of`` the highest voltage seen; 0: unknown, the voltage is not used).  ``since_s``: when the
    clock last jumped (``VehicleClock.jumped_at_s``: its first sync to the vehicle's time jumps it forward by
    the time the autopilot has run); a stamp before it is on the old time line and counts from there."""
    out: dict = {}
    timeout = limits.telemetry_timeout_s * max(1.0, float(speed) if math.isfinite(speed) else 1.0)
    # a source without these fields (a test double, a replay) says nothing about freshness: no belief
    stamps = ("attitude_time_s", "sys_status_time_s")
    if all(hasattr(state, name) for name in stamps):
        # a stream not seen yet is as old as the link (a mission may start before a 1 Hz stream's first
        # message has arrived: that is not stale telemetry); never seen on a link never up: infinitely old
        up = getattr(state, "link_up_time_s", None)

        def stamp(name):
            t = getattr(state, name)
            t = up if t is None else t
            if t is not None and since_s is not None:
                try:
                    t = max(float(t), float(since_s))
                except (TypeError, ValueError):
                    pass
            return t
        ages = [_age(now_s, stamp(name)) for name in stamps]
        oldest = max(ages)
        out["telemetry_fresh"] = bool(getattr(state, "link_ok", True)) and oldest <= timeout
        # 0 while fresh (no belief churn), then in steps of 0.5 s, in the timeout's own scale (divided by
        # the speed above 1), so that the plan library's thresholds mean the same at any --speed
        age = oldest / max(1.0, timeout / limits.telemetry_timeout_s)
        out["telemetry_age_s"] = 0.0 if out["telemetry_fresh"] else (
            1e6 if not math.isfinite(age) else round(min(age, 1e6) * 2.0) / 2.0)
        if hasattr(state, "position_time_s"):
            health = getattr(state, "health", None)
            gps_ok = bool(getattr(health, "gps_ok", True)) if health is not None else True
            # (a SYS_STATUS not received yet has no GPS bit to believe: the default health says nothing)
            status_fresh = getattr(state, "sys_status_time_s", None) is not None and ages[1] <= timeout
            pos_fresh = _age(now_s, stamp("position_time_s")) <= timeout
            # the GPS bit is believed only from a fresh SYS_STATUS; a stale stream says nothing either way
            out["position_valid"] = pos_fresh and (gps_ok or not status_fresh)
    batt = getattr(state, "battery", None)
    rem = getattr(batt, "remaining", None) if batt is not None else None
    volt = getattr(batt, "voltage_v", None) if batt is not None else None
    low = False
    if rem is not None and math.isfinite(rem) and rem < limits.battery_low_fraction:
        low = True
    if cells and volt is not None and math.isfinite(volt) and 0.5 < volt < limits.battery_low_cell_v * cells:
        low = True
    out["battery_low"] = low
    if hasattr(state, "reboot_time_s"):
        rt = state.reboot_time_s
        out["autopilot_rebooted"] = rt is not None and _age(now_s, rt) <= REBOOT_MEMORY_S * (
            timeout / limits.telemetry_timeout_s)
    home = getattr(state, "home", None)
    hp = getattr(home, "position_ned_m", None) if home is not None else None
    if hp is not None:
        out["home_ned_m"] = [_r(hp[0], 1), _r(hp[1], 1), _r(hp[2], 1)]
    return out


def summary(beliefs: Beliefs) -> dict:
    """What an operator wants to see at a glance."""
    keys = ("airborne", "armed", "mode", "position_ned_m", "battery_remaining", "operative_mode",
            "map_version", "operator_control", "paused", "last_failure", "position_valid", "telemetry_fresh",
            "battery_low", "tracking_ok")
    return {"version": beliefs.version, **{k: beliefs.get(k) for k in keys}}


__all__ = ["BELIEFS", "HealthLimits", "cells_of", "from_vehicle_state", "health_beliefs", "initial_beliefs", "summary"]
