"""Messages inside the simulated vehicle (between the MAVLink server, the controllers, the dynamics
and the sensors).  Local NED metres, body FRD, radians, SI units; frozen and slotted.

Contract: ``sim_autopilot.vehicle.SimVehicle.step(dt_s, FlightCommand) -> VehicleState`` is the one
call the MAVLink server makes per physics step; the camera and range sensor read ``VehicleState``.
"""

from __future__ import annotations

import enum
from dataclasses import dataclass, replace

Vec3 = tuple[float, float, float]


class CommandKind(enum.Enum):
    IDLE = "idle"              # disarmed, or armed on the ground with motors at idle
    TRAJECTORY = "trajectory"  # position / velocity / acceleration / yaw set-points (any subset)
    ATTITUDE = "attitude"      # attitude quaternion (or body rates) + collective thrust
    LAND = "land"              # descend at the land speed and cut motors on touchdown


@dataclass(frozen=True, slots=True)
class FlightCommand:
    """What the flight controller should track this step.

    TRAJECTORY: each of ``pos_ned_m``, ``vel_ned_m_s``, ``acc_ned_m_s2`` may be None (not controlled);
    per-axis None is given as NaN inside the tuple (PX4 semantics: NaN = not controlled). If position is
    given, velocity and acceleration act as feed-forward. ``yaw_rad`` or ``yaw_rate_rad_s`` (or neither:
    hold the current yaw).
    ATTITUDE: ``q_wxyz`` (body -> NED) or ``body_rates_rad_s``, and ``thrust`` in [0, 1].
    """

    kind: CommandKind
    pos_ned_m: Vec3 | None = None
    vel_ned_m_s: Vec3 | None = None
    acc_ned_m_s2: Vec3 | None = None
    yaw_rad: float | None = None
    yaw_rate_rad_s: float | None = None
    q_wxyz: tuple[float, float, float, float] | None = None
    body_rates_rad_s: Vec3 | None = None
    thrust: float | None = None


@dataclass(frozen=True, slots=True)
class VehicleState:
    """Ground truth of the simulated vehicle after a step."""

    time_s: float                      # simulation time since start
    pos_ned_m: Vec3
    vel_ned_m_s: Vec3
    acc_ned_m_s2: Vec3
    q_wxyz: tuple[float, float, float, float]   # body -> NED
    rates_frd_rad_s: Vec3
    roll_rad: float
    pitch_rad: float
    yaw_rad: float
    on_ground: bool
    thrust: float                      # collective, 0..1
    battery_voltage_v: float
    battery_current_a: float
    battery_remaining: float           # 0..1
    collisions: int                    # collisions with world geometry since start
    in_contact: bool                   # touching world geometry (wall contact model active)
    contact_force_n: float
    touches: int = 0                   # body (not probe tip) contacts with world geometry since start, any speed
    script_time_s: float = 0.0         # the world's script clock: s since the first flight command (0 before)
    # the simulated position estimate's error (estimate - truth; zeros unless the sim's ASV_EST_NOISE is set):
    # what the autopilot itself sees and reports (PX4 flies and reports its EKF's estimate)
    est_error_ned_m: Vec3 = (0.0, 0.0, 0.0)

    def estimated(self) -> "VehicleState":
        """This state as the autopilot knows it: the position estimate in place of the true position."""
        e = self.est_error_ned_m
        if e == (0.0, 0.0, 0.0):
            return self
        p = self.pos_ned_m
        return replace(self, pos_ned_m=(p[0] + e[0], p[1] + e[1], p[2] + e[2]))
