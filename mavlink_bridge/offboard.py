"""Offboard setpoint streaming with a dead-man.

Consumes: ``asv_common.setpoint.TrajectorySetpoint`` values fed by a producer (trajectory follower,
operator goto) and a clock.  Produces: SET_POSITION_TARGET_LOCAL_NED encoded by the shared codec
(``asv_common.setpoint.encode_set_position_target``: MAV_FRAME_LOCAL_NED, a type_mask bit per NaN) at
``rate_hz`` (50 Hz default, in the clock's time base, so a simulation at ``--speed X`` gets the same
setpoints per simulated second), and events.

Dead-man: each cycle checks the age of the last ``feed()``.  When it is older than ``deadman_s`` the
streamer STOPS sending (state ``DEADMAN``) and reports it, so the autopilot's own offboard-loss
failsafe (PX4 ``COM_OF_LOSS_T`` -> ``COM_OBL_RC_ACT``) fires.  It never repeats a stale setpoint
forever - the flaw users report in MAVSDK's offboard plugin.  Only ``start()`` re-arms it.
``deadman_min_wall_s`` (0.25 s) is a floor in wall time: with a clock running X times faster than
wall time (``asv sim --speed X``), 0.5 s of vehicle time is only 0.5/X s of wall time, and on a loaded
machine a process can go unscheduled that long without its producer having failed.  At speed 1 the
floor is below ``deadman_s`` and changes nothing.
Bad setpoints (inf, wrong shape, nothing controlled) are refused at ``feed()`` with ValueError
(``SetpointError``); nothing is sent.  NaN is an axis that is not controlled, as in PX4.

One producer at a time: ``lease(owner)`` gives a component the stream (``StreamLease.feed``, ``start``,
``stop``); while a lease is held nobody else may feed, start or stop it (``OffboardError`` names the
holder), and ``release()`` hands it back.  A client with a single producer (a script, a test) may feed
without a lease while nobody holds one.

Two timing engines, same behaviour: an asyncio task with absolute deadlines (the default), or, with
``threaded=True`` (UDP/serial links and a clock that can convert to wall time, e.g. ``ScaledClock``),
a small dedicated thread.  ``asv bench bridge`` measures both: on this 2-core shared machine, with the
event loop blocked 15 ms every 40 ms by GIL-holding Python, the thread did not beat the task reliably
(p99 interval 35-72 ms vs 38-42 ms), so the simpler task is the default.  The producer always feeds
from the event loop: if the loop stalls, feeds stop and the dead-man trips, which is the point.
``halt(reason)`` may be called from any thread (the companion's event-loop watchdog,
companion/watchdog.py): the stream stops at once (state ``HALTED``), nothing more is sent - not by the
thread, not by the task once the loop runs again, not by a late feed - until ``start()`` re-arms it.
Spec: PX4 offboard mode (https://docs.px4.io/main/en/flight_modes/offboard.html).
"""

from __future__ import annotations

import asyncio
import enum
import math
import threading
import time
from typing import Callable

from asv_common.setpoint import TrajectorySetpoint, encode_set_position_target
from mavlink_bridge.aio import cancel_and_wait
from mavlink_bridge.connection import BridgeClock, MavConnection, MonotonicClock
from mavlink_bridge.errors import OffboardError
from mavlink_bridge.types import EventKind


class StreamState(enum.Enum):
    IDLE = "idle"            # not streaming (never started, or stopped by the caller)
    STREAMING = "streaming"
    DEADMAN = "deadman"      # stopped because the producer went silent
    HALTED = "halted"        # stopped from outside (a stuck event loop): only start() re-arms it


class StreamLease:
    """The right to produce the setpoint stream: ``feed``, ``start`` and ``stop`` go through it."""

    def __init__(self, streamer: "SetpointStreamer", owner: str):
        self._streamer = streamer
        self.owner = owner

    @property
    def held(self) -> bool:
        return self._streamer._lease is self

    def _check(self) -> "SetpointStreamer":
        if not self.held:
            raise OffboardError(f"the setpoint stream lease of {self.owner!r} was released")
        return self._streamer

    def feed(self, sp: TrajectorySetpoint) -> None:
        self._check()._feed(sp)

    async def start(self, **kw) -> None:
        await self._check()._start(**kw)

    async def stop(self, **kw) -> None:
        await self._check()._stop(**kw)

    def release(self) -> None:
        if self.held:
            self._streamer._lease = None


class SetpointStreamer:
    """``feed(sp)`` from the producer; ``await start()`` streams (and switches to OFFBOARD); ``await stop()``."""

    def __init__(self, conn: MavConnection, *, clock: BridgeClock | None = None, rate_hz: float = 50.0,
                 deadman_s: float = 0.5, set_mode: Callable | None = None, min_wall_interval_s: float = 0.002,
                 threaded: bool | None = None, deadman_min_wall_s: float = 0.25):
        self.conn = conn
        self.clock = clock or MonotonicClock()
        self._threaded_opt = threaded
        self.configure(rate_hz=rate_hz, deadman_s=deadman_s)
        self._set_mode = set_mode            # async fn(name) -> ack; given by System (Action.set_mode)
        self.min_wall_interval_s = min_wall_interval_s
        self.deadman_min_wall_s = float(deadman_min_wall_s)
        self._sp: TrajectorySetpoint | None = None
        self._fed_s: float | None = None
        self._fed_wall: float | None = None
        self.state = StreamState.IDLE
        self._task: asyncio.Task | None = None
        self.sent = 0
        self.deadman_trips = 0
        self.send_failures = 0
        self._t0_s = self.clock.now_s()
        self._thread: threading.Thread | None = None
        self._thread_stop = threading.Event()
        self._lease: StreamLease | None = None
        self._last_send_s = -1e18
        self.halts = 0
        self.halt_reason = ""

    # ------------------------------------------------------------------ ownership

    def lease(self, owner: str) -> StreamLease:
        """The stream for ``owner`` alone; ``OffboardError`` while another holds it."""
        if not owner:
            raise ValueError("a lease needs an owner name")
        if self._lease is not None:
            raise OffboardError(f"the setpoint stream is held by {self._lease.owner!r}")
        self._lease = StreamLease(self, owner)
        return self._lease

    @property
    def holder(self) -> str | None:
        """Who holds the stream's lease (None: nobody)."""
        return None if self._lease is None else self._lease.owner

    def _unleased(self, what: str) -> None:
        if self._lease is not None:
            raise OffboardError(f"cannot {what}: the setpoint stream is held by {self._lease.owner!r}")

    @property
    def threaded(self) -> bool:
        """Whether the next start() streams from a thread (see the module docstring)."""
        possible = getattr(self.conn.link, "thread_safe_send", False) and \
            (isinstance(self.clock, MonotonicClock) or hasattr(self.clock, "to_wall_s"))
        return bool(self._threaded_opt) and possible

    def _wall_s(self, clock_s: float) -> float:
        to_wall = getattr(self.clock, "to_wall_s", None)
        return clock_s if to_wall is None else to_wall(clock_s)

    def configure(self, *, rate_hz: float | None = None, deadman_s: float | None = None,
                  threaded: bool | None = None) -> None:
        """Change the rate and dead-man at any time; ``threaded`` takes effect at the next start()."""
        if threaded is not None:
            self._threaded_opt = bool(threaded)
        if rate_hz is not None:
            if not (isinstance(rate_hz, (int, float)) and math.isfinite(rate_hz) and 2.0 <= rate_hz <= 1000.0):
                raise ValueError(f"setpoint rate_hz must be in 2..1000 (PX4 needs > 2 Hz), got {rate_hz!r}")
            self.rate_hz = float(rate_hz)
        if deadman_s is not None:
            if not (isinstance(deadman_s, (int, float)) and math.isfinite(deadman_s) and deadman_s > 0):
                raise ValueError(f"deadman_s must be > 0, got {deadman_s!r}")
            self.deadman_s = float(deadman_s)

    # ------------------------------------------------------------------ producer side

    def feed(self, sp: TrajectorySetpoint) -> None:
        """Give the next setpoint (only while nobody holds a lease).  ValueError if it is not a valid
        ``TrajectorySetpoint`` (nothing changes)."""
        self._unleased("feed")
        self._feed(sp)

    def _feed(self, sp: TrajectorySetpoint) -> None:
        if not isinstance(sp, TrajectorySetpoint):
            raise ValueError(f"feed() takes a TrajectorySetpoint, got {type(sp).__name__}")
        sp.check()      # validated at construction; again in case someone bypassed it with object.__setattr__
        self._sp = sp
        self._fed_s = self.clock.now_s()
        self._fed_wall = time.monotonic()
        # a producer's setpoint goes out at once (one clock drives the stream: the producer's); the stream's
        # own loop only keeps it alive when the producer is slower than the rate, and runs the dead-man
        if self.state == StreamState.STREAMING and self.conn.link.can_send and \
                self._fed_s - self._last_send_s >= 0.5 / self.rate_hz:      # at most twice the stream's rate
            try:
                self._send(sp)
            except Exception:             # a send error must not reach the producer: count it
                self.send_failures += 1

    @property
    def last_setpoint(self) -> TrajectorySetpoint | None:
        return self._sp

    @property
    def fresh(self) -> bool:
        return self._fed_s is not None and not self._stale(self.clock.now_s() - self._fed_s)

    def _stale(self, age_s: float | None) -> bool:
        """The dead-man condition: no feed for ``deadman_s`` (clock) and ``deadman_min_wall_s`` (wall)."""
        if age_s is None or self._fed_wall is None:
            return True
        return age_s > self.deadman_s and time.monotonic() - self._fed_wall > self.deadman_min_wall_s

    @property
    def streaming(self) -> bool:
        return self.state == StreamState.STREAMING

    # ------------------------------------------------------------------ control

    def halt(self, reason: str) -> bool:
        """Stop the stream now, from any thread; True if it was streaming.  Nothing is sent afterwards until
        ``start()``: the task sees the state when the loop runs again, the thread stops at once."""
        was = self.state == StreamState.STREAMING
        if was:
            self.state = StreamState.HALTED
            self.halts += 1
            self.halt_reason = str(reason)[:200]
            self._thread_stop.set()
        return was

    async def start(self, *, set_mode: bool = True, warmup_s: float = 0.2) -> None:
        """``_start`` for a client without a lease (refused while a lease is held)."""
        self._unleased("start the stream")
        await self._start(set_mode=set_mode, warmup_s=warmup_s)

    async def stop(self, *, mode: str | None = None) -> None:
        """``_stop`` for a client without a lease (refused while a lease is held)."""
        self._unleased("stop the stream")
        await self._stop(mode=mode)

    async def shutdown(self) -> None:
        """Stop streaming whoever holds it (the service is closing); the lease is released."""
        self._lease = None
        await self._stop()

    async def _start(self, *, set_mode: bool = True, warmup_s: float = 0.2) -> None:
        """Start streaming the fed setpoint; with ``set_mode`` switch to OFFBOARD after ``warmup_s``
        of streaming (PX4 refuses OFFBOARD without a stream).  Raises ``OffboardError`` without a
        fresh setpoint, and ``CommandError``/``CommandTimeout`` if the mode change is refused (streaming
        is stopped then)."""
        if self.state == StreamState.HALTED:          # re-armed after a halt: end the old engine first
            await self._stop()
            self.state = StreamState.IDLE
        if not self.fresh:
            raise OffboardError("feed a setpoint before starting the stream (none fresh within deadman_s)")
        running = (self._task is not None and not self._task.done()) or \
            (self._thread is not None and self._thread.is_alive())
        if not running:
            self.state = StreamState.STREAMING
            if self.threaded:
                self._thread_stop = threading.Event()
                self._thread = threading.Thread(target=self._thread_run, args=(self._thread_stop,),
                                                name="offboard-stream", daemon=True)
                self._thread.start()
            else:
                self._task = asyncio.get_running_loop().create_task(self._run(), name="offboard-stream")
            self.conn.emit(EventKind.STREAM_STARTED, rate_hz=self.rate_hz, deadman_s=self.deadman_s,
                           threaded=self._thread is not None and self._thread.is_alive())
        if set_mode:
            if self._set_mode is None:
                raise OffboardError("no mode setter configured")
            await self.clock.sleep(warmup_s)
            if self.state != StreamState.STREAMING:
                raise OffboardError(f"stream stopped during warm-up ({self.state.value})")
            try:
                await self._set_mode("OFFBOARD")
            except Exception:
                await self._stop(mode=None)
                raise

    async def _stop(self, *, mode: str | None = None) -> None:
        """Stop streaming; optionally switch mode first (e.g. ``"AUTO.LOITER"`` to hold)."""
        if mode is not None and self._set_mode is not None:
            await self._set_mode(mode)
        task, self._task = self._task, None
        await cancel_and_wait(task)
        thread, self._thread = self._thread, None
        if thread is not None:
            self._thread_stop.set()
            await asyncio.to_thread(thread.join, 5.0)
        if self.state == StreamState.STREAMING:
            self.state = StreamState.IDLE
            self.conn.emit(EventKind.STREAM_STOPPED, reason="stopped")

    # ------------------------------------------------------------------ stream loop

    def _send(self, sp: TrajectorySetpoint) -> None:
        if self.state != StreamState.STREAMING:     # halted (or stopped) between the caller's check and here
            return
        self._last_send_s = self.clock.now_s()
        c = self.conn
        t_ms = int((self.clock.now_s() - self._t0_s) * 1000)
        c.send(encode_set_position_target(c.mav, sp, time_boot_ms=t_ms, target_system=c.target_system,
                                          target_component=c.target_component))
        self.sent += 1

    def _trip(self, age: float | None) -> None:
        self.state = StreamState.DEADMAN
        self.deadman_trips += 1
        self.conn.emit(EventKind.DEADMAN, setpoint_age_s=None if age is None else round(age, 3),
                       deadman_s=self.deadman_s)

    def _thread_run(self, stop: threading.Event) -> None:
        """The threaded engine: absolute wall deadlines, one packet per period, the same dead-man."""
        next_wall = time.monotonic()
        while not stop.is_set() and self.state == StreamState.STREAMING:
            now = self.clock.now_s()
            age = None if self._fed_s is None else now - self._fed_s
            if self._stale(age):
                self._trip(age)
                return
            sp = self._sp
            if sp is not None and self.conn.link.can_send:
                try:
                    self._send(sp)
                except Exception:         # a send error must not kill the stream: count it
                    self.send_failures += 1
            period_wall = max(self._wall_s(1.0 / self.rate_hz), self.min_wall_interval_s)
            next_wall += period_wall
            delay = next_wall - time.monotonic()
            if delay < -period_wall:      # fell behind: resync, no burst
                next_wall = time.monotonic()
                delay = 0.0
            stop.wait(max(delay, 0.0))

    async def _run(self) -> None:
        period = 1.0 / self.rate_hz
        next_s = self.clock.now_s()
        loop = asyncio.get_running_loop()
        while True:
            if self.state != StreamState.STREAMING:       # halted from outside (companion/watchdog.py)
                self._task = None
                return
            now = self.clock.now_s()
            age = None if self._fed_s is None else now - self._fed_s
            if self._stale(age):
                self._trip(age)
                self._task = None
                return
            period = 1.0 / self.rate_hz
            if self._sp is not None and self.conn.link.can_send and \
                    now - self._last_send_s >= 0.9 * period:          # the producer did not send this period
                self._send(self._sp)
            next_s += period
            delay = next_s - self.clock.now_s()
            if delay < -period:           # fell behind (a stall of the loop): do not burst, resync
                next_s = self.clock.now_s()
                delay = 0.0
            t_wall = loop.time()
            await self.clock.sleep(max(delay, 0.0))
            if loop.time() - t_wall < self.min_wall_interval_s:   # keep a high --speed from spinning
                await asyncio.sleep(self.min_wall_interval_s)
