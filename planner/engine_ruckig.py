"""The ruckig trajectory engine: time-optimal jerk-limited segments (ruckig, community edition).

For: ``planner.trajectory.TrajectoryGenerator`` (``engine="ruckig"``, the default).
Consumes: a start ``TrajectoryState``, a 4-D target (north, east, down, yaw) with its velocity, and
``MotionLimits``.  Produces: segments with ``at(t) -> (p4, v4, a4)`` and ``duration_s`` (multiples of
``dt_s``: ruckig's discrete durations), a brake (velocity control to rest), and a 1-D arc-length profile.
The community version has one target per calculation; the generator chains targets.

Reference: Berscheid & Kröger 2021, "Jerk-limited Real-time Trajectory Generation with Arbitrary Target
States" (ruckig).
"""

from __future__ import annotations

import math
from typing import Sequence

import numpy as np
from ruckig import (ControlInterface, DurationDiscretization, InputParameter, Result, Ruckig,
                    RuckigError, Synchronization, Trajectory)

from planner.motion_types import MotionError, MotionLimits, SegmentKind, TrajectoryState
from planner.segments import brake_limits, split_shares


class RuckigSegment:
    """A 4-DoF ruckig trajectory from a state to a target (position control) or to rest (velocity)."""

    def __init__(self, traj: Trajectory, kind: SegmentKind):
        self.traj = traj
        self.kind = kind
        self.duration_s = float(traj.duration)

    def at(self, t_s: float):
        p, v, a = self.traj.at_time(min(max(t_s, 0.0), self.duration_s))
        return list(p), list(v), list(a)


def _input(start: TrajectoryState, limits: MotionLimits) -> InputParameter:
    inp = InputParameter(4)
    inp.current_position = start.p4()
    inp.current_velocity = start.v4()
    inp.current_acceleration = start.a4()
    inp.max_velocity = limits.vel4
    inp.max_acceleration = limits.acc4
    inp.max_jerk = limits.jerk4
    inp.duration_discretization = DurationDiscretization.Discrete
    return inp


def _calc(inp: InputParameter, dt_s: float) -> Trajectory:
    traj = Trajectory(4)
    try:
        res = Ruckig(4, dt_s).calculate(inp, traj)
    except RuckigError as exc:
        raise MotionError(f"trajectory calculation failed: {str(exc).splitlines()[0]}") from None
    except ValueError as exc:   # a result code the binding has no name for (e.g. -101: duration too long)
        raise MotionError(f"trajectory calculation failed: ruckig result {exc}") from None
    if res not in (Result.Working, Result.Finished):
        raise MotionError(f"trajectory calculation failed: {res}")
    return traj


def ruckig_linear(start: TrajectoryState, target_p4: Sequence[float], target_v4: Sequence[float],
                  limits: MotionLimits, dt_s: float, *, xy_split: bool = False) -> RuckigSegment:
    """A segment from ``start`` to the target state.  Rest to rest: the straight line, within the
    per-axis limits and the horizontal norms.  Otherwise per-axis limits (horizontal ones capped at the
    norms, or with ``xy_split`` at shares of them along the leg, ``planner.segments.split_shares``, which
    guarantees the norms)."""
    inp = _input(start, limits)
    inp.target_position = list(target_p4)
    inp.target_velocity = list(target_v4)
    inp.target_acceleration = [0.0] * 4
    inp.synchronization = Synchronization.Phase
    vxy, axy = limits.horizontal_norm_caps()
    # (a measured start state that is only jittering, mm/s, counts as at rest)
    at_rest = (max(map(abs, start.vel_ned_m_s + start.acc_ned_m_s2)) < 1e-3
               and max(abs(x) for x in target_v4[:3]) < 1e-12)
    d = np.asarray(target_p4[:3]) - np.asarray(start.pos_ned_m)
    if at_rest and np.linalg.norm(d) > 1e-9:
        # rest to rest: limits proportional to the displacement, so phase synchronization is always
        # possible and the path is the straight line (each axis within its own limit, and the
        # horizontal speed and acceleration within their norms)
        ad = np.abs(d)
        dxy = math.hypot(d[0], d[1])
        mv = ad > 1e-9 * np.linalg.norm(d)
        for name, lim, norm in (("max_velocity", limits.max_vel_ned_m_s, vxy),
                                ("max_acceleration", limits.max_acc_ned_m_s2, axy),
                                ("max_jerk", limits.max_jerk_ned_m_s3, math.inf)):
            k = min(lim[i] / ad[i] for i in range(3) if mv[i])
            if dxy > 1e-12 and math.isfinite(norm):
                k = min(k, norm / dxy)
            cur = getattr(inp, name)
            setattr(inp, name, [k * ad[i] if mv[i] else lim[i] for i in range(3)] + [cur[3]])
    elif math.isfinite(vxy) or math.isfinite(axy):
        # 1 % under the norm: room for peaks between samples; or the norm split along the leg
        f = split_shares(float(d[0]), float(d[1])) if xy_split else (0.99, 0.99)
        v = list(inp.max_velocity)
        a = list(inp.max_acceleration)
        for i in (0, 1):
            v[i] = min(v[i], vxy * f[i])
            a[i] = min(a[i], axy * f[i])
        inp.max_velocity, inp.max_acceleration = v, a
    return RuckigSegment(_calc(inp, dt_s), SegmentKind.LINEAR)


def ruckig_brake(start: TrajectoryState, limits: MotionLimits, dt_s: float) -> RuckigSegment:
    inp = _input(start, brake_limits(start, limits))
    inp.control_interface = ControlInterface.Velocity
    inp.target_velocity = [0.0] * 4
    inp.target_acceleration = [0.0] * 4
    inp.synchronization = Synchronization.No   # each axis stops as fast as it can
    inp.duration_discretization = DurationDiscretization.Continuous   # (discrete would re-synchronize)
    return RuckigSegment(_calc(inp, dt_s), SegmentKind.BRAKE)


class Ruckig1D:
    """Rest-to-rest 1-D jerk-limited profile of arc length (0 → length)."""

    def __init__(self, length_m: float, v: float, a: float, j: float, dt_s: float):
        inp = InputParameter(1)
        inp.current_position, inp.current_velocity, inp.current_acceleration = [0.0], [0.0], [0.0]
        inp.target_position, inp.target_velocity, inp.target_acceleration = [length_m], [0.0], [0.0]
        inp.max_velocity, inp.max_acceleration, inp.max_jerk = [v], [a], [j]
        inp.duration_discretization = DurationDiscretization.Discrete
        self.traj = Trajectory(1)
        try:
            res = Ruckig(1, dt_s).calculate(inp, self.traj)
        except RuckigError as exc:
            raise MotionError(f"arc profile failed: {str(exc).splitlines()[0]}") from None
        if res not in (Result.Working, Result.Finished):
            raise MotionError(f"arc profile failed: {res}")
        self.duration_s = float(self.traj.duration)

    def at(self, t_s: float):
        p, v, a = self.traj.at_time(min(max(t_s, 0.0), self.duration_s))
        return p[0], v[0], a[0]



class RuckigEngine:
    """``planner.segments.TrajectoryEngine`` on ruckig."""

    name = "ruckig"

    def linear(self, start: TrajectoryState, target_p4: Sequence[float], target_v4: Sequence[float],
               limits: MotionLimits, dt_s: float, *, xy_split: bool = False) -> RuckigSegment:
        return ruckig_linear(start, target_p4, target_v4, limits, dt_s, xy_split=xy_split)

    def brake(self, start: TrajectoryState, limits: MotionLimits, dt_s: float) -> RuckigSegment:
        return ruckig_brake(start, limits, dt_s)

    def profile_1d(self, length_m: float, v: float, a: float, j: float, dt_s: float) -> Ruckig1D:
        return Ruckig1D(length_m, v, a, j, dt_s)
