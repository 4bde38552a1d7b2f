"""A jerk-limited velocity follower: the reference for teleoperation (and any velocity-commanded motion).

What it is for: an operator (``asv op teleop``, a joystick over zenoh) commands velocities; the Primitive
Supervisor still streams a full reference — position, velocity and acceleration feed-forward, yaw — within the
active controller profile, so the autopilot tracks it to the profile's e_max.  ``VelocityFollower`` turns a target
velocity (NED) and yaw rate into that reference with ruckig's velocity interface (Berscheid & Kröger 2021,
"Jerk-limited real-time trajectory generation with arbitrary target states"), one ``update()`` per control cycle.

It offers the part of ``TrajectoryGenerator``'s interface the supervisor's execution uses (``update``, ``state``,
``time_s``, ``remaining_s``, ``done``, ``brake``, ``limits``, ``sample_at``): ``done`` is true only once it has
been told to stop (``brake``) and has come to rest.  Targets beyond the profile are clipped to it (horizontal
speed as a norm, as PX4 limits it).  Pure: time is the count of ``dt_s`` steps.
"""

from __future__ import annotations

import math

import numpy as np
import ruckig

from planner.motion_types import MotionError, MotionLimits, SegmentKind, TrajectorySample, TrajectoryState


class VelocityFollower:
    def __init__(self, limits: MotionLimits, dt_s: float, *, start: TrajectoryState):
        if not (isinstance(dt_s, (int, float)) and math.isfinite(dt_s) and 0 < dt_s <= 0.5):
            raise MotionError(f"dt_s must be in (0, 0.5] s, got {dt_s!r}")
        self.limits = limits
        self.dt_s = float(dt_s)
        self._otg = ruckig.Ruckig(4, self.dt_s)
        self._inp = ruckig.InputParameter(4)
        self._out = ruckig.OutputParameter(4)
        self._inp.control_interface = ruckig.ControlInterface.Velocity
        self._inp.current_position = [*start.pos_ned_m, start.yaw_rad]
        self._inp.current_velocity = [*start.vel_ned_m_s, start.yaw_rate_rad_s]
        self._inp.current_acceleration = [*start.acc_ned_m_s2, start.yaw_acc_rad_s2]
        self._inp.max_velocity = limits.vel4
        self._inp.max_acceleration = limits.acc4
        self._inp.max_jerk = [*limits.max_jerk_ned_m_s3, limits.yaw_max_jerk_rad_s3]
        self._inp.target_velocity = [0.0, 0.0, 0.0, 0.0]
        self._inp.target_acceleration = [0.0, 0.0, 0.0, 0.0]
        self._state = TrajectoryState(tuple(start.pos_ned_m), tuple(start.vel_ned_m_s), tuple(start.acc_ned_m_s2),
                                      float(start.yaw_rad), float(start.yaw_rate_rad_s))
        self._t = 0.0
        self._stopping = False
        self.target_vel_ned_m_s: tuple[float, float, float] = (0.0, 0.0, 0.0)
        self.target_yaw_rate_rad_s = 0.0
        self.targets_set = 0

    # ------------------------------------------------------------------ commands

    def clip(self, vel_ned_m_s, yaw_rate_rad_s: float) -> tuple[tuple[float, float, float], float]:
        """The target within the profile: per axis, the horizontal speed as a norm, the yaw rate."""
        v = np.asarray(vel_ned_m_s, dtype=float).reshape(3)
        if not np.all(np.isfinite(v)) or not math.isfinite(yaw_rate_rad_s):
            raise MotionError(f"velocity command must be finite, got {list(v)} / {yaw_rate_rad_s}")
        lim = np.asarray(self.limits.max_vel_ned_m_s)
        v = np.clip(v, -lim, lim)
        vxy = float(np.hypot(v[0], v[1]))
        cap = self.limits.max_speed_xy_m_s
        if cap is not None and vxy > cap:
            v[:2] *= cap / vxy
        r = max(-self.limits.yaw_max_rate_rad_s, min(self.limits.yaw_max_rate_rad_s, float(yaw_rate_rad_s)))
        return (float(v[0]), float(v[1]), float(v[2])), r

    def set_target(self, vel_ned_m_s, yaw_rate_rad_s: float = 0.0) -> None:
        """Follow this velocity from now on (clipped to the profile).  Ignored once stopping."""
        if self._stopping:
            return
        v, r = self.clip(vel_ned_m_s, yaw_rate_rad_s)
        self.target_vel_ned_m_s, self.target_yaw_rate_rad_s = v, r
        self._inp.target_velocity = [*v, r]
        self.targets_set += 1

    def brake(self) -> None:
        """Come to rest (jerk-limited) and stay there; ``done`` once at rest."""
        self._stopping = True
        self.target_vel_ned_m_s, self.target_yaw_rate_rad_s = (0.0, 0.0, 0.0), 0.0
        self._inp.target_velocity = [0.0, 0.0, 0.0, 0.0]

    # ------------------------------------------------------------------ the generator interface

    def update(self) -> TrajectorySample:
        res = self._otg.update(self._inp, self._out)
        if res not in (ruckig.Result.Working, ruckig.Result.Finished):
            raise MotionError(f"velocity follower: ruckig {res}")
        o = self._out
        p, v, a = list(o.new_position), list(o.new_velocity), list(o.new_acceleration)
        o.pass_to_input(self._inp)
        self._t += self.dt_s
        self._state = TrajectoryState((p[0], p[1], p[2]), (v[0], v[1], v[2]), (a[0], a[1], a[2]),
                                      math.remainder(p[3], 2 * math.pi), v[3], a[3])
        return TrajectorySample(self._t, self._state.pos_ned_m, self._state.vel_ned_m_s, self._state.acc_ned_m_s2,
                                self._state.yaw_rad, self._state.yaw_rate_rad_s, 0, SegmentKind.HOLD, self.done)

    @property
    def state(self) -> TrajectoryState:
        return self._state

    @property
    def time_s(self) -> float:
        return self._t

    @property
    def remaining_s(self) -> float:
        """Open-ended until told to stop; then the time the brake still needs (an estimate)."""
        if not self._stopping:
            return math.inf
        v = np.abs(np.asarray(self._state.vel_ned_m_s))
        a = np.asarray(self.limits.max_acc_ned_m_s2)
        return float(np.max(v / a)) + 0.5

    @property
    def done(self) -> bool:
        if not self._stopping:
            return False
        s = self._state
        return max(map(abs, s.vel_ned_m_s)) < 1e-3 and max(map(abs, s.acc_ned_m_s2)) < 1e-3 and \
            abs(s.yaw_rate_rad_s) < 1e-3

    def sample_at(self, t_s: float) -> TrajectorySample:
        s = self._state
        return TrajectorySample(t_s, s.pos_ned_m, s.vel_ned_m_s, s.acc_ned_m_s2, s.yaw_rad, s.yaw_rate_rad_s, 0,
                                SegmentKind.HOLD, self.done)

    def set_waypoints(self, items) -> None:
        raise MotionError("a velocity-commanded flight takes velocities, not waypoints")

    def append(self, items) -> None:
        raise MotionError("a velocity-commanded flight takes velocities, not waypoints")


__all__ = ["VelocityFollower"]
