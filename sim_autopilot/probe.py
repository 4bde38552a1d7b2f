"""The end-effector: a rigid probe on the front of the airframe, its tip's contact with the world, and the
force/torque sensor at its base.

What it is for: the seed's contact operative mode (AIRobots: docking, physical inspection "in contact
with the surface").  The probe's tip is what touches a wall when the vehicle docks; the force and
torque of that contact act on the airframe *at the contact point* (so a push off the CG line pitches
or yaws the vehicle), with Coulomb friction for sliding; the sensor at the probe's base measures the
wrench the probe carries, as a payload sensor on the companion would (published by
``sim_autopilot.wrench_pub``; wire format ``asv_common.wrench``, docs/contracts.md).

Consumes: ``asv_common.world.World`` (objects' signed distances), the body state (CG position and
velocity, local NED; attitude quaternion; body rates FRD), ``ProbeConfig`` / ``ForceSensorConfig``
(``configs/vehicle.yaml``: ``probe``, ``force_sensor``), an injected RNG for the sensor noise.
Produces: ``ProbeContact`` (force on the airframe in NED at the contact point, torque about the CG in
body FRD = r x F, normal force, contact edge, collision) and ``WrenchSample`` readings.

Model: the tip is a sphere of ``tip_radius_m`` centred at ``tip_offset_frd_m`` from the CG (body FRD), or,
with ``wheel_axle_frd``, a foot of two wheels of that radius ``wheel_track_m`` apart along body y about it,
each with half the probe's stiffness and damping; each wheel rolls (``rolling_friction_coeff``) in the
direction perpendicular to its axle and the surface normal and slides across it (``friction_coeff``).  Why
the foot (configs/vehicle.yaml): a single rubber tip dragged sideways has a friction moment about the CG
beyond the airframe's yaw authority, and a single rolling point pushed from ahead of the CG is unstable in
yaw; two wheels side by side hold the yaw by the difference of their normal forces.
Penetration delta = tip_radius - distance(tip centre, nearest object); the probe's compliance is a
spring-damper along the outward normal n: F_n = max(0, k delta - c v_n) with v_n the tip velocity
(v_cg + w x r) along n; friction -mu F_n v_t / max(|v_t|, stiction speed) (regularized Coulomb).
The contact point is the tip centre minus tip_radius n; its lever arm r_c (from the CG) gives the
torque r_c x F.  A new tip contact faster than ``collision_speed_m_s`` along the normal is a collision.
The sensor reads the force the world exerts on the probe, in the sensor frame (body FRD axes at the
probe base) and the torque about the sensor origin, plus a constant bias and white Gaussian noise,
sampled at ``rate_hz`` of sim time on the physics step where each sample falls due.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from asv_common.mathx import quat_to_rotmat
from asv_common.wrench import WrenchSample
from sim_autopilot.contact import NearObjects


@dataclass(frozen=True, slots=True)
class ProbeConfig:
    """configs/vehicle.yaml ``probe``: geometry (body FRD from the CG, metres) and compliance."""

    enabled: bool = True
    tip_offset_frd_m: tuple[float, float, float] = (0.30, 0.0, -0.11)   # tip sphere centre from the CG
    base_offset_frd_m: tuple[float, float, float] = (0.2, 0.0, 0.0)   # sensor origin (probe base)
    tip_radius_m: float = 0.02
    stiffness_n_m: float = 800.0      # probe + tip compliance along the normal
    damping_n_s_m: float = 15.0
    friction_coeff: float = 0.5
    # a wheel at the tip (None: a plain tip): its axle in body FRD; the tip rolls perpendicular to the axle
    # with ``rolling_friction_coeff`` and slides along the axle with ``friction_coeff``
    wheel_axle_frd: tuple[float, float, float] | None = None
    wheel_track_m: float = 0.0        # two wheels this far apart along body y (0: one wheel at the tip)
    rolling_friction_coeff: float = 0.03
    stiction_speed_m_s: float = 0.02
    collision_speed_m_s: float = 0.35
    release_margin_m: float = 0.002

    def __post_init__(self) -> None:
        for name in ("tip_radius_m", "stiffness_n_m", "damping_n_s_m", "friction_coeff", "rolling_friction_coeff",
                     "wheel_track_m", "stiction_speed_m_s", "collision_speed_m_s", "release_margin_m"):
            v = getattr(self, name)
            if not math.isfinite(v) or v < 0:
                raise ValueError(f"probe config: {name} must be a finite number >= 0, got {v!r}")
        if self.tip_radius_m <= 0 or self.stiffness_n_m <= 0:
            raise ValueError("probe config: tip_radius_m and stiffness_n_m must be > 0")
        for name in ("tip_offset_frd_m", "base_offset_frd_m"):
            v = getattr(self, name)
            if len(v) != 3 or not all(math.isfinite(x) for x in v):
                raise ValueError(f"probe config: {name} must be 3 finite numbers, got {v!r}")
        a = self.wheel_axle_frd
        if a is not None and (len(a) != 3 or not all(math.isfinite(x) for x in a) or math.hypot(*a) < 1e-6):
            raise ValueError(f"probe config: wheel_axle_frd must be 3 finite numbers, not all zero, got {a!r}")


@dataclass(frozen=True, slots=True)
class ForceSensorConfig:
    """configs/vehicle.yaml ``force_sensor``: the F/T sensor at the probe base."""

    rate_hz: float = 200.0
    force_noise_std_n: float = 0.05
    torque_noise_std_n_m: float = 0.005
    force_bias_n: tuple[float, float, float] = (0.0, 0.0, 0.0)
    torque_bias_n_m: tuple[float, float, float] = (0.0, 0.0, 0.0)

    def __post_init__(self) -> None:
        if not (math.isfinite(self.rate_hz) and 1.0 <= self.rate_hz <= 2000.0):
            raise ValueError(f"force_sensor: rate_hz must be within 1..2000, got {self.rate_hz!r}")
        for name in ("force_noise_std_n", "torque_noise_std_n_m"):
            v = getattr(self, name)
            if not math.isfinite(v) or v < 0:
                raise ValueError(f"force_sensor: {name} must be a finite number >= 0, got {v!r}")


@dataclass(frozen=True, slots=True)
class ProbeContact:
    force_ned_n: tuple[float, float, float]          # on the airframe, at the contact point
    torque_frd_n_m: tuple[float, float, float]       # about the CG, body FRD (r_c x F)
    normal_force_n: float
    in_contact: bool
    new_collision: bool = False
    approach_speed_m_s: float = 0.0
    object_name: str = ""
    contact_point_ned_m: tuple[float, float, float] | None = None
    tip_distance_m: float = math.inf                 # tip surface to the nearest object (<0: pressed in)
    lever_frd_m: tuple[float, float, float] = (0.0, 0.0, 0.0)   # contact point from the CG, body FRD


NO_CONTACT = ProbeContact((0.0, 0.0, 0.0), (0.0, 0.0, 0.0), 0.0, False)


class ProbeModel:
    """The tip's contact with the world; stateful only in 'touching' (for the collision edge)."""

    def __init__(self, world, config: ProbeConfig | None = None):
        self.cfg = config or ProbeConfig()
        reach = (float(np.linalg.norm(self.cfg.tip_offset_frd_m)) + self.cfg.tip_radius_m + 0.5
                 + 0.5 * max(0.0, self.cfg.wheel_track_m))
        self._near = NearObjects(world, reach)
        self.in_contact = False
        self.last = NO_CONTACT

    def reset(self) -> None:
        self.in_contact = False
        self.last = NO_CONTACT

    def tip_ned_m(self, pos_ned_m, q_wxyz) -> np.ndarray:
        return np.asarray(pos_ned_m, float) + quat_to_rotmat(q_wxyz) @ np.asarray(self.cfg.tip_offset_frd_m)

    def contact_offsets_frd_m(self) -> list[np.ndarray]:
        """The centres of the tip's contact spheres from the CG, body FRD: the tip itself, or the two wheels
        of a wheeled foot, ``wheel_track_m`` apart along body y."""
        c = self.cfg
        tip = np.asarray(c.tip_offset_frd_m, float)
        if c.wheel_axle_frd is None or c.wheel_track_m <= 0:
            return [tip]
        half = np.array([0.0, 0.5 * c.wheel_track_m, 0.0])
        return [tip - half, tip + half]

    def update(self, pos_ned_m, vel_ned_m_s, q_wxyz, rates_frd_rad_s, time_s: float = 0.0) -> ProbeContact:
        """One physics step at vehicle time ``time_s`` (where the world's scripted objects are then)."""
        c = self.cfg
        if not c.enabled or not self._near:
            self.in_contact = False
            self.last = NO_CONTACT
            return NO_CONTACT
        R = quat_to_rotmat(q_wxyz)                       # body FRD -> NED
        pos = np.asarray(pos_ned_m, float)
        offsets = self.contact_offsets_frd_m()
        k_pt, c_pt = c.stiffness_n_m / len(offsets), c.damping_n_s_m / len(offsets)
        omega_ned = R @ np.asarray(rates_frd_rad_s, float)
        force = np.zeros(3)
        torque = np.zeros(3)
        f_n_sum, min_gap, approach, name = 0.0, math.inf, 0.0, ""
        p_w, w_sum = np.zeros(3), 0.0
        touching_any = False
        for off in offsets:
            r_tip = R @ off
            tip = pos + r_tip
            best, dist = None, math.inf
            for o in self._near.near(tip, time_s):
                d = float(o.signed_distance_m(tip.reshape(1, 3))[0])
                if d < dist:
                    best, dist = o, d
            depth = c.tip_radius_m - dist
            min_gap = min(min_gap, -depth)
            touching = best is not None and (depth > 0 or (self.in_contact and depth > -c.release_margin_m))
            if not touching:
                continue
            touching_any = True
            n = _normal(best, tip)
            r_c = r_tip - c.tip_radius_m * n                 # contact point from the CG (NED axes)
            v = np.asarray(vel_ned_m_s, float) + np.cross(omega_ned, r_c) - np.asarray(best.velocity_at(time_s))
            v_n = float(v @ n)
            f_n = max(0.0, k_pt * max(depth, 0.0) - c_pt * v_n)
            v_t = v - v_n * n
            s_t = float(np.linalg.norm(v_t))
            if s_t > 1e-9 and f_n > 0:
                f_t = -f_n * self._friction_matrix(R, n) @ v_t / max(s_t, c.stiction_speed_m_s)
            else:
                f_t = np.zeros(3)
            f = f_n * n + f_t
            force += f
            torque += np.cross(r_c, f)
            f_n_sum += f_n
            p_w += (f_n + 1e-9) * r_c
            w_sum += f_n + 1e-9
            approach = max(approach, -v_n)
            name = name or best.name
        if not touching_any:
            self.in_contact = False
            self.last = ProbeContact((0.0, 0.0, 0.0), (0.0, 0.0, 0.0), 0.0, False, tip_distance_m=min_gap)
            return self.last
        r_c = p_w / w_sum                                # the force-weighted contact point from the CG
        torque_frd = R.T @ torque
        new_collision = False
        if not self.in_contact:
            new_collision = approach > c.collision_speed_m_s
        else:
            approach = 0.0
        self.in_contact = True
        p_c = pos + r_c
        self.last = ProbeContact(tuple(float(x) for x in force), tuple(float(x) for x in torque_frd), f_n_sum,
                                 True, new_collision, approach, name, tuple(float(x) for x in p_c),
                                 min_gap, tuple(float(x) for x in R.T @ r_c))
        return self.last

    def _friction_matrix(self, R: np.ndarray, n: np.ndarray) -> np.ndarray:
        """The friction coefficients as a matrix on the tangent plane: ``friction_coeff`` in every direction
        for a plain tip; for a wheel, ``rolling_friction_coeff`` along its rolling direction (perpendicular
        to the axle and the normal) and ``friction_coeff`` across it."""
        c = self.cfg
        if c.wheel_axle_frd is None:
            return c.friction_coeff * np.eye(3)
        roll = np.cross(R @ np.asarray(c.wheel_axle_frd, float), n)
        nr = float(np.linalg.norm(roll))
        if nr < 1e-6:                       # the axle along the normal: the wheel cannot roll on it
            return c.friction_coeff * np.eye(3)
        roll /= nr
        side = np.cross(n, roll)
        return c.rolling_friction_coeff * np.outer(roll, roll) + c.friction_coeff * np.outer(side, side)

    def sensor_wrench(self, contact: ProbeContact, q_wxyz) -> tuple[np.ndarray, np.ndarray]:
        """True wrench at the sensor (body FRD axes at the probe base): the force the world exerts on the
        probe and its torque about the sensor origin, (r_c - r_base) x f."""
        if not contact.in_contact:
            return np.zeros(3), np.zeros(3)
        f_b = quat_to_rotmat(q_wxyz).T @ np.asarray(contact.force_ned_n)
        # about the sensor origin b: sum of (r_i - b) x f_i = (torque about the CG) - b x f
        return f_b, np.asarray(contact.torque_frd_n_m) - np.cross(np.asarray(self.cfg.base_offset_frd_m), f_b)


class ForceTorqueSensor:
    """Samples the probe's wrench at ``rate_hz`` of sim time with bias and noise (seeded RNG)."""

    def __init__(self, config: ForceSensorConfig | None = None, rng: np.random.Generator | None = None):
        self.cfg = config or ForceSensorConfig()
        self.rng = rng if rng is not None else np.random.default_rng(0)
        self.period_s = 1.0 / self.cfg.rate_hz
        self._next_s: float | None = None

    def reset(self) -> None:
        self._next_s = None

    def due(self, time_s: float) -> bool:
        return self._next_s is None or time_s >= self._next_s - 1e-9

    def sample(self, time_s: float, force_frd_n, torque_frd_n_m) -> WrenchSample | None:
        """A reading if one falls due at ``time_s`` (else None)."""
        if not self.due(time_s):
            return None
        if self._next_s is None or time_s >= self._next_s + self.period_s:
            self._next_s = time_s + self.period_s          # first sample, or after a gap
        else:
            self._next_s += self.period_s
        c = self.cfg
        f = np.asarray(force_frd_n, float) + np.asarray(c.force_bias_n) + self.rng.normal(0.0, c.force_noise_std_n, 3)
        t = (np.asarray(torque_frd_n_m, float) + np.asarray(c.torque_bias_n_m)
             + self.rng.normal(0.0, c.torque_noise_std_n_m, 3))
        return WrenchSample(int(round(time_s * 1e6)), tuple(float(x) for x in f), tuple(float(x) for x in t))


def _normal(obj, point, eps_m: float = 1e-4) -> np.ndarray:
    """Outward normal of one object at a point (finite differences of its SDF)."""
    offs = np.eye(3) * eps_m
    d = obj.signed_distance_m(np.concatenate([point + offs, point - offs]))
    g = (d[:3] - d[3:]) / (2 * eps_m)
    nrm = float(np.linalg.norm(g))
    return g / nrm if nrm > 0 else np.array([0.0, 0.0, -1.0])


__all__ = ["ForceSensorConfig", "ForceTorqueSensor", "NO_CONTACT", "ProbeConfig", "ProbeContact", "ProbeModel"]
