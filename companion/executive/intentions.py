"""Intention stacks: small pure helpers on ``Intention`` / ``Frame`` and their JSON form.

What it is for: the engine edits intention stacks copy-on-write (replace the top frame, push a
sub-goal, pop a finished one); the runtime publishes them (``asv/<id>/executive/intentions``) and
the checkpoint stores them.  Consumes and produces the frozen types of ``types.py``.
"""

from __future__ import annotations

from dataclasses import asdict, replace

from companion.executive.types import (TERMINAL, Frame, Intention, IntentionBase)


def top(it: Intention) -> Frame | None:
    return it.stack[-1] if it.stack else None


def with_top(it: Intention, **changes) -> Intention:
    return replace(it, stack=it.stack[:-1] + (replace(it.stack[-1], **changes),))


def push(it: Intention, frame: Frame) -> Intention:
    return replace(it, stack=it.stack + (frame,))


def pop(it: Intention) -> Intention:
    return replace(it, stack=it.stack[:-1])


def replace_intention(base: IntentionBase, it: Intention) -> IntentionBase:
    return replace(base, intentions=tuple(it if x.id == it.id else x for x in base.intentions))


def open_intentions(base: IntentionBase) -> tuple[Intention, ...]:
    return tuple(i for i in base.intentions if i.status not in TERMINAL)


def frame_text(f: Frame) -> str:
    args = ", ".join(f"{k}={_short(v)}" for k, v in f.args.items() if v is not None)
    plan = f" via {f.instance or f.plan} step {f.pc}" if f.plan else ""
    wait = f" (waiting on action {f.waiting_action})" if f.waiting_action is not None else ""
    if f.waiting_expr:
        wait = f" (waiting until {f.waiting_expr})"
    return f"{f.task}({args}){plan}{wait}"


def _short(v) -> str:
    if isinstance(v, float):
        return f"{v:g}"
    if isinstance(v, (list, tuple)):
        return "[" + ", ".join(_short(x) for x in v) + "]"
    return str(v)


def summary(base: IntentionBase) -> dict:
    """Goals and intention stacks, as a person reads them."""
    return {
        "mission": base.mission, "mission_status": base.mission_status, "reason": base.mission_reason,
        "paused": base.paused, "control": base.control, "active": base.active,
        "goals": [{"id": i.id, "label": i.label, "task": i.task, "status": i.status, "reason": i.reason,
                   "stack": [frame_text(f) for f in i.stack]} for i in base.intentions],
    }


def to_json(base: IntentionBase) -> dict:
    """Full JSON form (checkpoints)."""
    return asdict(base)


def from_json(data: dict) -> IntentionBase:
    its = []
    for i in data.get("intentions", []):
        frames = tuple(Frame(**{**f, "tried": tuple(f.get("tried", ()))}) for f in i.get("stack", []))
        its.append(Intention(**{**i, "stack": frames, "resumes": tuple(i.get("resumes", ()))}))
    rest = {k: v for k, v in data.items() if k != "intentions"}
    rest["cancelled_actions"] = tuple(rest.get("cancelled_actions", ()))
    rest["reactions_active"] = tuple(rest.get("reactions_active", ()))
    return IntentionBase(intentions=tuple(its), **rest)


__all__ = ["from_json", "frame_text", "open_intentions", "pop", "push", "replace_intention", "summary",
           "to_json", "top", "with_top"]
