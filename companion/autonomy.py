"""Sliding autonomy: the vehicle's autonomy level, who holds control, and the executive's proposals.

What it is for: one controller at a time (the seed's sliding autonomy and mixed-initiative control).

Levels (``Level``):
    autonomous   the executive flies its mission and repairs its plans itself
    supervised   the executive flies, but asks before a plan repair when time allows (replan, alternative plan,
                 escape): the operator sees the proposal and approves or vetoes; no answer in time = hold.
                 Brake never waits for anyone.
    assisted     an operator holds control: goto (planned) and teleop (velocity commands filtered against
                 the map), through the same Primitive Supervisor
    manual       an operator flies through the autopilot's own manual modes (RC / a GCS joystick); the
                 companion streams nothing and only watches

``Authority`` (pure) decides who may do what: motion verbs from anyone but the holder are refused with the
reason unless they take over; safety verbs (hold, land, return) are always accepted from an operator and take
control.  ``ProposalDesk`` (asyncio) holds the executive's open proposals until approved, vetoed or timed out.

Consumes: the operator's verbs with their sender (companion/operator.py); produces decisions and proposals.
"""

from __future__ import annotations

import asyncio
import enum
import itertools
import math
from dataclasses import dataclass, field, replace
from typing import Any


class Level(enum.Enum):
    AUTONOMOUS = "autonomous"
    SUPERVISED = "supervised"
    ASSISTED = "assisted"
    MANUAL = "manual"


EXECUTIVE = "executive"           # the holder when no operator holds control
MOTION_VERBS = ("goto", "takeoff", "teleop", "arm")
SAFETY_VERBS = ("hold", "land", "rtl")


@dataclass(frozen=True, slots=True)
class Authority:
    """Who holds control, at which autonomy level (``holder`` = ``"executive"`` or an operator's name)."""

    level: Level = Level.AUTONOMOUS
    holder: str = EXECUTIVE
    auto_level: Level = Level.AUTONOMOUS     # the executive's level to go back to on handback
    since_s: float = 0.0

    @property
    def operator_holds(self) -> bool:
        return self.holder != EXECUTIVE

    def refusal(self, verb: str, user: str, *, mission_flying: bool) -> str | None:
        """None if ``user`` may ``verb`` now; else why not."""
        if verb in SAFETY_VERBS:
            return None
        if verb not in MOTION_VERBS:
            return None
        if self.operator_holds:
            if user != self.holder:
                return f"{self.holder} holds control ({self.level.value}): take over first (asv op call takeover)"
            if self.level is Level.MANUAL and verb in ("goto", "teleop"):
                return "manual: the autopilot's manual modes fly the vehicle; set autonomy assisted for goto/teleop"
            return None
        if mission_flying:
            return (f"the executive is flying its mission ({self.level.value}): pause it or take over first "
                    "(asv op call pause | takeover)")
        return None

    def take(self, user: str, level: Level, now_s: float) -> "Authority":
        if level not in (Level.ASSISTED, Level.MANUAL):
            raise ValueError(f"an operator takes control in assisted or manual, not {level.value}")
        return Authority(level, user, self.auto_level, now_s)

    def give_back(self, user: str, *, admin: bool, now_s: float) -> "Authority":
        if not self.operator_holds:
            raise PermissionError("nobody holds control")
        if user != self.holder and not admin:
            raise PermissionError(f"{self.holder} holds control: only they (or an admin) can hand back")
        return Authority(self.auto_level, EXECUTIVE, self.auto_level, now_s)

    def set_auto_level(self, level: Level, now_s: float) -> "Authority":
        if level not in (Level.AUTONOMOUS, Level.SUPERVISED):
            raise ValueError(f"the executive flies autonomous or supervised, not {level.value}")
        if self.operator_holds:
            return replace(self, auto_level=level)
        return Authority(level, EXECUTIVE, level, now_s)

    def as_dict(self) -> dict:
        return {"level": self.level.value, "holder": self.holder, "executive_level": self.auto_level.value,
                "since_s": round(self.since_s, 3)}


# ---------------------------------------------------------------------------------------------- proposals


@dataclass(slots=True)
class Proposal:
    id: int
    kind: str                      # replan | alternative | escape
    reason: str
    created_s: float
    deadline_s: float
    detail: dict = field(default_factory=dict)       # path, cost breakdown, the numbers that decided it
    decision: str = "open"         # open | approved | vetoed | timeout
    decided_by: str = ""
    future: Any = None

    def as_dict(self) -> dict:
        return {"id": self.id, "kind": self.kind, "reason": self.reason, "created_s": round(self.created_s, 3),
                "deadline_s": round(self.deadline_s, 3), "decision": self.decision, "decided_by": self.decided_by,
                **self.detail}


class ProposalDesk:
    """The executive's proposals to the operator in supervised mode.  ``ask()`` waits for the answer;
    ``answer(id, approve, user)`` gives it; an unanswered proposal times out (the caller holds)."""

    def __init__(self, clock, publish=None, *, default_timeout_s: float = 20.0):
        self.clock = clock
        self.publish = publish or (lambda key, obj: None)
        self.default_timeout_s = default_timeout_s
        self._ids = itertools.count(1)
        self.open: dict[int, Proposal] = {}
        self.history: list[Proposal] = []

    async def ask(self, kind: str, reason: str, detail: dict | None = None, *, timeout_s: float | None = None) -> str:
        """'approved' | 'vetoed' | 'timeout'."""
        t = self.default_timeout_s if timeout_s is None else timeout_s
        if not (math.isfinite(t) and t > 0):
            raise ValueError(f"proposal timeout must be > 0, got {t!r}")
        now = self.clock.now_s()
        p = Proposal(next(self._ids), kind, reason, now, now + t, dict(detail or {}))
        p.future = asyncio.get_running_loop().create_future()
        self.open[p.id] = p
        self.publish("executive/proposal", p.as_dict())
        sleeper = asyncio.ensure_future(self.clock.sleep(t))
        try:
            await asyncio.wait({p.future, sleeper}, return_when=asyncio.FIRST_COMPLETED)
        finally:
            sleeper.cancel()
            self.open.pop(p.id, None)
        if not p.future.done():
            p.decision = "timeout"
            p.future.cancel()
        self.history.append(p)
        self.publish("executive/proposal", p.as_dict())
        return p.decision

    def answer(self, pid: int, approve: bool, user: str) -> str | None:
        """None when recorded; else why not (unknown or already decided)."""
        p = self.open.get(pid)
        if p is None:
            return f"no open proposal {pid} (open: {sorted(self.open) or 'none'})"
        p.decision = "approved" if approve else "vetoed"
        p.decided_by = user
        if not p.future.done():
            p.future.set_result(p.decision)
        return None


__all__ = ["Authority", "EXECUTIVE", "Level", "MOTION_VERBS", "Proposal", "ProposalDesk", "SAFETY_VERBS"]
