"""TIMESYNC: estimate the offset between our clock and the autopilot's, and answer its requests.

Consumes: TIMESYNC messages.  Produces: ``offset_ns`` (autopilot time - our time, nanoseconds; add it
to our time to get the autopilot's) and ``rtt_s`` of the last exchange, smoothed.  Our request carries
``ts1`` = our time in ns and ``tc1`` = 0; the autopilot replies with ``tc1`` = its time.  As PX4 does,
we answer a request (``tc1 == 0``) with our time, and ignore replies that are not to our request.
Our time base: the injected clock.  Spec: https://mavlink.io/en/services/timesync.html
"""

from __future__ import annotations

import asyncio

from mavlink_bridge.connection import MavConnection
from mavlink_bridge.aio import cancel_and_wait


class TimeSync:
    def __init__(self, conn: MavConnection, *, period_s: float = 1.0, alpha: float = 0.3):
        self.conn = conn
        self.period_s = period_s
        self.alpha = alpha
        self.offset_ns: float | None = None
        self.rtt_s: float | None = None
        self.exchanges = 0
        self._sent: set[int] = set()
        self._task: asyncio.Task | None = None
        conn.subscribe("TIMESYNC", self._on_timesync)

    def _now_ns(self) -> int:
        return int(self.conn.clock.now_s() * 1e9)

    def _on_timesync(self, m) -> None:
        c = self.conn
        if m.tc1 == 0:
            # a request: answer with our time (the requester's ts1 echoed)
            if c.link.can_send:
                c.send(c.mav.timesync_encode(self._now_ns(), m.ts1))
            return
        if m.ts1 not in self._sent:
            return
        self._sent.discard(m.ts1)
        now = self._now_ns()
        rtt_ns = now - m.ts1
        if rtt_ns < 0:
            return
        offset = m.tc1 + rtt_ns / 2 - now
        a = self.alpha
        self.offset_ns = offset if self.offset_ns is None else (1 - a) * self.offset_ns + a * offset
        self.rtt_s = rtt_ns / 1e9 if self.rtt_s is None else (1 - a) * self.rtt_s + a * rtt_ns / 1e9
        self.exchanges += 1

    def request(self) -> None:
        c = self.conn
        ts = self._now_ns()
        self._sent = {t for t in self._sent if ts - t < 10e9}
        self._sent.add(ts)
        c.send(c.mav.timesync_encode(0, ts))

    def start(self) -> None:
        self._task = asyncio.get_running_loop().create_task(self._run(), name="timesync")

    async def _run(self) -> None:
        while True:
            if self.conn.link.can_send and self.conn.target_system:
                self.request()
            await asyncio.sleep(self.period_s)

    async def stop(self) -> None:
        await cancel_and_wait(self._task)
