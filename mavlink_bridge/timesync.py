"""TIMESYNC: estimate the offset between our clock and the autopilot's, and answer its requests.

Consumes: TIMESYNC messages.  Produces: ``offset_ns`` (autopilot time - our time, nanoseconds; add it
to our time to get the autopilot's) and ``rtt_s`` of the last exchange, smoothed.  Our request carries
``ts1`` = our time in ns and ``tc1`` = 0; the autopilot replies with ``tc1`` = its time.  As PX4 does,
we answer a request (``tc1 == 0``) with our time, and ignore replies that are not to our request.
Our time base: the injected clock.  Spec: https://mavlink.io/en/services/timesync.html
"""

from __future__ import annotations

import asyncio
import time
from typing import Callable

from mavlink_bridge.connection import MavConnection
from mavlink_bridge.aio import cancel_and_wait

#: ``listener(wall_mid_s, autopilot_s, rtt_wall_s)``: at monotonic wall time ``wall_mid_s`` (the middle of the
#: exchange) the autopilot's clock read ``autopilot_s``; the exchange took ``rtt_wall_s`` of wall time
SampleListener = Callable[[float, float, float], None]


class TimeSync:
    def __init__(self, conn: MavConnection, *, period_s: float = 0.5, alpha: float = 0.3):
        self.conn = conn
        self.period_s = period_s
        self.alpha = alpha
        self.offset_ns: float | None = None
        self.rtt_s: float | None = None
        self.exchanges = 0
        self._sent: dict[int, float] = {}          # our ts1 -> monotonic wall time it was sent
        self._task: asyncio.Task | None = None
        self.listeners: list[SampleListener] = []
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
        sent_wall = self._sent.pop(m.ts1, None)
        if sent_wall is None:
            return
        wall = time.monotonic()
        for fn in list(self.listeners):
            fn(0.5 * (sent_wall + wall), m.tc1 * 1e-9, wall - sent_wall)
        now = self._now_ns()
        rtt_ns = now - m.ts1
        if rtt_ns < 0:
            return
        offset = m.tc1 + rtt_ns / 2 - now
        a = self.alpha
        if self.offset_ns is None or abs(offset - self.offset_ns) > 1e9:
            self.offset_ns = offset           # first exchange, or a clock that jumped (reboot, re-sync): restart
        else:
            self.offset_ns = (1 - a) * self.offset_ns + a * offset
        self.rtt_s = rtt_ns / 1e9 if self.rtt_s is None else (1 - a) * self.rtt_s + a * rtt_ns / 1e9
        self.exchanges += 1

    def request(self) -> None:
        c = self.conn
        ts = self._now_ns()
        wall = time.monotonic()
        self._sent = {t: w for t, w in self._sent.items() if wall - w < 10.0}
        self._sent[ts] = wall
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
