"""Clocks for the companion: every component reads time from one injected clock.

``Clock`` is the protocol (``now_s()``, ``async sleep(s)``).  ``WallClock`` is monotonic wall time;
``ScaledClock(speed)`` runs ``speed`` x wall time, so the companion keeps step with ``asv sim --speed X``
(its seconds are the vehicle's seconds); ``ManualClock`` only moves when a test calls ``advance()``.
The mavlink_bridge takes the same protocol (it needs only ``now_s`` and ``sleep``).
Consumes nothing; produces time.
"""

from __future__ import annotations

import asyncio
import heapq
import itertools
import math
import time
from typing import Protocol


class Clock(Protocol):
    def now_s(self) -> float: ...

    async def sleep(self, seconds: float) -> None: ...


class ScaledClock:
    """Time that runs ``speed`` x the wall clock (speed 1 = wall time), starting at ``start_s``."""

    def __init__(self, speed: float = 1.0, *, start_s: float = 0.0):
        if not isinstance(speed, (int, float)) or not math.isfinite(speed) or speed <= 0:
            raise ValueError(f"clock speed must be a finite number > 0, got {speed!r}")
        self.speed = float(speed)
        self._t0_wall = time.monotonic()
        self._t0 = float(start_s)

    def now_s(self) -> float:
        return self._t0 + (time.monotonic() - self._t0_wall) * self.speed

    def to_wall_s(self, seconds: float) -> float:
        return seconds / self.speed

    async def sleep(self, seconds: float) -> None:
        await asyncio.sleep(max(0.0, seconds) / self.speed)


class WallClock(ScaledClock):
    def __init__(self) -> None:
        super().__init__(1.0)


class ManualClock:
    """A clock that tests move by hand: ``advance(dt)`` wakes every sleeper whose time has come."""

    def __init__(self, start_s: float = 0.0):
        self._now = float(start_s)
        self._sleepers: list = []
        self._seq = itertools.count()

    def now_s(self) -> float:
        return self._now

    async def sleep(self, seconds: float) -> None:
        if seconds <= 0:
            await asyncio.sleep(0)
            return
        fut = asyncio.get_running_loop().create_future()
        heapq.heappush(self._sleepers, (self._now + seconds, next(self._seq), fut))
        await fut

    def advance(self, dt_s: float) -> None:
        if dt_s < 0:
            raise ValueError("a clock does not run backwards")
        self._now += dt_s
        while self._sleepers and self._sleepers[0][0] <= self._now:
            _, _, fut = heapq.heappop(self._sleepers)
            if not fut.done():
                fut.set_result(None)

    @property
    def sleepers(self) -> int:
        return sum(1 for s in self._sleepers if not s[2].done())
