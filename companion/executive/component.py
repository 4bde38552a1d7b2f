"""The executive inside ``CompanionApp``: runtime + executor + flight, and its operator verbs.

What it is for: one call, ``install_executive(app, world=..., ...)``, wires the BDI executive into a
running companion: the Primitive Supervisor (or the executive's own ``DirectFlight``), the motion
executor over the known world and the mapper's map (when a ``MappingComponent`` is given), the runtime
publishing on the app's zenoh interface, and these verbs on the app's operator (``asv/<id>/cmd/<verb>``):

    mission       {"yaml": "<mission file text>"}   upload and start a mission (validated first;
                                                     refused while another runs: never merged)
    pause / resume                                   stop where it is (hold) / continue the mission
    takeover / handback                              sliding autonomy: the operator flies (AUTO.LOITER,
                                                     the companion's goto/land verbs), then hands back
    abort                                            end the mission (safe ending: land or hold)
    drop / suspend / resume_goal  {"goal_id": N}    one goal of the mission
    executive                                        beliefs summary, goals and intention stacks

Consumes: the app (``operator``, ``zenoh``, ``system``, ``clock``, ``run_dir``), the plan library, the
world.  Produces: a component (``start(tg)`` / ``stop()``) added to the app; ``.runtime`` for callers.
"""

from __future__ import annotations

import logging
from pathlib import Path

from companion.executive.engine import Engine
from companion.executive.executor import MotionExecutor
from companion.executive.missions import load_mission_text
from companion.executive.plan_library import default_plan_library_path, load_plan_library
from companion.executive.runtime import ExecutiveRuntime, RuntimeSettings
from companion.executive.types import Mission, PlanLibrary
from asv_common.resources import config_path
from asv_common.world import World
from asv_common.yamlio import ConfigError

log = logging.getLogger("asv.executive")


class ExecutiveComponent:
    def __init__(self, app, world: World, *, library: PlanLibrary | None = None, flight: str = "direct",
                 occupancy=None, mission: Mission | None = None, mission_base_dir: Path | None = None,
                 settings: RuntimeSettings = RuntimeSettings(), on_notify=None, resume: bool = True):
        self.app = app
        self.world = world
        self.library = library or load_plan_library(default_plan_library_path())
        self.occupancy = occupancy
        self.initial_mission = mission
        self.mission_base_dir = mission_base_dir
        self.supervisor = None
        if flight == "supervisor":
            from asv_common.profiles import load_profiles
            from companion.control_manager import ControlManager
            from companion.executive.flight import SupervisorFlight
            from companion.supervisor import PrimitiveSupervisor, SupervisorConfig
            cm = ControlManager(load_profiles(), app.system.params)
            fence = (tuple(world.bounds_min_ned_m), tuple(world.bounds_max_ned_m))
            self.supervisor = PrimitiveSupervisor(app.system, app.clock, cm, SupervisorConfig(geofence_ned_m=fence))
            self.flight = SupervisorFlight(self.supervisor, app.system, app.clock)
        elif flight == "direct":
            from companion.executive.flight import DirectFlight, default_profiles_path, load_motion_limits
            self.flight = DirectFlight(app.system, app.clock, load_motion_limits(default_profiles_path()),
                                       geofence_ned_m=(tuple(world.bounds_min_ned_m), tuple(world.bounds_max_ned_m)))
        else:
            raise ValueError(f"flight must be 'supervisor' or 'direct', got {flight!r}")
        from companion.executive.executor import ObservedWorldMap
        self.plan_map = ObservedWorldMap(world, occupancy) if occupancy is not None else None
        self.executor = MotionExecutor(self.flight, world, state_source=lambda: app.system.state,
                                       map_source=self.plan_map.current if self.plan_map is not None else None,
                                       on_event=self._executor_event, clock=app.clock)
        extra = None
        if occupancy is not None:
            def extra() -> dict:
                return {"map_version": int(getattr(occupancy, "version", 0))}
        zen = app.zenoh
        self.runtime = ExecutiveRuntime(
            Engine(self.library), self.executor, clock=app.clock, run_dir=app.run_dir,
            publish=(lambda k, o: zen.publish(k, o)) if zen is not None else None,
            state_source=lambda: app.system.state, extra_beliefs=extra, settings=settings,
            resume=resume, on_notify=self._on_notify)
        self._user_notify = on_notify
        self._register(app.operator)

    # ---------------------------------------------------------------- verbs

    def _register(self, op) -> None:
        from companion.operator import Arg, accepted, rejected

        async def mission(yaml: str) -> object:
            try:
                m = load_mission_text(yaml, self.library, self.world, source="cmd/mission",
                                      base_dir=self.mission_base_dir)
            except ConfigError as exc:
                return rejected(f"mission refused: {exc}")
            ok, why = await self.runtime.submit_mission(m)
            return accepted(f"mission {m.name!r} started", tasks=[t.label for t in m.tasks]) if ok else rejected(why)

        def simple(verb: str):
            async def handler() -> object:
                if verb == "handback" and self.runtime.base.control == "operator" and \
                        getattr(self.app, "vehicle_verbs", None) is not None:
                    await self.app.vehicle_verbs._stop_producer()     # the operator's goto stops feeding
                ok, why = await self.runtime.operator(verb)
                if ok and verb == "takeover" and hasattr(self.flight, "release"):
                    await self.flight.release()
                return accepted(verb) if ok else rejected(why)
            return handler

        def goal(verb: str):
            async def handler(goal_id: int) -> object:
                ok, why = await self.runtime.operator(verb, goal_id)
                return accepted(f"{verb} {goal_id}") if ok else rejected(why)
            return handler

        async def status() -> object:
            return accepted("executive", **self.runtime.status())

        op.register("mission", mission, (Arg("yaml", str, doc="the mission file's text (YAML)"),),
                    doc="upload and start a mission (refused while one runs)")
        docs = {"pause": "pause the mission: the vehicle holds where it is",
                "resume": "resume the paused mission", "takeover": "the operator takes control (sliding autonomy)",
                "handback": "give control back to the executive", "abort": "end the mission (safe ending)"}
        for v, d in docs.items():
            op.register(v, simple(v), (), doc=d)
        for v, d in (("drop", "drop one goal"), ("suspend", "suspend one goal"),
                     ("resume_goal", "resume a suspended goal")):
            op.register(v, goal(v), (Arg("goal_id", int, min=1, doc="goal id (asv op call executive)"),), doc=d)
        op.register("executive", status, (), doc="beliefs, goals and intention stacks")

    def _executor_event(self, kind: str, **detail) -> None:
        """The executor's own events (replans) on the companion's bus: events.jsonl and zenoh."""
        from companion.bus import Event
        self.app.bus.publish(Event(kind, self.app.clock.now_s(), "executive", detail))

    def _on_notify(self, n) -> None:
        if self._user_notify is not None:
            self._user_notify(n)

    # ---------------------------------------------------------------- lifecycle

    async def start(self, tg) -> None:
        if self.supervisor is not None:
            await self.supervisor.start(tg)
        tg.create_task(self._start_when_ready(tg), name="executive-start")

    async def _start_when_ready(self, tg) -> None:
        """Start deliberating (and the first or resumed mission) once the vehicle reports a position."""
        try:
            await self.app.system.wait_for(lambda s: s.position_ned_m is not None and s.link_ok, 60.0)
        except (TimeoutError, Exception) as exc:
            log.error("executive: no vehicle position within 60 s: %s", exc)
            return
        await self.runtime.start(tg)
        if self.initial_mission is not None and not self.runtime.resumed:
            ok, why = await self.runtime.submit_mission(self.initial_mission)
            if not ok:
                log.error("executive: mission refused: %s", why)

    async def stop(self) -> None:
        await self.runtime.stop()
        if self.supervisor is not None:
            await self.supervisor.stop()
        close = getattr(self.flight, "close", None)
        if close is not None:
            await close()


def install_executive(app, world: World, **kw) -> ExecutiveComponent:
    comp = ExecutiveComponent(app, world, **kw)
    app.add(comp)
    return comp


__all__ = ["ExecutiveComponent", "install_executive"]


# ---------------------------------------------------------------------------------------------- CLI hook
# ``asv companion --mission FILE [--world FILE] [--flight supervisor|direct]``: companion/cli.py calls
# ``check_cli_mission(args)`` while it validates its config (errors exit 2 before anything connects)
# and ``install_from_cli(app, args)`` once the app exists.  A run folder holding a checkpoint of a
# running mission resumes it (the executive is installed even without --mission then).


def _cli_world(args, mission_path: Path | None):
    from companion.executive.missions import load_mission
    from asv_common.world import load_world
    library = load_plan_library(default_plan_library_path())
    world = load_world(args.world) if getattr(args, "world", None) else None
    mission = None
    if mission_path is not None:
        mission = load_mission(mission_path, library, world)
        if world is None:
            world = load_world(mission.world_path)
    return library, world, mission


def check_cli_mission(args) -> None:
    """Validate ``--mission`` / ``--world`` (raises ``ConfigError`` naming file:line: field)."""
    m = getattr(args, "mission", None)
    if m or getattr(args, "world", None):
        _cli_world(args, Path(m) if m else None)


def install_from_cli(app, args) -> ExecutiveComponent | None:
    from companion.executive import checkpoint as C
    m = getattr(args, "mission", None)
    has_ckpt = app.run_dir is not None and (Path(app.run_dir) / C.FILENAME).is_file()
    if not (m or getattr(args, "world", None) or has_ckpt):
        return None
    library, world, mission = _cli_world(args, Path(m) if m else None)
    if world is None:
        from asv_common.world import load_world
        got = C.load(Path(app.run_dir) / C.FILENAME)
        wpath = (got[2] or {}).get("world") if got else None
        world = load_world(wpath or config_path("worlds", "plant.yaml"))
    return install_executive(app, world, library=library, flight=getattr(args, "flight", None) or "direct",
                             mission=mission, mission_base_dir=Path(m).parent if m else None)


# ---------------------------------------------------------------------------------------------- asv op status
# companion/cli.py's ``asv op status`` adds the executive's section through these two functions.


def executive_status(session, prefix: str, rep: dict, timeout_s: float = 3.0) -> dict:
    """``rep`` with an ``executive`` entry (goals, intention stacks, beliefs) when an executive answers."""
    from companion.zenoh_iface import query_json
    try:
        ex = query_json(session, f"{prefix}/cmd/executive", {}, timeout_s=timeout_s)
    except Exception:
        return rep
    if isinstance(ex, dict) and ex.get("accepted"):
        rep = dict(rep)
        rep["executive"] = {k: v for k, v in ex.items() if k not in ("accepted", "reason")}
    return rep


def executive_text(ex: dict | None) -> str:
    """The executive's part of the status text: mission, mode, then one line per goal with its stack."""
    if not ex:
        return ""
    lines = [f"\n  executive: mission {ex.get('mission')!r} {ex.get('mission_status')}"
             + ("  PAUSED" if ex.get("paused") else "") + f"  control={ex.get('control')}"
             + (f"  ({ex.get('reason')})" if ex.get("reason") else "")]
    for g in ex.get("goals", []):
        stack = " > ".join(g.get("stack", []))
        lines.append(f"    [{g.get('id')}] {g.get('label'):<22} {g.get('status'):<9} {stack}"
                     + (f"  ({g.get('reason')})" if g.get("reason") else ""))
    b = ex.get("beliefs") or {}
    if b:
        lines.append(f"    beliefs: airborne={b.get('airborne')} mode={b.get('mode')} "
                     f"battery={b.get('battery_remaining')} last_failure={b.get('last_failure') or '-'}")
    return "\n".join(lines)
