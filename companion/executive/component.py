"""The executive inside ``CompanionApp``: the runtime over the motion executor, and its operator verbs.

What it is for: the BDI executive as one component of the service (the composition root,
``companion/compose.py``, builds it with the Primitive Supervisor, the flight adapter and the motion executor
it runs on), with these verbs on the app's operator (``asv/<id>/cmd/<verb>``):

    mission       {"yaml": "<mission file text>"}   upload and start a mission (validated first;
                                                     refused while another runs: never merged)
    pause / resume                                   stop where it is (hold) / continue the mission
    takeover / handback                              sliding autonomy: the operator flies (goto, hold, land
                                                     through the same supervisor), then hands back
    abort                                            end the mission (safe ending: land or hold)
    drop / suspend / resume_goal  {"goal_id": N}    one goal of the mission
    executive                                        beliefs summary, goals and intention stacks

Consumes: the app (``operator``, ``zenoh``, ``system``, ``clock``, ``run_dir``), the plan library, the
world.  Produces: a component (``start(tg)`` / ``stop()``); ``.runtime`` for callers.  With
``on_mission_end="exit"`` the companion stops once the mission has ended (``app.failed`` unless it succeeded).
"""

from __future__ import annotations

import logging
from pathlib import Path

from companion.executive.engine import Engine
from companion.executive.missions import load_mission_text
from companion.executive.runtime import ExecutiveRuntime, RuntimeSettings
from companion.executive.types import Mission, PlanLibrary
from asv_common.world import World
from asv_common.yamlio import ConfigError

log = logging.getLogger("asv.executive")


class ExecutiveComponent:
    def __init__(self, app, world: World, *, library: PlanLibrary, supervisor, flight, executor,
                 occupancy=None, mission: Mission | None = None, mission_base_dir: Path | None = None,
                 settings: RuntimeSettings = RuntimeSettings(), on_notify=None, resume: bool = True,
                 on_mission_end: str = "stay"):
        if on_mission_end not in ("stay", "exit"):
            raise ValueError(f"on_mission_end must be 'stay' or 'exit', got {on_mission_end!r}")
        self.app = app
        self.world = world
        self.library = library
        self.occupancy = occupancy
        self.initial_mission = mission
        self.mission_base_dir = mission_base_dir
        self.supervisor = supervisor
        self.flight = flight
        self.executor = executor
        self.on_mission_end = on_mission_end
        self.final_status: str | None = None
        self.motion = None          # companion.compose.OperatorMotion (the authority), set by the composition
        extra = None
        if occupancy is not None:
            def extra() -> dict:
                return {"map_version": int(getattr(occupancy, "version", 0))}
        zen = app.zenoh
        self.runtime = ExecutiveRuntime(
            Engine(self.library, max_tracking_failures=settings.health.max_tracking_failures),
            self.executor, clock=app.clock, run_dir=app.run_dir,
            publish=(lambda k, o: zen.publish(k, o)) if zen is not None else None,
            state_source=lambda: app.system.state, extra_beliefs=extra, settings=settings,
            resume=resume, on_notify=self._on_notify)
        self._user_notify = on_notify
        self._register(app.operator)

    # ---------------------------------------------------------------- verbs

    def _register(self, op) -> None:
        from companion.operator import Arg, accepted, rejected

        async def mission(yaml: str) -> object:
            import asyncio

            from companion.security import excerpt
            try:        # parsing runs off the event loop: a hostile file never stalls the setpoint stream
                m = await asyncio.to_thread(load_mission_text, yaml, self.library, self.world, source="cmd/mission",
                                            base_dir=self.mission_base_dir,
                                            profiles=tuple(self.supervisor.control.table.names))
            except ConfigError as exc:
                return rejected(f"mission refused: {excerpt(str(exc), 400)}")
            motion = self.motion
            if motion is not None and motion.authority.operator_holds:
                user, role = op.sender
                if motion.authority.holder != user and role != "admin":
                    return rejected(f"{motion.authority.holder} holds control: a mission starts only when control "
                                    "is handed back to the executive")
                why = await motion.give_back(user, role)
                if why:
                    return rejected(why)
            ok, why = await self.runtime.submit_mission(m)
            return accepted(f"mission {m.name!r} started", tasks=[t.label for t in m.tasks]) if ok else rejected(why)

        def simple(verb: str):
            async def handler() -> object:
                user, role = op.sender
                motion = self.motion
                if motion is not None and verb == "takeover":
                    from companion.autonomy import Level
                    holder = motion.authority.holder
                    if motion.authority.operator_holds and holder == user:
                        return rejected(f"{user} already holds control")
                    why = await motion.take(user, Level.ASSISTED, "takeover")
                    return rejected(why) if why else accepted("takeover", **motion.authority.as_dict())
                if motion is not None and verb == "handback":
                    why = await motion.give_back(user, role)
                    return rejected(why) if why else accepted("handback", **motion.authority.as_dict())
                if motion is not None and verb in ("pause", "resume", "abort") and motion.authority.operator_holds \
                        and motion.authority.holder != user and role != "admin":
                    return rejected(f"{motion.authority.holder} holds control: take over first")
                ok, why = await self.runtime.operator(verb)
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
        await self.supervisor.start(tg)
        tg.create_task(self._start_when_ready(tg), name="executive-start")

    async def _start_when_ready(self, tg) -> None:
        """Start deliberating (and the first or resumed mission) once the vehicle reports a position."""
        try:
            await self.app.system.wait_for(lambda s: s.position_ned_m is not None and s.link_ok, 60.0)
        except TimeoutError as exc:
            log.error("executive: no vehicle position within 60 s: %s", exc)
            self.app.event("executive_not_started", reason="no vehicle position within 60 s")
            return
        await self.runtime.start(tg)
        if self.initial_mission is not None and not self.runtime.resumed:
            ok, why = await self.runtime.submit_mission(self.initial_mission)
            if not ok:
                log.error("executive: mission refused: %s", why)
                self.app.event("mission_refused", reason=why)
                if self.on_mission_end == "exit":
                    self.final_status = "refused"
                    self.app.failed = True
                    self.app.request_stop(f"mission refused: {why}")
                return
        if self.on_mission_end == "exit" and (self.initial_mission is not None or self.runtime.resumed):
            tg.create_task(self._exit_when_finished(), name="executive-exit-on-end")

    async def _exit_when_finished(self) -> None:
        status = await self.runtime.wait_finished()
        self.final_status = status
        if status != "succeeded":
            self.app.failed = True
        self.app.request_stop(f"mission {status}")

    async def stop(self) -> None:
        await self.runtime.stop()
        await self.supervisor.stop()
        if self.app.config.control.restore_params and self.app.system.state.link_ok:
            await self.supervisor.control.restore()


__all__ = ["ExecutiveComponent"]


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
