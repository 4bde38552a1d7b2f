"""Primitive Supervisor: executes motion primitives by streaming a jerk-limited reference to the autopilot.

For: the executive (task decomposition hands it micro-actions with constraints) and the path monitor
(brake / escape / replan).  The seed (AIRobots, "Low Level Supervisory Control"): the Primitive
Supervisor receives micro-actions and constraints, lets the Control Manager select the controller,
generates the trajectory and executes it.

Consumes: motion primitives (``planner.primitives``), per-segment demands (``SegmentDemand`` or the
planner's ``SegmentConstraints``), the operative mode, a ``mavlink_bridge.System``-like object
(``state``, ``offboard.feed/start/stop/streaming``, ``action.arm/takeoff/land``, ``params``), a clock
(``companion.clock.Clock``: ``now_s()``, ``async sleep(s)``) and a ``ControlManager``.
Produces: offboard setpoints (position, velocity and acceleration feed-forward, yaw) every ``dt_s`` of
the clock; ``Progress`` reports; one ``PrimitiveResult`` (``PrimitiveStatus`` enum) per primitive.

Structure: a pure, synchronous core (``Execution.step(now_s, measured) -> StepOutput``: reference
sample, tracking error against the profile's e_max — and yaw error against the table's Δθ_max —
compared with the reference of the instant the measurement was taken, success / failure) and a thin
asyncio shell
(``PrimitiveSupervisor``) whose one loop is the only setpoint producer: it steps the running execution,
or holds the last reference between primitives, so the bridge's dead-man never trips while the
companion is healthy and the reference never jumps from one primitive to the next.  Any cycle may be
preempted: ``brake()``, ``replan(waypoints)`` (continue from the current reference, no stop), a new
``execute`` (the running one ends PREEMPTED), or ``preempt_operator()``.

Bad input (NaN or out-of-geofence waypoints, collinear circle, unknown profile, no profile meeting the
demand) ends the primitive with ``BAD_INPUT`` before any setpoint is sent.
"""

from __future__ import annotations

import asyncio
import enum
import logging
import math
from dataclasses import dataclass, field
from typing import Any, Callable, Sequence

import numpy as np

from companion.control_manager import ControlError, ControlManager, OperativeMode, ProfileChoice
from planner.motion_types import MotionError, MotionLimits, TrajectorySample, TrajectoryState, Waypoint
from planner.primitives import (Brake, Escape, FlyLinearTo, Land, MotionPrimitive, ReplanFlyLinearTo, TakeOff,
                                plan_items)
from planner.trajectory import TrajectoryGenerator
from mavlink_bridge.aio import cancel_and_wait

log = logging.getLogger("asv.supervisor")


class PrimitiveStatus(enum.Enum):
    SUCCEEDED = "succeeded"
    BAD_INPUT = "bad_input"              # refused before anything moved
    DENIED = "denied"                    # the autopilot refused (arming, mode, parameters)
    TRACKING_ERROR = "tracking_error"    # the vehicle left the e_max tube for too long / did not settle
    OFFBOARD_LOST = "offboard_lost"      # the autopilot left OFFBOARD (failsafe, operator, RC)
    PREEMPTED = "preempted"              # brake, replan, a newer primitive, or the operator
    TIMEOUT = "timeout"
    INTERNAL_ERROR = "internal_error"    # a fault in the companion: the reference is held where it was


class Preemption(enum.Enum):
    BRAKE = "brake"
    REPLAN = "replan"
    SUPERSEDED = "superseded"
    OPERATOR = "operator"


@dataclass(frozen=True, slots=True)
class Progress:
    primitive: str
    time_s: float                 # clock time
    fraction: float               # 0..1 of the planned duration
    tracking_error_m: float
    profile: str


@dataclass(frozen=True, slots=True)
class PrimitiveResult:
    status: PrimitiveStatus
    primitive: str
    message: str = ""
    profile: str = ""
    duration_s: float = 0.0
    max_tracking_error_m: float = 0.0
    mean_tracking_error_m: float = 0.0
    e_max_m: float = 0.0
    cycles: int = 0
    preemption: Preemption | None = None
    final_pos_ned_m: tuple[float, float, float] | None = None
    p95_tracking_error_m: float = 0.0
    max_yaw_error_rad: float = 0.0

    @property
    def ok(self) -> bool:
        return self.status is PrimitiveStatus.SUCCEEDED


@dataclass(frozen=True, slots=True)
class SupervisorConfig:
    """Supervisor settings (all times in the clock's seconds = the vehicle's seconds)."""
    dt_s: float = 0.02                  # control cycle = setpoint rate (50 Hz)
    error_fail_factor: float = 2.0      # failure when the error exceeds factor * e_max ...
    error_grace_s: float = 1.0          # ... for longer than this
    settle_timeout_s: float = 10.0      # after the reference stops: time to come within e_max
    timeout_factor: float = 2.0         # primitive timeout = factor * planned duration + settle timeout
    continue_radius_m: float = 1.0      # continue from the last reference when the vehicle is this close
    takeoff_timeout_s: float = 60.0
    land_timeout_s: float = 120.0
    max_catch_up_cycles: int = 5        # a late loop steps the reference up to this many cycles at once
    geofence_ned_m: tuple | None = None  # ((min n, e, d), (max n, e, d)) or None
    feed_acceleration: bool = True      # send the reference's acceleration as feed-forward
    learn_speed: bool = True            # tell the Control Manager each primitive's tracking (it slows a
                                        # profile whose controller does not keep e_max at the table's speed)

    def __post_init__(self) -> None:
        for k in ("dt_s", "error_fail_factor", "error_grace_s", "settle_timeout_s", "timeout_factor",
                  "continue_radius_m", "takeoff_timeout_s", "land_timeout_s"):
            v = getattr(self, k)
            if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v) or v <= 0:
                raise ValueError(f"supervisor.{k}: must be a finite number > 0, got {v!r}")


@dataclass(frozen=True, slots=True)
class StepOutput:
    sample: TrajectorySample
    tracking_error_m: float
    result: PrimitiveResult | None = None


@dataclass(slots=True)
class _Stats:
    n: int = 0
    total: float = 0.0
    worst: float = 0.0
    values: list = field(default_factory=list)

    def add(self, e: float) -> None:
        self.n += 1
        self.total += e
        self.worst = max(self.worst, e)
        self.values.append(e)

    def p95(self) -> float:
        if not self.values:
            return 0.0
        return float(np.percentile(self.values, 95))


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


@dataclass(slots=True)
class _Running:
    execution: Execution
    future: asyncio.Future
    on_progress: Callable[[Progress], None] | None = None


class PrimitiveSupervisor:
    """Asyncio shell: one streaming loop, primitives executed through it.  ``start(tg)`` / ``stop()``."""

    def __init__(self, system, clock, control: ControlManager, config: SupervisorConfig | None = None):
        self.system = system
        self.clock = clock
        self.control = control
        self.cfg = config or SupervisorConfig()
        self._running: _Running | None = None
        self._hold: TrajectorySample | None = None     # the reference held between primitives
        self._ref: TrajectoryState | None = None       # last reference state handed out
        self._task: asyncio.Task | None = None
        self._wake = asyncio.Event()
        self.setpoints: list[TrajectorySample] | None = None   # record of fed samples (tests, logs)
        self.trace: list[tuple[float, tuple, tuple | None]] | None = None   # (time, reference, measured)
        self.fed = 0
        self.last_error_m = 0.0
        self._seen_offboard = False     # telemetry has shown OFFBOARD since the stream started

    # ------------------------------------------------------------------ lifecycle
    async def start(self, tg: asyncio.TaskGroup | None = None) -> None:
        if self._task is not None and not self._task.done():
            return
        coro = self._loop()
        self._task = tg.create_task(coro, name="primitive-supervisor") if tg else asyncio.create_task(
            coro, name="primitive-supervisor")

    async def stop(self) -> None:
        """Stop streaming (the running primitive ends PREEMPTED).  Does not change the vehicle's mode."""
        if self._running is not None:
            self._resolve(self._running.execution._finish(PrimitiveStatus.PREEMPTED, self.clock.now_s(),
                                                          "supervisor stopped"))
        self._hold = None
        task, self._task = self._task, None
        await cancel_and_wait(task)

    # ------------------------------------------------------------------ helpers
    def _measured_state(self) -> TrajectoryState:
        st = self.system.state
        p = st.position_ned_m
        if p is None:
            raise MotionError("no vehicle position yet")
        v = st.velocity_ned_m_s or (0.0, 0.0, 0.0)
        yaw = st.yaw_rad if st.yaw_rad is not None else 0.0
        return TrajectoryState(tuple(p), tuple(v), (0.0, 0.0, 0.0), float(yaw))

    def _start_state(self) -> TrajectoryState:
        """The last reference if the vehicle is near it and we are streaming (no jump), else measured."""
        m = self._measured_state()
        if self._ref is not None and self.system.offboard.streaming and \
                float(np.linalg.norm(np.subtract(self._ref.pos_ned_m, m.pos_ned_m))) < self.cfg.continue_radius_m:
            return self._ref
        return m

    def _resolve(self, result: PrimitiveResult) -> None:
        r = self._running
        if r is None:
            return
        self._running = None
        if self.cfg.learn_speed and result.profile and result.status in (PrimitiveStatus.SUCCEEDED,
                                                                         PrimitiveStatus.TRACKING_ERROR):
            try:
                self.control.observe(result.profile, result.p95_tracking_error_m, result.cycles)
            except Exception:
                log.exception("control manager could not learn from %s", result.primitive)
        if not r.future.done():
            r.future.set_result(result)
        log.info("primitive %s: %s %s", result.primitive, result.status.value, result.message)

    def _feed(self, s: TrajectorySample) -> None:
        self.system.offboard.feed(setpoint_of(s, acceleration=self.cfg.feed_acceleration))
        self._ref = s.state() if self._running is None else self._running.execution.gen.state
        self.fed += 1
        if self.setpoints is not None:
            self.setpoints.append(s)

    # ------------------------------------------------------------------ the loop
    async def _loop(self) -> None:
        next_s = self.clock.now_s()
        while True:
            now = self.clock.now_s()
            try:
                await self._cycle(now)
            except asyncio.CancelledError:
                raise
            except Exception as exc:        # never let a fault end the stream: fail the primitive, hold
                log.exception("supervisor cycle failed")
                r = self._running
                if r is not None:
                    if self._ref is not None:
                        st = self._ref
                        self._hold = TrajectorySample(now, st.pos_ned_m, (0.0, 0.0, 0.0), (0.0, 0.0, 0.0),
                                                      st.yaw_rad, 0.0)
                    self._resolve(r.execution._finish(PrimitiveStatus.INTERNAL_ERROR, now,
                                                      f"{type(exc).__name__}: {exc}"))
            next_s += self.cfg.dt_s
            if next_s < now - self.cfg.dt_s * self.cfg.max_catch_up_cycles:
                next_s = now
            await self.clock.sleep(max(0.0, next_s - self.clock.now_s()))

    async def _cycle(self, now: float) -> None:
        """One control cycle: step the running primitive (or hold) and feed the setpoint."""
        r = self._running
        lost = False
        if self.system.offboard.streaming:
            mode = self.system.state.mode
            if mode == "OFFBOARD":
                self._seen_offboard = True
            lost = self._seen_offboard and mode != "OFFBOARD"
        if r is not None:
            st = self.system.state
            ex = r.execution
            if lost:
                self._resolve(ex._finish(PrimitiveStatus.OFFBOARD_LOST, now, f"vehicle in {st.mode}",
                                         st.position_ned_m))
                self._hold = None
                await self.system.offboard.stop()
            else:
                out = ex.step(now, st.position_ned_m, st.position_time_s, st.yaw_rad)
                self.last_error_m = out.tracking_error_m
                if self.trace is not None:
                    self.trace.append((now, out.sample.pos_ned_m, st.position_ned_m))
                self._feed(out.sample)
                if r.on_progress is not None:
                    try:
                        r.on_progress(ex.progress(now, out.tracking_error_m))
                    except Exception:       # a subscriber's bug never stops the vehicle's stream
                        log.exception("progress callback failed")
                if out.result is not None:
                    self._hold = out.sample
                    self._resolve(out.result)
        elif self._hold is not None:
            if lost:
                self._hold = None
                await self.system.offboard.stop()
            else:
                self._feed(self._hold)

    # ------------------------------------------------------------------ primitives
    async def execute(self, prim: MotionPrimitive, demand: Any = None,
                      mode: OperativeMode = OperativeMode.FREE_FLIGHT, *, profile: str | None = None,
                      on_progress: Callable[[Progress], None] | None = None) -> PrimitiveResult:
        """Fly ``prim`` under ``demand`` in ``mode`` (or with the named ``profile``); returns when done."""
        name = type(prim).__name__
        now = self.clock.now_s()
        if isinstance(prim, Land):
            return await self._land()
        if isinstance(prim, Brake):
            return await self.brake()
        # ---- validation: nothing is sent before all of this passes
        try:
            choice = self.control.select(demand, mode, profile=profile)
            st = self.system.state
            # geometry first (NaN, geofence, circles), whatever the vehicle is doing
            probe = self._measured_state() if st.position_ned_m is not None else TrajectoryState((0.0, 0.0, 0.0))
            probe_items = plan_items(prim, probe)
            if probe_items:
                TrajectoryGenerator(choice.limits, self.cfg.dt_s, start=probe,
                                    geofence_ned_m=self.cfg.geofence_ned_m).validate(probe_items)
            if isinstance(prim, TakeOff) and not (st.armed and st.in_air):
                items = plan_items(prim, self._measured_state())
                gen0 = TrajectoryGenerator(choice.limits, self.cfg.dt_s, geofence_ned_m=self.cfg.geofence_ned_m)
                gen0._check_point("TakeOff target", items[0].pos_ned_m)
                return await self._takeoff(prim, choice)
            if not (st.armed and st.in_air):
                return PrimitiveResult(PrimitiveStatus.DENIED, name, "vehicle is not flying (take off first)")
            start = self._start_state()
            items = plan_items(prim, start)
            gen = TrajectoryGenerator(choice.limits, self.cfg.dt_s, start=start,
                                      geofence_ned_m=self.cfg.geofence_ned_m)
            gen.set_waypoints(items)
        except (MotionError, ControlError) as exc:
            return PrimitiveResult(PrimitiveStatus.BAD_INPUT, name, str(exc))
        # ---- replan: continue the running generator (no stop, no jump)
        r = self._running
        if isinstance(prim, (ReplanFlyLinearTo, Escape)) and r is not None and \
                choice.profile.name == r.execution.gen.limits.profile_name:
            try:
                r.execution.gen.set_waypoints(items)
            except MotionError as exc:
                return PrimitiveResult(PrimitiveStatus.BAD_INPUT, name, str(exc))
            old = r
            ex = Execution(name, old.execution.gen, choice, self.cfg, now)
            ex._last_step_s = old.execution._last_step_s
            ex._history = old.execution._history
            ex._yaw_history = old.execution._yaw_history
            old.execution.preemption = Preemption.REPLAN
            self._resolve(old.execution._finish(PrimitiveStatus.PREEMPTED, now, f"replaced by {name}"))
            return await self._run(ex, on_progress, switch=False)
        # ---- a running primitive is superseded; continue from its reference
        if r is not None:
            start = r.execution.gen.state
            try:
                gen = TrajectoryGenerator(choice.limits, self.cfg.dt_s, start=start,
                                          geofence_ned_m=self.cfg.geofence_ned_m)
                gen.set_waypoints(plan_items(prim, start))
            except MotionError as exc:
                return PrimitiveResult(PrimitiveStatus.BAD_INPUT, name, str(exc))
            r.execution.preemption = Preemption.SUPERSEDED
            self._resolve(r.execution._finish(PrimitiveStatus.PREEMPTED, now, f"superseded by {name}"))
        return await self._run(Execution(name, gen, choice, self.cfg, now), on_progress)

    async def _run(self, ex: Execution, on_progress, *, switch: bool = True) -> PrimitiveResult:
        if switch and (self.control.active is None or self.control.active.name != ex.choice.profile.name):
            try:
                await self.control.apply(ex.choice.profile)
            except ControlError as exc:
                return PrimitiveResult(PrimitiveStatus.DENIED, ex.name, str(exc))
        fut = asyncio.get_running_loop().create_future()
        first_needed = not self.system.offboard.streaming or self.system.state.mode != "OFFBOARD"
        if first_needed:
            # the stream starts on the reference's current state; OFFBOARD needs a fresh stream first
            s0 = ex.gen.sample_at(ex.gen.time_s)
            self._hold = s0
            self.system.offboard.feed(setpoint_of(s0, acceleration=self.cfg.feed_acceleration))
            await self.start()
            self._seen_offboard = False
            try:
                await self.system.offboard.start()
            except Exception as exc:
                self._hold = None
                return PrimitiveResult(PrimitiveStatus.DENIED, ex.name, f"offboard refused: {exc}")
            ex.start_s = self.clock.now_s()
        await self.start()
        self._running = _Running(ex, fut, on_progress)
        return await fut

    def switch_profile(self, name: str, demand: Any = None, mode: OperativeMode = OperativeMode.FREE_FLIGHT) -> asyncio.Task:
        """Change the controller profile in flight: the running trajectory continues from its current
        state under the new limits (no setpoint jump), and the autopilot is switched by parameters —
        after the reference has come within the new limits when they are tighter."""
        choice = self.control.select(demand, mode, profile=name)
        r = self._running
        if r is not None:
            r.execution.gen.set_limits(choice.limits)
            r.execution.choice = choice
            r.execution.replanned()
        return asyncio.get_running_loop().create_task(self._apply_when_within(choice))

    async def _apply_when_within(self, choice: ProfileChoice) -> None:
        lim = choice.limits
        for _ in range(int(30.0 / self.cfg.dt_s)):
            ref = self._ref
            if ref is None or all(abs(v) <= vm * 1.001 for v, vm in zip(ref.vel_ned_m_s, lim.max_vel_ned_m_s)):
                break
            await self.clock.sleep(self.cfg.dt_s)
        await self.control.apply(choice.profile)

    async def brake(self) -> PrimitiveResult:
        """Hard brake (the fastest stop within the limits) from the current reference."""
        r = self._running
        now = self.clock.now_s()
        if r is None:
            return PrimitiveResult(PrimitiveStatus.SUCCEEDED, "Brake", "not moving")
        fut = r.future
        r.execution.preempt(Preemption.BRAKE, now)
        ex = r.execution
        await asyncio.shield(fut)
        res = fut.result()
        return PrimitiveResult(PrimitiveStatus.SUCCEEDED if res.status is PrimitiveStatus.PREEMPTED else res.status,
                               "Brake", res.message, res.profile, res.duration_s, res.max_tracking_error_m,
                               res.mean_tracking_error_m, ex.e_max_m, res.cycles, Preemption.BRAKE,
                               res.final_pos_ned_m)

    def preempt_operator(self) -> bool:
        """The operator's stop: brake the running primitive (it ends PREEMPTED).  False if none runs."""
        r = self._running
        if r is None:
            return False
        r.execution.preempt(Preemption.OPERATOR, self.clock.now_s())
        return True

    def replan(self, waypoints: Sequence) -> None:
        """Replace the running flight's remaining path (no stop, no jump).  MotionError if bad."""
        r = self._running
        if r is None:
            raise MotionError("replan: no primitive is running")
        r.execution.replan(list(waypoints))

    def append(self, waypoints: Sequence) -> None:
        """Add waypoints beyond the running flight's last one (no change to what is already flying)."""
        r = self._running
        if r is None:
            raise MotionError("append: no primitive is running")
        r.execution.append(list(waypoints))

    @property
    def running(self) -> str | None:
        return None if self._running is None else self._running.execution.name

    # ------------------------------------------------------------------ take-off and landing
    async def _takeoff(self, prim: TakeOff, choice: ProfileChoice) -> PrimitiveResult:
        """On the ground: the autopilot's own take-off (PX4 AUTO.TAKEOFF) to ``alt_m``, then hold."""
        t0 = self.clock.now_s()
        if self.control.active is None or self.control.active.name != choice.profile.name:
            try:
                await self.control.apply(choice.profile)
            except ControlError as exc:
                return PrimitiveResult(PrimitiveStatus.DENIED, "TakeOff", str(exc))
        try:
            await self.system.action.arm()
            await self.system.action.takeoff(prim.alt_m)
        except Exception as exc:
            return PrimitiveResult(PrimitiveStatus.DENIED, "TakeOff", str(exc))
        try:
            # reached and settled (the autopilot's climb has ended), so offboard starts from rest
            await self.system.wait_for(lambda s: s.position_ned_m is not None
                                       and abs(-s.position_ned_m[2] - prim.alt_m) < choice.profile.e_max_m
                                       and s.velocity_ned_m_s is not None
                                       and max(map(abs, s.velocity_ned_m_s)) < 0.1,
                                       self.cfg.takeoff_timeout_s)
        except (asyncio.TimeoutError, TimeoutError):
            return PrimitiveResult(PrimitiveStatus.TIMEOUT, "TakeOff", "take-off altitude not reached")
        self._ref = None
        p = self.system.state.position_ned_m
        return PrimitiveResult(PrimitiveStatus.SUCCEEDED, "TakeOff", "", choice.profile.name,
                               self.clock.now_s() - t0, final_pos_ned_m=tuple(p) if p else None)

    async def _land(self) -> PrimitiveResult:
        from mavlink_bridge.types import LandedState
        t0 = self.clock.now_s()
        if self._running is not None:
            self._resolve(self._running.execution._finish(PrimitiveStatus.PREEMPTED, t0, "superseded by Land"))
        try:
            await self.system.action.land()
        except Exception as exc:
            return PrimitiveResult(PrimitiveStatus.DENIED, "Land", str(exc))
        self._hold = None
        self._ref = None
        if self.system.offboard.streaming:
            await self.system.offboard.stop()
        try:
            await self.system.wait_for(lambda s: s.landed_state == LandedState.ON_GROUND, self.cfg.land_timeout_s)
        except (asyncio.TimeoutError, TimeoutError):
            return PrimitiveResult(PrimitiveStatus.TIMEOUT, "Land", "not landed")
        p = self.system.state.position_ned_m
        return PrimitiveResult(PrimitiveStatus.SUCCEEDED, "Land", "", duration_s=self.clock.now_s() - t0,
                               final_pos_ned_m=tuple(p) if p else None)


__all__ = ["Execution", "PrimitiveResult", "PrimitiveStatus", "PrimitiveSupervisor", "Preemption", "Progress",
           "StepOutput", "SupervisorConfig", "setpoint_of"]
