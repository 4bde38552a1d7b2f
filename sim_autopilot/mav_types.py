"""Messages between the MAVLink server modules of ``asv sim`` (commander, commands, offboard, missions).

Frozen, slotted; local NED metres, radians, seconds of simulation time.  MAVLink enum values are the
ints of the common dialect, named through ``asv_common.mavlink`` (``mavlink.MAV_RESULT_DENIED``,
``mavlink.MAV_SEVERITY_WARNING``, ``mavlink.MAV_LANDED_STATE_IN_AIR`` ...).
"""

from __future__ import annotations

from dataclasses import dataclass

from asv_common.mavlink import mavlink

Vec3 = tuple[float, float, float]

@dataclass(frozen=True, slots=True)
class Reply:
    """Outcome of a command: a MAV_RESULT and, when refused, why (also sent as STATUSTEXT)."""

    result: int
    text: str = ""

    @property
    def ok(self) -> bool:
        return self.result == mavlink.MAV_RESULT_ACCEPTED


ACCEPTED = Reply(mavlink.MAV_RESULT_ACCEPTED)


@dataclass(frozen=True, slots=True)
class StatusText:
    severity: int
    text: str


@dataclass(frozen=True, slots=True)
class OffboardSetpoint:
    """A decoded, validated offboard setpoint in local NED (PX4 trajectory_setpoint semantics).

    kind "trajectory": any of pos/vel/acc (per-axis NaN = not controlled; None = none of the axes),
    yaw or yaw rate.  kind "attitude": ``q_wxyz`` and/or ``body_rates_rad_s`` with ``thrust`` 0..1.
    ``received_s``: simulation time of arrival.
    """

    kind: str
    received_s: float
    pos_ned_m: Vec3 | None = None
    vel_ned_m_s: Vec3 | None = None
    acc_ned_m_s2: Vec3 | None = None
    yaw_rad: float | None = None
    yaw_rate_rad_s: float | None = None
    q_wxyz: tuple[float, float, float, float] | None = None
    body_rates_rad_s: Vec3 | None = None
    thrust: float | None = None


@dataclass(frozen=True, slots=True)
class MissionItem:
    """One MISSION_ITEM_INT as stored (x, y: degE7 for global frames; z: metres)."""

    seq: int
    frame: int
    command: int
    current: int
    autocontinue: int
    param1: float
    param2: float
    param3: float
    param4: float
    x: int
    y: int
    z: float
    mission_type: int = mavlink.MAV_MISSION_TYPE_MISSION
