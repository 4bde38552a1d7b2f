"""The Primitive Supervisor's pure core: one motion primitive being flown along a trajectory generator.

``Execution.step(now_s, measured)`` advances the reference (whole control cycles, with a catch-up cap),
compares the measured position with the reference of the instant the measurement was taken (so telemetry
latency is not counted as tracking error), watches e_max and the yaw error against the table's Δθ_max, and
decides success, tracking error, timeout or preemption.  No I/O, no clock of its own: tests drive it with any
times they like.  ``setpoint_of`` is the one conversion from a trajectory sample to the wire's setpoint.
"""

from __future__ import annotations

import math
from typing import Sequence

import numpy as np

from companion.control_manager import ProfileChoice
from companion.supervisor.types import (PrimitiveResult, PrimitiveStatus, Preemption, Progress, StepOutput,
                                        SupervisorConfig, _Stats)
from planner.motion_types import TrajectorySample
from planner.trajectory import TrajectoryGenerator


class Execution:
    """Pure core: one primitive being flown along ``gen`` — steps, monitors, decides the result."""

    def __init__(self, name: str, gen: TrajectoryGenerator, choice: ProfileChoice, cfg: SupervisorConfig,
                 start_s: float):
        self.name = name
        self.gen = gen
        self.choice = choice
        self.cfg = cfg
        self.start_s = start_s
        self.gen_t0_s = gen.time_s
        self.planned_end_s = gen.time_s + gen.remaining_s      # in the generator's time
        self.stats = _Stats()
        self._bad_since: float | None = None
        self._done_since: float | None = None
        self._last_step_s: float | None = None
        self.preemption: Preemption | None = None
        self.result: PrimitiveResult | None = None
        self._history: list[tuple[float, tuple]] = []
        self._yaw_history: list[tuple[float, float]] = []
        self.yaw_worst = 0.0
        self._yaw_bad_since: float | None = None

    @property
    def e_max_m(self) -> float:
        return self.gen.limits.e_max_m

    def _finish(self, status: PrimitiveStatus, now_s: float, msg: str = "", pos=None) -> PrimitiveResult:
        self.result = PrimitiveResult(status, self.name, msg, self.gen.limits.profile_name, now_s - self.start_s,
                                      self.stats.worst, self.stats.total / max(1, self.stats.n), self.e_max_m,
                                      self.stats.n, self.preemption, None if pos is None else tuple(pos),
                                      self.stats.p95(), self.yaw_worst)
        return self.result

    def preempt(self, kind: Preemption, now_s: float) -> PrimitiveResult | None:
        """BRAKE / OPERATOR: brake now, finish PREEMPTED when stopped.  SUPERSEDED: finish now."""
        self.preemption = kind
        if kind is Preemption.SUPERSEDED:
            return self._finish(PrimitiveStatus.PREEMPTED, now_s, "superseded by a newer primitive")
        if kind in (Preemption.BRAKE, Preemption.OPERATOR):
            self.gen.brake()
        return None

    def replan(self, items: Sequence) -> None:
        """Fly ``items`` from the current reference instead (MotionError leaves the plan unchanged)."""
        self.gen.set_waypoints(items)
        self.preemption = Preemption.REPLAN
        self.replanned()
        self._done_since = None

    def _ref_at(self, t_s: float):
        """The reference position handed out at clock time ``t_s`` (interpolated over recent cycles)."""
        h = self._history
        if not h or t_s >= h[-1][0]:
            return h[-1][1] if h else None
        if t_s <= h[0][0]:
            return h[0][1]
        lo, hi = 0, len(h) - 1
        while hi - lo > 1:
            mid = (lo + hi) // 2
            if h[mid][0] <= t_s:
                lo = mid
            else:
                hi = mid
        (t0, p0), (t1, p1) = h[lo], h[hi]
        u = (t_s - t0) / (t1 - t0) if t1 > t0 else 1.0
        return tuple(a + u * (b - a) for a, b in zip(p0, p1))

    def append(self, items: Sequence) -> None:
        """Add waypoints to the running multi-waypoint flight (the seed's incremental multi-fly): what
        was already generated is kept.  MotionError leaves the plan unchanged."""
        self.gen.append(items)
        self.replanned()
        self._done_since = None

    def _yaw_ref_at(self, t_s: float) -> float | None:
        h = self._yaw_history
        if not h:
            return None
        best = h[-1][1]
        for t, y in reversed(h):
            if t <= t_s:
                return y
            best = y
        return best

    def step(self, now_s: float, measured_pos_ned_m, measured_time_s: float | None = None,
             measured_yaw_rad: float | None = None) -> StepOutput:
        """Advance the reference to ``now_s`` (whole cycles, up to the catch-up cap) and judge.

        The tracking error compares the measured position with the reference of the instant it was
        measured (``measured_time_s``, clock time; None = now), so telemetry latency is not counted
        as tracking error."""
        n = 1
        if self._last_step_s is not None:
            n = int(round((now_s - self._last_step_s) / self.cfg.dt_s))
            n = max(1, min(n, self.cfg.max_catch_up_cycles))
        self._last_step_s = now_s if self._last_step_s is None else self._last_step_s + n * self.cfg.dt_s
        for _ in range(n):
            sample = self.gen.update()
        self._history.append((now_s, sample.pos_ned_m))
        self._yaw_history.append((now_s, sample.yaw_rad))
        while len(self._history) > 2 and self._history[0][0] < now_s - 2.0:
            self._history.pop(0)
            self._yaw_history.pop(0)
        yaw_err = 0.0
        if measured_yaw_rad is not None and math.isfinite(measured_yaw_rad):
            t_m = now_s if measured_time_s is None else min(now_s, measured_time_s)
            yref = self._yaw_ref_at(t_m)
            if yref is not None:
                yaw_err = abs(math.remainder(measured_yaw_rad - yref, 2 * math.pi))
                self.yaw_worst = max(self.yaw_worst, yaw_err)
        err = math.inf
        if measured_pos_ned_m is not None:
            t_m = now_s if measured_time_s is None else min(now_s, measured_time_s)
            ref = self._ref_at(t_m)
            err = float(np.linalg.norm(np.asarray(measured_pos_ned_m) - np.asarray(ref)))
            self.stats.add(err)
        if self.result is not None:
            return StepOutput(sample, err, self.result)
        e_max = self.e_max_m
        y_max = self.gen.limits.yaw_e_max_rad
        if y_max is not None and yaw_err > self.cfg.error_fail_factor * y_max:
            self._yaw_bad_since = now_s if self._yaw_bad_since is None else self._yaw_bad_since
            if now_s - self._yaw_bad_since > self.cfg.error_grace_s:
                return StepOutput(sample, err, self._finish(
                    PrimitiveStatus.TRACKING_ERROR, now_s,
                    f"yaw error {yaw_err:.3f} rad > {self.cfg.error_fail_factor:g} x {y_max:g} rad "
                    f"for {now_s - self._yaw_bad_since:.2f} s", measured_pos_ned_m))
        else:
            self._yaw_bad_since = None
        if err > self.cfg.error_fail_factor * e_max:
            self._bad_since = now_s if self._bad_since is None else self._bad_since
            if now_s - self._bad_since > self.cfg.error_grace_s:
                return StepOutput(sample, err, self._finish(
                    PrimitiveStatus.TRACKING_ERROR, now_s,
                    f"tracking error {err:.3f} m > {self.cfg.error_fail_factor:g} x e_max {e_max:g} m "
                    f"for {now_s - self._bad_since:.2f} s", measured_pos_ned_m))
        else:
            self._bad_since = None
        if self.gen.done:
            self._done_since = now_s if self._done_since is None else self._done_since
            if err <= e_max:
                if self.preemption in (Preemption.BRAKE, Preemption.OPERATOR):
                    return StepOutput(sample, err, self._finish(PrimitiveStatus.PREEMPTED, now_s,
                                                                f"stopped by {self.preemption.value}",
                                                                measured_pos_ned_m))
                return StepOutput(sample, err, self._finish(PrimitiveStatus.SUCCEEDED, now_s, "",
                                                            measured_pos_ned_m))
            if now_s - self._done_since > self.cfg.settle_timeout_s:
                return StepOutput(sample, err, self._finish(
                    PrimitiveStatus.TRACKING_ERROR, now_s, f"did not settle within e_max {e_max:g} m "
                    f"({err:.3f} m after {self.cfg.settle_timeout_s:g} s)", measured_pos_ned_m))
        limit = self.cfg.timeout_factor * self.planned_s + self.cfg.settle_timeout_s + 1.0
        if now_s - self.start_s > limit:
            return StepOutput(sample, err, self._finish(PrimitiveStatus.TIMEOUT, now_s,
                                                        f"not done after {limit:.1f} s", measured_pos_ned_m))
        return StepOutput(sample, err)

    @property
    def planned_s(self) -> float:
        """Planned duration of the flight (from its start to the end of the current plan)."""
        return self.planned_end_s - self.gen_t0_s

    def replanned(self) -> None:
        self.planned_end_s = self.gen.time_s + self.gen.remaining_s

    def progress(self, now_s: float, err: float) -> Progress:
        if self.gen.done:
            frac = 1.0
        else:
            frac = min(1.0, max(0.0, (self.gen.time_s - self.gen_t0_s) / max(self.planned_s, 1e-9)))
        return Progress(self.name, now_s, frac, err, self.gen.limits.profile_name)


def setpoint_of(s: TrajectorySample, *, acceleration: bool = True):
    """The ``TrajectorySetpoint`` of a sample: position with velocity and acceleration feed-forward, yaw.

    (The reference's yaw is sent; its yaw rate is not, as before.)
    """
    from asv_common.setpoint import NAN3, TrajectorySetpoint
    return TrajectorySetpoint(s.time_s, position_ned_m=tuple(s.pos_ned_m), velocity_ned_m_s=tuple(s.vel_ned_m_s),
                              acceleration_ned_m_s2=tuple(s.acc_ned_m_s2) if acceleration else NAN3,
                              yaw_rad=float(s.yaw_rad))
