"""The composition root: ``asv companion`` builds the whole system here, from one config.

What it is for: one place that wires every component of the seed's architecture into a ``CompanionApp``, so
the daemon a user deploys is the system the demo flies:

    stereo voxel mapper   companion.mapping.MappingComponent over the occupancy map (prior = the world's
                          known objects), frames from ``asv/<id>/<mapping.sensor_key>`` (a camera driver on the
                          vehicle, or ``asv sim``)
    Control Manager       companion.control_manager.ControlManager (profiles table, PX4 parameters)
    Primitive Supervisor  companion.supervisor.PrimitiveSupervisor: the one producer of setpoints (it holds the
                          stream's lease); every motion — mission, operator goto, takeover — flies through it
    path planner +        companion.executive.executor.MotionExecutor: Refine_RRT on the observed map, the path
    path monitor          monitor with Brake / Escape / Replan, its figures from the active profile and the
                          measured link latency
    BDI executive         companion.executive.component.ExecutiveComponent (runtime, plan library, verbs)
    operator verbs        companion.operator.VehicleVerbs, their motion through ``OperatorMotion`` below
    run recorder          companion.run_record.RunRecorder: track, map, planned paths and figures in the run
                          folder, for ``asv report``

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
from companion.control_manager import ControlManager, OperativeMode, load_control_profiles
from companion.executive.component import ExecutiveComponent
from companion.executive.executor import MotionExecutor, ObservedWorldMap
from companion.executive.flight import SupervisorFlight
from companion.executive.runtime import Outcome, RuntimeSettings
from companion.executive.types import Mission, PlanLibrary
from companion.monitor import MonitorLimits
from companion.run_record import RunRecorder
from companion.supervisor import PrimitiveSupervisor, SupervisorConfig
from mapper.world import World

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
    """How the operator's verbs move the vehicle: through the same planner, monitor and supervisor as a mission.

    ``authority(verb)`` arbitrates with the executive: while a mission flies under the executive's control,
    goto and takeoff are refused (pause or take over first); hold, land and return are always allowed and
    take control from the executive first (its running primitive is braked, the mission waits).
    """

    SAFETY = ("hold", "land", "rtl")

    def __init__(self, system, supervisor: PrimitiveSupervisor, flight: SupervisorFlight, executor: MotionExecutor,
                 executive: ExecutiveComponent, clock, *, goto_constraints: dict | None = None):
        self.system = system
        self.sup = supervisor
        self.flight = flight
        self.executor = executor
        self.executive = executive
        self.clock = clock
        self.goto_constraints = dict(goto_constraints or {})
        self._task: asyncio.Task | None = None
        self.last_outcome: Outcome | None = None

    def _mission_flying(self) -> bool:
        base = self.executive.runtime.base
        return base.mission_status == "running" and base.control == "autonomous" and not base.paused

    async def authority(self, verb: str) -> str | None:
        """None when the operator may do ``verb`` now; else the reason it is refused."""
        if not self._mission_flying():
            return None
        if verb in self.SAFETY:
            ok, why = await self.executive.runtime.operator("takeover")
            return None if ok else f"cannot take control from the executive: {why}"
        return (f"mission {self.executive.runtime.base.mission!r} is flying: pause it or take over first "
                f"(asv op call pause | takeover)")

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

        async def fly() -> Outcome:
            out = await self.executor.goto(tuple(pos_ned_m), float(yaw_rad), dict(self.goto_constraints),
                                           f"operator goto {list(pos_ned_m)}", on_planned=on_planned)
            self.last_outcome = out
            if not planned.done():
                planned.set_result(None)
            return out

        create = tg.create_task if tg is not None else asyncio.get_running_loop().create_task
        self._task = create(fly(), name="operator-goto")
        path = await planned
        if path is None:
            out = self._task.result() if self._task.done() else Outcome(False, "no_path")
            return out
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


def compose(app, cfg: CompanionConfig, *, world: World, library: PlanLibrary, mission: Mission | None = None,
            mission_base_dir: Path | None = None, resume: bool = True, on_notify=None) -> Composition:
    """Build every component into ``app`` (added in start order) and return them."""
    system, clock = app.system, app.clock
    # ---- the map: the world's known objects as the prior, the stereo camera for the rest
    from mapper.occupancy import OccupancyMap
    from mapper.prior import rasterize_prior
    occupancy = OccupancyMap.from_world(world, cfg.mapper)
    rasterize_prior(occupancy, world.known_only())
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
    control = ControlManager(load_control_profiles(resolve_file(cfg, c.profiles_file)), system.params,
                             mode_profiles={OperativeMode.FREE_FLIGHT: c.free_flight_profiles,
                                            OperativeMode.APPROACH: c.approach_profiles,
                                            OperativeMode.CONTACT: c.contact_profiles},
                             airframe_max_jerk_m_s3=c.airframe_max_jerk_m_s3, speed_margin=c.speed_margin)
    s = cfg.supervisor
    fence = (tuple(world.bounds_min_ned_m), tuple(world.bounds_max_ned_m))
    supervisor = PrimitiveSupervisor(system, clock, control, SupervisorConfig(
        dt_s=1.0 / cfg.bridge.setpoint_rate_hz, error_fail_factor=s.error_fail_factor,
        error_grace_s=s.error_grace_s, settle_timeout_s=s.settle_timeout_s, timeout_factor=s.timeout_factor,
        continue_radius_m=s.continue_radius_m, takeoff_timeout_s=s.takeoff_timeout_s,
        land_timeout_s=s.land_timeout_s, max_catch_up_cycles=s.max_catch_up_cycles, geofence_ned_m=fence,
        feed_acceleration=s.feed_acceleration, learn_speed=s.learn_speed))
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
                              monitor_limits=make_monitor_limits(cfg, control, system))
    # ---- the executive
    executive = ExecutiveComponent(
        app, world, library=library, supervisor=supervisor, flight=flight, executor=executor,
        occupancy=occupancy if mapping is not None else None, mission=mission, mission_base_dir=mission_base_dir,
        settings=RuntimeSettings(tick_s=ex.tick_s, belief_poll_s=ex.belief_poll_s,
                                 publish_period_s=ex.publish_period_s),
        on_notify=on_notify, resume=resume, on_mission_end=ex.on_mission_end)
    app.add(executive)
    motion = OperatorMotion(system, supervisor, flight, executor, executive, clock)
    if app.vehicle_verbs is not None:
        app.vehicle_verbs.motion = motion
    recorder = app.add(RunRecorder(app, world=world, occupancy=occupancy if mapping is not None else None,
                                   mapping=mapping, executor=executor, flight=flight, supervisor=supervisor,
                                   executive=executive))
    return Composition(occupancy, mapping, control, supervisor, flight, executor, executive, recorder, motion)


def _vehicle_time_us(system, clock) -> int | None:
    """The autopilot's clock now (TIMESYNC), in microseconds, for the mapper's stale-frame check."""
    t = system.autopilot_time_s() if hasattr(system, "autopilot_time_s") else None
    return None if t is None else int(t * 1e6)


__all__ = ["Composition", "OperatorMotion", "compose", "link_latency_s", "make_monitor_limits"]
