"""The composition root: ``asv companion`` builds the whole system here, from one config.

What it is for: one place that wires every component of the seed's architecture into a ``CompanionApp``, so
the daemon a user deploys is the system the demo flies:

    stereo voxel mapper   companion.mapping.MappingComponent over the occupancy map (prior = the world's
                          known objects), frames from ``asv/<id>/<mapping.sensor_key>`` (a camera driver on the
                          vehicle, or ``asv sim``)
    Control Manager       companion.control_manager.ControlManager (profiles table, PX4 parameters)
    Force sensor          companion.force.ForceSensorComponent (asv/<id>/sensors/wrench → the contact loop's force)
    Primitive Supervisor  companion.supervisor.PrimitiveSupervisor: the one producer of setpoints (it holds the
                          stream's lease); every motion — mission, operator goto, takeover — flies through it
    path planner +        companion.executive.executor.MotionExecutor: Refine_RRT on the observed map, the path
    path monitor          monitor with Brake / Escape / Replan, its figures from the active profile and the
                          measured link latency
    BDI executive         companion.executive.component.ExecutiveComponent (runtime, plan library, verbs)
    operator verbs        companion.operator.VehicleVerbs, their motion through ``OperatorMotion`` below
    run recorder          companion.run_record.RunRecorder: track, map, planned paths and figures in the run
                          folder, for ``asv report``
    Foxglove view         companion.foxglove_view.FoxgloveView: run.mcap and the live Foxglove WebSocket

Consumes: the app (bridge ``System``, zenoh, bus, clock, run folder), the ``CompanionConfig``, the world, the
plan library and an optional mission.  Produces: ``Composition`` (the parts, for the CLI and tests).
"""

from __future__ import annotations

import asyncio
import logging
import math
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from companion.config import CompanionConfig, resolve_file
from asv_common.profiles import load_profiles
from companion.control_manager import ControlManager, OperativeMode
from companion.executive.beliefs import HealthLimits
from companion.executive.component import ExecutiveComponent
from companion.executive.executor import MotionExecutor, ObservedWorldMap
from companion.executive.flight import SupervisorFlight
from companion.executive.runtime import Outcome, RuntimeSettings
from companion.executive.types import Mission, PlanLibrary
from companion.bus import Event
from companion.monitor import MonitorLimits
from companion.run_record import RunRecorder
from companion.supervisor import PrimitiveSupervisor, SupervisorConfig
from asv_common.world import World

log = logging.getLogger("asv.companion")


@dataclass(slots=True)
class Composition:
    occupancy: Any
    mapping: Any
    control: ControlManager
    supervisor: PrimitiveSupervisor
    flight: SupervisorFlight
    executor: MotionExecutor
    executive: ExecutiveComponent
    recorder: RunRecorder
    motion: "OperatorMotion"
    teleop: Any = None


def link_latency_s(system, default_s: float = 0.05) -> float:
    """One-way latency to the autopilot: half the TIMESYNC round trip (``default_s`` before the first)."""
    rtt = getattr(getattr(system, "timesync", None), "rtt_s", None)
    if rtt is None or not math.isfinite(rtt) or rtt < 0:
        return default_s
    return 0.5 * float(rtt)


def make_monitor_limits(cfg: CompanionConfig, control: ControlManager, system):
    """``limits(constraints) -> MonitorLimits`` from the active controller profile and the measured latency:
    braking deceleration and jerk are the profile's, latency = link + telemetry period + one monitor period +
    the decision latency of the config."""
    planner = cfg.planner
    mon = cfg.monitor

    def limits(cons: dict) -> MonitorLimits:
        prof = control.active or control.table.default
        jerk = min(prof.max_jerk_m_s3)
        if control.airframe_max_jerk_m_s3 is not None:
            jerk = min(jerk, control.airframe_max_jerk_m_s3)
        latency = link_latency_s(system) + 1.0 / max(1.0, cfg.telemetry.pose_hz) + mon.period_s \
            + mon.decision_latency_s
        need = float(cons.get("min_clearance_m", planner.min_clearance_m))
        return MonitorLimits(max_decel_m_s2=min(prof.max_acc_m_s2), max_jerk_m_s3=jerk, latency_s=latency,
                             min_clearance_m=max(0.2, 0.5 * need), escape_distance_m=planner.escape_distance_m,
                             escape_speed_m_s=planner.escape_speed_m_s, max_deviation_m=mon.max_deviation_m,
                             check_step_m=mon.check_step_m)
    return limits


class OperatorMotion:
    """How the operator's verbs move the vehicle: through the same planner, monitor and supervisor as a mission,
    under one authority (``companion.autonomy``): the autonomy level and who holds control.

    ``authorize(verb, user, role)`` arbitrates: while the executive flies a mission, goto / takeoff / teleop are
    refused (pause or take over first); while an operator holds control, everyone else's motion is refused
    unless they take over; hold, land and return are always accepted from an operator and take control (the
    executive's running primitive is braked, the mission waits for a handback).
    """

    def __init__(self, system, supervisor: PrimitiveSupervisor, flight: SupervisorFlight, executor: MotionExecutor,
                 executive: ExecutiveComponent, clock, *, publish=None, goto_constraints: dict | None = None,
                 bus=None):
        from companion.autonomy import Authority, ProposalDesk
        self.system = system
        self.sup = supervisor
        self.flight = flight
        self.executor = executor
        self.executive = executive
        self.clock = clock
        self.bus = bus
        self.publish = publish or (lambda key, obj: None)
        self.goto_constraints = dict(goto_constraints or {})
        self._task: asyncio.Task | None = None
        self.last_outcome: Outcome | None = None
        self.authority = Authority(since_s=clock.now_s())
        self.desk = ProposalDesk(clock, self.publish)

    # ------------------------------------------------------------------ authority

    def _mission_flying(self) -> bool:
        base = self.executive.runtime.base
        return base.mission_status == "running" and base.control == "autonomous" and not base.paused

    def _changed(self, why: str, user: str) -> None:
        d = self.authority.as_dict()
        self.publish("executive/autonomy", d)
        if self.bus is not None:
            from companion.bus import Event
            self.bus.publish(Event("autonomy", self.clock.now_s(), "operator", {**d, "why": why, "by": user}))

    async def take(self, user: str, level, why: str) -> str | None:
        """``user`` takes control at ``level`` (assisted or manual); None, or why not."""
        from companion.autonomy import Level
        rt = self.executive.runtime
        if rt.base.mission_status == "running" and rt.base.control == "autonomous":
            ok, reason = await rt.operator("takeover")
            if not ok:
                return f"cannot take control from the executive: {reason}"
        previous = self.authority.holder
        self.authority = self.authority.take(user, level, self.clock.now_s())
        if level is Level.MANUAL:
            await self.cancel()
            from mavlink_bridge.errors import BridgeError
            try:       # the autopilot's own position control, flown by RC / a GCS joystick
                await self.sup.leave_offboard(lambda: self.system.action.set_mode("POSCTL"), "manual control")
            except BridgeError as exc:
                self.authority = self.authority.take(user, Level.ASSISTED, self.clock.now_s())
                self._changed(f"{why}; manual refused by the autopilot ({exc})", user)
                return None
        self._changed(f"{why} (from {previous})", user)
        return None

    async def give_back(self, user: str, role: str) -> str | None:
        rt = self.executive.runtime
        try:
            self.authority = self.authority.give_back(user, admin=role == "admin", now_s=self.clock.now_s())
        except PermissionError as exc:
            return str(exc)
        await self.cancel()
        if rt.base.control == "operator":
            ok, reason = await rt.operator("handback")
            if not ok:
                return reason
        self._changed("handback", user)
        return None

    async def set_level(self, user: str, role: str, level_name: str) -> str | None:
        from companion.autonomy import Level
        try:
            level = Level(level_name)
        except ValueError:
            return f"unknown autonomy level {level_name!r} (levels: {', '.join(v.value for v in Level)})"
        if level in (Level.ASSISTED, Level.MANUAL):
            holder = self.authority.holder
            if self.authority.operator_holds and holder != user and role != "admin":
                return f"{holder} holds control: take over first"
            return await self.take(user, level, f"autonomy {level.value}")
        self.authority = self.authority.set_auto_level(level, self.clock.now_s())
        self.executor.approve = self.approve if level is Level.SUPERVISED else None
        self.executive.runtime.approve = self.approve if level is Level.SUPERVISED else None
        self._changed(f"executive level {level.value}", user)
        return None

    async def approve(self, kind: str, reason: str, detail: dict, timeout_s: float | None = None) -> bool:
        """Supervised mode: ask the operator; True only when approved in time."""
        return await self.desk.ask(kind, reason, detail, timeout_s=timeout_s) == "approved"

    async def authorize(self, verb: str, user: str, role: str) -> str | None:
        """None when ``user`` may ``verb`` now (taking control where the verb implies it); else why not."""
        from companion.autonomy import SAFETY_VERBS, Level
        why = self.authority.refusal(verb, user, mission_flying=self._mission_flying())
        if why is not None:
            return why
        if verb in SAFETY_VERBS and (self._mission_flying() or
                                     (self.authority.operator_holds and self.authority.holder != user)):
            return await self.take(user, Level.ASSISTED, f"{verb} (safety)")
        if verb in ("goto", "takeoff", "teleop") and not self.authority.operator_holds:
            return await self.take(user, Level.ASSISTED, verb)
        return None

    async def authority_verb(self, user: str, role: str) -> dict:
        return {"autonomy": self.authority.as_dict(), "proposals": [p.as_dict() for p in self.desk.open.values()]}

    # ------------------------------------------------------------------ motion

    async def cancel(self) -> None:
        t, self._task = self._task, None
        if t is not None and not t.done():
            t.cancel()
            try:
                await t
            except (asyncio.CancelledError, Exception):
                pass

    async def takeoff(self, alt_m: float) -> Outcome:
        await self.cancel()
        return await self.flight.takeoff(alt_m, {})

    async def goto(self, pos_ned_m, yaw_rad: float, tg=None) -> Outcome:
        """Plan to the target; reply once the path is planned (or refused) while the flight goes on."""
        await self.cancel()
        planned = asyncio.get_running_loop().create_future()

        def on_planned(path) -> None:
            if not planned.done():
                planned.set_result(path)

        def told(ok: bool, reason: str) -> None:      # how the goto ended, as the take-off's end is told
            if self.bus is not None:
                self.bus.publish(Event("operator_goto", self.clock.now_s(), "operator",
                                       {"target_ned_m": [round(float(x), 3) for x in pos_ned_m], "ok": ok,
                                        "reason": reason}))

        async def fly() -> Outcome:
            try:
                out = await self.executor.goto(tuple(pos_ned_m), float(yaw_rad), dict(self.goto_constraints),
                                               f"operator goto {list(pos_ned_m)}", on_planned=on_planned)
            except asyncio.CancelledError:
                told(False, "cancelled (another command took over)")
                raise
            self.last_outcome = out
            if not planned.done():
                planned.set_result(None)
            told(out.ok, out.reason)
            return out

        create = tg.create_task if tg is not None else asyncio.get_running_loop().create_task
        self._task = create(fly(), name="operator-goto")
        path = await planned
        if path is None:
            out = self._task.result() if self._task.done() else Outcome(False, "no_path")
            return out
        # answer once the vehicle is on its way (the supervisor flies it in OFFBOARD), or after 5 s anyway
        for _ in range(100):
            if self._task.done() or (self.sup.running is not None and self.system.state.mode == "OFFBOARD"):
                break
            await self.clock.sleep(0.05)
        if self._task.done() and not self._task.result().ok:
            return self._task.result()
        return Outcome(True, data={"waypoints": len(path)})

    async def hold(self) -> None:
        await self.cancel()
        await self.sup.leave_offboard(self.system.action.hold, "operator: hold")

    async def land(self) -> None:
        await self.cancel()
        await self.sup.leave_offboard(self.system.action.land, "operator: land")

    async def rtl(self) -> None:
        await self.cancel()
        await self.sup.leave_offboard(self.system.action.rtl, "operator: return to launch")


def prepare_map(cfg: CompanionConfig, world: World):
    """The occupancy map with the world's known objects as its prior and its clearance computed: seconds of
    work, done before the autopilot link exists (nothing waits on it then)."""
    from mapper.occupancy import OccupancyMap, warm_up
    from mapper.prior import rasterize_prior
    occupancy = OccupancyMap.from_world(world, cfg.mapper)
    rasterize_prior(occupancy, world.known_only())
    warm_up()
    occupancy.refresh_clearance()
    from planner.rrt import warm_up as planner_warm_up
    planner_warm_up()                        # the planner's compiled checks, not inside the first plan
    return occupancy


def compose(app, cfg: CompanionConfig, *, world: World, library: PlanLibrary, mission: Mission | None = None,
            mission_base_dir: Path | None = None, resume: bool = True, on_notify=None,
            occupancy=None) -> Composition:
    """Build every component into ``app`` (added in start order) and return them.  ``occupancy``: the map
    from ``prepare_map`` (made here when not given)."""
    system, clock = app.system, app.clock
    # ---- the map: the world's known objects as the prior, the stereo camera for the rest
    if occupancy is None:
        occupancy = prepare_map(cfg, world)
    mapping = None
    if cfg.mapping.enabled and app.session is not None:
        from companion.mapping import MappingComponent
        mapping = app.add(MappingComponent(app.session, app.vehicle_id, occupancy, clock,
                                           summary_period_s=cfg.mapping.summary_period_s,
                                           sensor_key=cfg.mapping.sensor_key,
                                           vehicle_time_us=lambda: _vehicle_time_us(system, clock)))
    plan_map = ObservedWorldMap(world, occupancy) if mapping is not None else None
    # ---- the low level: Control Manager and Primitive Supervisor
    c = cfg.control
    control = ControlManager(load_profiles(resolve_file(cfg, c.profiles_file)), system.params,
                             mode_profiles={OperativeMode.FREE_FLIGHT: c.free_flight_profiles,
                                            OperativeMode.APPROACH: c.approach_profiles,
                                            OperativeMode.CONTACT: c.contact_profiles},
                             airframe_max_jerk_m_s3=c.airframe_max_jerk_m_s3, speed_margin=c.speed_margin,
                             extra_params=c.autopilot_params,
                             on_event=lambda kind, **d: app.event(kind, **d))
    s = cfg.supervisor
    fence = (tuple(world.bounds_min_ned_m), tuple(world.bounds_max_ned_m))
    supervisor = PrimitiveSupervisor(system, clock, control, SupervisorConfig(
        dt_s=1.0 / cfg.bridge.setpoint_rate_hz, error_fail_factor=s.error_fail_factor,
        error_grace_s=s.error_grace_s, settle_timeout_s=s.settle_timeout_s, timeout_factor=s.timeout_factor,
        continue_radius_m=s.continue_radius_m, takeoff_timeout_s=s.takeoff_timeout_s,
        land_timeout_s=s.land_timeout_s, max_catch_up_cycles=s.max_catch_up_cycles, geofence_ned_m=fence,
        feed_acceleration=s.feed_acceleration, learn_speed=s.learn_speed))
    # ---- the probe's force/torque sensor (a payload sensor on zenoh, like the camera): the contact loop's input
    force_sensor = None
    if app.session is not None:
        from companion.force import ForceSensorComponent
        force_sensor = app.add(ForceSensorComponent(app.session, app.vehicle_id, clock))
        supervisor.force_sensor = force_sensor
    flight = SupervisorFlight(supervisor, system, clock)
    # ---- the path planner and monitor
    ex = cfg.executive

    def executor_event(kind: str, **detail) -> None:
        from companion.bus import Event
        app.bus.publish(Event(kind, clock.now_s(), "executive", detail))

    executor = MotionExecutor(flight, world, state_source=lambda: system.state,
                              map_source=plan_map.current if plan_map is not None else None,
                              planner_config=cfg.planner, planner_timeout_s=ex.planner_timeout_s,
                              approach_lead_m=ex.approach_lead_m, monitor_period_s=cfg.monitor.period_s,
                              max_replans=ex.max_replans, on_event=executor_event, clock=clock,
                              monitor_limits=make_monitor_limits(cfg, control, system),
                              unknown_fn=occupancy.unknown_mask if mapping is not None else None)
    # ---- the executive
    executive = ExecutiveComponent(
        app, world, library=library, supervisor=supervisor, flight=flight, executor=executor,
        occupancy=occupancy if mapping is not None else None, mission=mission, mission_base_dir=mission_base_dir,
        settings=RuntimeSettings(tick_s=ex.tick_s, belief_poll_s=ex.belief_poll_s,
                                 publish_period_s=ex.publish_period_s, speed=float(cfg.companion.speed),
                                 health=HealthLimits(ex.telemetry_timeout_s, ex.battery_low_fraction,
                                                     ex.battery_low_cell_v, ex.max_tracking_failures)),
        on_notify=on_notify, resume=resume, on_mission_end=ex.on_mission_end)
    app.add(executive)
    zen = app.zenoh
    motion = OperatorMotion(system, supervisor, flight, executor, executive, clock, bus=app.bus,
                            publish=(lambda k, o: zen.publish(k, o, reliable=True)) if zen is not None else None)
    executive.motion = motion
    if app.vehicle_verbs is not None:
        app.vehicle_verbs.motion = motion
    _register_autonomy_verbs(app.operator, motion)
    teleop = None
    if cfg.teleop.enabled:
        from dataclasses import replace as _replace

        from companion.teleop import TeleopComponent
        mon = make_monitor_limits(cfg, control, system)
        t = cfg.teleop
        teleop = app.add(TeleopComponent(app, motion, supervisor, executor, max_speed_m_s=t.max_speed_m_s,
                                         deadman_s=t.deadman_s,
                                         limits_source=lambda cons: _replace(mon(cons),
                                                                             min_clearance_m=t.min_clearance_m)))
    if app.telemetry is not None:
        def control_state() -> dict:
            prof = control.active
            return {"time_s": round(clock.now_s(), 3), "profile": prof.name if prof else None,
                    "e_max_m": prof.e_max_m if prof else None, "primitive": supervisor.running,
                    "tracking_error_m": round(float(supervisor.last_error_m), 4),
                    "autonomy": motion.authority.level.value, "holder": motion.authority.holder,
                    "stream_holder": system.offboard.holder}
        app.telemetry.add_topic("control", control_state, cfg.telemetry.mode_hz)
        app.telemetry.add_topic("autonomy", lambda: motion.authority.as_dict(), 1.0)
        from companion.fleet import mission_summary
        app.telemetry.add_topic("mission", lambda: mission_summary(executive.runtime), 1.0)
    if app.session is not None:             # found by asv op fleet through any router: asv/<id>/alive
        from companion.fleet import FleetPresence
        app.add(FleetPresence(app.session, app.vehicle_id))
    if app.session is not None and zen is not None and cfg.fleet.deconflict:
        import time as _time

        from companion.fleet import FleetDeconfliction
        app.add(FleetDeconfliction(app.session, app.vehicle_id, clock=clock, wall_s=_time.time,
                                   speed=cfg.companion.speed, supervisor=supervisor, runtime=executive.runtime,
                                   settings=cfg.fleet, radius_m=cfg.planner.body_radius_m,
                                   publish=lambda k, o: zen.publish(k, o), event=app.event))
    recorder = app.add(RunRecorder(app, world=world, occupancy=occupancy if mapping is not None else None,
                                   mapping=mapping, executor=executor, flight=flight, supervisor=supervisor,
                                   executive=executive))
    # ---- the Foxglove view: the run's MCAP recording and, opt-in, the live WebSocket (same channels)
    if cfg.foxglove.record_mcap or cfg.foxglove.enabled:
        from companion.foxglove_view import FoxgloveView
        app.add(FoxgloveView(app, cfg.foxglove, occupancy=occupancy if mapping is not None else None,
                             executor=executor, supervisor=supervisor, control=control, executive=executive,
                             world=world, sensor_key=cfg.mapping.sensor_key, access=app.access))
    return Composition(occupancy, mapping, control, supervisor, flight, executor, executive, recorder, motion, teleop)


def _register_autonomy_verbs(op, motion: OperatorMotion) -> None:
    from companion.operator import Arg, accepted, rejected

    async def autonomy(level: str | None = None):
        user, role = op.sender
        if level is None:
            return accepted(motion.authority.level.value, **await motion.authority_verb(user, role))
        why = await motion.set_level(user, role, level)
        return rejected(why) if why else accepted(f"autonomy {level}", **motion.authority.as_dict())

    async def decide(approve: bool, pid: int):
        user, _ = op.sender
        why = motion.desk.answer(pid, approve, user)
        return rejected(why) if why else accepted(f"proposal {pid} {'approved' if approve else 'vetoed'}")

    async def approve(proposal_id: int):
        return await decide(True, proposal_id)

    async def veto(proposal_id: int):
        return await decide(False, proposal_id)

    op.register("autonomy", autonomy, (Arg("level", str, required=False, default=None,
                                            choices=("autonomous", "supervised", "assisted", "manual"),
                                            doc="the new level (none: show it)"),),
                doc="the autonomy level and who holds control; set it (assisted / manual take control)")
    pid = (Arg("proposal_id", int, min=1, aliases=("id",), doc="the proposal's id (executive/proposal)"),)
    op.register("approve", approve, pid, doc="supervised mode: approve the executive's proposal")
    op.register("veto", veto, pid, doc="supervised mode: veto the executive's proposal (the vehicle holds)")


def _vehicle_time_us(system, clock) -> int | None:
    """The autopilot's clock now (TIMESYNC), in microseconds, for the mapper's stale-frame check."""
    t = system.autopilot_time_s() if hasattr(system, "autopilot_time_s") else None
    return None if t is None else int(t * 1e6)


__all__ = ["Composition", "OperatorMotion", "compose", "link_latency_s", "make_monitor_limits"]
