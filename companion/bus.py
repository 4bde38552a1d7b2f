"""The companion's internal bus: typed messages between components, in one module.

Consumes/produces: frozen, slotted message dataclasses (this module defines the shared ones; a
component may define its own as long as they are frozen dataclasses).  ``Bus.publish(msg)`` calls every
subscriber of ``type(msg)`` (and of ``object``) synchronously in the event loop; ``Bus.stream(type)`` is
an async iterator with a bounded queue (oldest dropped, counted) for consumers that ``await``.
No dicts between components: the only dict here is ``Event.detail``, which is the free-form part of an
event written to events.jsonl and published on zenoh.
"""

from __future__ import annotations

import asyncio
from collections import defaultdict
from dataclasses import dataclass, field
from typing import Any, AsyncIterator, Callable, TypeVar

T = TypeVar("T")


@dataclass(frozen=True, slots=True)
class Event:
    """Something that happened, for people and logs (events.jsonl, ``asv/<id>/events``)."""

    kind: str                 # e.g. "link_lost", "mode_changed", "operator_command", "deadman"
    time_s: float             # companion clock
    source: str               # the component: "bridge", "operator", "app", ...
    detail: dict = field(default_factory=dict)

    def as_dict(self) -> dict:
        return {"time_s": round(self.time_s, 4), "kind": self.kind, "source": self.source, **self.detail}


@dataclass(frozen=True, slots=True)
class OperatorCommand:
    """A command that came from an operator (zenoh queryable), after validation."""

    verb: str
    args: tuple[tuple[str, Any], ...]
    time_s: float
    accepted: bool
    reason: str = ""
    sender: str = "local"     # the authenticated user, "anonymous" (loopback), or "local" (in-process)


@dataclass(frozen=True, slots=True)
class ShutdownRequested:
    reason: str               # "SIGTERM", "SIGINT", "operator", ...
    time_s: float


class Bus:
    def __init__(self) -> None:
        self._subs: dict[type, list[Callable[[Any], None]]] = defaultdict(list)
        self.dropped = 0

    def subscribe(self, msg_type: type[T], fn: Callable[[T], None]) -> Callable[[], None]:
        self._subs[msg_type].append(fn)
        return lambda: self._subs[msg_type].remove(fn) if fn in self._subs[msg_type] else None

    def publish(self, msg: Any) -> None:
        for key in (type(msg), object):
            for fn in list(self._subs.get(key, ())):
                try:
                    fn(msg)
                except Exception:  # one faulty subscriber must not stop the others
                    self.dropped += 1

    async def stream(self, msg_type: type[T], maxsize: int = 256) -> AsyncIterator[T]:
        q: asyncio.Queue = asyncio.Queue(maxsize)

        def put(m) -> None:
            if q.full():
                q.get_nowait()
                self.dropped += 1
            q.put_nowait(m)

        unsub = self.subscribe(msg_type, put)
        try:
            while True:
                yield await q.get()
        finally:
            unsub()
