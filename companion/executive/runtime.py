"""The executive as a companion component: feeds events to the pure engine, executes its actions.

What it is for: the asyncio shell around ``engine.Engine`` (the seed's Plan Supervisor).  It owns
the belief base and the intention base, and:

- polls the vehicle state (any object with the ``mavlink_bridge`` ``VehicleStateView`` fields) and
  extra belief sources (the map) and turns changes into ``BeliefUpdate`` events;
- runs each ``Execute`` action as a task on a ``PrimitiveExecutor`` (executor.py: path planner +
  Primitive Supervisor) and feeds its outcome back as a ``PrimitiveResult``; ``Cancel`` cancels that
  task (the executor holds the vehicle where it is);
- takes missions (``submit_mission``: refused while one runs, never merged) and operator verbs
  (``operator``: pause / resume / takeover / handback / abort / drop / suspend / resume_goal) and
  answers accepted / refused with the engine's reason;
- publishes progress events (``events``), the beliefs summary (``executive/beliefs``) and the goals
  with their intention stacks (``executive/intentions``) through an injected ``publish(key, obj)``
  (the companion's zenoh interface), and writes them as JSON lines in the run folder
  (``executive_events.jsonl``, ``executive_intentions.jsonl``), with a checkpoint after every change
  (checkpoint.py) so a restarted companion resumes the mission.

Consumes: an ``Engine``, a ``PrimitiveExecutor``, a clock (``now_s()``, ``async sleep(s)``).
Produces: the actions' effects, the files and the publications above.
"""

from __future__ import annotations

import asyncio
import json
import logging
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Callable, Protocol

from companion.executive import beliefs as B
from companion.executive import checkpoint as C
from companion.executive import intentions as I
from companion.executive.engine import Engine
from companion.executive.missions import mission_from_dict, mission_to_dict
from companion.executive.types import (
    BeliefUpdate, Beliefs, Cancel, Execute, IntentionBase, LoadMission, Mission, Notify, OperatorCommand,
    PrimitiveResult, Tick)
from mavlink_bridge.aio import cancel_and_wait

log = logging.getLogger("asv.executive")


@dataclass(frozen=True, slots=True)
class Outcome:
    """What a primitive came to: ``ok``, or a failure ``reason`` (no_path, goal_invalid, tracking_error,
    timeout, denied, bad_args, …) and any figures worth keeping (``data``)."""

    ok: bool
    reason: str = ""
    data: dict | None = None


class PrimitiveExecutor(Protocol):
    async def execute(self, action: Execute, beliefs: Beliefs) -> Outcome: ...

    async def hold(self, reason: str) -> None: ...


@dataclass(frozen=True, slots=True)
class RuntimeSettings:
    tick_s: float = 1.0            # vehicle seconds between Tick events (task time-outs)
    belief_poll_s: float = 0.25    # vehicle seconds between vehicle-state polls
    publish_period_s: float = 1.0  # vehicle seconds between periodic beliefs publications
    health: B.HealthLimits = B.HealthLimits()   # thresholds of the vehicle-health beliefs
    max_notes: int = 2000          # progress events kept in memory (``notes``; all are in the run folder)
    speed: float = 0.0             # the configured --speed (telemetry timeouts); 0: the clock's own rate


class ExecutiveRuntime:
    def __init__(self, engine: Engine, executor: PrimitiveExecutor, *, clock, run_dir: Path | None = None,
                 publish: Callable[[str, Any], None] | None = None,
                 state_source: Callable[[], Any] | None = None,
                 extra_beliefs: Callable[[], dict] | None = None,
                 settings: RuntimeSettings = RuntimeSettings(), resume: bool = True,
                 on_notify: Callable[[Notify], None] | None = None):
        self.engine = engine
        self.executor = executor
        self.clock = clock
        self.run_dir = Path(run_dir) if run_dir is not None else None
        self._publish = publish
        self.state_source = state_source
        self.extra_beliefs = extra_beliefs
        self.settings = settings
        self.on_notify = on_notify
        self.beliefs: Beliefs = B.initial_beliefs()
        self.base = IntentionBase()
        self.mission: Mission | None = None
        self._queue: asyncio.Queue | None = None
        self._tasks: dict[int, asyncio.Task] = {}
        self._loops: list[asyncio.Task] = []
        self._tg = None
        self._done: asyncio.Event | None = None
        self.notes: list[Notify] = []
        self._max_voltage_v = 0.0       # the highest pack voltage seen: its cell count (beliefs.cells_of)
        self.resumed = False
        # supervised autonomy: ``approve(kind, reason, detail) -> bool`` is asked before a plan repair (an
        # alternative plan after a failure); None = autonomous (companion.compose.OperatorMotion sets it)
        self.approve: Callable[..., Any] | None = None
        if resume and self.run_dir is not None:
            self._restore()

    # ---------------------------------------------------------------- lifecycle

    def _restore(self) -> None:
        got = C.load(self.run_dir / C.FILENAME)
        if got is None:
            return
        mental, base, mission = got
        if base.mission_status != "running":
            return
        self.beliefs = self.beliefs.updated(mental)
        self.base = base
        self.mission = mission_from_dict(mission) if mission else None
        self.resumed = True
        log.info("executive: resuming mission %r from its checkpoint", base.mission)

    async def start(self, tg) -> None:
        self._tg = tg
        self._queue = asyncio.Queue()
        self._done = asyncio.Event()
        if self.run_dir is not None:
            self.run_dir.mkdir(parents=True, exist_ok=True)
        self._loops = [tg.create_task(self._run(), name="executive"),
                       tg.create_task(self._ticker(), name="executive-tick")]
        if self.state_source is not None or self.extra_beliefs is not None:
            self._loops.append(tg.create_task(self._poll(), name="executive-beliefs"))
        if self.resumed:
            self._emit(Notify("mission_resumed", {"t_s": round(self.clock.now_s(), 3), "mission": self.base.mission,
                                                  "goals": I.summary(self.base)["goals"]}))
            await self._queue.put((Tick(), None))

    async def stop(self) -> None:
        for t in list(self._tasks.values()) + self._loops:
            t.cancel()
        for t in list(self._tasks.values()) + self._loops:
            try:
                await t
            except (asyncio.CancelledError, Exception):
                pass
        self._tasks.clear()
        self._loops.clear()

    # ---------------------------------------------------------------- API

    async def submit_mission(self, mission: Mission) -> tuple[bool, str]:
        return await self._submit(LoadMission(mission), mission=mission)

    async def operator(self, verb: str, goal_id: int | None = None) -> tuple[bool, str]:
        return await self._submit(OperatorCommand(verb, goal_id))

    async def _submit(self, event, mission: Mission | None = None) -> tuple[bool, str]:
        if self._queue is None:
            return False, "the executive is not running yet (waiting for the vehicle)"
        fut = asyncio.get_running_loop().create_future()
        await self._queue.put((event, fut, mission))
        return await fut

    async def wait_finished(self) -> str:
        while self._done is None:
            await asyncio.sleep(0.05)
        await self._done.wait()
        return self.base.mission_status

    def status(self) -> dict:
        return {"beliefs": B.summary(self.beliefs), **I.summary(self.base)}

    # ---------------------------------------------------------------- loops

    async def _ticker(self) -> None:
        while True:
            await self.clock.sleep(self.settings.tick_s)
            await self._queue.put((Tick(), None))

    async def _poll(self) -> None:
        last_pub = -1e9
        while True:
            changes = self._read_sources()
            diff = {k: v for k, v in changes.items() if self.beliefs.get(k, object()) != v}
            if diff:
                await self._queue.put((BeliefUpdate(diff), None))
            now = self.clock.now_s()
            if now - last_pub >= self.settings.publish_period_s:
                last_pub = now
                self._pub("executive/beliefs", B.summary(self.beliefs))
            await self.clock.sleep(self.settings.belief_poll_s)

    def _read_sources(self) -> dict:
        changes: dict = {}
        try:
            if self.state_source is not None:
                st = self.state_source()
                if st is not None:
                    v = getattr(getattr(st, "battery", None), "voltage_v", None)
                    if isinstance(v, (int, float)) and v > self._max_voltage_v and v < 100:
                        self._max_voltage_v = float(v)
                    changes.update(B.from_vehicle_state(st, now_s=self.clock.now_s(), limits=self.settings.health,
                                                        speed=self.settings.speed or getattr(self.clock, "speed", 1.0),
                                                        cells=B.cells_of(self._max_voltage_v),
                                                        since_s=getattr(self.clock, "jumped_at_s", None)))
            if self.extra_beliefs is not None:
                changes.update(self.extra_beliefs() or {})
        except Exception as exc:  # a broken source must not stop the executive
            log.warning("executive: belief source failed: %s", exc)
        return changes

    async def _run(self) -> None:
        while True:
            item = await self._queue.get()
            event, fut = item[0], item[1]
            mission = item[2] if len(item) > 2 else None
            before = self.base
            try:
                self.beliefs, self.base, actions = self.engine.step(self.beliefs, self.base, event,
                                                                   self.clock.now_s())
            except Exception as exc:  # the engine is pure and tested; still, never crash the service
                log.exception("executive: engine step failed on %r", event)
                if fut is not None and not fut.done():
                    fut.set_result((False, f"internal error: {exc}"))
                continue
            refusal = ""
            repair = next((a for a in actions if isinstance(a, Notify) and a.kind == "plan_failed"), None)
            for a in actions:
                if isinstance(a, Notify):
                    if a.kind in ("refused", "mission_refused") and not refusal:
                        refusal = a.data.get("reason", a.kind)
                    self._emit(a)
                elif isinstance(a, Execute):
                    run = self._execute(a) if repair is None or self.approve is None else \
                        self._execute_approved(a, repair)
                    self._tasks[a.action_id] = self._tg.create_task(run, name=f"primitive-{a.action_id}")
                elif isinstance(a, Cancel):
                    await self._cancel(a)
            if isinstance(event, LoadMission) and not refusal:
                self.mission = mission
            if fut is not None and not fut.done():
                fut.set_result((not refusal, refusal))
            if self.base is not before:
                self._changed()
            if self.base.mission_status in ("succeeded", "failed", "aborted") and self._done is not None:
                self._done.set()

    async def _execute(self, a: Execute) -> None:
        try:
            out = await self.executor.execute(a, self.beliefs)
        except asyncio.CancelledError:
            raise
        except Exception as exc:
            log.exception("executive: primitive %s raised", a.primitive)
            out = Outcome(False, f"error: {type(exc).__name__}: {exc}")
        finally:
            self._tasks.pop(a.action_id, None)
        # the beliefs the result depends on (airborne after TakeOff) go in first
        fresh = self._read_sources()
        diff = {k: v for k, v in fresh.items() if self.beliefs.get(k, object()) != v}
        if diff:
            await self._queue.put((BeliefUpdate(diff), None))
        await self._queue.put((PrimitiveResult(a.action_id, out.ok, out.reason, dict(out.data or {})), None))

    async def _execute_approved(self, a: Execute, failed: Notify) -> None:
        """Supervised: the alternative plan runs only once the operator approves it; else the mission pauses
        (the vehicle holds) until the operator decides."""
        d = failed.data
        goal = d.get("goal")
        it = self.base.intention(goal) if isinstance(goal, int) else None
        ok = await self.approve("alternative", f"{d.get('task', '')}: {d.get('reason', 'plan failed')}",
                                {"goal": goal, "label": it.label if it is not None else None,
                                 "failed_plan": d.get("plan"), "next_primitive": a.primitive,
                                 "args": {k: v for k, v in a.args.items() if isinstance(v, (int, float, str))}})
        if ok:
            await self._execute(a)
            return
        self._tasks.pop(a.action_id, None)
        await self._queue.put((OperatorCommand("pause", None), None))

    async def _cancel(self, c: Cancel) -> None:
        t = self._tasks.pop(c.action_id, None)
        await cancel_and_wait(t)
        try:
            await self.executor.hold(c.reason)
        except Exception as exc:
            log.warning("executive: hold after cancel failed: %s", exc)

    # ---------------------------------------------------------------- outputs

    def _pub(self, key: str, obj: Any) -> None:
        if self._publish is None:
            return
        try:
            self._publish(key, obj)
        except Exception as exc:
            log.debug("executive: publish %s failed: %s", key, exc)

    def _append(self, name: str, obj: dict) -> None:
        if self.run_dir is None:
            return
        with open(self.run_dir / name, "a", encoding="utf-8") as fh:
            fh.write(json.dumps(obj, default=_jsonable) + "\n")

    def _emit(self, n: Notify) -> None:
        self.notes.append(n)
        if len(self.notes) > self.settings.max_notes:      # bounded: a long run must not grow without end
            del self.notes[: len(self.notes) - self.settings.max_notes]
        if n.kind in ("reaction", "reaction_deferred", "reaction_failed"):
            log.warning("executive: %s %s: %s", n.kind, n.data.get("reaction"), n.data.get("reason"))
        rec = {"source": "executive", "kind": n.kind, **n.data}
        self._append("executive_events.jsonl", rec)
        self._pub("events", rec)
        if self.on_notify is not None:
            try:
                self.on_notify(n)
            except Exception:
                pass

    def _changed(self) -> None:
        summ = I.summary(self.base)
        self._append("executive_intentions.jsonl", {"t_s": round(self.clock.now_s(), 3), **summ,
                                                     "beliefs": B.summary(self.beliefs)})
        self._pub("executive/intentions", summ)
        self._pub("executive/beliefs", B.summary(self.beliefs))
        if self.run_dir is not None:
            try:
                C.save(self.run_dir / C.FILENAME, self.beliefs, self.base,
                       mission=mission_to_dict(self.mission) if self.mission else None, now_s=self.clock.now_s())
            except OSError as exc:
                log.warning("executive: checkpoint failed: %s", exc)


def _jsonable(o):
    if hasattr(o, "tolist"):
        return o.tolist()
    return str(o)


__all__ = ["ExecutiveRuntime", "Outcome", "PrimitiveExecutor", "RuntimeSettings"]
