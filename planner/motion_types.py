"""Messages of motion planning: limits, trajectory states and samples, segment kinds, results.

For: the trajectory core (``planner.trajectory``, ``planner.polynomial``), the primitive geometry
(``planner.primitives``) and the companion's Control Manager and Primitive Supervisor, which hand limits
in and take samples out.  Local NED metres, radians, SI units; frozen and slotted; validated on
construction with messages that name the field (ruckig's style: limits checked precisely, up front).

Implements the seed's "Motion Planning" constraints (AIRobots, low-level supervisory control): limits on
the absolute values of velocity, acceleration and jerk per axis and for yaw (the controller table row).
"""

from __future__ import annotations

import enum
import math
from dataclasses import dataclass, field
from typing import TYPE_CHECKING

if TYPE_CHECKING:
    from asv_common.profiles import ControllerProfile

Vec3 = tuple[float, float, float]


class MotionError(ValueError):
    """Bad input to motion planning (limits, waypoints, geometry).  Raised before anything moves."""


def _finite_vec(name: str, v, n: int = 3) -> tuple[float, ...]:
    try:
        t = tuple(float(x) for x in v)
    except (TypeError, ValueError):
        raise MotionError(f"{name}: expected {n} numbers, got {v!r}") from None
    if len(t) != n:
        raise MotionError(f"{name}: expected {n} numbers, got {len(t)}")
    for i, x in enumerate(t):
        if not math.isfinite(x):
            raise MotionError(f"{name}[{i}]: must be finite, got {x}")
    return t


def _positive_vec(name: str, v) -> Vec3:
    t = _finite_vec(name, v)
    for i, x in enumerate(t):
        if x <= 0.0:
            raise MotionError(f"{name}[{i}]: must be > 0, got {x}")
    return t  # type: ignore[return-value]


def _positive(name: str, x) -> float:
    try:
        x = float(x)
    except (TypeError, ValueError):
        raise MotionError(f"{name}: expected a number, got {x!r}") from None
    if not math.isfinite(x) or x <= 0.0:
        raise MotionError(f"{name}: must be a finite number > 0, got {x}")
    return x


@dataclass(frozen=True, slots=True)
class MotionLimits:
    """Bounds on |v|, |a|, |j| per NED axis and for yaw (one row of the controller table).

    ``e_max_m`` is the tracking error the controller guarantees within these limits (the supervisor
    monitors it); ``path_tolerance_m`` is how far a multi-waypoint flight may cut a corner at a
    pass-through waypoint (defaults to half of e_max).
    """

    max_vel_ned_m_s: Vec3
    max_acc_ned_m_s2: Vec3
    max_jerk_ned_m_s3: Vec3
    yaw_max_rate_rad_s: float
    yaw_max_acc_rad_s2: float
    yaw_max_jerk_rad_s3: float
    e_max_m: float = 0.25
    path_tolerance_m: float | None = None
    profile_name: str = ""
    max_speed_xy_m_s: float | None = None     # horizontal speed as a norm (PX4 MPC_XY_VEL_MAX), or None
    max_acc_xy_m_s2: float | None = None      # horizontal acceleration as a norm (PX4 MPC_ACC_HOR), or None
    yaw_e_max_rad: float | None = None        # the yaw error the controller guarantees (the table's Δθ_max)

    def __post_init__(self) -> None:
        object.__setattr__(self, "max_vel_ned_m_s", _positive_vec("max_vel_ned_m_s", self.max_vel_ned_m_s))
        object.__setattr__(self, "max_acc_ned_m_s2", _positive_vec("max_acc_ned_m_s2", self.max_acc_ned_m_s2))
        object.__setattr__(self, "max_jerk_ned_m_s3", _positive_vec("max_jerk_ned_m_s3", self.max_jerk_ned_m_s3))
        object.__setattr__(self, "yaw_max_rate_rad_s", _positive("yaw_max_rate_rad_s", self.yaw_max_rate_rad_s))
        object.__setattr__(self, "yaw_max_acc_rad_s2", _positive("yaw_max_acc_rad_s2", self.yaw_max_acc_rad_s2))
        object.__setattr__(self, "yaw_max_jerk_rad_s3", _positive("yaw_max_jerk_rad_s3", self.yaw_max_jerk_rad_s3))
        object.__setattr__(self, "e_max_m", _positive("e_max_m", self.e_max_m))
        tol = self.e_max_m * 0.5 if self.path_tolerance_m is None else _positive("path_tolerance_m",
                                                                                   self.path_tolerance_m)
        object.__setattr__(self, "path_tolerance_m", tol)
        for k in ("max_speed_xy_m_s", "max_acc_xy_m_s2", "yaw_e_max_rad"):
            if getattr(self, k) is not None:
                object.__setattr__(self, k, _positive(k, getattr(self, k)))

    @staticmethod
    def from_profile(profile: "ControllerProfile", max_speed_m_s: float | None = None, *,
                     max_jerk_cap_m_s3: float | None = None, speed_margin: float = 1.0) -> "MotionLimits":
        """The trajectory limits of a controller profile (``asv_common.profiles``).

        Velocity and yaw rate times ``speed_margin`` (headroom for the autopilot's own limiter), jerk
        capped at ``max_jerk_cap_m_s3`` (what the airframe can follow; None = the table's), every speed
        capped at the segment's ``max_speed_m_s``.  The horizontal speed and acceleration are also
        bounded as norms by the smaller of x and y, as PX4 applies MPC_XY_VEL_MAX and MPC_ACC_HOR.
        """
        p = profile
        jerk = p.max_jerk_m_s3 if max_jerk_cap_m_s3 is None else tuple(
            min(j, max_jerk_cap_m_s3) for j in p.max_jerk_m_s3)
        vel = tuple(v * speed_margin for v in p.max_vel_m_s)
        lim = MotionLimits(vel, p.max_acc_m_s2, jerk, p.yaw_max_rate_rad_s * speed_margin,  # type: ignore[arg-type]
                           p.yaw_max_acc_rad_s2, p.yaw_max_jerk_rad_s3, e_max_m=p.e_max_m,
                           profile_name=p.name, max_speed_xy_m_s=min(vel[0], vel[1]),
                           max_acc_xy_m_s2=min(p.max_acc_m_s2[0], p.max_acc_m_s2[1]),
                           yaw_e_max_rad=p.yaw_max_step_rad)
        return lim.capped(max_speed_m_s)

    # 4-DoF views for the engines (n, e, d, yaw)
    @property
    def vel4(self) -> list[float]:
        return [*self.max_vel_ned_m_s, self.yaw_max_rate_rad_s]

    @property
    def acc4(self) -> list[float]:
        return [*self.max_acc_ned_m_s2, self.yaw_max_acc_rad_s2]

    @property
    def jerk4(self) -> list[float]:
        return [*self.max_jerk_ned_m_s3, self.yaw_max_jerk_rad_s3]

    def capped(self, max_speed_m_s: float | None) -> "MotionLimits":
        """These limits with every axis velocity capped at ``max_speed_m_s`` (a segment constraint)."""
        if max_speed_m_s is None:
            return self
        s = _positive("max_speed_m_s", max_speed_m_s)
        v = tuple(min(x, s) for x in self.max_vel_ned_m_s)
        vxy = s if self.max_speed_xy_m_s is None else min(s, self.max_speed_xy_m_s)
        return MotionLimits(v, self.max_acc_ned_m_s2, self.max_jerk_ned_m_s3, self.yaw_max_rate_rad_s,
                            self.yaw_max_acc_rad_s2, self.yaw_max_jerk_rad_s3, self.e_max_m,
                            self.path_tolerance_m, self.profile_name, vxy, self.max_acc_xy_m_s2, self.yaw_e_max_rad)

    def horizontal_norm_caps(self) -> tuple[float, float]:
        """(speed, acceleration) bounds on the horizontal norm (inf where none is set)."""
        return (math.inf if self.max_speed_xy_m_s is None else self.max_speed_xy_m_s,
                math.inf if self.max_acc_xy_m_s2 is None else self.max_acc_xy_m_s2)


@dataclass(frozen=True, slots=True)
class TrajectoryState:
    """A kinematic state of the reference (or of the vehicle): position to acceleration, and yaw."""

    pos_ned_m: Vec3
    vel_ned_m_s: Vec3 = (0.0, 0.0, 0.0)
    acc_ned_m_s2: Vec3 = (0.0, 0.0, 0.0)
    yaw_rad: float = 0.0
    yaw_rate_rad_s: float = 0.0
    yaw_acc_rad_s2: float = 0.0

    def __post_init__(self) -> None:
        object.__setattr__(self, "pos_ned_m", _finite_vec("pos_ned_m", self.pos_ned_m))
        object.__setattr__(self, "vel_ned_m_s", _finite_vec("vel_ned_m_s", self.vel_ned_m_s))
        object.__setattr__(self, "acc_ned_m_s2", _finite_vec("acc_ned_m_s2", self.acc_ned_m_s2))
        for k in ("yaw_rad", "yaw_rate_rad_s", "yaw_acc_rad_s2"):
            x = float(getattr(self, k))
            if not math.isfinite(x):
                raise MotionError(f"{k}: must be finite, got {x}")
            object.__setattr__(self, k, x)

    @staticmethod
    def at_rest(pos_ned_m, yaw_rad: float = 0.0) -> "TrajectoryState":
        return TrajectoryState(tuple(pos_ned_m), yaw_rad=yaw_rad)

    def p4(self) -> list[float]:
        return [*self.pos_ned_m, self.yaw_rad]

    def v4(self) -> list[float]:
        return [*self.vel_ned_m_s, self.yaw_rate_rad_s]

    def a4(self) -> list[float]:
        return [*self.acc_ned_m_s2, self.yaw_acc_rad_s2]

    @staticmethod
    def from4(p, v, a) -> "TrajectoryState":
        return TrajectoryState((p[0], p[1], p[2]), (v[0], v[1], v[2]), (a[0], a[1], a[2]), p[3], v[3], a[3])


class SegmentKind(enum.Enum):
    LINEAR = "linear"      # point to point (possibly passing through with non-zero velocity)
    ARC = "arc"            # along a circle (FlyCircular / FlyArc)
    BRAKE = "brake"        # fastest stop within the limits
    HOLD = "hold"          # at rest at the end of everything


@dataclass(frozen=True, slots=True)
class TrajectorySample:
    """The reference at one instant: what the supervisor streams as a setpoint."""

    time_s: float                      # since the trajectory's start (the generator's own time)
    pos_ned_m: Vec3
    vel_ned_m_s: Vec3
    acc_ned_m_s2: Vec3
    yaw_rad: float
    yaw_rate_rad_s: float
    segment_index: int = 0             # which committed segment produced it
    kind: SegmentKind = SegmentKind.HOLD
    done: bool = False                 # at rest at the last target

    def state(self) -> TrajectoryState:
        return TrajectoryState(self.pos_ned_m, self.vel_ned_m_s, self.acc_ned_m_s2, self.yaw_rad,
                               self.yaw_rate_rad_s)


@dataclass(frozen=True, slots=True)
class Waypoint:
    """A pose to fly to (or through).  ``yaw_rad`` None = keep the yaw the trajectory has there."""

    pos_ned_m: Vec3
    yaw_rad: float | None = None

    def __post_init__(self) -> None:
        object.__setattr__(self, "pos_ned_m", _finite_vec("pos_ned_m", self.pos_ned_m))
        if self.yaw_rad is not None:
            y = float(self.yaw_rad)
            if not math.isfinite(y):
                raise MotionError(f"yaw_rad: must be finite, got {y}")
            object.__setattr__(self, "yaw_rad", y)


@dataclass(frozen=True, slots=True)
class Circle:
    """A circle in 3-D: centre, radius, unit normal and the in-plane basis (u points at the start)."""

    center_ned_m: Vec3
    radius_m: float
    normal_ned: Vec3
    u_ned: Vec3
    w_ned: Vec3                         # normal x u: the direction of travel at the start


@dataclass(frozen=True, slots=True)
class ArcPath:
    """A piece of a circle from angle 0 (``circle.u_ned``) to ``sweep_rad`` (> 0, travel along w)."""

    circle: Circle
    sweep_rad: float
    yaw_start_rad: float
    yaw_end_rad: float

    @property
    def length_m(self) -> float:
        return self.circle.radius_m * self.sweep_rad


@dataclass(frozen=True, slots=True)
class BrakeBound:
    """The analytic stopping bound from a state: time and distance along each axis."""

    time_s: float
    distance_ned_m: Vec3


class GeneratorStatus(enum.Enum):
    WORKING = "working"        # still moving along the committed segments
    FINISHED = "finished"      # at rest at the last target
    BRAKING = "braking"        # executing a brake


@dataclass(frozen=True, slots=True)
class SegmentInfo:
    """Summary of one committed segment (for tests, logs and the operator)."""

    kind: SegmentKind
    start_time_s: float
    duration_s: float
    start: TrajectoryState
    end: TrajectoryState
    max_path_deviation_m: float = 0.0
    extra: dict = field(default_factory=dict, compare=False)
