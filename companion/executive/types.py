"""Messages and state of the BDI executive (frozen, slotted).  Local NED metres, radians, seconds.

What it is for: the vocabulary shared by the pure engine (engine.py), the plan library and mission
loaders, the checkpoint and the asyncio runtime.  The seed's "High-Level Execution Cycle": beliefs (the
abstract state), the plan library (how each task may be done), goals (the mission's tasks) and
intentions (the plans being executed, as stacks of frames).

Dict-valued fields (task arguments, bindings, beliefs) are never mutated after construction: the
engine always builds new ones (copy on write), so every state is a value that can be checkpointed.

Events in:  ``LoadMission``, ``PostGoal``, ``PrimitiveResult``, ``BeliefUpdate``, ``OperatorCommand``,
``Tick``.  Actions out: ``Execute`` (run a motion primitive), ``Cancel`` (preempt one), ``Notify``
(a progress event for zenoh and the run folder).
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

from companion.executive.expr import Expr

# ---------------------------------------------------------------------------------------------
# plan library


@dataclass(frozen=True, slots=True)
class ParamSpec:
    """One parameter of a task primitive.

    ``type``: number | bool | string | pose (NED [n, e, d] or [n, e, d, yaw_rad], or a pose name) |
    poses (list of poses) | interval ([lo, hi]) | surface (world object with surface: true) |
    object (world object with object: true) | target (any world object or a pose).
    """

    name: str
    type: str
    required: bool = True
    default: Any = None
    doc: str = ""


@dataclass(frozen=True, slots=True)
class TaskSpec:
    """A task primitive of the seed (TakeOff, Land, Hover, MoveTo, MoveCircular, Scan, Inspect, …)."""

    name: str
    params: tuple[ParamSpec, ...]
    doc: str = ""
    line: int | None = None

    def param(self, name: str) -> ParamSpec | None:
        for p in self.params:
            if p.name == name:
                return p
        return None


@dataclass(frozen=True, slots=True)
class Step:
    """One step of a plan body.

    kind: ``do`` (run motion primitive ``name`` with ``args``), ``achieve`` (post sub-goal task
    ``name`` with ``args``), ``check`` (``expr`` must hold, else the plan fails), ``believe``
    (set beliefs: ``args`` maps belief names to expressions), ``wait`` (block until ``expr`` holds).
    ``optional``: a failure of this step does not fail the plan.
    """

    kind: str
    name: str = ""
    args: tuple[tuple[str, Expr], ...] = ()
    expr: Expr | None = None
    optional: bool = False
    line: int | None = None


@dataclass(frozen=True, slots=True)
class Plan:
    """A plan of the library: how to achieve ``task`` when ``context`` holds.

    ``for_each``: (variable, expression giving a list): one applicable instance per element, tried in
    order (alternative viewpoints, alternative radii).  ``available`` is False when the plan uses a motion
    primitive that is not implemented yet (Dock, UnDock, Manipulate): it is kept, listed, never chosen.
    """

    name: str
    task: str
    context: Expr
    body: tuple[Step, ...]
    for_each: tuple[str, Expr] | None = None
    available: bool = True
    unavailable_reason: str = ""
    doc: str = ""
    line: int | None = None


@dataclass(frozen=True, slots=True)
class PrimitiveSpec:
    """A motion primitive the runtime can execute (through the path planner and the supervisor)."""

    name: str
    required: tuple[str, ...] = ()
    optional: tuple[str, ...] = ()
    available: bool = True
    doc: str = ""


@dataclass(frozen=True, slots=True)
class Reaction:
    """A reactive rule of the plan library (PRS's fact-invoked plans): when ``when`` (a condition over the
    beliefs) becomes true, the executive adopts a goal of ``task`` with ``args`` at once, preempting the
    goal that owns the vehicle.  ``mission``: ``end`` (the rest of the mission is dropped; it ends failed
    with ``reason``) or ``suspend`` (the preempted goal is suspended and resumed once the reaction's goal is
    done; should that goal fail, the mission fails with its safe ending).  A reaction fires again only after
    its condition has been false."""

    name: str
    when: Expr
    task: str
    args: tuple[tuple[str, Expr], ...] = ()
    reason: str = ""
    mission: str = "end"
    doc: str = ""
    line: int | None = None


@dataclass(frozen=True, slots=True)
class PlanLibrary:
    tasks: tuple[TaskSpec, ...]
    plans: tuple[Plan, ...]
    source: str = ""
    reactions: tuple[Reaction, ...] = ()

    def task(self, name: str) -> TaskSpec | None:
        for t in self.tasks:
            if t.name == name:
                return t
        return None

    def plans_for(self, task: str) -> tuple[Plan, ...]:
        return tuple(p for p in self.plans if p.task == task)

    def task_available(self, task: str) -> tuple[bool, str]:
        plans = self.plans_for(task)
        if any(p.available for p in plans):
            return True, ""
        reasons = "; ".join(f"plan {p.name}: {p.unavailable_reason}" for p in plans)
        return False, reasons or "no plan"


# ---------------------------------------------------------------------------------------------
# missions


@dataclass(frozen=True, slots=True)
class MissionTask:
    """One task of a mission: a task primitive with resolved arguments and its constraints (the C)."""

    task: str
    args: dict
    constraints: dict
    label: str
    required: bool = True
    line: int | None = None


@dataclass(frozen=True, slots=True)
class Mission:
    name: str
    tasks: tuple[MissionTask, ...]
    geofence_min_ned_m: tuple[float, float, float]
    geofence_max_ned_m: tuple[float, float, float]
    world_path: str = ""
    on_failure: str = "land"        # land | hold | continue
    constraints: dict = field(default_factory=dict)
    source: str = ""


# ---------------------------------------------------------------------------------------------
# intention base


@dataclass(frozen=True, slots=True)
class Frame:
    """One level of an intention stack: a (sub-)goal and the plan instance chosen for it.

    ``plan`` is "" until a plan is selected; ``instance`` is the key of the chosen plan instance
    ("plan#binding-index"); ``tried`` the instance keys that already failed for this goal.
    ``waiting_action`` is the id of the primitive this frame is suspended on; ``waiting_expr`` the
    source of a ``wait`` condition.
    """

    goal_id: int
    task: str
    args: dict
    constraints: dict
    plan: str = ""
    instance: str = ""
    binding: dict = field(default_factory=dict)
    pc: int = 0
    tried: tuple[str, ...] = ()
    waiting_action: int | None = None
    waiting_expr: str | None = None
    last_failure: str = ""


# intention status values
PENDING, ACTIVE, SUSPENDED, DONE, FAILED, DROPPED = "pending", "active", "suspended", "done", "failed", "dropped"
TERMINAL = (DONE, FAILED, DROPPED)


@dataclass(frozen=True, slots=True)
class Intention:
    """A top-level goal (a mission task) and its intention stack."""

    id: int
    task: str
    args: dict
    constraints: dict
    label: str
    status: str = PENDING
    stack: tuple[Frame, ...] = ()
    required: bool = True
    reason: str = ""
    started_s: float | None = None
    finished_s: float | None = None
    reaction: str = ""                    # the reaction that adopted this goal ("" for mission tasks)
    resumes: tuple[int, ...] = ()         # goals suspended by that reaction, resumed when this one is done


@dataclass(frozen=True, slots=True)
class Beliefs:
    """The belief base: a flat map of (dotted) names to JSON-able values, with a version counter."""

    values: dict = field(default_factory=dict)
    version: int = 0

    def get(self, name: str, default: Any = None) -> Any:
        return self.values.get(name, default)

    def updated(self, changes: dict) -> "Beliefs":
        if all(k in self.values and self.values[k] == v for k, v in changes.items()):
            return self
        return Beliefs({**self.values, **changes}, self.version + 1)


@dataclass(frozen=True, slots=True)
class IntentionBase:
    """All intentions of the current mission and the executive's mode.

    ``mission_status``: idle | running | succeeded | failed | aborted.
    ``control``: autonomous | operator (sliding autonomy: the operator has taken over).
    """

    intentions: tuple[Intention, ...] = ()
    active: int | None = None
    paused: bool = False
    control: str = "autonomous"
    mission: str = ""
    mission_status: str = "idle"
    on_failure: str = "land"
    mission_reason: str = ""
    next_id: int = 1
    next_action_id: int = 1
    cancelled_actions: tuple[int, ...] = ()
    reactions_active: tuple[str, ...] = ()   # reactions whose condition holds (each fires on its rising edge)

    def intention(self, iid: int) -> Intention | None:
        for i in self.intentions:
            if i.id == iid:
                return i
        return None


# ---------------------------------------------------------------------------------------------
# events


@dataclass(frozen=True, slots=True)
class LoadMission:
    """Start a mission: refused (a Notify 'mission_refused') while another one is running."""

    mission: Mission


@dataclass(frozen=True, slots=True)
class PostGoal:
    task: str
    args: dict
    constraints: dict = field(default_factory=dict)
    label: str = ""


@dataclass(frozen=True, slots=True)
class PrimitiveResult:
    """The runtime's answer to an ``Execute``: ``ok`` or a failure ``reason`` (e.g. 'no_path')."""

    action_id: int
    ok: bool
    reason: str = ""
    data: dict = field(default_factory=dict)


@dataclass(frozen=True, slots=True)
class BeliefUpdate:
    changes: dict


@dataclass(frozen=True, slots=True)
class OperatorCommand:
    """verb: pause | resume | takeover | handback | abort | drop | suspend | resume_goal."""

    verb: str
    goal_id: int | None = None


@dataclass(frozen=True, slots=True)
class Tick:
    """Time passes (task timeouts are checked against ``now_s``)."""


# ---------------------------------------------------------------------------------------------
# actions


@dataclass(frozen=True, slots=True)
class Execute:
    action_id: int
    primitive: str
    args: dict
    constraints: dict
    intention_id: int
    task: str


@dataclass(frozen=True, slots=True)
class Cancel:
    action_id: int
    reason: str


@dataclass(frozen=True, slots=True)
class Notify:
    kind: str
    data: dict = field(default_factory=dict)
