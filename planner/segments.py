"""Engine-independent pieces of trajectory generation: the segment protocols, arcs, brake bounds, checks.

For: the trajectory engines (``planner.engine_ruckig``, ``planner.polynomial``) and the generator
(``planner.trajectory``), which build and chain segments; the Primitive Supervisor and the path monitor,
which use ``brake_bound`` (the analytic stopping bound of a profile).
Consumes: ``planner.motion_types`` (limits, states, arcs).  Produces: ``Segment`` / ``Profile1D`` /
``TrajectoryEngine`` protocols, ``ArcSegment`` (a 1-D arc-length profile mapped onto a circle) with its
speed limits, the per-axis limits of a straight brake (``brake_limits``) and its analytic bound
(``brake_bound``), and the checks the generator runs on computed segments (horizontal norms, deviation
from the straight leg).  Imports no engine: the engines import this module, never the other way.

Paper: the seed (AIRobots, "Motion Planning": smooth to acceleration, bounded |v|, |a|, |j|).
"""

from __future__ import annotations

import math
from typing import Protocol, Sequence

import numpy as np

from planner.motion_types import ArcPath, BrakeBound, MotionLimits, SegmentKind, TrajectoryState


class Profile1D(Protocol):
    duration_s: float

    def at(self, t_s: float) -> tuple[float, float, float]: ...


class Segment(Protocol):
    kind: SegmentKind
    duration_s: float

    def at(self, t_s: float) -> tuple[list[float], list[float], list[float]]:
        """(p4, v4, a4) at local time ``t_s`` in [0, duration] (n, e, d, yaw)."""


class TrajectoryEngine(Protocol):
    """What the generator needs from an engine (ruckig, or the seed's quintic polynomials)."""

    name: str

    def linear(self, start: TrajectoryState, target_p4: Sequence[float], target_v4: Sequence[float],
               limits: MotionLimits, dt_s: float, *, xy_split: bool = False) -> Segment:
        """A segment from ``start`` to the target state (position, velocity; acceleration 0)."""

    def brake(self, start: TrajectoryState, limits: MotionLimits, dt_s: float) -> Segment:
        """The fastest stop from ``start`` within the limits."""

    def profile_1d(self, length_m: float, v: float, a: float, j: float, dt_s: float) -> Profile1D:
        """A rest-to-rest profile of arc length 0 → ``length_m``."""


def horizontal_norm_ok(seg: Segment, limits: MotionLimits, dt_s: float = 0.02, max_n: int = 400) -> bool:
    """Whether the segment's horizontal speed and acceleration stay within the norms, checked on the
    control grid (at most ``max_n`` samples)."""
    vxy, axy = limits.horizontal_norm_caps()
    if not (math.isfinite(vxy) or math.isfinite(axy)):
        return True
    T = seg.duration_s
    n = max(8, min(max_n, int(math.ceil(T / dt_s))))
    vlim, alim = vxy * (1 + 1e-9) + 1e-12, axy * (1 + 1e-9) + 1e-12
    for i in range(n + 1):
        _p, v, a = seg.at(T * i / n)
        if math.hypot(v[0], v[1]) > vlim or math.hypot(a[0], a[1]) > alim:
            return False
    return True



SPLIT_FLOOR = 0.3   # smallest share of a horizontal norm an axis keeps when the norms are split


def split_shares(dx: float, dy: float) -> tuple[float, float]:
    """Shares of a horizontal norm for the north and east axes when per-axis limits must guarantee it
    (|v_n| <= s_n·norm and |v_e| <= s_e·norm give |v_xy| <= norm, as s_n² + s_e² = 1): along the leg
    (dx, dy), each axis at least ``SPLIT_FLOOR`` before normalising, so that a leg along one axis keeps
    ~96 % of the norm on it (an even split, 1/√2 each, cost a straight leg 30 % of its speed)."""
    h = math.hypot(dx, dy)
    if h < 1e-12:
        return 1.0 / math.sqrt(2.0), 1.0 / math.sqrt(2.0)
    sx, sy = max(abs(dx) / h, SPLIT_FLOOR), max(abs(dy) / h, SPLIT_FLOOR)
    n = math.hypot(sx, sy)
    return sx / n, sy / n


def brake_limits(state: TrajectoryState, limits: MotionLimits) -> MotionLimits:
    """Per-axis limits of a brake: with a horizontal acceleration norm, each horizontal axis gets the
    share of it (and of the horizontal jerk) along the current horizontal velocity, so the stop is straight,
    within the norm, and from a steady speed as long as the one-dimensional jerk-limited stop along the way
    it was going (v²/2a + v·a/2j; without the jerk share a diagonal stop braked with √2 times the jerk and
    came up to 16 % short of it)."""
    vxy, axy = limits.horizontal_norm_caps()
    if not math.isfinite(axy):
        return limits
    vn, ve = state.vel_ned_m_s[0], state.vel_ned_m_s[1]
    sp = math.hypot(vn, ve)
    acc = list(limits.max_acc_ned_m_s2)
    jerk = list(limits.max_jerk_ned_m_s3)
    jxy = min(jerk[0], jerk[1])
    if sp > 1e-9:
        for i, c in ((0, vn), (1, ve)):
            share = max(abs(c) / sp, 1e-3)
            acc[i] = min(acc[i], axy * share)
            # the jerk share, but enough to ramp an acceleration along the velocity down before that axis
            # passes its speed limit (the speed grows by a0²/2j meanwhile)
            a0 = state.acc_ned_m_s2[i]
            need = 0.0
            if a0 * c > 0.0:
                room = max(limits.max_vel_ned_m_s[i] - abs(c), 1e-6)
                need = 1.01 * a0 * a0 / (2.0 * room)
            jerk[i] = min(jerk[i], max(jxy * share, need))
    else:
        acc[0], acc[1] = min(acc[0], axy / math.sqrt(2)), min(acc[1], axy / math.sqrt(2))
        jerk[0], jerk[1] = min(jerk[0], jxy / math.sqrt(2)), min(jerk[1], jxy / math.sqrt(2))
    return MotionLimits(limits.max_vel_ned_m_s, tuple(acc), tuple(jerk), limits.yaw_max_rate_rad_s,
                        limits.yaw_max_acc_rad_s2, limits.yaw_max_jerk_rad_s3, limits.e_max_m,
                        limits.path_tolerance_m, limits.profile_name, yaw_e_max_rad=limits.yaw_e_max_rad)


def arc_speed_limits(arc: ArcPath, limits: MotionLimits) -> tuple[float, float, float]:
    """(v, a_t, j_t) of the arc-length profile so every axis stays within the limits.

    The acceleration budget is split between tangential and centripetal (0.7 each: |a| <= 0.99 a_min);
    the jerk budget leaves room for the terms the curvature adds (3 a_t v / R + v^3 / R^2).  Limits are
    taken per axis through the share of the circle's plane on that axis, sqrt(u_k^2 + w_k^2).
    """
    r = arc.circle.radius_m
    # the largest share of the in-plane motion that falls on each axis: sqrt(u_k^2 + w_k^2)
    ext = [math.hypot(arc.circle.u_ned[k], arc.circle.w_ned[k]) for k in range(3)]
    v_min = min(limits.max_vel_ned_m_s[k] / e for k, e in enumerate(ext) if e > 1e-9)
    a_min = min(limits.max_acc_ned_m_s2[k] / e for k, e in enumerate(ext) if e > 1e-9)
    j_min = min(limits.max_jerk_ned_m_s3[k] / e for k, e in enumerate(ext) if e > 1e-9)
    vxy, axy = limits.horizontal_norm_caps()
    if math.hypot(ext[0], ext[1]) > 1e-9:          # the circle has horizontal extent
        v_min = min(v_min, vxy)
        a_min = min(a_min, axy)
    v = min(v_min * 0.999, math.sqrt(0.7 * a_min * r))
    dyaw = abs(arc.yaw_end_rad - arc.yaw_start_rad)
    if dyaw > 1e-9:
        ratio = dyaw / arc.length_m                       # yaw rad per metre of arc
        v = min(v, 0.999 * limits.yaw_max_rate_rad_s / ratio)
        at_yaw = 0.999 * limits.yaw_max_acc_rad_s2 / ratio
        jt_yaw = 0.999 * limits.yaw_max_jerk_rad_s3 / ratio
    else:
        at_yaw = jt_yaw = math.inf
    # jerk along a circle: |j| <= j_t + 3 a_t v / R + v^3 / R^2; give each curvature term a quarter
    v = min(v, (0.25 * j_min * r * r) ** (1.0 / 3.0))
    a_t = min(0.7 * a_min, at_yaw, 0.25 * j_min * r / (3.0 * v))
    j_t = min(0.5 * j_min, jt_yaw)
    return v, a_t, j_t


class ArcSegment:
    """Motion along a circle: a jerk-limited profile of arc length mapped onto the circle."""

    kind = SegmentKind.ARC

    def __init__(self, arc: ArcPath, profile: Profile1D):
        self.arc = arc
        self.profile = profile
        self.duration_s = float(profile.duration_s)
        c = arc.circle
        self._c = np.asarray(c.center_ned_m)
        self._u = np.asarray(c.u_ned)
        self._w = np.asarray(c.w_ned)
        self._r = c.radius_m

    def at(self, t_s: float):
        s, sd, sdd = self.profile.at(t_s)
        th = s / self._r
        ct, st = math.cos(th), math.sin(th)
        radial = ct * self._u + st * self._w
        tangent = -st * self._u + ct * self._w
        p = self._c + self._r * radial
        v = sd * tangent
        a = sdd * tangent - (sd * sd / self._r) * radial
        k = (self.arc.yaw_end_rad - self.arc.yaw_start_rad) / self.arc.length_m
        return ([p[0], p[1], p[2], self.arc.yaw_start_rad + k * s],
                [v[0], v[1], v[2], k * sd], [a[0], a[1], a[2], k * sdd])


def deviation_from_leg(seg: Segment, a: np.ndarray, b: np.ndarray, n: int = 64) -> float:
    """Largest distance (m) of the segment's path from the straight leg a→b (segment, not line),
    on ``n`` + 1 samples."""
    ab = b - a
    L2 = float(np.dot(ab, ab))
    T = seg.duration_s
    P = np.array([seg.at(T * i / n)[0][:3] for i in range(n + 1)])
    if L2 < 1e-12:
        return float(np.max(np.linalg.norm(P - a, axis=1)))
    u = np.clip((P - a) @ ab / L2, 0.0, 1.0)
    return float(np.max(np.linalg.norm(P - (a + u[:, None] * ab), axis=1)))


def backtrack_from_leg(seg: Segment, a: np.ndarray, b: np.ndarray, n: int = 64) -> float:
    """How far (m) the segment moves back along the leg a→b after having got further along it, on ``n`` + 1
    samples: 0 for a segment that only ever advances.  (A segment can keep near the leg and still go to
    and fro along it; ``deviation_from_leg`` does not see that.)"""
    ab = np.asarray(b, dtype=float) - np.asarray(a, dtype=float)
    L = float(np.linalg.norm(ab))
    if L < 1e-12:
        return 0.0
    T = seg.duration_s
    P = np.array([seg.at(T * i / n)[0][:3] for i in range(n + 1)])
    s_ = (P - a) @ (ab / L)
    return float(np.max(np.maximum.accumulate(s_) - s_))


def brake_bound(state: TrajectoryState, limits: MotionLimits) -> BrakeBound:
    """Analytic upper bound on the time and per-axis distance of the fastest stop within the limits.

    Per axis, a feasible (not optimal) stop: ramp the acceleration to zero (|a0|/j), during which speed
    grows to at most v1 = |v0| + a0^2/(2j); then stop from v1 with a trapezoidal deceleration:
    T = v1/a + a/j, distance v1*T/2 (exact when a0 = 0).  The time-optimal stop takes no longer.
    When a0 opposes v0 the optimal stop may reverse; its speed stays below v1, so distance <= v1*T.
    """
    limits = brake_limits(state, limits)
    t_worst = 0.0
    dist = []
    for k in range(3):
        v0, a0 = abs(state.vel_ned_m_s[k]), state.acc_ned_m_s2[k]
        a, j = limits.max_acc_ned_m_s2[k], limits.max_jerk_ned_m_s3[k]
        a0m = abs(a0)             # (may exceed a: a brake shares the horizontal limits along the velocity)
        t1 = a0m / j
        v1 = v0 + a0m * a0m / (2 * j)
        if v1 >= a * a / j:
            t2 = v1 / a + a / j
        else:                                   # never reaches full deceleration
            t2 = 2.0 * math.sqrt(v1 / j)
        t_worst = max(t_worst, t1 + t2)
        if state.vel_ned_m_s[k] * a0 >= 0.0:
            dist.append(v1 * t1 + v1 * t2 / 2.0)
        else:   # already decelerating harder than needed: the stop may overshoot and come back
            dist.append(v1 * (t1 + t2))
    vy = abs(state.yaw_rate_rad_s)
    ay, jy = limits.yaw_max_acc_rad_s2, limits.yaw_max_jerk_rad_s3
    ty = (min(abs(state.yaw_acc_rad_s2), ay) / jy) + (vy + state.yaw_acc_rad_s2 ** 2 / (2 * jy)) / ay + ay / jy
    return BrakeBound(max(t_worst, ty if vy > 0 or state.yaw_acc_rad_s2 else 0.0), (dist[0], dist[1], dist[2]))


def stopping_distance_m(speed_m_s: float, max_decel_m_s2: float, max_jerk_m_s3: float = math.inf,
                        latency_s: float = 0.0) -> float:
    """Distance to stop from ``speed_m_s`` at zero acceleration with a jerk-limited deceleration, after
    ``latency_s`` at that speed: v·latency + v²/2a + v·a/2j (v >= a²/j: the trapezoid), or
    v·latency + v·sqrt(v/j) (a slower start never reaches full deceleration)."""
    v, a, j = abs(float(speed_m_s)), float(max_decel_m_s2), float(max_jerk_m_s3)
    if v == 0.0:
        return 0.0
    if not math.isfinite(j):
        return v * latency_s + v * v / (2.0 * a)
    if v >= a * a / j:
        return v * latency_s + v * v / (2.0 * a) + v * a / (2.0 * j)
    return v * latency_s + v * math.sqrt(v / j)
