"""Jerk-limited, online and incremental trajectories for the Primitive Supervisor: the generator.

For: turning motion primitives (waypoints to fly through, circular arcs, brake) into a reference that is
continuous up to acceleration and bounded in |v|, |a|, |j| per NED axis and for yaw by the active
controller profile, sampled every control cycle.

Consumes: ``MotionLimits`` (from the Control Manager), waypoints (``Waypoint``), arcs (``ArcPath`` from
``planner.primitives``), the control period ``dt_s``; optionally a geofence (min/max NED corners).
Produces: one ``TrajectorySample`` per ``update()`` (position, velocity, acceleration feed-forward, yaw,
yaw rate), segment summaries, and ``BrakeBound`` for a brake.

How (the seed's "Motion Planning": smooth to acceleration, bounded, online and incremental):
- The trajectory is a sequence of *committed segments*, each a time-optimal jerk-limited profile
  (ruckig, community edition: one target per calculation, so targets are chained here).  A waypoint
  followed by another is passed through with a non-zero velocity along the corner's bisector; its speed
  is chosen so the path stays within ``limits.path_tolerance_m`` of the straight legs (checked on the
  computed segment, halved until it holds), and so the next leg can still stop in tolerance.
- Online: ``set_waypoints`` / ``set_limits`` / ``brake`` recompute from the reference's current state (the
  last sample handed out), so there is never a setpoint jump.  Incremental: ``append`` only rebuilds the
  last segment — the one arriving at rest at the old last waypoint — from the current state if it is
  already running, so no sample already handed out changes.
- Arcs follow the circle exactly: a 1-D jerk-limited profile of arc length with speed bounded by the
  centripetal acceleration (and by the yaw rate when yaw turns along the arc).
- Brake: ruckig velocity control to zero velocity and acceleration (the fastest stop within the limits),
  with an analytic bound (``brake_bound``).
- Durations are multiples of ``dt_s`` (ruckig's discrete durations), so segment ends fall on samples.
- Horizontal norms (PX4 limits horizontal speed and acceleration as norms: ``MotionLimits.max_speed_xy_m_s``
  / ``max_acc_xy_m_s2``): exact on straight legs from rest (limits proportional to the displacement),
  on arcs and brakes; corners are checked on the control grid.  A replan, append or limit change from a
  moving, accelerating state keeps the per-axis limits exactly and the norms within sqrt(2) during the
  jerk-limited transient.

Rooms: this module chains segments (the generator); the engines that compute one segment live beside
it: ``planner.engine_ruckig`` (the default) and the seed's quintic polynomials in ``planner.polynomial``
(``TrajectoryGenerator(..., engine="quintic")``; ``asv bench motion`` compares the two); what both share
(arcs, brake limits and the analytic brake bound, checks) is in ``planner.segments``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Sequence

import numpy as np

from asv_common.mathx import wrap_pi
from planner.engine_ruckig import RuckigEngine
from planner.motion_types import (ArcPath, BrakeBound, GeneratorStatus, MotionError, MotionLimits,
                                  SegmentInfo, SegmentKind, TrajectorySample, TrajectoryState, Waypoint)
from planner.polynomial import QuinticEngine
from planner.segments import (ArcSegment, Segment, TrajectoryEngine, arc_speed_limits, backtrack_from_leg,
                              brake_bound, deviation_from_leg, horizontal_norm_ok)

__all__ = ["ENGINES", "TrajectoryGenerator", "brake_bound", "pass_through_speed_candidate"]

ENGINES: dict[str, type] = {"ruckig": RuckigEngine, "quintic": QuinticEngine}


def _unit(v: np.ndarray) -> np.ndarray | None:
    n = float(np.linalg.norm(v))
    return None if n < 1e-9 else v / n


def pass_through_speed_candidate(prev: np.ndarray, wp: np.ndarray, nxt: np.ndarray,
                                 limits: MotionLimits) -> np.ndarray:
    """First guess of the velocity at a pass-through waypoint: along the bisector of the corner, as fast
    as the per-axis limits, the legs' lengths and the corner tolerance allow."""
    d_in, d_out = _unit(wp - prev), _unit(nxt - wp)
    if d_in is None or d_out is None:
        return np.zeros(3)
    b = _unit(d_in + d_out)
    if b is None:
        return np.zeros(3)
    cos_t = float(np.clip(np.dot(d_in, d_out), -1.0, 1.0))
    half = math.acos(cos_t) / 2.0
    vmax = np.asarray(limits.max_vel_ned_m_s)
    amin = min(limits.max_acc_ned_m_s2)
    s = min(0.95 * vmax[k] / abs(b[k]) for k in range(3) if abs(b[k]) > 1e-9)
    vxy, _axy = limits.horizontal_norm_caps()
    bxy = math.hypot(b[0], b[1])
    if bxy > 1e-9 and math.isfinite(vxy):
        s = min(s, 0.95 * vxy / bxy)
    s = min(s, 0.8 * math.sqrt(2 * amin * min(np.linalg.norm(wp - prev), np.linalg.norm(nxt - wp))))
    if math.sin(half) > 1e-6:
        s = min(s, math.sqrt(2 * amin * limits.path_tolerance_m) / math.sin(half))
    if half > math.radians(60):          # sharp corner: stop there
        return np.zeros(3)
    return s * b



# ----------------------------------------------------------------------------------------------- specs

@dataclass(frozen=True, slots=True)
class _LinearSpec:
    target_p4: tuple[float, float, float, float]


@dataclass(frozen=True, slots=True)
class _ArcSpec:
    arc: ArcPath


@dataclass(slots=True)
class _Committed:
    seg: Segment
    start_s: float
    start: TrajectoryState
    spec: object | None            # None for a brake
    deviation_m: float = 0.0


class TrajectoryGenerator:
    """Online, incremental trajectory over committed segments, sampled every ``dt_s``.

    ``update()`` advances the reference by one cycle and returns the new sample.  The reference is
    fed forward from its own state (never from the measured vehicle state, which would make the
    setpoints jump with the tracking error); ``reset(state)`` starts it from a measured state.
    """

    def __init__(self, limits: MotionLimits, dt_s: float, *, start: TrajectoryState | None = None,
                 engine: str = "ruckig", geofence_ned_m: tuple[Sequence[float], Sequence[float]] | None = None):
        if not isinstance(limits, MotionLimits):
            raise MotionError(f"limits: expected MotionLimits, got {type(limits).__name__}")
        try:
            dt_s = float(dt_s)
        except (TypeError, ValueError):
            raise MotionError(f"dt_s: expected a number, got {dt_s!r}") from None
        if not math.isfinite(dt_s) or not 1e-4 <= dt_s <= 1.0:
            raise MotionError(f"dt_s: must be in [0.0001, 1] s, got {dt_s}")
        if engine not in ENGINES:
            raise MotionError(f"engine: {engine!r} is not one of {list(ENGINES)}")
        self.limits = limits
        self.dt_s = dt_s
        self.engine = engine
        self._engine: TrajectoryEngine = ENGINES[engine]()
        self._fence = None
        if geofence_ned_m is not None:
            lo = np.asarray(geofence_ned_m[0], dtype=float)
            hi = np.asarray(geofence_ned_m[1], dtype=float)
            if lo.shape != (3,) or hi.shape != (3,) or not np.all(np.isfinite(lo)) or not np.all(lo < hi):
                raise MotionError(f"geofence_ned_m: expected (min, max) corners with min < max, got {geofence_ned_m}")
            self._fence = (lo, hi)
        self._step = 0
        self._state = start if start is not None else TrajectoryState((0.0, 0.0, 0.0))
        self._segs: list[_Committed] = []
        self._cursor = 0
        self.segments_committed = 0

    # ------------------------------------------------------------------ state
    @property
    def time_s(self) -> float:
        return self._step * self.dt_s

    @property
    def state(self) -> TrajectoryState:
        """The reference's current state (the last sample handed out)."""
        return self._state

    @property
    def status(self) -> GeneratorStatus:
        if not self._segs or self.time_s >= self._end_time() - 1e-9:
            return GeneratorStatus.FINISHED
        if self._segs[-1].spec is None:
            return GeneratorStatus.BRAKING
        return GeneratorStatus.WORKING

    @property
    def done(self) -> bool:
        return self.status is GeneratorStatus.FINISHED

    @property
    def remaining_s(self) -> float:
        return max(0.0, self._end_time() - self.time_s)

    def segment_infos(self) -> list[SegmentInfo]:
        out = []
        for c in self._segs:
            p, v, a = c.seg.at(c.seg.duration_s)
            out.append(SegmentInfo(c.seg.kind, c.start_s, c.seg.duration_s, c.start,
                                   TrajectoryState.from4(p, v, a), c.deviation_m))
        return out

    def _end_time(self) -> float:
        if not self._segs:
            return 0.0
        last = self._segs[-1]
        return last.start_s + last.seg.duration_s

    def reset(self, state: TrajectoryState) -> None:
        """Drop everything and start the reference from ``state`` (e.g. the measured vehicle state)."""
        if not isinstance(state, TrajectoryState):
            raise MotionError(f"state: expected TrajectoryState, got {type(state).__name__}")
        self._segs.clear()
        self._state = state

    # --------------------------------------------------------------- validation
    def _check_point(self, name: str, p) -> np.ndarray:
        arr = np.asarray(p, dtype=float)
        if arr.shape != (3,) or not np.all(np.isfinite(arr)):
            raise MotionError(f"{name}: expected 3 finite numbers (NED m), got {p!r}")
        if self._fence is not None and (np.any(arr < self._fence[0] - 1e-9) or np.any(arr > self._fence[1] + 1e-9)):
            raise MotionError(f"{name}: {tuple(arr)} is outside the geofence "
                              f"{tuple(self._fence[0])} .. {tuple(self._fence[1])}")
        return arr

    def _specs_from(self, items: Sequence, last_yaw: float) -> list:
        if isinstance(items, (Waypoint, ArcPath)):
            items = [items]
        specs: list = []
        yaw = last_yaw
        for i, it in enumerate(items):
            if isinstance(it, ArcPath):
                c = it.circle
                for k, th in enumerate(np.linspace(0.0, it.sweep_rad, 33)):
                    p = (np.asarray(c.center_ned_m) + c.radius_m * (math.cos(th) * np.asarray(c.u_ned)
                                                                     + math.sin(th) * np.asarray(c.w_ned)))
                    self._check_point(f"arc[{i}] point {k}", p)
                specs.append(_ArcSpec(it))
                yaw = it.yaw_end_rad
                continue
            if not isinstance(it, Waypoint):
                try:
                    it = Waypoint(tuple(it))
                except MotionError as exc:
                    raise MotionError(f"waypoint[{i}]: {exc}") from None
                except TypeError:
                    raise MotionError(f"waypoint[{i}]: expected a Waypoint or 3 numbers, got {it!r}") from None
            p = self._check_point(f"waypoint[{i}]", it.pos_ned_m)
            if it.yaw_rad is not None:
                yaw = yaw + wrap_pi(it.yaw_rad - yaw)
            specs.append(_LinearSpec((float(p[0]), float(p[1]), float(p[2]), yaw)))
        return specs

    # ------------------------------------------------------------------ building
    def _make_linear(self, start: TrajectoryState, target_p4, target_v4, limits: MotionLimits, *,
                     xy_split: bool = False) -> Segment:
        return self._engine.linear(start, target_p4, target_v4, limits, self.dt_s, xy_split=xy_split)

    def _make_brake(self, start: TrajectoryState) -> Segment:
        return self._engine.brake(start, self.limits, self.dt_s)

    def _make_arc(self, arc: ArcPath) -> Segment:
        v, a, j = arc_speed_limits(arc, self.limits)
        return ArcSegment(arc, self._engine.profile_1d(arc.length_m, v, a, j, self.dt_s))

    def _build(self, start: TrajectoryState, t0: float, specs: list) -> list[_Committed]:
        """Segments for ``specs`` from ``start`` at time ``t0``."""
        out: list[_Committed] = []
        cur = start
        t = t0
        lim = self.limits
        for i, spec in enumerate(specs):
            if isinstance(spec, _ArcSpec):
                arc = spec.arc
                c = arc.circle
                p0 = np.asarray(c.center_ned_m) + c.radius_m * np.asarray(c.u_ned)
                p0_4 = (p0[0], p0[1], p0[2], arc.yaw_start_rad)
                here = np.asarray(cur.pos_ned_m)
                moving = np.linalg.norm(cur.v4()) > 1e-9 or np.linalg.norm(cur.a4()) > 1e-9
                if moving or np.linalg.norm(here - p0) > 1e-6 or abs(cur.yaw_rad - arc.yaw_start_rad) > 1e-6:
                    seg = self._make_linear(cur, p0_4, [0.0] * 4, lim)
                    if not horizontal_norm_ok(seg, lim, self.dt_s):
                        seg = self._make_linear(cur, p0_4, [0.0] * 4, lim, xy_split=True)
                    out.append(_Committed(seg, t, cur, _LinearSpec(p0_4),
                                          deviation_from_leg(seg, here, p0)))
                    t += seg.duration_s
                    cur = TrajectoryState(tuple(p0), yaw_rad=arc.yaw_start_rad)
                seg = self._make_arc(arc)
                out.append(_Committed(seg, t, cur, spec))
                t += seg.duration_s
                p, v, a = seg.at(seg.duration_s)
                cur = TrajectoryState((p[0], p[1], p[2]), yaw_rad=p[3])   # arcs end at rest
                continue
            # linear: pass through with velocity if the next item is linear too
            nxt = specs[i + 1] if i + 1 < len(specs) else None
            here = np.asarray(cur.pos_ned_m)
            wp = np.asarray(spec.target_p4[:3])
            v_end = np.zeros(3)
            if isinstance(nxt, _LinearSpec):
                v_end = pass_through_speed_candidate(here, wp, np.asarray(nxt.target_p4[:3]), lim)
            seg, dev = self._linear_within_tolerance(cur, spec, nxt, v_end)
            out.append(_Committed(seg, t, cur, spec, dev))
            t += seg.duration_s
            p, v, a = seg.at(seg.duration_s)
            cur = TrajectoryState((p[0], p[1], p[2]), (v[0], v[1], v[2]), (a[0], a[1], a[2]), p[3], v[3], a[3])
        return out

    def _linear_within_tolerance(self, cur: TrajectoryState, spec: _LinearSpec, nxt, v_end: np.ndarray):
        """The segment to ``spec``: passing through with the largest fraction of ``v_end`` for which the
        path stays within tolerance of the leg (and does not go to and fro along it) and within the
        horizontal norms, and the next leg can still stop within tolerance.  Each fraction is tried with the
        horizontal per-axis caps at the norms, then (diagonal legs from a moving state, where those caps let
        the norm grow) with the norms split over the axes."""
        lim = self.limits
        here = np.asarray(cur.pos_ned_m)
        wp = np.asarray(spec.target_p4[:3])
        nxt_p = np.asarray(nxt.target_p4[:3]) if isinstance(nxt, _LinearSpec) else None
        tol = 0.9 * lim.path_tolerance_m      # margin for the path between the checked samples
        best = None
        scale = 1.0
        for _ in range(8):
            done = False
            for split in (False, True):
                v4 = [*(scale * v_end), 0.0]
                try:
                    seg = self._make_linear(cur, spec.target_p4, v4, lim, xy_split=split)
                except MotionError:       # e.g. a target velocity beyond the split caps
                    continue
                dev = deviation_from_leg(seg, here, wp)
                norm_ok = horizontal_norm_ok(seg, lim, self.dt_s)
                ok = dev <= tol and norm_ok and backtrack_from_leg(seg, here, wp) <= tol
                if ok and scale > 0 and nxt_p is not None:
                    # the next leg must still be able to stop within tolerance from this velocity
                    st = TrajectoryState(tuple(wp), tuple(scale * v_end), yaw_rad=spec.target_p4[3])
                    ok = False
                    for nsplit in (False, True):
                        try:
                            trial = self._make_linear(st, nxt.target_p4, [0.0] * 4, lim, xy_split=nsplit)
                        except MotionError:
                            continue
                        if (deviation_from_leg(trial, wp, nxt_p) <= tol
                                and horizontal_norm_ok(trial, lim, self.dt_s)):
                            ok = True
                            break
                if norm_ok and (best is None or dev < best[1]):
                    best = (seg, dev)
                if ok:
                    return seg, dev
                done = scale == 0.0
            if done or scale == 0.0:
                break
            scale = scale * 0.5 if scale > 0.1 else 0.0
        if best is None:      # no candidate kept the horizontal norms: split them over the axes, to rest
            seg = self._make_linear(cur, spec.target_p4, [0.0] * 4, lim, xy_split=True)
            best = (seg, deviation_from_leg(seg, here, wp))
        return best

    def _rebuild_from_now(self, specs: list) -> None:
        """Replace every segment after the current instant with ``specs`` built from the current state."""
        t0 = self.time_s
        self._segs = [c for c in self._segs if c.start_s + c.seg.duration_s <= t0 + 1e-9]
        self._segs = self._segs[-2:]
        new = self._build(self._state, t0, specs)
        self._segs.extend(new)
        self.segments_committed += len(new)

    def _pending_specs(self) -> tuple[int, list]:
        """Index of the first segment not finished at the current instant, and the specs from it."""
        t0 = self.time_s
        k = len(self._segs)
        for i, c in enumerate(self._segs):
            if c.start_s + c.seg.duration_s > t0 + 1e-9:
                k = i
                break
        return k, [c.spec for c in self._segs[k:] if c.spec is not None]

    # ------------------------------------------------------------------- API
    def validate(self, items: Sequence) -> None:
        """Check ``items`` (finite, inside the geofence, arcs inside too) without changing anything."""
        if not self._specs_from(items, self._state.yaw_rad):
            raise MotionError("waypoints: at least one is needed")

    def set_waypoints(self, items: Sequence) -> None:
        """Fly to (through) ``items`` — ``Waypoint``s, 3-tuples or ``ArcPath``s — from the current state,
        replacing whatever was planned (ReplanFlyLinearTo).  Validates everything before changing anything."""
        specs = self._specs_from(items, self._state.yaw_rad)
        if not specs:
            raise MotionError("waypoints: at least one is needed")
        self._rebuild_from_now(specs)

    def append(self, items: Sequence) -> None:
        """Add ``items`` after the last target.  Samples already handed out never change: only the final
        segment (arriving at rest) is rebuilt to pass through, from the current state if it is running."""
        if self._segs and self._segs[-1].spec is None and not self.done:
            raise MotionError("append: the trajectory is braking; set new waypoints after the stop")
        last_spec = self._segs[-1].spec if self._segs else None
        last_yaw = self._state.yaw_rad
        if isinstance(last_spec, _LinearSpec):
            last_yaw = last_spec.target_p4[3]
        elif isinstance(last_spec, _ArcSpec):
            last_yaw = last_spec.arc.yaw_end_rad
        new = self._specs_from(items, last_yaw)
        if not new:
            return
        if self.done:
            self._rebuild_from_now(new)
            return
        last = self._segs[-1]
        t0 = self.time_s
        if isinstance(last.spec, _LinearSpec) and isinstance(new[0], _LinearSpec):
            if last.start_s > t0 + 1e-9:
                # not started: rebuild it from its own start state with a pass-through end
                del self._segs[-1]
                built = self._build(last.start, last.start_s, [last.spec] + new)
            else:
                del self._segs[-1]
                built = self._build(self._state, t0, [last.spec] + new)
        else:
            end = self._end_time()
            p, v, a = last.seg.at(last.seg.duration_s)
            built = self._build(TrajectoryState((p[0], p[1], p[2]), yaw_rad=p[3]), end, new)
        self._segs.extend(built)
        self.segments_committed += len(built)

    def set_limits(self, limits: MotionLimits) -> None:
        """Switch limits in flight (a profile change): the rest of the plan is rebuilt from the current
        state under the new limits — no jump in the reference."""
        if not isinstance(limits, MotionLimits):
            raise MotionError(f"limits: expected MotionLimits, got {type(limits).__name__}")
        k, specs = self._pending_specs()
        braking = self._segs and self._segs[-1].spec is None and not self.done
        self.limits = limits
        if braking:
            self._segs = self._segs[:k] if k < len(self._segs) else self._segs
            self._rebuild_from_now([])
            seg = self._make_brake(self._state)
            self._segs.append(_Committed(seg, self.time_s, self._state, None))
        elif specs:
            self._rebuild_from_now(specs)

    def brake(self) -> BrakeBound:
        """Stop as fast as the limits allow, from the current state.  Returns the analytic bound."""
        bound = brake_bound(self._state, self.limits)
        self._rebuild_from_now([])
        seg = self._make_brake(self._state)
        self._segs.append(_Committed(seg, self.time_s, self._state, None))
        self.segments_committed += 1
        return bound

    def _eval(self, t_s: float) -> tuple[TrajectorySample, float]:
        if not self._segs or t_s < self._segs[0].start_s - 1e-12:
            st = self._state
            return (TrajectorySample(t_s, st.pos_ned_m, st.vel_ned_m_s, st.acc_ned_m_s2, st.yaw_rad,
                                     st.yaw_rate_rad_s, 0, SegmentKind.HOLD, True), 0.0)
        n = len(self._segs)
        idx = n - 1
        start = self._cursor if self._cursor < n and self._segs[self._cursor].start_s <= t_s else 0
        for i in range(start, n):
            c = self._segs[i]
            if t_s < c.start_s + c.seg.duration_s - 1e-12:
                idx = i
                break
        self._cursor = idx
        c = self._segs[idx]
        local = t_s - c.start_s
        end = idx == n - 1 and local >= c.seg.duration_s - 1e-12
        p, v, a = c.seg.at(local)
        if end:
            v = [0.0] * 4
            a = [0.0] * 4
        return (TrajectorySample(t_s, (p[0], p[1], p[2]), (v[0], v[1], v[2]), (a[0], a[1], a[2]), p[3], v[3],
                                 self.segments_committed - n + idx, SegmentKind.HOLD if end else c.seg.kind,
                                 end), a[3])

    def sample_at(self, t_s: float) -> TrajectorySample:
        """The reference at time ``t_s`` per the current plan (pure; does not advance)."""
        return self._eval(t_s)[0]

    def update(self, current: TrajectoryState | None = None) -> TrajectorySample:
        """Advance one cycle and return the new reference sample.

        ``current`` (optional) is accepted for the contract's signature; the reference does not follow
        the measured state (use ``reset`` for that) so that tracking errors never jump the setpoints.
        """
        self._step += 1
        s, yaw_acc = self._eval(self.time_s)
        self._state = TrajectoryState(s.pos_ned_m, s.vel_ned_m_s, s.acc_ned_m_s2, s.yaw_rad, s.yaw_rate_rad_s,
                                      yaw_acc)
        return s
