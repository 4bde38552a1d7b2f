"""Clocks for the companion: every component reads time from one injected clock.

``Clock`` is the protocol (``now_s()``, ``async sleep(s)``).  ``WallClock`` is monotonic wall time;
``ScaledClock(speed)`` runs ``speed`` x wall time; ``VehicleClock`` follows the autopilot's own clock
(TIMESYNC), so the companion keeps step with ``asv sim --speed X`` even when the simulator falls behind (the
companion's clock); ``ManualClock`` only moves when a test calls ``advance()``.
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


class VehicleClock:
    """The autopilot's clock, followed: ``now_s()`` is the vehicle's time since boot (as its ``time_boot_ms``
    and TIMESYNC count it), so the companion's references, dead-man and timeouts run on the vehicle's time —
    also when ``asv sim --speed X`` falls behind X on a loaded machine, or a real autopilot's clock drifts.

    Until the first ``observe()`` it runs at ``nominal_speed`` (the configured ``--speed``).  Each observation
    (from ``mavlink_bridge.timesync``: at monotonic wall time ``w`` the autopilot read ``v``; the exchange took
    ``rtt`` of wall time) goes into a window; the vehicle's time line is a least-squares fit over the
    exchanges with the smallest round trips (queued ones are less precise), and the clock is steered onto it
    over ``slew_wall_s``: continuous and never backwards (it slows, at worst to 10 % of the fitted rate, when
    it is ahead), jumping forward only for a gap beyond ``max_slew_s`` (a reboot of the autopilot, or the
    first observation).  ``speed`` is the rate the clock runs at now (vehicle seconds per wall second).
    """

    def __init__(self, nominal_speed: float = 1.0, *, window: int = 24, slew_wall_s: float = 1.0,
                 max_slew_s: float = 2.0, wall=time.monotonic):
        if not isinstance(nominal_speed, (int, float)) or not math.isfinite(nominal_speed) or nominal_speed <= 0:
            raise ValueError(f"clock speed must be a finite number > 0, got {nominal_speed!r}")
        self.nominal_speed = float(nominal_speed)
        self.window = int(window)
        self.slew_wall_s = float(slew_wall_s)
        self.max_slew_s = float(max_slew_s)
        self._wall = wall                   # the monotonic wall-time source (injectable for tests)
        self._w0 = wall()
        self._t0 = 0.0
        self._rate = self.nominal_speed
        self._samples: list[tuple[float, float, float]] = []
        self.synced = False
        self.jumps = 0
        # the clock's reading right after its last jump (the first sync included): anything stamped before it
        # is on the old time line, so an age across it means nothing (health beliefs count from here)
        self.jumped_at_s: float | None = None
        self.fitted_rate: float | None = None

    @property
    def speed(self) -> float:
        return self._rate

    def _at(self, wall_s: float) -> float:
        return self._t0 + (wall_s - self._w0) * self._rate

    def now_s(self) -> float:
        return self._at(self._wall())

    def to_wall_s(self, seconds: float) -> float:
        return seconds / self._rate

    async def sleep(self, seconds: float) -> None:
        await asyncio.sleep(max(0.0, seconds) / self._rate)

    def observe(self, wall_mid_s: float, vehicle_s: float, rtt_wall_s: float = 0.0) -> None:
        """One reading of the vehicle's clock (``vehicle_s`` at monotonic wall time ``wall_mid_s``)."""
        if not (math.isfinite(wall_mid_s) and math.isfinite(vehicle_s) and math.isfinite(rtt_wall_s)):
            return
        if self._samples and vehicle_s + 1.0 < self._samples[-1][1] - 1e-9 and wall_mid_s >= self._samples[-1][0]:
            self._samples.clear()              # the autopilot's clock went back: it rebooted
        self._samples.append((wall_mid_s, vehicle_s, max(0.0, rtt_wall_s)))
        del self._samples[:-self.window]
        now_w = self._wall()
        target_at = self._fit()
        here = self._at(now_w)
        if not self.synced or abs(target_at(now_w) - here) > self.max_slew_s:
            # first reading, or too far off to steer: jump (only ever forward after the first time)
            t_new = target_at(now_w)
            if self.synced and t_new < here:
                t_new = here
            self.jumps += int(self.synced)
            self._w0, self._t0 = now_w, t_new
            self._rate = self.fitted_rate or self.nominal_speed
            self.synced = True
            self.jumped_at_s = t_new
            return
        goal = target_at(now_w + self.slew_wall_s)
        base = self.fitted_rate or self.nominal_speed
        rate = (goal - here) / self.slew_wall_s
        self._w0, self._t0 = now_w, here
        self._rate = min(max(rate, 0.1 * base), 3.0 * base)

    def _fit(self):
        """The vehicle's time line ``v(w)`` from the window (the best-timed exchanges)."""
        pts = self._samples
        best = min(r for _, _, r in pts)
        good = [(w, v) for w, v, r in pts if r <= 2.0 * best + 0.002] or [(pts[-1][0], pts[-1][1])]
        if len(good) >= 2 and good[-1][0] - good[0][0] >= 0.4:
            n = len(good)
            mw = sum(w for w, _ in good) / n
            mv = sum(v for _, v in good) / n
            sww = sum((w - mw) ** 2 for w, _ in good)
            swv = sum((w - mw) * (v - mv) for w, v in good)
            rate = swv / sww if sww > 0 else self._rate
            if rate > 0 and math.isfinite(rate):
                self.fitted_rate = rate
                return lambda w: mv + (w - mw) * rate
        w1, v1 = good[-1]
        rate = self.fitted_rate or self.nominal_speed
        return lambda w: v1 + (w - w1) * rate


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
