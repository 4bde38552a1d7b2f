"""The contact controller: Docking and UnDocking as a force/admittance loop on top of offboard setpoints.

For: the Primitive Supervisor, which flies ``Docking`` / ``UnDocking`` (planner/primitives.py) with a
``ContactFollower`` in place of a trajectory generator (the same ``update() -> TrajectorySample``
interface), so the one setpoint stream, the tracking-error watch and preemption stay as they are.
The seed (AIRobots, hybrid automaton of the low level): free flight -> proximity -> contact, with a
controller per primitive and operative mode; here the contact controller runs in the companion, so it
works with any PX4 (see docs/contact.md for what PX4 offers for it and what it does not).

Consumes (pure, synchronous, no clock of its own: stepped every ``dt_s``): the docking geometry (a point
on the surface, its outward normal, the probe's reach from the CG), the measured CG position (a callable)
and the measured normal force (a callable: the compressive force along the wall normal, N, tared, or None
when the sensor is silent).  Produces: ``TrajectorySample`` setpoints (position, velocity and acceleration
feed-forward, yaw facing the wall), the ``phase``, ``events`` (contact, abort, ...) and ``outcome``.

Phases: APPROACH (along the normal at ``contact_speed_m_s`` <= ``max_contact_speed_m_s``, from where it
starts, until the force exceeds ``contact_threshold_n``) -> RAMP_UP (the force setpoint ramps up at
``force_ramp_n_s``) -> HOLD (regulated; Docking is done after ``dwell_s``, and the follower keeps
regulating while the vehicle stays docked) -> RAMP_DOWN (UnDocking: the setpoint ramps to zero and the loop
goes on until the force has gone, pulling back a little if need be) -> RETREAT (back along the normal to the
standoff at ``retreat_speed_m_s``) -> DONE (when the vehicle is there too, or after ``retreat_wait_s``).
WallSlide (``slide()``, only while docked): in HOLD the reference also moves along a tangent of the surface
at ``slide_speed`` (bounded by ``max_slide_speed_m_s``) while the normal force stays regulated, with a
friction feed-forward along the slide (the measured normal force x ``slide_rolling_ff`` on the horizontal,
where the tip's two wheels roll, x ``slide_friction_ff`` on the vertical, where their tyres slide); the slide
is done when the reference has travelled its distance and stopped, and the vehicle stays docked after it.
Force law: acceleration feed-forward (F_sp + k_i * integral of the force error) / mass along the wall's
inward normal, and an admittance on the position reference (d s_ref / dt = (F_sp - F) / D, bounded speed,
kept within ``max_ref_offset_m`` of the measured position), so a stiff wall is pressed with the force set.
Safety: a force above ``spike_force_n`` (any phase), contact lost for ``lost_contact_s`` while regulating,
or no contact within ``max_overtravel_m`` past the expected surface -> abort: the setpoint ramps to zero
and the vehicle retreats to the standoff (``outcome`` says why).
"""

from __future__ import annotations

import enum
import math
from dataclasses import dataclass
from typing import Callable

import numpy as np

from planner.motion_types import MotionError, MotionLimits, TrajectorySample, TrajectoryState


class ContactPhase(enum.Enum):
    APPROACH = "approach"
    RAMP_UP = "ramp_up"
    HOLD = "hold"
    RAMP_DOWN = "ramp_down"
    RETREAT = "retreat"
    DONE = "done"


class ContactOutcome(enum.Enum):
    RUNNING = "running"
    DOCKED = "docked"                 # dwell complete, still regulating
    UNDOCKED = "undocked"             # back at the standoff after an UnDocking
    ABORTED_SPIKE = "aborted_force_spike"
    ABORTED_LOST = "aborted_lost_contact"
    ABORTED_NO_CONTACT = "aborted_no_contact"


@dataclass(frozen=True, slots=True)
class ContactConfig:
    """The contact controller's settings (configs/companion.yaml ``contact``)."""
    probe_reach_m: float = 0.32            # CG to the probe tip's surface along body x (the vehicle's probe)
    probe_above_cg_m: float = 0.11         # the tip's height above the CG
    standoff_m: float = 0.3                # tip to the surface at the approach / undocked pose
    contact_speed_m_s: float = 0.05        # approach speed along the normal
    max_contact_speed_m_s: float = 0.1     # bound on any speed toward the surface
    contact_threshold_n: float = 1.0       # normal force that means contact
    force_ramp_n_s: float = 2.0            # setpoint ramp (up and down)
    max_force_n: float = 10.0              # the most the vehicle may push (tilt margin)
    spike_margin_n: float = 4.0            # abort above setpoint + margin (capped by max_force_n + 2)
    lost_contact_s: float = 0.5            # abort after this long below half the threshold while docked
    admittance_damping_n_s_m: float = 40.0 # D: force error (N) -> reference speed (m/s)
    max_ref_speed_m_s: float = 0.05        # the admittance's speed bound
    max_ref_offset_m: float = 0.01         # the reference stays this close to the measured position
    force_ki_1_s: float = 0.5              # integral of the force error in the feed-forward
    mass_kg: float = 1.4                   # the vehicle's mass (feed-forward)
    retreat_speed_m_s: float = 0.1
    max_overtravel_m: float = 0.25         # past the expected surface without contact: abort
    accel_m_s2: float = 0.3                # speed changes of the approach / retreat reference
    max_tracking_error_m: float = 0.3      # position error tolerated in contact (the tip pinned by friction,
                                           # the vehicle pivots about it as it tilts to push: ~0.1 m of sag)
    slide_speed_m_s: float = 0.05          # WallSlide's default speed along the surface
    max_slide_speed_m_s: float = 0.15      # the most a WallSlide may ask for
    slide_rolling_ff: float = 0.03         # friction feed-forward along the wheels' rolling direction (the
                                           # wall's horizontal tangent: the tip is a foot of two wheels)
    slide_friction_ff: float = 0.5         # across the wheels (vertical): the tyres slide (feed-forward)
    max_slide_m: float = 20.0              # the longest single slide
    max_slide_lead_m: float = 0.05         # the slide's reference stays this close ahead of the vehicle
    release_wait_s: float = 3.0            # ramped down: wait this long at most for the force to go
    release_pull_max_n: float = 1.0        # ramping down, the loop may pull back this much (N) to let go
    retreat_wait_s: float = 5.0            # at the standoff: wait this long at most for the vehicle

    def __post_init__(self) -> None:
        for k in ContactConfig.__slots__:
            v = getattr(self, k)
            if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v) or v <= 0:
                raise ValueError(f"contact.{k}: must be a finite number > 0, got {v!r}")
        if self.slide_speed_m_s > self.max_slide_speed_m_s:
            raise ValueError(f"contact.slide_speed_m_s: {self.slide_speed_m_s} exceeds "
                             f"max_slide_speed_m_s {self.max_slide_speed_m_s}")
        if self.contact_speed_m_s > self.max_contact_speed_m_s:
            raise ValueError(f"contact.contact_speed_m_s: {self.contact_speed_m_s} exceeds "
                             f"max_contact_speed_m_s {self.max_contact_speed_m_s}")

    @property
    def spike_force_n(self) -> float:
        return self.max_force_n + 2.0


class ContactFollower:
    """A reference generator for contact (see the module docstring)."""

    def __init__(self, cfg: ContactConfig, limits: MotionLimits, dt_s: float, *, start: TrajectoryState,
                 target_ned_m, normal_ned, force_n: float, dwell_s: float, position_fn: Callable,
                 force_fn: Callable[[], float | None]):
        n = np.asarray(normal_ned, float)
        if not np.all(np.isfinite(n)) or np.linalg.norm(n) < 1e-9:
            raise MotionError("Docking: the surface normal must be a finite non-zero vector")
        self.n = n / np.linalg.norm(n)                 # outward normal (toward the vehicle)
        self.u = -self.n                               # into the wall
        self.target = np.asarray(target_ned_m, float)
        if not np.all(np.isfinite(self.target)):
            raise MotionError("Docking: the target must be finite")
        if not (isinstance(force_n, (int, float)) and math.isfinite(force_n) and force_n > 0):
            raise MotionError(f"Docking.force_n: must be > 0, got {force_n!r}")
        if force_n > cfg.max_force_n:
            raise MotionError(f"Docking.force_n: {force_n:g} N exceeds what the vehicle may push "
                              f"({cfg.max_force_n:g} N)")
        self.cfg = cfg
        self.limits = limits
        self.dt_s = float(dt_s)
        self.force_sp_n = float(force_n)
        self.dwell_s = max(0.0, float(dwell_s))
        self.position_fn = position_fn
        self.force_fn = force_fn
        self.yaw_rad = math.atan2(self.u[1], self.u[0])
        p0 = np.asarray(start.pos_ned_m, float)
        # the approach line: through the target along the normal; s = CG position along u from the point
        # where the tip touches the (expected) surface; negative = out in front of it
        self.cg_at_contact = self.target + self.n * cfg.probe_reach_m + np.array([0.0, 0.0, cfg.probe_above_cg_m])
        lateral = (p0 - self.cg_at_contact) - float((p0 - self.cg_at_contact) @ self.u) * self.u
        if float(np.linalg.norm(lateral)) > 0.5:
            raise MotionError(f"Docking: start {tuple(round(float(x), 2) for x in p0)} is "
                              f"{float(np.linalg.norm(lateral)):.2f} m off the approach line (Approach first)")
        self.s_ref = float((p0 - self.cg_at_contact) @ self.u)
        self.s_standoff = -cfg.standoff_m
        self.v_ref = 0.0
        self.time_s = 0.0
        self.phase = ContactPhase.APPROACH
        self.outcome = ContactOutcome.RUNNING
        self.mode = "dock"
        self.events: list[tuple[float, str, dict]] = []
        self.f_cmd_n = 0.0                              # the ramped setpoint
        self.f_int_n = 0.0
        self.f_meas_n = 0.0
        self._hold_s = 0.0
        self._low_s = 0.0
        self._stall_s = 0.0                             # stopped at the surface with some force (approach)
        self._ramp_end_s = 0.0                          # ramped down to zero, waiting for the force to go
        self._wait_s = 0.0                              # at the standoff, waiting for the vehicle
        self.contact_speed_m_s: float | None = None     # measured speed along the normal at first contact
        self.peak_force_n = 0.0
        self._last_pos: np.ndarray | None = None
        self._est = 0.0
        # WallSlide: the tangent, the reference's offset along it, its speed and the goal
        self.t_dir = np.zeros(3)
        self.l_ref = 0.0
        self.v_lat = 0.0
        self._slide_goal = 0.0
        self._slide_speed = cfg.slide_speed_m_s
        self.slide_stats: dict | None = None            # the last (or running) slide's figures

    # --------------------------------------------------------------------------------- interface
    @property
    def state(self) -> TrajectoryState:
        p = self._ref_pos()
        return TrajectoryState(tuple(float(x) for x in p), tuple(float(x) for x in self._ref_vel()),
                               (0.0, 0.0, 0.0), self.yaw_rad)

    def _ref_pos(self) -> np.ndarray:
        return self.cg_at_contact + self.u * self.s_ref + self.t_dir * self.l_ref

    def _ref_vel(self) -> np.ndarray:
        return self.u * self.v_ref + self.t_dir * self.v_lat

    @property
    def surface_point_ned_m(self) -> np.ndarray:
        """Where the tip's reference meets the surface now (the docking point, moved by the slides)."""
        c = self.cfg
        return (self.cg_at_contact + self.t_dir * self.l_ref - self.n * c.probe_reach_m
                - np.array([0.0, 0.0, c.probe_above_cg_m]))

    @property
    def done(self) -> bool:
        if self.phase is ContactPhase.DONE:
            return True
        return self.mode == "dock" and self.outcome is ContactOutcome.DOCKED

    @property
    def sliding(self) -> bool:
        return self.mode == "slide"

    @property
    def remaining_s(self) -> float:
        c = self.cfg
        approach = max(0.0, -self.s_ref) / c.contact_speed_m_s + 2.0
        ramps = 2 * self.force_sp_n / c.force_ramp_n_s + 2.0
        retreat = c.standoff_m / c.retreat_speed_m_s + 2.0
        if self.mode == "slide":
            return abs(self._slide_goal - self.l_ref) / self._slide_speed + 3.0
        return approach + ramps + self.dwell_s + retreat

    def sample_at(self, t_s: float) -> TrajectorySample:
        return self._sample()

    def brake(self) -> None:
        """A brake / operator stop in contact is an undock (never a hard stop against the wall)."""
        self.undock("brake")

    def set_waypoints(self, items) -> None:
        raise MotionError("a contact primitive cannot be replanned")

    def append(self, items) -> None:
        raise MotionError("a contact primitive cannot be extended")

    def slide(self, tangent_ned, distance_m: float, speed_m_s: float | None = None) -> float:
        """WallSlide: move ``distance_m`` along ``tangent_ned`` (projected onto the surface) at ``speed_m_s``,
        holding the normal force; only while docked.  Returns the unit tangent's length before projection
        was applied (1.0 for a tangent already on the surface)."""
        c = self.cfg
        if self.outcome is not ContactOutcome.DOCKED or self.phase is not ContactPhase.HOLD or self.mode != "dock":
            raise MotionError("WallSlide: the vehicle is not docked (Dock first)")
        t = np.asarray(tangent_ned, float)
        if t.shape != (3,) or not np.all(np.isfinite(t)):
            raise MotionError("WallSlide: the direction must be three finite numbers")
        t_on = t - float(t @ self.u) * self.u
        norm = float(np.linalg.norm(t_on))
        if norm < 1e-6 or norm < 0.2 * float(np.linalg.norm(t)):
            raise MotionError("WallSlide: the direction must lie along the surface, not into or out of it")
        if not (isinstance(distance_m, (int, float)) and math.isfinite(distance_m) and 0 < distance_m <= c.max_slide_m):
            raise MotionError(f"WallSlide.distance_m: must be in (0, {c.max_slide_m:g}] m, got {distance_m!r}")
        speed = c.slide_speed_m_s if speed_m_s is None else speed_m_s
        if not (isinstance(speed, (int, float)) and math.isfinite(speed) and 0 < speed <= c.max_slide_speed_m_s):
            raise MotionError(f"WallSlide.speed_m_s: must be in (0, {c.max_slide_speed_m_s:g}] m/s, got {speed!r}")
        # a new tangent: fold the offset travelled so far into the contact point, then slide from there
        self.cg_at_contact = self.cg_at_contact + self.t_dir * self.l_ref
        self.t_dir = t_on / norm
        self.l_ref, self.v_lat = 0.0, 0.0
        self._slide_goal = float(distance_m)
        self._slide_speed = float(speed)
        self.mode = "slide"
        self.slide_stats = {"distance_m": 0.0, "in_band_m": 0.0, "samples": 0, "in_band": 0,
                            "max_err_n": 0.0, "setpoint_n": self.force_sp_n}
        self._event("slide", distance_m=round(float(distance_m), 3), speed_m_s=round(float(speed), 3),
                    tangent=[round(float(x), 3) for x in self.t_dir])
        return norm

    def friction_ff_vector(self) -> np.ndarray:
        """Friction per newton of normal force met by a slide along ``t_dir`` (the wheels' model): the rolling
        coefficient on the horizontal part of the tangent, the sliding one on its vertical part."""
        t = self.t_dir
        t_v = np.array([0.0, 0.0, float(t[2])])
        return self.cfg.slide_rolling_ff * (t - t_v) + self.cfg.slide_friction_ff * t_v

    def undock(self, why: str = "undock") -> None:
        self.mode = "undock"
        self.v_lat = 0.0
        if self.phase in (ContactPhase.APPROACH,):
            self.phase = ContactPhase.RETREAT
        elif self.phase in (ContactPhase.RAMP_UP, ContactPhase.HOLD):
            self.phase = ContactPhase.RAMP_DOWN
        self._event("undock", why=why)

    def set_force(self, force_n: float) -> None:
        if not (math.isfinite(force_n) and 0 < force_n <= self.cfg.max_force_n):
            raise MotionError(f"force setpoint {force_n!r} N outside (0, {self.cfg.max_force_n:g}]")
        self.force_sp_n = float(force_n)

    # --------------------------------------------------------------------------------- the step
    def update(self) -> TrajectorySample:
        c, dt = self.cfg, self.dt_s
        self.time_s += dt
        f = self.force_fn()
        if f is not None and math.isfinite(f):
            self.f_meas_n = float(f)
        F = self.f_meas_n
        self.peak_force_n = max(self.peak_force_n, F)
        pos = self.position_fn()
        s_meas = None
        if pos is not None:
            pv = np.asarray(pos, float)
            s_meas = float((pv - self.cg_at_contact) @ self.u)
            if self._last_pos is not None:
                v = float((pv - self._last_pos) @ self.u) / dt
                self._est += 0.3 * (v - self._est)
            self._last_pos = pv
        # -- safety first
        if self.phase not in (ContactPhase.RETREAT, ContactPhase.DONE) and F > c.spike_force_n:
            self._abort(ContactOutcome.ABORTED_SPIKE, force_n=round(F, 2))
        ph = self.phase
        if ph is ContactPhase.APPROACH:
            # a gentle touch may never reach the threshold: the autopilot pushes the reference's lead only with
            # its velocity loop (bounded by the profile's speed); a vehicle stopped at the expected surface, its
            # reference running ahead and some force on the probe, has touched
            stalled = (s_meas is not None and s_meas > -0.05 and self.s_ref - s_meas > 0.03
                       and abs(self._est) < 0.2 * c.contact_speed_m_s and F > 0.5 * c.contact_threshold_n)
            self._stall_s = self._stall_s + dt if stalled else 0.0
            if F > c.contact_threshold_n or self._stall_s >= 0.5:
                self.contact_speed_m_s = self._est
                self._event("contact", force_n=round(F, 2), speed_m_s=round(self._est, 3),
                            stalled=bool(F <= c.contact_threshold_n))
                self.phase = ContactPhase.RAMP_UP
                self.f_cmd_n = min(F, self.force_sp_n)
                if s_meas is not None:
                    self.s_ref = s_meas
                self.v_ref = 0.0
            elif self.s_ref > c.max_overtravel_m:
                self._abort(ContactOutcome.ABORTED_NO_CONTACT, s_m=round(self.s_ref, 3))
            else:
                self._move_toward(c.max_overtravel_m + 1.0, c.contact_speed_m_s)
        if self.phase in (ContactPhase.RAMP_UP, ContactPhase.HOLD, ContactPhase.RAMP_DOWN):
            self._regulate(F, s_meas)
        if self.mode == "slide" and self.phase is ContactPhase.HOLD:
            self._slide_step(F, pos)
        if self.phase is ContactPhase.RETREAT:
            self.f_cmd_n = 0.0
            self.f_int_n = 0.0
            if self._move_toward(self.s_standoff, c.retreat_speed_m_s):
                # the reference is at the standoff: done when the vehicle is too (or after a while)
                self._wait_s += dt
                if s_meas is None or s_meas <= self.s_standoff + 0.05 or self._wait_s >= c.retreat_wait_s:
                    self.phase = ContactPhase.DONE
                    if self.outcome in (ContactOutcome.RUNNING, ContactOutcome.DOCKED):
                        self.outcome = ContactOutcome.UNDOCKED
                    self._event("standoff", s_m=None if s_meas is None else round(s_meas - self.s_standoff, 3))
        return self._sample()

    def _regulate(self, F: float, s_meas: float | None) -> None:
        c, dt = self.cfg, self.dt_s
        if self.phase is ContactPhase.RAMP_DOWN:
            self.f_cmd_n = max(0.0, self.f_cmd_n - c.force_ramp_n_s * dt)
            if self.f_cmd_n <= 0.0:
                self._ramp_end_s += dt
            # released when the force is gone (the loop pulls back against whatever still pushes: after a long
            # contact the autopilot's velocity integrator has wound up toward the wall), or after a while
            if self.f_cmd_n <= 0.0 and (F <= 0.5 * c.contact_threshold_n or self._ramp_end_s >= c.release_wait_s):
                self.f_int_n = 0.0
                self.phase = ContactPhase.RETREAT
                self.v_ref = 0.0
                self._event("released", force_n=round(F, 2))
                return
        else:
            self.f_cmd_n = min(self.force_sp_n, self.f_cmd_n + c.force_ramp_n_s * dt)
            if self.phase is ContactPhase.RAMP_UP and self.f_cmd_n >= self.force_sp_n:
                self.phase = ContactPhase.HOLD
                self._event("holding", force_n=round(F, 2))
        err = self.f_cmd_n - F
        if self.phase is not ContactPhase.RAMP_DOWN or err < 0:
            # (ramping down, the integral only lets go: it never pushes harder than it did)
            self.f_int_n = float(np.clip(self.f_int_n + c.force_ki_1_s * err * dt, -0.5 * c.max_force_n,
                                         0.5 * c.max_force_n))
        # admittance on the reference along the normal
        self.v_ref = float(np.clip(err / c.admittance_damping_n_s_m, -c.max_ref_speed_m_s, c.max_ref_speed_m_s))
        self.s_ref += self.v_ref * dt
        if s_meas is not None:
            self.s_ref = float(np.clip(self.s_ref, s_meas - c.max_ref_offset_m, s_meas + c.max_ref_offset_m))
        # lost contact while regulating
        if self.phase is ContactPhase.HOLD and F < 0.5 * c.contact_threshold_n:
            self._low_s += dt
            if self._low_s >= c.lost_contact_s:
                self._abort(ContactOutcome.ABORTED_LOST, force_n=round(F, 2))
                return
        else:
            self._low_s = 0.0
        if self.phase is ContactPhase.HOLD and self.mode == "dock":
            self._hold_s += dt
            if self._hold_s >= self.dwell_s and self.outcome is ContactOutcome.RUNNING:
                self.outcome = ContactOutcome.DOCKED
                self._event("docked", force_n=round(F, 2))

    def _slide_step(self, F: float, pos) -> None:
        c, dt = self.cfg, self.dt_s
        before = self.l_ref
        l_meas = None if pos is None else float((np.asarray(pos, float) - self.cg_at_contact) @ self.t_dir)
        d = self._slide_goal - self.l_ref
        if abs(d) < 1e-4 and abs(self.v_lat) < 1e-3:
            self.v_lat = 0.0
            self.mode = "dock"
            st = self.slide_stats or {}
            self._event("slid", distance_m=round(st.get("distance_m", 0.0), 3),
                        in_band_m=round(st.get("in_band_m", 0.0), 3), max_err_n=round(st.get("max_err_n", 0.0), 2))
            return
        v_stop = math.sqrt(2 * c.accel_m_s2 * abs(d))
        v_des = math.copysign(min(self._slide_speed, v_stop), d)
        self.v_lat += float(np.clip(v_des - self.v_lat, -c.accel_m_s2 * dt, c.accel_m_s2 * dt))
        step = self.v_lat * dt
        if abs(step) >= abs(d):
            self.l_ref, self.v_lat = self._slide_goal, 0.0
        else:
            self.l_ref += step
        if l_meas is not None and abs(self.l_ref - l_meas) > c.max_slide_lead_m:
            # the tip sticks (friction): the reference waits for the vehicle rather than running away
            self.l_ref = l_meas + math.copysign(c.max_slide_lead_m, self.l_ref - l_meas)
            self.v_lat = float(np.clip(self.v_lat, -self._slide_speed, self._slide_speed))
        st = self.slide_stats
        if st is not None:
            moved = abs(self.l_ref - before)
            err = abs(F - self.force_sp_n)
            st["distance_m"] += moved
            st["samples"] += 1
            st["max_err_n"] = max(st["max_err_n"], err)
            if err <= 1.0:
                st["in_band_m"] += moved
                st["in_band"] += 1

    def _move_toward(self, s_goal: float, speed: float) -> bool:
        """Move the reference along the normal toward ``s_goal`` with bounded speed and acceleration; True
        when there."""
        c, dt = self.cfg, self.dt_s
        d = s_goal - self.s_ref
        if abs(d) < 1e-4 and abs(self.v_ref) < 1e-3:
            self.v_ref = 0.0
            return True
        v_stop = math.sqrt(2 * c.accel_m_s2 * abs(d))
        v_des = math.copysign(min(speed, v_stop), d)
        dv = float(np.clip(v_des - self.v_ref, -c.accel_m_s2 * dt, c.accel_m_s2 * dt))
        self.v_ref += dv
        step = self.v_ref * dt
        if abs(step) >= abs(d):
            self.s_ref = s_goal
            self.v_ref = 0.0
            return True
        self.s_ref += step
        return False

    def _abort(self, outcome: ContactOutcome, **detail) -> None:
        if self.outcome not in (ContactOutcome.RUNNING, ContactOutcome.DOCKED):
            return
        self.outcome = outcome
        self.mode = "undock"
        self.v_lat = 0.0
        self._event("abort", reason=outcome.value, **detail)
        self.phase = ContactPhase.RAMP_DOWN if self.phase in (ContactPhase.RAMP_UP, ContactPhase.HOLD) \
            else ContactPhase.RETREAT
        if outcome is ContactOutcome.ABORTED_SPIKE:
            self.f_cmd_n = 0.0            # a spike: stop pushing at once
            self.f_int_n = min(0.0, self.f_int_n)

    def _event(self, kind: str, **detail) -> None:
        self.events.append((self.time_s, kind, detail))

    def _sample(self) -> TrajectorySample:
        p = self._ref_pos()
        if self.phase in (ContactPhase.APPROACH, ContactPhase.DONE):
            push = 0.0
        elif self.phase is ContactPhase.RETREAT:
            push = 0.0
        elif self.phase is ContactPhase.RAMP_DOWN:
            push = max(-self.cfg.release_pull_max_n, self.f_cmd_n + self.f_int_n)   # may pull back, a little
        else:
            push = max(0.0, self.f_cmd_n + self.f_int_n)
        acc = self.u * (push / self.cfg.mass_kg)
        if self.mode == "slide" and abs(self.v_lat) > 1e-3:
            # the tip's friction opposes the slide: push through it (rolling along the horizontal, sliding
            # the tyres across the wheels along the vertical)
            acc = acc + self.friction_ff_vector() * math.copysign(max(0.0, self.f_meas_n) / self.cfg.mass_kg,
                                                                  self.v_lat)
        return TrajectorySample(self.time_s, tuple(float(x) for x in p), tuple(float(x) for x in self._ref_vel()),
                                tuple(float(x) for x in acc), self.yaw_rad, 0.0, done=self.done)


__all__ = ["ContactConfig", "ContactFollower", "ContactOutcome", "ContactPhase"]
