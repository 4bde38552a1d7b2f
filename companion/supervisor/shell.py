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
import logging
from dataclasses import dataclass
from typing import Any, Callable, Sequence

import numpy as np

from companion.control_manager import ControlError, ControlManager, OperativeMode, ProfileChoice
from companion.supervisor.core import Execution, setpoint_of
from companion.supervisor.types import PrimitiveResult, PrimitiveStatus, Preemption, Progress, SupervisorConfig
from planner.motion_types import MotionError, TrajectorySample, TrajectoryState
from planner.primitives import (Brake, Docking, Escape, Land, MotionPrimitive, ReplanFlyLinearTo, TakeOff, UnDocking,
                                WallSlide, plan_items)
from companion.supervisor.contact import ContactConfig, ContactFollower, ContactOutcome, ContactPhase
from planner.trajectory import TrajectoryGenerator
from mavlink_bridge.aio import cancel_and_wait

log = logging.getLogger("asv.supervisor")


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
        self._lease = None              # the setpoint stream's lease (mavlink_bridge.offboard.StreamLease)
        self.feed_listeners: list[Callable[[], None]] = []    # called after each setpoint (measurements)
        # contact: the force sensor (companion.force.ForceSensorComponent) and the contact controller's
        # settings; ``contact`` is the follower that keeps regulating while the vehicle stays docked
        self.force_sensor = None
        self.contact_config = ContactConfig()
        self.contact: ContactFollower | None = None
        self.contact_events: list[tuple[float, str, dict]] = []

    # ------------------------------------------------------------------ lifecycle
    @property
    def lease(self):
        """The setpoint stream's lease: the supervisor is the one producer of offboard setpoints.  Taken at
        ``start`` (or first use); a lease revoked by the service's safe ending is not taken again until a
        new primitive starts streaming."""
        if self._lease is None:
            self._lease = self.system.offboard.lease("primitive-supervisor")
        return self._lease

    async def _stop_stream(self) -> None:
        if self._lease is not None and self._lease.held:
            await self._lease.stop()

    def _retake_lease(self) -> None:
        if self._lease is not None and not self._lease.held:
            self._lease = None

    async def start(self, tg: asyncio.TaskGroup | None = None) -> None:
        self.lease  # noqa: B018  the property takes the setpoint stream's lease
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
        if self._lease is not None:
            if self._lease.held and self.system.offboard.streaming:
                await self._lease.stop()
            self._lease.release()
            self._lease = None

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

    def _feed(self, s: TrajectorySample, contact: bool = False) -> None:
        if self._lease is None or not self._lease.held:
            return                      # the stream was taken back (safe ending): produce nothing
        # in contact the acceleration feed-forward carries the force: always sent
        self._lease.feed(setpoint_of(s, acceleration=self.cfg.feed_acceleration or contact))
        self._ref = s.state() if self._running is None else self._running.execution.gen.state
        self.fed += 1
        for fn in self.feed_listeners:
            fn()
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
                await self._stop_stream()
            else:
                t_meas = getattr(st, "position_sample_time_s", None)
                t_meas = st.position_time_s if t_meas is None else t_meas
                out = ex.step(now, st.position_ned_m, t_meas, st.yaw_rad)
                self.last_error_m = out.tracking_error_m
                if self.trace is not None:
                    self.trace.append((now, out.sample.pos_ned_m, st.position_ned_m))
                self._feed(out.sample, contact=isinstance(ex.gen, ContactFollower))
                if r.on_progress is not None:
                    try:
                        r.on_progress(ex.progress(now, out.tracking_error_m))
                    except Exception:       # a subscriber's bug never stops the vehicle's stream
                        log.exception("progress callback failed")
                if out.result is not None:
                    self._hold = out.sample
                    self._resolve(out.result)
        elif self.contact is not None:
            # docked between primitives: the contact loop keeps regulating (or retreats after an abort)
            fol = self.contact
            if lost:
                self.contact = None
                self._hold = None
                await self._stop_stream()
            else:
                sample = fol.update()
                self._feed(sample, contact=True)
                self._note_contact(fol)
                if fol.phase is ContactPhase.DONE:
                    self.contact = None
                    self._hold = sample
        elif self._hold is not None:
            if lost:
                self._hold = None
                await self._stop_stream()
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
        if isinstance(prim, Docking):
            return await self._docking(prim, demand, profile, on_progress)
        if isinstance(prim, UnDocking) and self.contact is not None:
            return await self._undocking(prim, demand, profile, on_progress)
        if isinstance(prim, WallSlide):
            return await self._wallslide(prim, demand, profile, on_progress)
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

    async def teleop(self, *, max_speed_m_s: float, demand: Any = None,
                     mode: OperativeMode = OperativeMode.FREE_FLIGHT, profile: str | None = None,
                     on_progress: Callable[[Progress], None] | None = None):
        """Start a velocity-commanded flight (teleoperation) from the current reference; returns the follower
        (``set_target(vel_ned, yaw_rate)``) and the task that ends with the primitive's result (preempted by
        the next primitive, ``hold`` or ``brake``).  ``ControlError`` / ``MotionError`` before anything moves."""
        from planner.velocity import VelocityFollower
        st = self.system.state
        if not (st.armed and st.in_air):
            raise MotionError("teleop: the vehicle is not flying (take off first)")
        choice = self.control.select(demand, mode, profile=profile)
        lim = choice.limits.capped(max_speed_m_s)
        now = self.clock.now_s()
        r = self._running
        start = r.execution.gen.state if r is not None else self._start_state()
        gen = VelocityFollower(lim, self.cfg.dt_s, start=start)
        if r is not None:
            r.execution.preemption = Preemption.SUPERSEDED
            self._resolve(r.execution._finish(PrimitiveStatus.PREEMPTED, now, "superseded by Teleop"))
        ex = Execution("Teleop", gen, choice, self.cfg, now)
        task = asyncio.get_running_loop().create_task(self._run(ex, on_progress), name="supervisor-teleop")
        return gen, task

    async def _run(self, ex: Execution, on_progress, *, switch: bool = True) -> PrimitiveResult:
        if switch and (self.control.active is None or self.control.active.name != ex.choice.profile.name):
            try:
                await self.control.apply(ex.choice.profile)
            except ControlError as exc:
                return PrimitiveResult(PrimitiveStatus.DENIED, ex.name, str(exc))
        fut = asyncio.get_running_loop().create_future()
        first_needed = not self.system.offboard.streaming or self.system.state.mode != "OFFBOARD"
        if first_needed:
            self._retake_lease()
            # the stream starts on the reference's current state; OFFBOARD needs a fresh stream first
            s0 = ex.gen.sample_at(ex.gen.time_s)
            self._hold = s0
            self.lease.feed(setpoint_of(s0, acceleration=self.cfg.feed_acceleration))
            await self.start()
            self._seen_offboard = False
            try:
                await self.lease.start()
            except Exception as exc:
                self._hold = None
                return PrimitiveResult(PrimitiveStatus.DENIED, ex.name, f"offboard refused: {exc}")
            ex.start_s = self.clock.now_s()
        await self.start()
        self._running = _Running(ex, fut, on_progress)
        return await fut

    # ------------------------------------------------------------------ contact
    def _note_contact(self, fol: ContactFollower) -> None:
        while len(self.contact_events) < len(fol.events):
            t, kind, detail = fol.events[len(self.contact_events)]
            self.contact_events.append((self.clock.now_s(), kind, detail))
            log.info("contact: %s %s", kind, detail)

    def _contact_force_fn(self, normal):
        sensor, system = self.force_sensor, self.system
        return lambda: sensor.normal_force_n(system.state.attitude, normal)

    async def _docking(self, prim: Docking, demand, profile, on_progress) -> PrimitiveResult:
        """Approach along the normal, detect contact, regulate ``prim.force_n`` for ``prim.dwell_s``; then
        the vehicle stays docked (``self.contact`` keeps regulating) until UnDocking."""
        name = "Docking"
        try:
            choice = self.control.select(demand, OperativeMode.CONTACT, profile=profile)
            st = self.system.state
            if self.force_sensor is None or not self.force_sensor.fresh():
                return PrimitiveResult(PrimitiveStatus.DENIED, name,
                                       "no force sensor readings (asv/<id>/sensors/wrench)")
            if not (st.armed and st.in_air):
                return PrimitiveResult(PrimitiveStatus.DENIED, name, "vehicle is not flying (take off first)")
            if self.contact is not None:
                return PrimitiveResult(PrimitiveStatus.BAD_INPUT, name, "already docked (UnDocking first)")
            start = self._start_state()
            fol = ContactFollower(self.contact_config, choice.limits, self.cfg.dt_s, start=start,
                                  target_ned_m=prim.target_ned_m, normal_ned=prim.normal_ned, force_n=prim.force_n,
                                  dwell_s=prim.dwell_s, position_fn=lambda: self.system.state.position_ned_m,
                                  force_fn=self._contact_force_fn(prim.normal_ned))
        except (MotionError, ControlError) as exc:
            return PrimitiveResult(PrimitiveStatus.BAD_INPUT, name, str(exc))
        self.force_sensor.tare()            # free flight: the bias
        self.contact_events = []
        return await self._run_contact(Execution(name, fol, choice, self.cfg, self.clock.now_s()), fol, on_progress)

    async def _undocking(self, prim: UnDocking, demand, profile, on_progress) -> PrimitiveResult:
        fol = self.contact
        self.contact = None
        fol.undock("UnDocking")
        choice = self.control.select(demand, OperativeMode.CONTACT, profile=profile)
        return await self._run_contact(Execution("UnDocking", fol, choice, self.cfg, self.clock.now_s()), fol,
                                       on_progress)

    async def _wallslide(self, prim: WallSlide, demand, profile, on_progress) -> PrimitiveResult:
        """Slide along the surface while docked (the follower's ``slide``); the vehicle stays docked after it.
        BAD_INPUT, before anything moves, when not docked or for a direction off the surface."""
        name = "WallSlide"
        fol = self.contact
        if fol is None or fol.outcome is not ContactOutcome.DOCKED or fol.phase is not ContactPhase.HOLD \
                or fol.mode != "dock":
            return PrimitiveResult(PrimitiveStatus.BAD_INPUT, name, "the vehicle is not docked (Dock first)")
        try:
            choice = self.control.select(demand, OperativeMode.CONTACT, profile=profile)
            fol.slide(prim.tangent_ned(fol.n), prim.distance_m, prim.speed_m_s)
        except (MotionError, ControlError) as exc:
            return PrimitiveResult(PrimitiveStatus.BAD_INPUT, name, str(exc))
        self.contact = None
        return await self._run_contact(Execution(name, fol, choice, self.cfg, self.clock.now_s()), fol, on_progress)

    async def _run_contact(self, ex: Execution, fol: ContactFollower, on_progress) -> PrimitiveResult:
        from dataclasses import replace
        factor = self.contact_config.max_tracking_error_m / max(ex.e_max_m, 1e-6)
        ex.cfg = replace(ex.cfg, error_fail_factor=max(self.cfg.error_fail_factor, factor))
        r = self._running
        if r is not None:
            r.execution.preemption = Preemption.SUPERSEDED
            self._resolve(r.execution._finish(PrimitiveStatus.PREEMPTED, self.clock.now_s(),
                                              f"superseded by {ex.name}"))

        def progress(p):
            self._note_contact(fol)
            if on_progress is not None:
                on_progress(p)
        res = await self._run(ex, progress)
        self._note_contact(fol)
        aborted = fol.outcome not in (ContactOutcome.RUNNING, ContactOutcome.DOCKED, ContactOutcome.UNDOCKED)
        if fol.phase is not ContactPhase.DONE:
            # docked (success), or the execution failed in contact: the loop keeps running between
            # primitives, and anything but success undocks and retreats
            if not (res.ok and fol.outcome is ContactOutcome.DOCKED):
                fol.undock(f"{ex.name} {res.status.value}")
            self.contact = fol
        if aborted:
            return replace(res, status=PrimitiveStatus.ABORTED, message=f"{fol.outcome.value}: "
                           f"{[e for e in fol.events if e[1] == 'abort']}")
        return res

    def switch_profile(self, name: str, demand: Any = None,
                       mode: OperativeMode = OperativeMode.FREE_FLIGHT) -> asyncio.Task:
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

    async def hold(self) -> PrimitiveResult | None:
        """Stop the running primitive (brake) and hold the reference in OFFBOARD; None if nothing ran."""
        r = self._running
        if r is None:
            return None
        r.execution.preempt(Preemption.OPERATOR, self.clock.now_s())
        await asyncio.shield(r.future)
        return r.future.result()

    async def leave_offboard(self, action: Callable[[], Any], why: str) -> None:
        """Hand the vehicle to one of the autopilot's own modes (hold, land, return): the running primitive
        ends PREEMPTED, ``action()`` commands the mode first and only then does the stream stop (no moment
        in which PX4 would see offboard loss).  ``action``'s errors propagate; the stream keeps holding then."""
        now = self.clock.now_s()
        if self._running is not None:
            self._resolve(self._running.execution._finish(PrimitiveStatus.PREEMPTED, now, why))
        if self._ref is not None and self._hold is None and self.system.offboard.streaming:
            r = self._ref
            self._hold = TrajectorySample(now, r.pos_ned_m, (0.0, 0.0, 0.0), (0.0, 0.0, 0.0), r.yaw_rad, 0.0)
        await action()
        self._hold = None
        self._ref = None
        if self.system.offboard.streaming:
            await self._stop_stream()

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
    def reference(self) -> TrajectoryState | None:
        """The reference state last handed to the autopilot (None before the first)."""
        return self._ref

    def predicted_path(self, horizon_s: float, step_s: float) -> tuple[list[tuple[float, float, float]], bool]:
        """The reference committed ahead: positions every ``step_s`` (vehicle seconds) over ``horizon_s`` from
        now, and whether the vehicle is moving along it.  Holding, hovering or on the ground: the one position
        where it stays.  (A velocity-commanded flight, teleop or contact, is not committed ahead: its
        reference now, and moving.)"""
        r = self._running
        if r is not None:
            gen = r.execution.gen
            if hasattr(gen, "sample_at") and hasattr(gen, "time_s"):
                t0 = gen.time_s
                n = max(1, int(horizon_s / step_s) + 1)
                path = [tuple(float(x) for x in gen.sample_at(t0 + k * step_s).pos_ned_m) for k in range(n)]
                return path, not gen.done
            st = gen.state if hasattr(gen, "state") else self._ref
            if st is not None:
                return [tuple(float(x) for x in st.pos_ned_m)], True
        ref = self._hold.pos_ned_m if self._hold is not None else (self._ref.pos_ned_m if self._ref else None)
        if ref is None:
            ref = self.system.state.position_ned_m
        return ([tuple(float(x) for x in ref)] if ref is not None else []), False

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
            # height above home: PX4's local origin is its estimator's, not the ground (0.1-0.3 m off)
            def up(s) -> float:
                home = getattr(s, "home", None)
                home_d = home.position_ned_m[2] if home is not None else 0.0
                return home_d - s.position_ned_m[2]
            await self.system.wait_for(lambda s: s.position_ned_m is not None
                                       and abs(up(s) - prim.alt_m) < choice.profile.e_max_m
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
            await self._stop_stream()
        try:
            await self.system.wait_for(lambda s: s.landed_state == LandedState.ON_GROUND, self.cfg.land_timeout_s)
        except (asyncio.TimeoutError, TimeoutError):
            return PrimitiveResult(PrimitiveStatus.TIMEOUT, "Land", "not landed")
        p = self.system.state.position_ned_m
        return PrimitiveResult(PrimitiveStatus.SUCCEEDED, "Land", "", duration_s=self.clock.now_s() - t0,
                               final_pos_ned_m=tuple(p) if p else None)


__all__ = ["PrimitiveSupervisor"]

