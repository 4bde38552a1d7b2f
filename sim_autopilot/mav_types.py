"""Messages between the MAVLink server modules of ``asv sim`` (commander, commands, offboard, missions).

Frozen, slotted; local NED metres, radians, seconds of simulation time.  MAVLink enum values are kept
as the ints of the common dialect (MAV_RESULT, MAV_MISSION_RESULT, MAV_SEVERITY, MAV_FRAME).
"""

from __future__ import annotations

from dataclasses import dataclass

Vec3 = tuple[float, float, float]

# MAV_RESULT
RESULT_ACCEPTED = 0
RESULT_TEMPORARILY_REJECTED = 1
RESULT_DENIED = 2
RESULT_UNSUPPORTED = 3
RESULT_FAILED = 4
RESULT_IN_PROGRESS = 5

# MAV_SEVERITY
SEV_EMERGENCY = 0
SEV_ALERT = 1
SEV_CRITICAL = 2
SEV_ERROR = 3
SEV_WARNING = 4
SEV_NOTICE = 5
SEV_INFO = 6

# MAV_LANDED_STATE
LANDED_UNDEFINED = 0
LANDED_ON_GROUND = 1
LANDED_IN_AIR = 2
LANDED_TAKEOFF = 3
LANDED_LANDING = 4


@dataclass(frozen=True, slots=True)
class Reply:
    """Outcome of a command: a MAV_RESULT and, when refused, why (also sent as STATUSTEXT)."""

    result: int
    text: str = ""

    @property
    def ok(self) -> bool:
        return self.result == RESULT_ACCEPTED


ACCEPTED = Reply(RESULT_ACCEPTED)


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
    mission_type: int = 0
