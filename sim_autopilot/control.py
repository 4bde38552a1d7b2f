"""Cascaded multicopter control for the simulated autopilot, after PX4's mc_pos_control,
mc_att_control and mc_rate_control, as pure classes stepped with an explicit dt.

What it is for: turning a ``FlightCommand`` (position / velocity / acceleration / yaw set-points, or an
attitude + thrust) into four motor throttles, within the limits of the active controller profile (the
seed's Control Manager table: AIRobots, "Integrated Planning and Execution for an Aerial Service
Vehicle"; configs/profiles.yaml).

Chain (each a class below):
  ``SetpointShaper``  jerk-limited smoothing of raw set-points (ruckig, per axis + yaw) within the
                      profile's velocity / acceleration / jerk limits, so a position step is approached
                      within the limits; limits change smoothly when the profile changes (bumpless);
  ``PositionControl`` position P -> velocity PID (acceleration feed-forward, derivative on measurement,
                      anti-windup) -> thrust vector -> attitude set-point (tilt-limited);
  ``AttitudeControl`` quaternion attitude P with reduced-attitude priority (PX4 AttitudeControl);
  ``RateControl``     body-rate PID -> angular acceleration -> torque (inertia);
  ``Mixer``           collective thrust + torques -> four rotor thrusts -> throttles (inverse of the
                      rotor thrust curve), roll/pitch prioritized over yaw on saturation.

Consumes: vehicle state as plain tuples (local NED metres, body FRD rad/s), ``ControlLimits``.
Produces: ``MotorOutput`` (throttles 0..1 in the airframe's rotor order, collective thrust).
Frames: local NED, body FRD; quaternions w, x, y, z rotating body -> NED.  No I/O, no clock.
"""

from __future__ import annotations

import bisect
import functools
import math
from dataclasses import dataclass

import ruckig

from asv_common.mathx import quat_conj, quat_from_two_vectors, quat_mul, quat_normalize, quat_rotate, wrap_pi
from asv_common.profiles import ControllerProfile

G_M_S2 = 9.80665
Vec3 = tuple[float, float, float]
Quat = tuple[float, float, float, float]


def _clip(v: float, lo: float, hi: float) -> float:
    return lo if v < lo else hi if v > hi else v


def _finite(*vals) -> bool:
    return all(math.isfinite(v) for v in vals)


@functools.lru_cache(maxsize=8)
def _thrust_column(curve: tuple[tuple[float, float], ...]) -> tuple[float, ...]:
    return tuple(t for _u, t in curve)


# ---------------------------------------------------------------------------------------------------
# limits and gains

@dataclass(frozen=True, slots=True)
class ControlLimits:
    """Set-point limits the shaper and the position loop honour (from a ``ControllerProfile``)."""

    max_vel_m_s: Vec3
    max_acc_m_s2: Vec3
    max_jerk_m_s3: Vec3
    yaw_max_rate_rad_s: float
    yaw_max_acc_rad_s2: float
    yaw_max_jerk_rad_s3: float
    e_max_m: float = 0.25

    @staticmethod
    def from_profile(p: ControllerProfile) -> "ControlLimits":
        return ControlLimits(tuple(p.max_vel_m_s), tuple(p.max_acc_m_s2), tuple(p.max_jerk_m_s3),
                             p.yaw_max_rate_rad_s, p.yaw_max_acc_rad_s2, p.yaw_max_jerk_rad_s3, p.e_max_m)

    def as_list(self) -> list[float]:
        return [*self.max_vel_m_s, *self.max_acc_m_s2, *self.max_jerk_m_s3, self.yaw_max_rate_rad_s,
                self.yaw_max_acc_rad_s2, self.yaw_max_jerk_rad_s3, self.e_max_m]

    @staticmethod
    def from_list(v: list[float]) -> "ControlLimits":
        return ControlLimits(tuple(v[0:3]), tuple(v[3:6]), tuple(v[6:9]), v[9], v[10], v[11], v[12])


@dataclass(frozen=True, slots=True)
class PositionGains:
    """PX4-like gains (MPC_XY_P, MPC_XY_VEL_P_ACC, ... in SI units)."""

    pos_p_xy_1_s: float = 0.95
    pos_p_z_1_s: float = 1.0
    vel_p_xy_1_s: float = 1.8
    vel_i_xy_1_s2: float = 0.4
    vel_d_xy: float = 0.2
    vel_p_z_1_s: float = 4.0
    vel_i_z_1_s2: float = 2.0
    vel_d_z: float = 0.0
    vel_int_max_m_s2: float = 3.0     # anti-windup clamp on the integral term
    tilt_max_rad: float = math.radians(35.0)
    thrust_min_n: float = 1.0         # never command less collective than this in flight


@dataclass(frozen=True, slots=True)
class AttitudeGains:
    roll_p_1_s: float = 4.5
    pitch_p_1_s: float = 4.5
    yaw_p_1_s: float = 2.8
    max_rate_rp_rad_s: float = math.radians(220.0)
    max_rate_yaw_rad_s: float = math.radians(200.0)


@dataclass(frozen=True, slots=True)
class RateGains:
    """Rate PID in angular acceleration units: alpha_sp = P*e + I*int(e) - D*d(rate)/dt."""

    p_1_s: Vec3 = (16.0, 16.0, 8.0)
    i_1_s2: Vec3 = (8.0, 8.0, 4.0)
    d: Vec3 = (0.25, 0.25, 0.0)
    int_max_rad_s2: Vec3 = (10.0, 10.0, 5.0)


@dataclass(frozen=True, slots=True)
class Airframe:
    """Geometry and rotor model the mixer inverts (sim_autopilot/dynamics.py measures it)."""

    mass_kg: float
    inertia_kg_m2: Vec3
    rotor_xy_m: tuple[tuple[float, float], ...]     # body FRD (forward, right) of each rotor
    rotor_yaw_sense: tuple[float, ...]              # +1 / -1: sign of yaw torque per unit thrust
    yaw_torque_per_thrust_m: float                  # reaction torque / thrust
    thrust_curve: tuple[tuple[float, float], ...]   # (throttle 0..1, static thrust N per rotor)
    idle_throttle: float = 0.05

    def thrust_at(self, throttle: float) -> float:
        c = self.thrust_curve
        u = _clip(throttle, 0.0, 1.0)
        i = min(max(bisect.bisect_left([p[0] for p in c], u), 1), len(c) - 1)
        (u0, t0), (u1, t1) = c[i - 1], c[i]
        return t0 + (t1 - t0) * (u - u0) / (u1 - u0)

    def throttle_for(self, thrust_n: float) -> float:
        """Inverse of the thrust curve (clipped to its range)."""
        ts = _thrust_column(self.thrust_curve)
        c = self.thrust_curve
        if thrust_n <= ts[0]:
            return c[0][0]
        if thrust_n >= ts[-1]:
            return c[-1][0]
        i = bisect.bisect_left(ts, thrust_n)
        (u0, t0), (u1, t1) = c[i - 1], c[i]
        return u0 + (u1 - u0) * (thrust_n - t0) / (t1 - t0)

    @property
    def max_rotor_thrust_n(self) -> float:
        return self.thrust_curve[-1][1]

    def collective_to_thrust_n(self, collective: float) -> float:
        """Normalized collective (the throttle all rotors would share, PX4's sense) -> total thrust N."""
        return len(self.rotor_xy_m) * self.thrust_at(collective)

    def thrust_n_to_collective(self, thrust_n: float) -> float:
        return self.throttle_for(thrust_n / len(self.rotor_xy_m))


# ---------------------------------------------------------------------------------------------------
# set-point shaping

@dataclass(frozen=True, slots=True)
class Reference:
    """Shaped reference the position loop tracks (NaN = axis not controlled at that level)."""

    pos_ned_m: Vec3
    vel_ned_m_s: Vec3
    acc_ned_m_s2: Vec3
    yaw_rad: float
    yaw_rate_rad_s: float


_XY_FLOOR = 0.05


class SetpointShaper:
    """Jerk-limited shaping of raw set-points (ruckig, 4 DoF: north, east, down, yaw).

    Per axis: a position target (with optional velocity / acceleration feed-forward as the target's
    motion), or a velocity target.  Horizontal speed is limited as a norm (PX4's MPC_XY_VEL_MAX),
    acceleration and jerk per axis (as PX4's smoothers do).  The reference's jerk is also capped at
    ``airframe_max_jerk_m_s3``: the seed's table allows 500-2000 m/s^3, steps in acceleration this airframe's
    attitude loop cannot follow (they would only turn into velocity overshoot); likewise the yaw acceleration at
    ``airframe_max_yaw_acc_rad_s2`` (0.5: what the F450's yaw torque follows; PX4's MPC_YAWRAUTO_ACC default of
    1.05 rad/s^2 left its yaw trailing the companion's circles by 0.24 rad).  Axes given only an
    acceleration pass it through (clipped).  Limits follow the profile; a profile change slews the limits
    with time constant ``limit_tau_s`` so the reference never jumps (bumpless switching).
    """

    def __init__(self, limits: ControlLimits, dt_s: float, limit_tau_s: float = 0.5,
                 transition_jerk_m_s3: float = 5.0, airframe_max_jerk_m_s3: float = 10.0,
                 airframe_max_yaw_acc_rad_s2: float = 0.5):
        if not (dt_s > 0 and math.isfinite(dt_s)):
            raise ValueError(f"dt_s must be a finite number > 0, got {dt_s!r}")
        self.dt_s = dt_s
        self.limit_tau_s = limit_tau_s
        self.transition_jerk_m_s3 = transition_jerk_m_s3
        self.airframe_max_jerk_m_s3 = airframe_max_jerk_m_s3
        self.airframe_max_yaw_acc_rad_s2 = airframe_max_yaw_acc_rad_s2
        self._transition_jerk: list[float] | None = None
        self._target_limits = limits
        self._limits = limits.as_list()
        self._settled = True
        self._otg = ruckig.Ruckig(4, dt_s)
        self._inp = ruckig.InputParameter(4)
        self._out = ruckig.OutputParameter(4)
        self._inp.synchronization = ruckig.Synchronization.No   # per-axis time-optimal
        self._active = False
        self.failures = 0

    @property
    def limits(self) -> ControlLimits:
        """The limits in force this step (slewing toward the target limits after a change)."""
        return ControlLimits.from_list(self._limits)

    def set_limits(self, limits: ControlLimits) -> None:
        """Change limits; until they have slewed to the new values the reference's jerk is bounded by
        the smaller of the two profiles' jerks and ``transition_jerk_m_s3`` (bumpless switching)."""
        if limits == self._target_limits:
            return
        old = self.limits
        jt = self.transition_jerk_m_s3
        self._transition_jerk = [min(a, b, jt) for a, b in zip(
            [*old.max_jerk_m_s3, old.yaw_max_jerk_rad_s3], [*limits.max_jerk_m_s3, limits.yaw_max_jerk_rad_s3])]
        self._target_limits = limits
        self._settled = False

    @property
    def active(self) -> bool:
        return self._active

    def reset(self, pos_ned_m: Vec3, vel_ned_m_s: Vec3, acc_ned_m_s2: Vec3, yaw_rad: float,
              yaw_rate_rad_s: float = 0.0) -> None:
        """Start shaping from the vehicle's current state (take-off, mode change, after a failure)."""
        lim = self.limits
        inp = self._inp
        inp.current_position = [*pos_ned_m, yaw_rad]
        inp.current_velocity = [*vel_ned_m_s, yaw_rate_rad_s]
        amax = [*lim.max_acc_m_s2, min(lim.yaw_max_acc_rad_s2, self.airframe_max_yaw_acc_rad_s2)]
        a = [*acc_ned_m_s2, 0.0]
        inp.current_acceleration = [_clip(a[i], -0.95 * amax[i], 0.95 * amax[i]) for i in range(4)]
        self._active = True

    def deactivate(self) -> None:
        self._active = False

    def follow(self, pos_ned_m: Vec3, vel_ned_m_s: Vec3, acc_ned_m_s2: Vec3) -> None:
        """Make the shaper's north/east/down state the given reference (yaw untouched).

        Used when a client streams complete trajectory points (position and velocity on every axis):
        like PX4 in offboard, those go to the position loop unshaped, and the shaper only keeps up so
        that the next shaped set-point starts from where the reference is (no jump)."""
        inp = self._inp
        lim = self.limits
        p, v, a = list(inp.current_position), list(inp.current_velocity), list(inp.current_acceleration)
        for i in range(3):
            p[i], v[i] = float(pos_ned_m[i]), float(vel_ned_m_s[i])
            a[i] = _clip(float(acc_ned_m_s2[i]), -0.95 * lim.max_acc_m_s2[i], 0.95 * lim.max_acc_m_s2[i])
        inp.current_position, inp.current_velocity, inp.current_acceleration = p, v, a

    def _slew_limits(self) -> None:
        if self._settled:
            return
        tgt = self._target_limits.as_list()
        k = 1.0 - math.exp(-self.dt_s / self.limit_tau_s)
        cur = self._limits
        done = True
        for i, t in enumerate(tgt):
            d = t - cur[i]
            if abs(d) <= 1e-4 * max(1.0, abs(t)):
                cur[i] = t
            else:
                cur[i] += k * d
                done = False
        if done:
            self._transition_jerk = None
            self._settled = True

    def update(self, pos_ned_m: Vec3 | None, vel_ned_m_s: Vec3 | None, acc_ned_m_s2: Vec3 | None,
               yaw_rad: float | None, yaw_rate_rad_s: float | None, *,
               min_vel_limit_z_m_s: float = 0.0) -> Reference:
        """One step toward the raw set-point; NaN components are 'not controlled' (PX4).
        ``min_vel_limit_z_m_s`` raises the vertical speed limit for this step (landing speed)."""
        if not self._active:
            raise RuntimeError("SetpointShaper.update before reset()")
        self._slew_limits()
        lim = self.limits
        inp = self._inp
        vmax = [lim.max_vel_m_s[0], lim.max_vel_m_s[1], max(lim.max_vel_m_s[2], min_vel_limit_z_m_s),
                lim.yaw_max_rate_rad_s]
        amax = [*lim.max_acc_m_s2, min(lim.yaw_max_acc_rad_s2, self.airframe_max_yaw_acc_rad_s2)]
        ja = self.airframe_max_jerk_m_s3
        jmax = [min(j, ja) for j in lim.max_jerk_m_s3] + [lim.yaw_max_jerk_rad_s3]
        cur_p = list(inp.current_position)
        cur_v = list(inp.current_velocity)
        # horizontal speed is a norm limit (PX4 MPC_XY_VEL_MAX): share it between north and east along
        # the direction of travel = (target - reference) + target velocity x 1 s; each axis keeps at
        # least ``_XY_FLOOR`` of it so the other can still correct small deviations (so the norm may
        # exceed the limit by at most a factor hypot(1, _XY_FLOOR) = 1.00125)
        dxy = [0.0, 0.0]
        for i in (0, 1):
            p = pos_ned_m[i] if pos_ned_m is not None else math.nan
            v = vel_ned_m_s[i] if vel_ned_m_s is not None else math.nan
            dxy[i] = (p - cur_p[i] if math.isfinite(p) else 0.0) + (v if math.isfinite(v) else 0.0)
        nxy = math.hypot(dxy[0], dxy[1])
        if nxy > 1e-3:
            vmax[0] *= max(abs(dxy[0]) / nxy, _XY_FLOOR)
            vmax[1] *= max(abs(dxy[1]) / nxy, _XY_FLOOR)
        inp.max_velocity = vmax
        inp.max_acceleration = amax
        inp.max_jerk = jmax
        iface = []
        tp, tv, ta = [0.0] * 4, [0.0] * 4, [0.0] * 4
        passthrough_acc = [math.nan] * 4
        for i in range(3):
            p = pos_ned_m[i] if pos_ned_m is not None else math.nan
            v = vel_ned_m_s[i] if vel_ned_m_s is not None else math.nan
            a = acc_ned_m_s2[i] if acc_ned_m_s2 is not None else math.nan
            vv = _clip(v, -0.999 * vmax[i], 0.999 * vmax[i]) if math.isfinite(v) else 0.0
            aa = _clip(a, -0.99 * amax[i], 0.99 * amax[i]) if math.isfinite(a) else 0.0
            if math.isfinite(p):
                iface.append(ruckig.ControlInterface.Position)
                tp[i], tv[i], ta[i] = p, vv, aa
            elif math.isfinite(v):
                iface.append(ruckig.ControlInterface.Velocity)
                tp[i], tv[i], ta[i] = cur_p[i], vv, aa
            else:
                # acceleration only, or nothing: hold velocity (acc 0) unless an acceleration is given
                iface.append(ruckig.ControlInterface.Velocity)
                tp[i], tv[i], ta[i] = cur_p[i], cur_v[i] if math.isfinite(a) else 0.0, 0.0
                if math.isfinite(a):
                    passthrough_acc[i] = _clip(a, -amax[i], amax[i])
        # yaw: unwrap the target next to the current reference
        if yaw_rad is not None and math.isfinite(yaw_rad):
            iface.append(ruckig.ControlInterface.Position)
            tp[3] = cur_p[3] + wrap_pi(yaw_rad - cur_p[3])
            # a yaw rate given with the yaw is the target's motion (feed-forward), as in PX4
            yr = yaw_rate_rad_s if yaw_rate_rad_s is not None and math.isfinite(yaw_rate_rad_s) else 0.0
            tv[3] = _clip(yr, -0.999 * vmax[3], 0.999 * vmax[3])
        elif yaw_rate_rad_s is not None and math.isfinite(yaw_rate_rad_s):
            iface.append(ruckig.ControlInterface.Velocity)
            tp[3], tv[3] = cur_p[3], _clip(yaw_rate_rad_s, -0.999 * vmax[3], 0.999 * vmax[3])
        else:
            iface.append(ruckig.ControlInterface.Velocity)
            tp[3], tv[3] = cur_p[3], 0.0
        inp.per_dof_control_interface = iface
        inp.target_position = tp
        inp.target_velocity = tv
        inp.target_acceleration = ta
        cur_a = list(inp.current_acceleration)
        try:
            res = self._otg.update(inp, self._out)
        except (ruckig.RuckigError, ValueError):
            # raised (not returned) for some synchronization failures; ValueError: a result code the
            # binding's enum lacks (-101, ErrorTrajectoryDuration: a target too far for the limits, seen
            # with a weak motor and a gust pushing the vehicle off its reference)
            res = ruckig.Result.Error
        out = self._out
        dt = self.dt_s
        jerk_cap = self._transition_jerk
        if res in (ruckig.Result.Working, ruckig.Result.Finished):
            new_a = list(out.new_acceleration)
            if jerk_cap is None or all(abs(new_a[i] - cur_a[i]) <= jerk_cap[i] * dt * (1 + 1e-9)
                                       for i in range(4)):
                out.pass_to_input(inp)
                new_a = None
        else:
            # never leave the vehicle without a reference: bring the acceleration to zero (jerk-
            # limited), coast, and let the next step retry from there
            self.failures += 1
            new_a = [0.0] * 4
            if jerk_cap is None:
                jerk_cap = [min(j, self.transition_jerk_m_s3) for j in jmax]
        if new_a is not None:
            # jerk-limit the step ourselves and integrate (profile transition or fallback)
            a = [cur_a[i] + _clip(new_a[i] - cur_a[i], -jerk_cap[i] * dt, jerk_cap[i] * dt) for i in range(4)]
            v = [cur_v[i] + 0.5 * (cur_a[i] + a[i]) * dt for i in range(4)]
            p = [cur_p[i] + cur_v[i] * dt + (2 * cur_a[i] + a[i]) * dt * dt / 6.0 for i in range(4)]
            inp.current_position = p
            inp.current_velocity = v
            inp.current_acceleration = a
        pos = tuple(inp.current_position)
        vel = tuple(inp.current_velocity)
        acc = list(inp.current_acceleration)
        for i in range(3):
            if math.isfinite(passthrough_acc[i]):
                acc[i] = passthrough_acc[i]
        # keep yaw reference wrapped
        if abs(pos[3]) > 4 * math.pi:
            cp = list(inp.current_position)
            cp[3] = wrap_pi(cp[3])
            inp.current_position = cp
        return Reference(pos[:3], vel[:3], tuple(acc[:3]), wrap_pi(pos[3]), vel[3])


# ---------------------------------------------------------------------------------------------------
# position / velocity loop

@dataclass(frozen=True, slots=True)
class AttitudeSetpoint:
    q_wxyz: Quat
    thrust_n: float
    yaw_rate_ff_rad_s: float = 0.0


class PositionControl:
    """Position P -> velocity PID -> thrust vector -> attitude set-point (PX4 PositionControl)."""

    def __init__(self, airframe: Airframe, gains: PositionGains | None = None):
        self.af = airframe
        self.g = gains or PositionGains()
        self.vel_int = [0.0, 0.0, 0.0]
        self.last_vel_sp = (0.0, 0.0, 0.0)
        self.last_acc_sp = (0.0, 0.0, 0.0)

    def reset_integrators(self) -> None:
        self.vel_int = [0.0, 0.0, 0.0]

    def update(self, dt_s: float, ref: Reference, pos_ned_m: Vec3, vel_ned_m_s: Vec3,
               acc_ned_m_s2: Vec3, limits: ControlLimits, *, pos_controlled=(True, True, True),
               vel_controlled=(True, True, True), extra_vel_limit_z_m_s: float = 0.0) -> AttitudeSetpoint:
        g = self.g
        kp_pos = (g.pos_p_xy_1_s, g.pos_p_xy_1_s, g.pos_p_z_1_s)
        kp_vel = (g.vel_p_xy_1_s, g.vel_p_xy_1_s, g.vel_p_z_1_s)
        ki_vel = (g.vel_i_xy_1_s2, g.vel_i_xy_1_s2, g.vel_i_z_1_s2)
        kd_vel = (g.vel_d_xy, g.vel_d_xy, g.vel_d_z)
        vmax = list(limits.max_vel_m_s)
        vmax[2] = max(vmax[2], extra_vel_limit_z_m_s)
        vel_sp = [0.0, 0.0, 0.0]
        acc_sp = [0.0, 0.0, 0.0]
        # velocity set-point = feed-forward + position correction; horizontally limited to MPC_XY_VEL_MAX as a
        # norm with the correction first and the feed-forward only up to the rest (PX4 PositionControl,
        # ControlMath::constrainXY): a vehicle that is behind is not also slowed by the feed-forward
        corr = [kp_pos[i] * (ref.pos_ned_m[i] - pos_ned_m[i]) if pos_controlled[i] and vel_controlled[i] else 0.0
                for i in range(3)]
        ff = [ref.vel_ned_m_s[i] if vel_controlled[i] else 0.0 for i in range(3)]
        vxy = constrain_xy((corr[0], corr[1]), (ff[0], ff[1]), vmax[0])
        for i in range(3):
            if vel_controlled[i]:
                v = vxy[i] if i < 2 else _clip(ff[2] + corr[2], -vmax[2], vmax[2])
                vel_sp[i] = v
                err = v - vel_ned_m_s[i]
                a = ref.acc_ned_m_s2[i] + kp_vel[i] * err + self.vel_int[i] - kd_vel[i] * acc_ned_m_s2[i]
                acc_sp[i] = a
            else:
                vel_sp[i] = vel_ned_m_s[i]
                acc_sp[i] = ref.acc_ned_m_s2[i]
        # thrust vector: specific force = acc - gravity (NED, gravity +z)
        fx, fy, fz = acc_sp[0], acc_sp[1], acc_sp[2] - G_M_S2
        fz = min(fz, -0.15 * G_M_S2)          # always keep some upward thrust
        # tilt limit: |horizontal| <= -fz * tan(tilt_max)
        h = math.hypot(fx, fy)
        hmax = -fz * math.tan(g.tilt_max_rad)
        sat_xy = h > hmax
        if sat_xy:
            fx, fy = fx * hmax / h, fy * hmax / h
        m = self.af.mass_kg
        thrust_n = m * math.sqrt(fx * fx + fy * fy + fz * fz)
        tmax = 0.9 * self.af.max_rotor_thrust_n * len(self.af.rotor_xy_m)
        sat_z = thrust_n > tmax
        if sat_z:
            thrust_n = tmax
        thrust_n = max(thrust_n, g.thrust_min_n)
        # anti-windup: integrate only while the output is not saturated in the direction of the error
        for i in range(3):
            if not vel_controlled[i]:
                continue
            err = vel_sp[i] - vel_ned_m_s[i]
            saturated = sat_xy if i < 2 else (sat_z and err < 0)
            if not saturated:
                self.vel_int[i] = _clip(self.vel_int[i] + ki_vel[i] * err * dt_s,
                                        -g.vel_int_max_m_s2, g.vel_int_max_m_s2)
        self.last_vel_sp = tuple(vel_sp)
        self.last_acc_sp = (fx, fy, fz + G_M_S2)
        n = math.sqrt(fx * fx + fy * fy + fz * fz)
        body_z = (-fx / n, -fy / n, -fz / n)          # body z (down) points against the specific force
        q_sp = attitude_from_body_z(body_z, ref.yaw_rad)
        return AttitudeSetpoint(q_sp, thrust_n, ref.yaw_rate_rad_s)


def constrain_xy(v0: tuple[float, float], v1: tuple[float, float], max_norm: float) -> tuple[float, float]:
    """v0 + v1 limited to ``max_norm``, keeping as much of v0 as fits first (PX4 ``ControlMath::constrainXY``):
    |v0 + v1| <= max: the sum; |v0| >= max: v0 scaled to max; else v0 + s v1 with the s in [0, 1] that
    reaches max."""
    sx, sy = v0[0] + v1[0], v0[1] + v1[1]
    if math.hypot(sx, sy) <= max_norm:
        return sx, sy
    n0 = math.hypot(v0[0], v0[1])
    if n0 >= max_norm:
        k = max_norm / n0 if n0 > 0 else 0.0
        return v0[0] * k, v0[1] * k
    # |v0 + s v1|^2 = max^2:  a s^2 + b s + c = 0
    a = v1[0] * v1[0] + v1[1] * v1[1]
    b = 2.0 * (v0[0] * v1[0] + v0[1] * v1[1])
    c = n0 * n0 - max_norm * max_norm
    if a <= 1e-12:
        return v0
    s = (-b + math.sqrt(max(b * b - 4 * a * c, 0.0))) / (2 * a)
    s = _clip(s, 0.0, 1.0)
    return v0[0] + s * v1[0], v0[1] + s * v1[1]


def attitude_from_body_z(body_z: Vec3, yaw_rad: float) -> Quat:
    """Attitude whose body z axis is ``body_z`` (NED, unit) and whose heading is ``yaw_rad`` (PX4)."""
    zx, zy, zz = body_z
    # PX4 bodyzToAttitude: y_C = heading's right vector, x_B = y_C x z_B, y_B = z_B x x_B
    cx, cy = math.cos(yaw_rad), math.sin(yaw_rad)
    ycx, ycy, ycz = -cy, cx, 0.0
    xx, xy, xz = ycy * zz - ycz * zy, ycz * zx - ycx * zz, ycx * zy - ycy * zx
    n = math.sqrt(xx * xx + xy * xy + xz * xz)
    if n < 1e-6:    # thrust axis horizontal along the heading's right vector: keep any x
        xx, xy, xz, n = cx, cy, 0.0, 1.0
    if zz < 0:      # upside-down thrust direction (never commanded): PX4 flips x
        xx, xy, xz = -xx, -xy, -xz
    xx, xy, xz = xx / n, xy / n, xz / n
    yx, yy, yz = zy * xz - zz * xy, zz * xx - zx * xz, zx * xy - zy * xx
    # rotation matrix columns x_b, y_b, z_b  ->  quaternion
    r00, r01, r02 = xx, yx, zx
    r10, r11, r12 = xy, yy, zy
    r20, r21, r22 = xz, yz, zz
    tr = r00 + r11 + r22
    if tr > 0:
        s = math.sqrt(tr + 1.0) * 2
        q = (0.25 * s, (r21 - r12) / s, (r02 - r20) / s, (r10 - r01) / s)
    elif r00 > r11 and r00 > r22:
        s = math.sqrt(1.0 + r00 - r11 - r22) * 2
        q = ((r21 - r12) / s, 0.25 * s, (r01 + r10) / s, (r02 + r20) / s)
    elif r11 > r22:
        s = math.sqrt(1.0 + r11 - r00 - r22) * 2
        q = ((r02 - r20) / s, (r01 + r10) / s, 0.25 * s, (r12 + r21) / s)
    else:
        s = math.sqrt(1.0 + r22 - r00 - r11) * 2
        q = ((r10 - r01) / s, (r02 + r20) / s, (r12 + r21) / s, 0.25 * s)
    q = quat_normalize(q)
    return q if q[0] >= 0 else (-q[0], -q[1], -q[2], -q[3])


# ---------------------------------------------------------------------------------------------------
# attitude and rate loops

class AttitudeControl:
    """Quaternion attitude P with reduced-attitude (roll/pitch) priority over yaw (PX4)."""

    def __init__(self, gains: AttitudeGains | None = None):
        self.g = gains or AttitudeGains()

    def update(self, q: Quat, q_sp: Quat, yaw_rate_ff_rad_s: float = 0.0) -> Vec3:
        g = self.g
        q = quat_normalize(q)
        q_sp = quat_normalize(q_sp)
        e_z = quat_rotate(q, (0.0, 0.0, 1.0))
        e_z_d = quat_rotate(q_sp, (0.0, 0.0, 1.0))
        qd_red = quat_mul(quat_from_two_vectors(e_z, e_z_d), q)
        # mix in yaw with a weight = yaw gain / roll-pitch gain
        yaw_w = _clip(g.yaw_p_1_s / max(g.roll_p_1_s, 1e-6), 0.0, 1.0)
        q_mix = quat_mul(quat_conj(qd_red), q_sp)
        if q_mix[0] < 0:
            q_mix = (-q_mix[0], -q_mix[1], -q_mix[2], -q_mix[3])
        w = _clip(q_mix[0], -1.0, 1.0)
        zc = _clip(q_mix[3], -1.0, 1.0)
        qd = quat_mul(qd_red, (math.cos(yaw_w * math.acos(w)), 0.0, 0.0, math.sin(yaw_w * math.asin(zc))))
        qe = quat_mul(quat_conj(q), qd)
        s = 2.0 if qe[0] >= 0 else -2.0
        ex, ey, ez = s * qe[1], s * qe[2], s * qe[3]
        rx = g.roll_p_1_s * ex
        ry = g.pitch_p_1_s * ey
        rz = g.roll_p_1_s * ez      # the yaw part was already scaled by yaw_w above
        # yaw-rate feed-forward about the NED down axis, expressed in body
        if yaw_rate_ff_rad_s:
            d = quat_rotate(quat_conj(q), (0.0, 0.0, 1.0))
            rx += d[0] * yaw_rate_ff_rad_s
            ry += d[1] * yaw_rate_ff_rad_s
            rz += d[2] * yaw_rate_ff_rad_s
        m = g.max_rate_rp_rad_s
        return (_clip(rx, -m, m), _clip(ry, -m, m), _clip(rz, -g.max_rate_yaw_rad_s, g.max_rate_yaw_rad_s))


class RateControl:
    """Body-rate PID -> angular acceleration set-point -> torque (N m) through the inertia."""

    def __init__(self, airframe: Airframe, gains: RateGains | None = None):
        self.af = airframe
        self.g = gains or RateGains()
        self.integral = [0.0, 0.0, 0.0]
        self._last_rates: Vec3 | None = None

    def reset_integrators(self) -> None:
        self.integral = [0.0, 0.0, 0.0]

    def update(self, dt_s: float, rates_sp: Vec3, rates: Vec3, *, saturated: bool = False) -> Vec3:
        g = self.g
        last = self._last_rates if self._last_rates is not None else rates
        self._last_rates = rates
        torque = []
        for i in range(3):
            e = rates_sp[i] - rates[i]
            d_rate = (rates[i] - last[i]) / dt_s
            alpha = g.p_1_s[i] * e + self.integral[i] - g.d[i] * d_rate
            if not saturated:
                lim = g.int_max_rad_s2[i]
                self.integral[i] = _clip(self.integral[i] + g.i_1_s2[i] * e * dt_s, -lim, lim)
            torque.append(self.af.inertia_kg_m2[i] * alpha)
        return (torque[0], torque[1], torque[2])


@dataclass(frozen=True, slots=True)
class MotorOutput:
    throttles: tuple[float, ...]       # per rotor, 0..1, airframe rotor order
    rotor_thrust_n: tuple[float, ...]  # what the mixer asked of each rotor
    collective: float                  # normalized collective thrust 0..1 (PX4 sense)
    saturated: bool


class Mixer:
    """Collective thrust + body torques -> rotor thrusts -> throttles (quad X)."""

    def __init__(self, airframe: Airframe):
        self.af = airframe
        n = len(airframe.rotor_xy_m)
        if n != 4:
            raise ValueError(f"the mixer supports 4 rotors, the airframe has {n}")
        # thrust T_i >= 0 (up, body -z) at (x_i, y_i):  tau_x = -y_i T_i, tau_y = x_i T_i,
        # tau_z = k * s_i * T_i;  invert the 4x4 map [sum, tau_x, tau_y, tau_z]
        import numpy as np  # local: only at construction
        a = np.array([[1.0] * 4,
                      [-y for _x, y in airframe.rotor_xy_m],
                      [x for x, _y in airframe.rotor_xy_m],
                      [airframe.yaw_torque_per_thrust_m * s for s in airframe.rotor_yaw_sense]])
        self._inv = [list(map(float, row)) for row in np.linalg.inv(a)]
        self.t_min = airframe.thrust_at(airframe.idle_throttle + 0.03)
        self.t_max = airframe.max_rotor_thrust_n

    def mix(self, thrust_n: float, torque_nm: Vec3) -> MotorOutput:
        (c0, r0, p0, y0), (c1, r1, p1, y1), (c2, r2, p2, y2), (c3, r3, p3, y3) = self._inv
        tmin, tmax = self.t_min, self.t_max
        total = _clip(thrust_n, 4 * tmin, 4 * tmax)
        tx, ty, tz = torque_nm
        saturated = False
        # roll / pitch first
        rp = [r0 * tx + p0 * ty, r1 * tx + p1 * ty, r2 * tx + p2 * ty, r3 * tx + p3 * ty]
        lo_rp, hi_rp = min(rp), max(rp)
        span = hi_rp - lo_rp
        if span > tmax - tmin:
            k = (tmax - tmin) / span
            rp = [t * k for t in rp]
            lo_rp, hi_rp = lo_rp * k, hi_rp * k
            saturated = True
        base = total * 0.25
        if base + lo_rp < tmin:
            base = tmin - lo_rp
            saturated = True
        elif base + hi_rp > tmax:
            base = tmax - hi_rp
            saturated = True
        # then yaw within what is left
        yw = [y0 * tz, y1 * tz, y2 * tz, y3 * tz]
        t = [base + rp[i] for i in range(4)]
        k = 1.0
        for i in range(4):
            y = yw[i]
            if y > 1e-12:
                room = tmax - t[i]
                if y > room:
                    k = min(k, max(room, 0.0) / y)
            elif y < -1e-12:
                room = t[i] - tmin
                if -y > room:
                    k = min(k, max(room, 0.0) / -y)
        if k < 1.0:
            saturated = True
        thrusts = tuple(_clip(t[i] + k * yw[i], tmin, tmax) for i in range(4))
        tf = self.af.throttle_for
        throttles = tuple(tf(x) for x in thrusts)
        collective = tf(sum(thrusts) * 0.25)
        return MotorOutput(throttles, thrusts, collective, saturated)

    def idle(self) -> MotorOutput:
        u = self.af.idle_throttle
        t = self.af.thrust_at(u)
        return MotorOutput((u,) * 4, (t,) * 4, u, False)

    def off(self) -> MotorOutput:
        return MotorOutput((0.0,) * 4, (0.0,) * 4, 0.0, False)


__all__ = ["G_M_S2", "ControlLimits", "PositionGains", "AttitudeGains", "RateGains", "Airframe",
           "Reference", "SetpointShaper", "AttitudeSetpoint", "PositionControl", "AttitudeControl",
           "RateControl", "MotorOutput", "Mixer", "attitude_from_body_z", "constrain_xy"]
