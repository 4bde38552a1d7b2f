"""The companion's event-loop watchdog: a stuck asyncio loop stops the setpoint stream instead of letting
it go stale.

What it is for: every time-critical thing the companion does (the setpoint stream, the path monitor, the
link) runs on one asyncio event loop.  A blocking call on it (a slow disk, a C extension holding the GIL, a
bug) freezes all of them at once; when the loop runs again, the stream would carry on with setpoints
computed before the stall.  A heartbeat task on the loop stamps the wall time every ``beat_s``; a watchdog
thread checks the stamp, and when it is older than ``stall_s`` it halts the offboard stream
(``SetpointStreamer.halt``: nothing more is sent until a primitive starts the stream again), so PX4's
offboard-loss failsafe (``COM_OF_LOSS_T`` → ``COM_OBL_RC_ACT``) takes the vehicle, and logs a warning from
the thread at once.  When the loop runs again it records a ``loop_stall`` event (how long, whether the
stream was halted).  It also measures the loop's lag (how late each beat wakes up) and reports it in a
``loop_health`` event every ``report_period_s`` (``asv bench soak`` reads these).

Test hook (for tests only; never on in a deployment): with the environment variable
``ASV_TEST_BLOCK_LOOP_FILE`` set to a path, the heartbeat looks for that file; when it appears it reads
a number of seconds from it, deletes it and blocks the event loop that long with ``time.sleep`` (the stall
the watchdog must catch).  Without the variable there is no way to block the loop from outside; with it the
companion logs a warning at start that the hook is on.

Consumes: the bridge's ``System`` (its ``offboard`` streamer), an ``event(kind, **detail)`` callback (the
app's), ``WatchdogSettings`` (companion config ``watchdog``).  Produces: the halt, the events, ``stats()``.
Times here are wall seconds (a stuck process is a wall-time matter, whatever ``--speed``).
"""

from __future__ import annotations

import asyncio
import logging
import math
import os
import threading
import time
from pathlib import Path
from typing import Callable

log = logging.getLogger("asv.watchdog")

TEST_HOOK_ENV = "ASV_TEST_BLOCK_LOOP_FILE"


class LoopWatchdog:
    def __init__(self, system, *, event: Callable[..., None], stall_s: float = 0.5, beat_s: float = 0.05,
                 report_period_s: float = 30.0, test_block_file: str | None = None):
        if not (math.isfinite(stall_s) and stall_s > 2 * beat_s > 0):
            raise ValueError(f"stall_s must exceed twice beat_s ({beat_s}), got {stall_s!r}")
        self.system = system
        self.event = event
        self.stall_s = float(stall_s)
        self.beat_s = float(beat_s)
        self.report_period_s = float(report_period_s)
        self.test_block_file = Path(test_block_file) if test_block_file else None
        self._last_beat = time.monotonic()
        self._stalled_since: float | None = None
        self._halted = False
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None
        self._task: asyncio.Task | None = None
        self.stalls = 0
        self.max_lag_s = 0.0
        self._window: list[float] = []

    @classmethod
    def from_env(cls, system, *, event, settings) -> "LoopWatchdog":
        hook = os.environ.get(TEST_HOOK_ENV) or None
        if hook:
            log.warning("test hook %s is set: a file at %s blocks the event loop (tests only)", TEST_HOOK_ENV, hook)
        return cls(system, event=event, stall_s=settings.stall_s, beat_s=settings.beat_s,
                   report_period_s=settings.report_period_s, test_block_file=hook)

    # ---- lifecycle --------------------------------------------------------------------------------------
    async def start(self, tg) -> None:
        self._last_beat = time.monotonic()
        self._stop.clear()
        self._thread = threading.Thread(target=self._watch, name="loop-watchdog", daemon=True)
        self._thread.start()
        self._task = tg.create_task(self._beat(), name="loop-watchdog-beat")

    async def stop(self) -> None:
        self._stop.set()
        if self._task is not None:
            self._task.cancel()
            try:
                await self._task
            except (asyncio.CancelledError, Exception):
                pass
        if self._thread is not None:
            await asyncio.to_thread(self._thread.join, 2.0)

    def stats(self) -> dict:
        return {"stalls": self.stalls, "max_lag_s": round(self.max_lag_s, 4)}

    # ---- the loop side ----------------------------------------------------------------------------------
    async def _beat(self) -> None:
        next_report = time.monotonic() + self.report_period_s
        while True:
            t0 = time.monotonic()
            await asyncio.sleep(self.beat_s)
            now = time.monotonic()
            lag = max(0.0, now - t0 - self.beat_s)
            self._last_beat = now
            self.max_lag_s = max(self.max_lag_s, lag)
            self._window.append(lag)
            if self._stalled_since is not None:
                stalled = now - self._stalled_since
                halted, self._halted = self._halted, False
                self._stalled_since = None
                self.event("loop_stall", stalled_s=round(stalled, 3), stream_halted=halted,
                           threshold_s=self.stall_s)
                log.warning("event loop ran again after %.2f s; setpoint stream %s", stalled,
                            "halted (a primitive must start it again)" if halted else "was not streaming")
            if now >= next_report:
                next_report = now + self.report_period_s
                w = sorted(self._window)
                self._window = []
                if w:
                    self.event("loop_health", beats=len(w), lag_p50_s=round(w[len(w) // 2], 4),
                               lag_p99_s=round(w[min(len(w) - 1, int(0.99 * len(w)))], 4),
                               lag_max_s=round(w[-1], 4), stalls=self.stalls)
            if self.test_block_file is not None:
                self._test_hook()

    def _test_hook(self) -> None:
        f = self.test_block_file
        if not f.is_file():
            return
        try:
            seconds = float(f.read_text().strip() or "2")
            f.unlink()
        except (OSError, ValueError):
            return
        seconds = min(max(seconds, 0.0), 30.0)
        log.warning("test hook: blocking the event loop for %.1f s", seconds)
        time.sleep(seconds)         # on purpose: the stall the watchdog must catch

    # ---- the watchdog thread ----------------------------------------------------------------------------
    def _watch(self) -> None:
        period = self.beat_s / 2.0
        while not self._stop.wait(period):
            gap = time.monotonic() - self._last_beat
            if gap <= self.stall_s or self._stalled_since is not None:
                continue
            self._stalled_since = self._last_beat
            self.stalls += 1
            off = getattr(self.system, "offboard", None)
            halted = bool(off.halt(f"event loop stalled {gap:.2f} s")) if off is not None else False
            self._halted = halted
            log.warning("event loop stalled for %.2f s (> %.2f s): setpoint stream %s", gap, self.stall_s,
                        "halted" if halted else "not streaming")


__all__ = ["LoopWatchdog", "TEST_HOOK_ENV"]
