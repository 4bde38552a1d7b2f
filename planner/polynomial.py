"""The quintic trajectory engine: concatenated fifth-order polynomials, the seed's motion-planning method, as
the alternative engine of ``planner.trajectory.TrajectoryGenerator`` (``engine="quintic"``).

For: comparing with the ruckig engine (``asv bench motion``: tracking error, time, smoothness) and as a
fallback.  Each segment is, per axis and for yaw, a quintic with position, velocity and acceleration
given at both ends (continuous to acceleration at the joints); its duration is the shortest multiple of
``dt_s`` for which every axis stays within |v|, |a|, |j| (checked exactly on the polynomial's extrema).
All axes of a segment share one duration, so rest-to-rest legs are straight lines.

Consumes: ``TrajectoryState`` start, a 4-D target (n, e, d, yaw) with its velocity, ``MotionLimits``.
Produces: segments with ``at(t) -> (p4, v4, a4)`` and ``duration_s``.

Reference: the seed (AIRobots, "Motion Planning": fifth-order polynomial concatenations after
Macfarlane & Croft 2003, jerk-bounded, near-time-optimal on-line trajectories).
"""

from __future__ import annotations

import math
from typing import Sequence

import numpy as np

from planner.motion_types import MotionError, MotionLimits, SegmentKind, TrajectoryState
from planner.segments import brake_limits, split_shares


def quintic_coeffs(p0, v0, a0, p1, v1, a1, T) -> np.ndarray:
    """Coefficients c0..c5 (ascending) of the quintic meeting the boundary conditions over [0, T]."""
    h = p1 - p0
    c3 = (20 * h - (8 * v1 + 12 * v0) * T - (3 * a0 - a1) * T * T) / (2 * T ** 3)
    c4 = (-30 * h + (14 * v1 + 16 * v0) * T + (3 * a0 - 2 * a1) * T * T) / (2 * T ** 4)
    c5 = (12 * h - 6 * (v1 + v0) * T + (a1 - a0) * T * T) / (2 * T ** 5)
    return np.array([p0, v0, a0 / 2.0, c3, c4, c5])


def _deriv(c: np.ndarray) -> np.ndarray:
    return np.array([c[i] * i for i in range(1, len(c))]) if len(c) > 1 else np.zeros(1)


def _abs_max(c: np.ndarray, T: float) -> float:
    """max |poly(t)| on [0, T] (ascending coefficients)."""
    ts = [0.0, T]
    d = _deriv(c)
    if np.any(np.abs(d) > 0):
        dd = np.trim_zeros(d[::-1], "f")
        if len(dd) > 1:
            for r in np.roots(dd):
                if abs(r.imag) < 1e-9 and 0.0 < r.real < T:
                    ts.append(r.real)
    return max(abs(np.polynomial.polynomial.polyval(t, c)) for t in ts)


def _feasible(c: np.ndarray, T: float, vmax: float, amax: float, jmax: float) -> bool:
    v = _deriv(c)
    a = _deriv(v)
    j = _deriv(a)
    return (_abs_max(v, T) <= vmax * (1 + 1e-9) + 1e-12 and _abs_max(a, T) <= amax * (1 + 1e-9) + 1e-12
            and _abs_max(j, T) <= jmax * (1 + 1e-9) + 1e-12)


def _min_duration(make, lims, dt_s: float, t_lo: float) -> float:
    """Smallest multiple of dt for which every DoF's polynomial from ``make(T)`` is within its limits."""
    def ok(T: float) -> bool:
        return all(_feasible(c, T, *lim) for c, lim in zip(make(T), lims))

    T = max(t_lo, dt_s)
    hi = None
    prev = T
    for _ in range(200):
        if ok(T):
            hi = T
            break
        prev = T
        T *= 1.25
    if hi is None:
        raise MotionError("quintic: no duration satisfies the limits")
    lo = prev if prev < hi else hi / 1.25
    for _ in range(30):
        if hi - lo < dt_s * 0.5:
            break
        mid = 0.5 * (lo + hi)
        if ok(mid):
            hi = mid
        else:
            lo = mid
    n = max(1, math.ceil(hi / dt_s - 1e-9))
    for _ in range(1000):
        if ok(n * dt_s):
            return n * dt_s
        n += 1
    raise MotionError("quintic: no duration on the control grid satisfies the limits")


class QuinticSegment:
    """Per-DoF quintics; DoF k holds its end state after ``durations[k]``."""

    def __init__(self, coeffs: list[np.ndarray], durations: list[float], kind: SegmentKind):
        self.coeffs = coeffs
        self.durations = durations
        self.kind = kind
        self.duration_s = max(durations)
        self._d = [(_deriv(c), _deriv(_deriv(c))) for c in coeffs]

    def at(self, t_s: float):
        p, v, a = [], [], []
        pv = np.polynomial.polynomial.polyval
        for c, (dc, ddc), T in zip(self.coeffs, self._d, self.durations):
            t = min(max(t_s, 0.0), T)
            p.append(float(pv(t, c)))
            if t_s >= T:
                v.append(float(pv(T, dc)) if T > 0 else 0.0)
                a.append(float(pv(T, ddc)) if T > 0 else 0.0)
            else:
                v.append(float(pv(t, dc)))
                a.append(float(pv(t, ddc)))
        return p, v, a


def _lims(limits: MotionLimits, start: TrajectoryState, target_v4=(0, 0, 0, 0)) -> list[tuple[float, float, float]]:
    """Per-DoF (v, a, j); a start already beyond a (new, smaller) limit may keep its own value."""
    v4, a4 = start.v4(), start.a4()
    return [(max(vl, abs(v4[k]), abs(target_v4[k])), max(al, abs(a4[k])), jl)
            for k, (vl, al, jl) in enumerate(zip(limits.vel4, limits.acc4, limits.jerk4))]


def _rest_to_rest_T(h: float, v: float, a: float, j: float) -> float:
    h = abs(h)
    return max(1.875 * h / v, math.sqrt(5.7735 * h / a), (60.0 * h / j) ** (1 / 3))


def quintic_linear(start: TrajectoryState, target_p4: Sequence[float], target_v4: Sequence[float],
                   limits: MotionLimits, dt_s: float, *, xy_split: bool = False) -> QuinticSegment:
    """One quintic per DoF over a common duration.  Rest to rest, the horizontal norms are checked on
    the (straight) horizontal distance; otherwise the horizontal per-axis limits are capped at the
    norms (at shares of them along the leg with ``xy_split``, ``planner.segments.split_shares``)."""
    p0, v0, a0 = start.p4(), start.v4(), start.a4()
    lims = _lims(limits, start, target_v4)
    vxy, axy = limits.horizontal_norm_caps()
    at_rest = max(map(abs, list(v0[:3]) + list(a0[:3]) + list(target_v4[:3]))) < 1e-12
    dxy = math.hypot(target_p4[0] - p0[0], target_p4[1] - p0[1])
    extra = at_rest and dxy > 1e-12 and (math.isfinite(vxy) or math.isfinite(axy))
    if not at_rest and (math.isfinite(vxy) or math.isfinite(axy)):
        f = split_shares(target_p4[0] - p0[0], target_p4[1] - p0[1]) if xy_split else (1.0, 1.0)
        for i in (0, 1):
            vl, al, jl = lims[i]
            lims[i] = (max(min(vl, vxy * f[i]), abs(v0[i]), abs(target_v4[i])), max(min(al, axy * f[i]), abs(a0[i])),
                       jl)

    def make(T: float):
        cs = [quintic_coeffs(p0[k], v0[k], a0[k], target_p4[k], target_v4[k], 0.0, T) for k in range(4)]
        if extra:
            cs.append(quintic_coeffs(0.0, 0.0, 0.0, dxy, 0.0, 0.0, T))     # the horizontal distance
        return cs

    all_lims = lims + ([(vxy, axy, math.inf)] if extra else [])
    t_lo = max(_rest_to_rest_T(target_p4[k] - p0[k], *lims[k]) for k in range(4)) * 0.5
    for _attempt in range(6):
        try:
            T = _min_duration(make, all_lims, dt_s, t_lo)
            break
        except MotionError:
            # from a moving state beyond what the (new) limits allow, no quintic stays inside them:
            # let velocity and acceleration exceed them by the least factor that works
            all_lims = [(v * 1.25, a * 1.25, j) for v, a, j in all_lims]
    else:
        raise MotionError("quintic: no duration satisfies the limits")
    return QuinticSegment(make(T)[:4], [T] * 4, SegmentKind.LINEAR)


def quintic_brake(start: TrajectoryState, limits: MotionLimits, dt_s: float) -> QuinticSegment:
    """Each DoF to rest as soon as its limits allow, at the free end position that makes it a quartic."""
    p0, v0, a0 = start.p4(), start.v4(), start.a4()
    lims = _lims(brake_limits(start, limits), start)
    coeffs, durs = [], []
    for k in range(4):
        if abs(v0[k]) < 1e-12 and abs(a0[k]) < 1e-12:
            coeffs.append(np.array([p0[k], 0, 0, 0, 0, 0.0]))
            durs.append(0.0)
            continue

        def make(T: float, k=k):
            return [quintic_coeffs(p0[k], v0[k], a0[k], p0[k] + v0[k] * T / 2 + a0[k] * T * T / 12, 0.0, 0.0, T)]
        vl, al, jl = lims[k]
        t_lo = abs(v0[k]) / al
        T = _min_duration(make, [lims[k]], dt_s, t_lo)
        coeffs.append(make(T)[0])
        durs.append(T)
    return QuinticSegment(coeffs, durs, SegmentKind.BRAKE)


class Quintic1D:
    """Rest-to-rest quintic of arc length 0 → length (the arc profile of the quintic engine)."""

    def __init__(self, length_m: float, v: float, a: float, j: float, dt_s: float):
        self.length_m = length_m
        T = _rest_to_rest_T(length_m, v, a, j)
        self.duration_s = max(1, math.ceil(T / dt_s - 1e-9)) * dt_s
        self.c = quintic_coeffs(0.0, 0.0, 0.0, length_m, 0.0, 0.0, self.duration_s)
        self.dc = _deriv(self.c)
        self.ddc = _deriv(self.dc)

    def at(self, t_s: float):
        t = min(max(t_s, 0.0), self.duration_s)
        pv = np.polynomial.polynomial.polyval
        return float(pv(t, self.c)), float(pv(t, self.dc)), float(pv(t, self.ddc))


class QuinticEngine:
    """``planner.segments.TrajectoryEngine`` on quintic polynomials."""

    name = "quintic"

    def linear(self, start: TrajectoryState, target_p4: Sequence[float], target_v4: Sequence[float],
               limits: MotionLimits, dt_s: float, *, xy_split: bool = False) -> QuinticSegment:
        return quintic_linear(start, target_p4, target_v4, limits, dt_s, xy_split=xy_split)

    def brake(self, start: TrajectoryState, limits: MotionLimits, dt_s: float) -> QuinticSegment:
        return quintic_brake(start, limits, dt_s)

    def profile_1d(self, length_m: float, v: float, a: float, j: float, dt_s: float) -> Quintic1D:
        return Quintic1D(length_m, v, a, j, dt_s)
