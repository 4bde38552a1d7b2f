"""The BDI engine: one pure deliberation step of a PRS-style executive.

What it is for: the seed's "High-Level Execution Cycle" — a Belief-Desire-Intention executive based on
PRS.  Goals are the mission's tasks; the plan library says how each task may be achieved; intentions
are stacks of (sub-)goals with the plan instance chosen for each.  ``Engine.step`` is a pure function

    step(beliefs, intentions, event, now_s) -> (beliefs', intentions', actions)

with no I/O, clock or randomness of its own, so it is tested without asyncio and replayed exactly.

Cycle, per event:
1. apply the event: a mission loaded (refused while one runs: never merged), a goal posted, a primitive
   result (the suspended intention resumes: success advances its plan, failure fails its plan), a
   belief update, an operator command (pause / resume / takeover / handback / abort; drop, suspend or
   resume one goal), a tick (task time-outs against ``now_s``);
2. deliberate: the active intention runs until it blocks on a motion primitive (``Execute``) or a
   ``wait`` condition, or finishes; then the next pending goal (mission order) is adopted.  One goal
   owns the vehicle at a time.  Plan selection: the task's plans in library order, each ``for_each``
   binding an instance, the first whose context holds and that has not failed for this goal yet.
   Plan failure → the next applicable instance; none left → the goal fails and the failure goes up to
   the parent plan (which then tries its own alternatives), up to the mission task.  A failed required
   mission task fails the mission; ``on_failure`` then says land (a safe-ending Land goal), hold or
   continue with the next task.
3. reactions (the plan library's ``reactions``, PRS's fact-invoked plans): after each event, a reaction
   whose condition over the beliefs has become true adopts its goal at once, preempting the goal that owns
   the vehicle (the mission ends, or its goal is suspended and resumed afterwards), with a ``reaction``
   event that carries the reason (low battery → return and land, position lost → land, stale telemetry →
   hold and wait, then land; docs/faults.md);
4. every change is reported as a ``Notify`` action (progress events).

Consumes: a ``PlanLibrary`` (plan_library.py).  Produces: ``Execute`` / ``Cancel`` / ``Notify`` actions
(types.py) for the runtime.
"""

from __future__ import annotations

from dataclasses import dataclass, field, replace
from typing import Any

from companion.executive import intentions as I
from companion.executive.expr import ExprError
from companion.executive.types import (
    ACTIVE, DONE, DROPPED, FAILED, PENDING, SUSPENDED, TERMINAL, BeliefUpdate, Beliefs, Cancel, Execute,
    Frame, Intention, IntentionBase, LoadMission, Notify, OperatorCommand, Plan, PlanLibrary, PostGoal,
    PrimitiveResult, Reaction, Tick)

OPERATOR_VERBS = ("pause", "resume", "takeover", "handback", "abort", "drop", "suspend", "resume_goal")


@dataclass
class _Work:
    """Scratch state of one step (never escapes it: the step returns frozen values)."""

    beliefs: Beliefs
    base: IntentionBase
    now_s: float
    actions: list = field(default_factory=list)

    def note(self, kind: str, **data) -> None:
        self.actions.append(Notify(kind, {"t_s": round(self.now_s, 3), **data}))

    def it(self, iid: int) -> Intention:
        x = self.base.intention(iid)
        assert x is not None
        return x

    def put(self, it: Intention) -> None:
        self.base = I.replace_intention(self.base, it)


class Engine:
    """The deliberation step over a fixed plan library."""

    def __init__(self, library: PlanLibrary, *, max_iterations: int = 500, max_tracking_failures: int = 2):
        self.library = library
        self.max_iterations = max_iterations
        self.max_tracking_failures = max_tracking_failures
        self._plans = {p.name: p for p in library.plans}

    # ---------------------------------------------------------------- public

    def step(self, beliefs: Beliefs, intentions: IntentionBase, event: Any, now_s: float
             ) -> tuple[Beliefs, IntentionBase, tuple]:
        w = _Work(beliefs, intentions, float(now_s))
        if isinstance(event, LoadMission):
            self._load_mission(w, event)
        elif isinstance(event, PostGoal):
            self._post_goal(w, event)
        elif isinstance(event, PrimitiveResult):
            self._primitive_result(w, event)
        elif isinstance(event, BeliefUpdate):
            w.beliefs = w.beliefs.updated(dict(event.changes))
        elif isinstance(event, OperatorCommand):
            self._operator(w, event)
        elif isinstance(event, Tick) or event is None:
            self._timeouts(w)
        else:
            w.note("refused", reason=f"unknown event {type(event).__name__}")
        if self.library.reactions:
            self._react(w)
        self._deliberate(w)
        return w.beliefs, w.base, tuple(w.actions)

    # ---------------------------------------------------------------- reactions

    def _react(self, w: _Work) -> None:
        """Fire each reaction whose condition has become true (library order); re-arm those now false."""
        was = set(w.base.reactions_active)
        now: list[str] = []
        for r in self.library.reactions:
            probe = Frame(0, r.task, {}, {})
            try:
                on = bool(r.when.evaluate(self._lookup(w, probe)))
            except ExprError:
                on = False
            if not on:
                continue
            now.append(r.name)
            if r.name not in was:
                self._fire(w, r)
        if tuple(now) != w.base.reactions_active:
            w.base = replace(w.base, reactions_active=tuple(now))

    def _fire(self, w: _Work, r: Reaction) -> None:
        b = w.base
        seen = {n: w.beliefs.get(n) for n in sorted(r.when.names) if n in w.beliefs.values}
        if b.control == "operator" or b.mission_status != "running":
            # the operator flies (a takeover, or verbs without a mission): the executive does not take the
            # vehicle from them; the event tells them what it would have done
            w.note("reaction_deferred", reaction=r.name, reason=r.reason, beliefs=seen, task=r.task,
                   detail="the operator has control" if b.control == "operator" else "no mission is running")
            return
        try:
            lookup = self._lookup(w, Frame(0, r.task, {}, {}))
            args = {k: e.evaluate(lookup) for k, e in r.args}
        except ExprError as exc:
            w.note("reaction_failed", reaction=r.name, reason=f"{r.reason}: arguments: {exc}")
            return
        policy = r.mission
        w.note("reaction", reaction=r.name, reason=r.reason, task=r.task, mission_policy=policy, beliefs=seen,
               preempted=b.active)
        nid = w.base.next_id
        why = f"reaction {r.name}: {r.reason}"
        if policy == "end":
            self._fail_mission(w, why, policy="reaction")
            it = Intention(nid, r.task, args, {}, f"reaction {r.name}: {r.task}", required=False, reaction=r.name)
            w.base = replace(w.base, intentions=w.base.intentions + (it,), next_id=nid + 1, paused=False,
                             mission_reason=w.base.mission_reason or why)
            return
        resumes: tuple[int, ...] = ()
        if b.active is not None:
            self._cancel_active_action(w, b.active, why)
            w.put(replace(w.it(b.active), status=SUSPENDED))
            w.note("goal_suspended", goal=b.active, label=w.it(b.active).label, reason=why)
            resumes = (b.active,)
            w.base = replace(w.base, active=None)
        it = Intention(nid, r.task, args, {}, f"reaction {r.name}: {r.task}", required=False, reaction=r.name,
                       resumes=resumes)
        w.base = replace(w.base, intentions=(it,) + w.base.intentions, next_id=nid + 1, paused=False)

    # ---------------------------------------------------------------- events

    def _load_mission(self, w: _Work, ev: LoadMission) -> None:
        b = w.base
        if b.mission_status == "running" and I.open_intentions(b):
            w.note("mission_refused", mission=ev.mission.name,
                   reason=f"mission {b.mission!r} is running: a new one is refused, never merged")
            return
        nid = b.next_id
        its = []
        for t in ev.mission.tasks:
            its.append(Intention(nid, t.task, dict(t.args), dict(t.constraints), t.label or f"{t.task}#{nid}",
                                 required=t.required))
            nid += 1
        w.base = replace(b, intentions=tuple(its), active=None, paused=False, mission=ev.mission.name,
                         mission_status="running", on_failure=ev.mission.on_failure, mission_reason="",
                         next_id=nid, cancelled_actions=())
        w.beliefs = w.beliefs.updated({"paused": False})
        w.note("mission_started", mission=ev.mission.name, tasks=[i.label for i in its])

    def _post_goal(self, w: _Work, ev: PostGoal) -> None:
        spec = self.library.task(ev.task)
        if spec is None:
            w.note("refused", reason=f"unknown task {ev.task!r}")
            return
        ok, why = self.library.task_available(ev.task)
        if not ok:
            w.note("refused", reason=f"task {ev.task} is not available: {why}")
            return
        missing = [p.name for p in spec.params if p.required and p.default is None and p.name not in ev.args]
        if missing:
            w.note("refused", reason=f"task {ev.task} needs argument(s) {missing}")
            return
        b = w.base
        it = Intention(b.next_id, ev.task, dict(ev.args), dict(ev.constraints), ev.label or f"{ev.task}#{b.next_id}")
        status = "running" if b.mission_status != "running" else b.mission_status
        w.base = replace(b, intentions=b.intentions + (it,), next_id=b.next_id + 1, mission_status=status,
                         mission=b.mission or "goals")
        w.note("goal_posted", goal=it.id, label=it.label)

    def _find_waiting(self, base: IntentionBase, action_id: int) -> Intention | None:
        for it in base.intentions:
            f = I.top(it)
            if f is not None and f.waiting_action == action_id and it.status == ACTIVE:
                return it
        return None

    def _primitive_result(self, w: _Work, ev: PrimitiveResult) -> None:
        it = self._find_waiting(w.base, ev.action_id)
        if it is None:
            if ev.action_id not in w.base.cancelled_actions:
                w.note("stale_result", action=ev.action_id, ok=ev.ok)
            return
        fr = I.top(it)
        step = self._plans[fr.plan].body[fr.pc]
        it = I.with_top(it, waiting_action=None)
        if ev.ok:
            if w.beliefs.get("tracking_failures"):     # tracking failures count only in a row
                w.beliefs = w.beliefs.updated({"tracking_failures": 0, "tracking_ok": True})
            w.note("action_done", goal=it.id, action=ev.action_id, primitive=step.name, data=dict(ev.data))
            w.put(I.with_top(it, pc=fr.pc + 1))
            return
        reason = ev.reason or "failed"
        changes: dict = {"last_failure": reason}
        if reason.startswith("tracking"):
            n = int(w.beliefs.get("tracking_failures", 0) or 0) + 1
            changes["tracking_failures"] = n
            changes["tracking_ok"] = n < self.max_tracking_failures
        w.beliefs = w.beliefs.updated(changes)
        w.note("action_failed", goal=it.id, action=ev.action_id, primitive=step.name, reason=reason)
        w.put(it)
        if step.optional:
            w.put(I.with_top(it, pc=fr.pc + 1))
        else:
            self._plan_failed(w, it.id, f"{step.name} failed: {reason}")

    def _cancel_active_action(self, w: _Work, iid: int, reason: str) -> None:
        it = w.it(iid)
        f = I.top(it)
        if f is not None and f.waiting_action is not None:
            w.actions.append(Cancel(f.waiting_action, reason))
            w.base = replace(w.base, cancelled_actions=(w.base.cancelled_actions + (f.waiting_action,))[-64:])
            w.put(I.with_top(w.it(iid), waiting_action=None))

    def _operator(self, w: _Work, ev: OperatorCommand) -> None:
        b = w.base
        verb = ev.verb
        if verb not in OPERATOR_VERBS:
            w.note("refused", verb=verb, reason=f"unknown operator verb {verb!r} (verbs: {list(OPERATOR_VERBS)})")
            return
        running = b.mission_status == "running"
        if verb in ("pause", "takeover"):
            if verb == "pause" and b.paused:
                w.note("refused", verb=verb, reason="already paused")
                return
            if verb == "takeover" and b.control == "operator":
                w.note("refused", verb=verb, reason="the operator already has control")
                return
            if b.active is not None:
                self._cancel_active_action(w, b.active, verb)
            ctl = "operator" if verb == "takeover" else w.base.control
            w.base = replace(w.base, paused=True, control=ctl)
            w.beliefs = w.beliefs.updated({"paused": True, "operator_control": ctl == "operator"})
            w.note("paused" if verb == "pause" else "takeover", control=ctl)
            return
        if verb in ("resume", "handback"):
            if not b.paused:
                w.note("refused", verb=verb, reason="not paused")
                return
            if verb == "resume" and b.control == "operator":
                w.note("refused", verb=verb, reason="the operator has control: hand back first (handback)")
                return
            w.base = replace(b, paused=False, control="autonomous")
            w.beliefs = w.beliefs.updated({"paused": False, "operator_control": False})
            w.note("resumed" if verb == "resume" else "handback")
            return
        if verb == "abort":
            if not running:
                w.note("refused", verb=verb, reason="no mission is running")
                return
            self._fail_mission(w, "aborted by the operator", policy="land" if b.on_failure == "land" else "hold")
            return
        # goal-level verbs
        it = b.intention(ev.goal_id) if ev.goal_id is not None else None
        if it is None:
            w.note("refused", verb=verb, reason=f"no goal with id {ev.goal_id!r}")
            return
        if verb in ("drop", "suspend"):
            if it.status not in (PENDING, ACTIVE):
                w.note("refused", verb=verb, goal=it.id, reason=f"goal {it.id} is {it.status}")
                return
            if b.active == it.id:
                self._cancel_active_action(w, it.id, verb)
                w.base = replace(w.base, active=None)
            it = w.it(it.id)
            if verb == "drop":
                w.put(replace(it, status=DROPPED, reason="dropped by the operator", finished_s=w.now_s))
                w.note("goal_dropped", goal=it.id, label=it.label)
            else:
                w.put(replace(it, status=SUSPENDED))
                w.note("goal_suspended", goal=it.id, label=it.label)
            return
        # resume_goal
        if it.status != SUSPENDED:
            w.note("refused", verb=verb, goal=it.id, reason=f"goal {it.id} is {it.status}, not suspended")
            return
        w.put(replace(it, status=PENDING))
        w.note("goal_resumed", goal=it.id, label=it.label)

    def _timeouts(self, w: _Work) -> None:
        b = w.base
        if b.active is None or b.paused:
            return
        it = w.it(b.active)
        limit = it.constraints.get("timeout_s")
        if limit is None or it.started_s is None or w.now_s - it.started_s <= float(limit):
            return
        self._cancel_active_action(w, it.id, "timeout")
        self._fail_intention(w, it.id, f"timed out after {float(limit):g} s")

    # ---------------------------------------------------------------- deliberation

    def _deliberate(self, w: _Work) -> None:
        for _ in range(self.max_iterations):
            b = w.base
            if b.mission_status != "running" or b.paused:
                return
            if b.active is None:
                nxt = next((i for i in b.intentions if i.status == PENDING), None)
                if nxt is None:
                    self._maybe_finish(w)
                    return
                first = not nxt.stack
                frame = Frame(nxt.id, nxt.task, self._with_defaults(nxt.task, nxt.args), dict(nxt.constraints))
                nxt = replace(nxt, status=ACTIVE, started_s=nxt.started_s if not first else w.now_s,
                              stack=nxt.stack if nxt.stack else (frame,))
                w.put(nxt)
                w.base = replace(w.base, active=nxt.id)
                w.note("task_started" if first else "task_resumed", goal=nxt.id, label=nxt.label, task=nxt.task)
                continue
            if not self._advance(w, b.active):
                return
        w.note("deliberation_limit", reason=f"no primitive issued after {self.max_iterations} steps")
        if w.base.active is not None:
            self._fail_intention(w, w.base.active, "plan loops without acting (deliberation limit)")

    def _with_defaults(self, task: str, args: dict) -> dict:
        spec = self.library.task(task)
        out = {p.name: p.default for p in spec.params} if spec else {}
        out.update(args)
        return out

    def _lookup(self, w: _Work, fr: Frame):
        scopes = (fr.binding, fr.args, w.beliefs.values)

        def lookup(name: str):
            for s in scopes:
                if name in s:
                    return s[name]
            head, _, rest = name.partition(".")
            for s in scopes:
                if head in s and rest:
                    v = s[head]
                    for part in rest.split("."):
                        if not isinstance(v, dict) or part not in v:
                            raise ExprError(f"{name!r} is not defined")
                        v = v[part]
                    return v
            if name in _belief_names():
                return None
            raise ExprError(f"{name!r} is not defined")
        return lookup

    def _instances(self, w: _Work, fr: Frame):
        for p in self.library.plans_for(fr.task):
            if not p.available:
                continue
            if p.for_each is None:
                yield p, p.name, {}
                continue
            var, e = p.for_each
            try:
                values = e.evaluate(self._lookup(w, fr))
            except ExprError:
                continue
            if not isinstance(values, (list, tuple)):
                continue
            for k, v in enumerate(values):
                yield p, f"{p.name}#{k}", {var: v}

    def _select(self, w: _Work, fr: Frame) -> tuple[Plan, str, dict] | None:
        for plan, key, binding in self._instances(w, fr):
            if key in fr.tried:
                continue
            probe = replace(fr, binding=binding)
            try:
                if plan.context.evaluate(self._lookup(w, probe)):
                    return plan, key, binding
            except ExprError:
                continue
        return None

    def _advance(self, w: _Work, iid: int) -> bool:
        """Run the top frame of intention ``iid`` one step; False when it is blocked."""
        it = w.it(iid)
        fr = I.top(it)
        if fr is None:
            w.put(replace(it, status=DONE, finished_s=w.now_s))
            w.base = replace(w.base, active=None)
            w.note("task_done", goal=it.id, label=it.label, task=it.task)
            for gid in it.resumes:          # a reaction's goal is done: the goals it suspended go on
                g = w.base.intention(gid)
                if g is not None and g.status == SUSPENDED:
                    w.put(replace(g, status=PENDING))
                    w.note("goal_resumed", goal=gid, label=g.label, reason=f"reaction {it.reaction} done")
            return True
        if fr.waiting_action is not None:
            return False
        if fr.waiting_expr is not None:
            step = self._plans[fr.plan].body[fr.pc]
            try:
                ok = bool(step.expr.evaluate(self._lookup(w, fr)))
            except ExprError as exc:
                return self._step_failed(w, iid, step, str(exc))
            if not ok:
                return False
            w.put(I.with_top(it, waiting_expr=None, pc=fr.pc + 1))
            return True
        if not fr.plan:
            sel = self._select(w, fr)
            if sel is None:
                why = f"no applicable plan for {fr.task}"
                if fr.last_failure:
                    why += f" (last failure: {fr.last_failure})"
                self._goal_failed(w, iid, why)
                return True
            plan, key, binding = sel
            w.put(I.with_top(it, plan=plan.name, instance=key, binding=binding, pc=0))
            w.note("plan_selected", goal=iid, task=fr.task, plan=key, depth=len(it.stack),
                   binding={k: v for k, v in binding.items()})
            return True
        plan = self._plans[fr.plan]
        if fr.pc >= len(plan.body):
            it = I.pop(it)
            w.note("subtask_done" if it.stack else "plan_done", goal=iid, task=fr.task, plan=fr.instance)
            if it.stack:
                it = I.with_top(it, pc=I.top(it).pc + 1)
            w.put(it)
            return True
        step = plan.body[fr.pc]
        lookup = self._lookup(w, fr)
        try:
            args = {k: e.evaluate(lookup) for k, e in step.args}
            value = step.expr.evaluate(lookup) if step.expr is not None and step.kind == "check" else None
        except ExprError as exc:
            return self._step_failed(w, iid, step, str(exc))
        if step.kind == "do":
            aid = w.base.next_action_id
            w.base = replace(w.base, next_action_id=aid + 1)
            w.put(I.with_top(w.it(iid), waiting_action=aid))
            w.actions.append(Execute(aid, step.name, args, dict(fr.constraints), iid, fr.task))
            w.note("action_started", goal=iid, action=aid, primitive=step.name, task=fr.task, plan=fr.instance)
            return False
        if step.kind == "achieve":
            sub = Frame(iid, step.name, self._with_defaults(step.name, args), dict(fr.constraints))
            w.put(I.push(it, sub))
            w.note("subtask_started", goal=iid, task=step.name, depth=len(it.stack) + 1)
            return True
        if step.kind == "check":
            if value:
                w.put(I.with_top(it, pc=fr.pc + 1))
                return True
            return self._step_failed(w, iid, step, f"check {step.expr.source!r} is false")
        if step.kind == "believe":
            w.beliefs = w.beliefs.updated(args)
            w.put(I.with_top(it, pc=fr.pc + 1))
            return True
        # wait
        w.put(I.with_top(it, waiting_expr=step.expr.source))
        return True

    # ---------------------------------------------------------------- failure

    def _step_failed(self, w: _Work, iid: int, step, reason: str) -> bool:
        it = w.it(iid)
        if step.optional:
            w.note("optional_step_failed", goal=iid, reason=reason)
            w.put(I.with_top(it, pc=I.top(it).pc + 1, waiting_expr=None))
            return True
        self._plan_failed(w, iid, reason)
        return True

    def _plan_failed(self, w: _Work, iid: int, reason: str) -> None:
        """The top frame's plan failed: mark it tried; the next deliberation picks an alternative."""
        it = w.it(iid)
        fr = I.top(it)
        w.note("plan_failed", goal=iid, task=fr.task, plan=fr.instance, reason=reason)
        w.put(I.with_top(it, plan="", instance="", binding={}, pc=0, waiting_expr=None, waiting_action=None,
                         tried=fr.tried + (fr.instance,), last_failure=reason))

    def _goal_failed(self, w: _Work, iid: int, reason: str) -> None:
        """The top frame has no applicable plan left: pop it; its parent's step fails (propagation)."""
        it = w.it(iid)
        fr = I.top(it)
        it = I.pop(it)
        if not it.stack:
            w.put(replace(it, stack=(fr,)))
            self._fail_intention(w, iid, reason)
            return
        w.put(it)
        w.note("subtask_failed", goal=iid, task=fr.task, reason=reason)
        parent = I.top(it)
        step = self._plans[parent.plan].body[parent.pc]
        self._step_failed(w, iid, step, f"sub-task {fr.task} failed: {reason}")

    def _fail_intention(self, w: _Work, iid: int, reason: str) -> None:
        it = w.it(iid)
        w.put(replace(it, status=FAILED, reason=reason, finished_s=w.now_s))
        if w.base.active == iid:
            w.base = replace(w.base, active=None)
        w.note("task_failed", goal=iid, label=it.label, task=it.task, reason=reason)
        if it.resumes and w.base.mission_status == "running":
            # a reaction that suspended the mission failed: the mission cannot go on; its safe ending
            self._fail_mission(w, f"reaction {it.reaction} failed: {reason}", policy=w.base.on_failure)
            return
        if it.required and w.base.mission_status == "running" and not w.base.mission_reason:
            if w.base.on_failure != "continue":
                self._fail_mission(w, f"task {it.label} failed: {reason}", policy=w.base.on_failure)
            else:
                w.base = replace(w.base, mission_reason=f"task {it.label} failed: {reason}")

    def _fail_mission(self, w: _Work, reason: str, *, policy: str) -> None:
        b = w.base
        if b.active is not None:
            self._cancel_active_action(w, b.active, "mission failed")
        its = tuple(replace(i, status=DROPPED, reason="mission ended", finished_s=w.now_s)
                    if i.status not in TERMINAL else i for i in w.base.intentions)
        w.base = replace(w.base, intentions=its, active=None, mission_reason=reason, paused=False,
                         control="autonomous")
        w.note("mission_failing", reason=reason, safe_ending=policy)
        if policy == "land" and w.beliefs.get("airborne"):
            nid = w.base.next_id
            land = Intention(nid, "Land", {}, {}, "safe ending: land", required=False)
            w.base = replace(w.base, intentions=w.base.intentions + (land,), next_id=nid + 1)
        elif policy == "hold":
            w.note("safe_ending", action="hold")

    def _maybe_finish(self, w: _Work) -> None:
        b = w.base
        if b.mission_status != "running":
            return
        if any(i.status == SUSPENDED for i in b.intentions):
            return
        if I.open_intentions(b):
            return
        failed_required = [i.label for i in b.intentions if i.required and i.status != DONE]
        if b.mission_reason or failed_required:
            reason = b.mission_reason or f"tasks not done: {failed_required}"
            w.base = replace(b, mission_status="failed", mission_reason=reason)
            w.note("mission_failed", mission=b.mission, reason=reason)
        else:
            w.base = replace(b, mission_status="succeeded")
            w.note("mission_succeeded", mission=b.mission,
                   tasks_done=sum(1 for i in b.intentions if i.status == DONE))


def _belief_names() -> set[str]:
    from companion.executive.beliefs import BELIEFS
    return set(BELIEFS)


__all__ = ["Engine", "OPERATOR_VERBS"]
