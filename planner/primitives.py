"""Geometry of the seed's motion primitives: what each one flies, as waypoints and arcs.

For: the Primitive Supervisor, which turns a micro-action into items for ``TrajectoryGenerator``, and the
path monitor (Brake / Escape / ReplanFlyLinearTo).  Pure; local NED metres, radians.

Consumes: a primitive (frozen dataclasses below) and the reference's current state.  Produces:
``plan_items(primitive, state) -> list[Waypoint | ArcPath]`` (empty for Brake and Land, which the
supervisor executes as a brake and as the autopilot's landing), with ``MotionError`` for bad geometry
(NaN, coincident or collinear circle points, non-positive distances) before anything moves.

Primitives (the seed, AIRobots "Task Decomposition", motion primitives): TakeOff(p), Land,
FlyLinearTo(ps), FlyCircular(p1, p2, p3) (the circle through the three points, in that order, back to
p1), FlyArc(p1, p2, p3) (the arc from p1 to p2 through p3), Brake, Escape(ps), ReplanFlyLinearTo(ps),
Approach(p, d) (towards the wall point p, hover at distance d), Docking (to contact, along the normal),
UnDocking (back off along the normal), WallSlide (while docked: along the surface, the force held).
"""

from __future__ import annotations

import enum
import math
from dataclasses import dataclass
from typing import Union

import numpy as np

from asv_common.mathx import wrap_pi
from planner.motion_types import ArcPath, Circle, MotionError, TrajectoryState, Vec3, Waypoint, _finite_vec


class YawMode(enum.Enum):
    HOLD = "hold"                # keep the yaw the vehicle has
    FACE_CENTER = "face_center"  # look at the circle's centre (horizontal circles)
    FACE_TARGET = "face_target"  # look at the target point (Approach / Docking)


def _p(name: str, v) -> np.ndarray:
    return np.asarray(_finite_vec(name, v), dtype=float)


def _pos(name: str, x) -> float:
    try:
        x = float(x)
    except (TypeError, ValueError):
        raise MotionError(f"{name}: expected a number, got {x!r}") from None
    if not math.isfinite(x) or x <= 0:
        raise MotionError(f"{name}: must be a finite number > 0, got {x}")
    return x


def _waypoints(name: str, ps) -> tuple[Waypoint, ...]:
    if isinstance(ps, Waypoint):
        ps = [ps]
    try:
        items = list(ps)
    except TypeError:
        raise MotionError(f"{name}: expected a sequence of poses, got {ps!r}") from None
    if not items:
        raise MotionError(f"{name}: at least one pose is needed")
    out = []
    for i, p in enumerate(items):
        if isinstance(p, Waypoint):
            out.append(p)
            continue
        try:
            t = tuple(p)
        except TypeError:
            raise MotionError(f"{name}[{i}]: expected (north, east, down[, yaw]), got {p!r}") from None
        if len(t) not in (3, 4):
            raise MotionError(f"{name}[{i}]: expected (north, east, down[, yaw]), got {p!r}")
        try:
            out.append(Waypoint(t[:3], t[3] if len(t) == 4 else None))
        except MotionError as exc:
            raise MotionError(f"{name}[{i}]: {exc}") from None
    return tuple(out)


# ------------------------------------------------------------------------------------------ primitives

@dataclass(frozen=True, slots=True)
class TakeOff:
    """Climb vertically from the current position and hover at ``alt_m`` above ground (z = -alt)."""
    alt_m: float

    def __post_init__(self):
        object.__setattr__(self, "alt_m", _pos("TakeOff.alt_m", self.alt_m))


@dataclass(frozen=True, slots=True)
class Land:
    """Land from the current position (the autopilot's landing: it knows when it touches down)."""


@dataclass(frozen=True, slots=True)
class FlyLinearTo:
    waypoints: tuple[Waypoint, ...]

    def __post_init__(self):
        object.__setattr__(self, "waypoints", _waypoints("FlyLinearTo.waypoints", self.waypoints))


@dataclass(frozen=True, slots=True)
class ReplanFlyLinearTo:
    """Replace the running flight with a new one from the current state (no stop, no jump)."""
    waypoints: tuple[Waypoint, ...]

    def __post_init__(self):
        object.__setattr__(self, "waypoints", _waypoints("ReplanFlyLinearTo.waypoints", self.waypoints))


@dataclass(frozen=True, slots=True)
class Escape:
    """Leave the current position along ``waypoints`` (after braking if moving)."""
    waypoints: tuple[Waypoint, ...]

    def __post_init__(self):
        object.__setattr__(self, "waypoints", _waypoints("Escape.waypoints", self.waypoints))


@dataclass(frozen=True, slots=True)
class Brake:
    """Hard brake: the fastest stop within the limits."""


@dataclass(frozen=True, slots=True)
class FlyCircular:
    p1: Vec3
    p2: Vec3
    p3: Vec3
    yaw_mode: YawMode = YawMode.HOLD

    def __post_init__(self):
        for k in ("p1", "p2", "p3"):
            object.__setattr__(self, k, tuple(_p(f"FlyCircular.{k}", getattr(self, k))))
        circle_through(self.p1, self.p2, self.p3)      # collinear / coincident -> MotionError now


@dataclass(frozen=True, slots=True)
class FlyArc:
    """The arc from p1 to p2 passing through p3."""
    p1: Vec3
    p2: Vec3
    p3: Vec3
    yaw_mode: YawMode = YawMode.HOLD

    def __post_init__(self):
        for k in ("p1", "p2", "p3"):
            object.__setattr__(self, k, tuple(_p(f"FlyArc.{k}", getattr(self, k))))
        circle_through(self.p1, self.p2, self.p3)


@dataclass(frozen=True, slots=True)
class Approach:
    """Fly towards the wall point ``target_ned_m`` and hover at ``distance_m`` from it, facing it.

    ``normal_ned`` (the wall's outward normal) gives the approach line; without it the line runs from
    the current position to the target.
    """
    target_ned_m: Vec3
    distance_m: float
    normal_ned: Vec3 | None = None

    def __post_init__(self):
        object.__setattr__(self, "target_ned_m", tuple(_p("Approach.target_ned_m", self.target_ned_m)))
        object.__setattr__(self, "distance_m", _pos("Approach.distance_m", self.distance_m))
        if self.normal_ned is not None:
            n = _p("Approach.normal_ned", self.normal_ned)
            if np.linalg.norm(n) < 1e-9:
                raise MotionError("Approach.normal_ned: must not be the zero vector")
            object.__setattr__(self, "normal_ned", tuple(n / np.linalg.norm(n)))


@dataclass(frozen=True, slots=True)
class Docking:
    """From the approach pose, move along the normal to contact with the wall point (plus a small
    ``preload_m`` into it, so the contact controller presses against the surface)."""
    target_ned_m: Vec3
    normal_ned: Vec3
    preload_m: float = 0.02
    force_n: float = 5.0          # normal force to regulate once in contact (the supervisor's contact loop)
    dwell_s: float = 0.0          # held this long before Docking succeeds (the vehicle stays docked after)

    def __post_init__(self):
        object.__setattr__(self, "target_ned_m", tuple(_p("Docking.target_ned_m", self.target_ned_m)))
        object.__setattr__(self, "force_n", _pos("Docking.force_n", self.force_n))
        if not math.isfinite(self.dwell_s) or self.dwell_s < 0:
            raise MotionError(f"Docking.dwell_s: must be >= 0, got {self.dwell_s}")
        n = _p("Docking.normal_ned", self.normal_ned)
        if np.linalg.norm(n) < 1e-9:
            raise MotionError("Docking.normal_ned: must not be the zero vector")
        object.__setattr__(self, "normal_ned", tuple(n / np.linalg.norm(n)))
        if not math.isfinite(self.preload_m) or self.preload_m < 0:
            raise MotionError(f"Docking.preload_m: must be >= 0, got {self.preload_m}")


@dataclass(frozen=True, slots=True)
class UnDocking:
    """Back off from the wall along its normal to ``distance_m``."""
    normal_ned: Vec3
    distance_m: float = 1.0

    def __post_init__(self):
        n = _p("UnDocking.normal_ned", self.normal_ned)
        if np.linalg.norm(n) < 1e-9:
            raise MotionError("UnDocking.normal_ned: must not be the zero vector")
        object.__setattr__(self, "normal_ned", tuple(n / np.linalg.norm(n)))
        object.__setattr__(self, "distance_m", _pos("UnDocking.distance_m", self.distance_m))


#: WallSlide directions, relative to the wall as the vehicle faces it
SLIDE_DIRECTIONS = ("right", "left", "up", "down")


@dataclass(frozen=True, slots=True)
class WallSlide:
    """While docked: slide the probe's tip ``distance_m`` along the surface, in ``direction`` (``right``,
    ``left``, ``up``, ``down`` as the vehicle faces the wall, or a NED vector projected onto the surface), at
    ``speed_m_s`` (None: the contact controller's default), the normal force still regulated; the vehicle
    stays docked after it."""
    direction: Union[str, Vec3]
    distance_m: float
    speed_m_s: float | None = None

    def __post_init__(self):
        d = self.direction
        if isinstance(d, str):
            if d not in SLIDE_DIRECTIONS:
                raise MotionError(f"WallSlide.direction: {d!r} is not one of {list(SLIDE_DIRECTIONS)}")
        else:
            v = _p("WallSlide.direction", d)
            if np.linalg.norm(v) < 1e-9:
                raise MotionError("WallSlide.direction: must not be the zero vector")
            object.__setattr__(self, "direction", tuple(float(x) for x in v / np.linalg.norm(v)))
        object.__setattr__(self, "distance_m", _pos("WallSlide.distance_m", self.distance_m))
        if self.speed_m_s is not None:
            object.__setattr__(self, "speed_m_s", _pos("WallSlide.speed_m_s", self.speed_m_s))

    def tangent_ned(self, normal_ned) -> tuple[float, float, float]:
        """The slide's direction in NED for a surface with outward normal ``normal_ned`` (the vehicle faces
        ``-normal``): right = down x facing, up = -down, both projected onto the surface."""
        n = _p("normal", normal_ned)
        n = n / np.linalg.norm(n)
        if not isinstance(self.direction, str):
            t = np.asarray(self.direction, float)
        else:
            down = np.array([0.0, 0.0, 1.0])
            facing = -n
            if self.direction in ("right", "left"):
                t = np.cross(down, facing)
                if np.linalg.norm(t) < 1e-6:
                    raise MotionError("WallSlide: right / left are undefined on a horizontal surface")
                t = t if self.direction == "right" else -t
            else:
                t = -down if self.direction == "up" else down
        t = t - float(t @ n) * n
        nt = float(np.linalg.norm(t))
        if nt < 1e-6:
            raise MotionError(f"WallSlide: {self.direction!r} does not lie along this surface")
        return tuple(float(x) for x in t / nt)


MotionPrimitive = Union[TakeOff, Land, FlyLinearTo, ReplanFlyLinearTo, Escape, Brake, FlyCircular, FlyArc,
                        Approach, Docking, UnDocking, WallSlide]


# -------------------------------------------------------------------------------------------- geometry

def circle_through(p1, p2, p3, *, min_radius_m: float = 0.05, max_radius_m: float = 1e4) -> Circle:
    """The circle through three points (``u`` points from the centre to p1, travel p1 → p2 → p3)."""
    a, b, c = _p("p1", p1), _p("p2", p2), _p("p3", p3)
    for (n1, x), (n2, y) in (((("p1", a), ("p2", b))), (("p2", b), ("p3", c)), (("p1", a), ("p3", c))):
        if np.linalg.norm(x - y) < 1e-6:
            raise MotionError(f"circle: {n1} and {n2} coincide ({tuple(x)})")
    u1, u2 = a - c, b - c
    cr = np.cross(u1, u2)
    den = float(np.dot(cr, cr))
    if den < (1e-6 * np.linalg.norm(u1) * np.linalg.norm(u2)) ** 2:
        raise MotionError(f"circle: points {tuple(a)}, {tuple(b)}, {tuple(c)} are collinear: no circle through them")
    center = c + np.cross(np.dot(u1, u1) * u2 - np.dot(u2, u2) * u1, cr) / (2.0 * den)
    r = float(np.linalg.norm(a - center))
    if not min_radius_m <= r <= max_radius_m:
        raise MotionError(f"circle: radius {r:.3f} m is outside [{min_radius_m}, {max_radius_m}] m")
    n = np.cross(b - a, c - b)
    n /= np.linalg.norm(n)
    u = (a - center) / r
    w = np.cross(n, u)
    return Circle(tuple(center), r, tuple(n), tuple(u), tuple(w))


def _angle_on(circle: Circle, p: np.ndarray) -> float:
    d = p - np.asarray(circle.center_ned_m)
    th = math.atan2(float(np.dot(d, circle.w_ned)), float(np.dot(d, circle.u_ned)))
    return th % (2.0 * math.pi)


def _yaws(circle: Circle, sweep: float, mode: YawMode, yaw_now: float) -> tuple[float, float]:
    if mode is YawMode.HOLD:
        return yaw_now, yaw_now
    if mode is not YawMode.FACE_CENTER:
        raise MotionError(f"yaw_mode: {mode} is not valid on a circle (hold or face_center)")
    n = np.asarray(circle.normal_ned)
    if abs(n[2]) < 0.9:
        raise MotionError("yaw_mode face_center: needs a (nearly) horizontal circle")
    to_c = -np.asarray(circle.u_ned)
    y0 = math.atan2(to_c[1], to_c[0])
    y0 = yaw_now + wrap_pi(y0 - yaw_now)
    return y0, y0 + math.copysign(sweep, n[2])


def circle_path(p1, p2, p3, yaw_mode: YawMode = YawMode.HOLD, yaw_now_rad: float = 0.0) -> ArcPath:
    """FlyCircular: the whole circle through p1, p2, p3 (in that order), starting and ending at p1."""
    c = circle_through(p1, p2, p3)
    y0, y1 = _yaws(c, 2 * math.pi, yaw_mode, yaw_now_rad)
    return ArcPath(c, 2 * math.pi, y0, y1)


def arc_path(p1, p2, p3, yaw_mode: YawMode = YawMode.HOLD, yaw_now_rad: float = 0.0) -> ArcPath:
    """FlyArc: from p1 to p2 along the circle, passing through p3."""
    c = circle_through(p1, p3, p2)        # orientation p1 -> p3 -> p2
    sweep = _angle_on(c, _p("p2", p2))
    y0, y1 = _yaws(c, sweep, yaw_mode, yaw_now_rad)
    return ArcPath(c, sweep, y0, y1)


def _face(frm: np.ndarray, to: np.ndarray, default: float) -> float:
    d = to - frm
    if math.hypot(d[0], d[1]) < 1e-6:
        return default
    return math.atan2(d[1], d[0])


def plan_items(prim: MotionPrimitive, state: TrajectoryState) -> list:
    """Waypoints / arcs the trajectory generator flies for ``prim`` from ``state``.

    Brake and Land give ``[]`` (executed by the supervisor as a brake / the autopilot's landing).
    """
    here = np.asarray(state.pos_ned_m)
    yaw = state.yaw_rad
    if isinstance(prim, TakeOff):
        return [Waypoint((here[0], here[1], -prim.alt_m), yaw)]
    if isinstance(prim, (FlyLinearTo, ReplanFlyLinearTo, Escape)):
        return list(prim.waypoints)
    if isinstance(prim, FlyCircular):
        return [circle_path(prim.p1, prim.p2, prim.p3, prim.yaw_mode, yaw)]
    if isinstance(prim, FlyArc):
        return [arc_path(prim.p1, prim.p2, prim.p3, prim.yaw_mode, yaw)]
    if isinstance(prim, Approach):
        tgt = np.asarray(prim.target_ned_m)
        if prim.normal_ned is not None:
            pose = tgt + prim.distance_m * np.asarray(prim.normal_ned)
        else:
            d = tgt - here
            dist = float(np.linalg.norm(d))
            if dist < 1e-6:
                raise MotionError("Approach: the vehicle is at the target; give the wall normal")
            pose = tgt - prim.distance_m * d / dist
        return [Waypoint(tuple(pose), _face(pose, tgt, yaw))]
    if isinstance(prim, Docking):
        tgt = np.asarray(prim.target_ned_m) - prim.preload_m * np.asarray(prim.normal_ned)
        return [Waypoint(tuple(tgt), _face(tgt + np.asarray(prim.normal_ned), tgt, yaw))]
    if isinstance(prim, UnDocking):
        return [Waypoint(tuple(here + prim.distance_m * np.asarray(prim.normal_ned)), yaw)]
    if isinstance(prim, (Brake, Land, WallSlide)):
        return []
    raise MotionError(f"unknown motion primitive {type(prim).__name__}")
