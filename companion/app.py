"""``CompanionApp``: the companion service's lifecycle - one asyncio ``TaskGroup``, components with
start/stop, and a safe ending.

Consumes: a ``CompanionConfig``, a clock, a connected ``mavlink_bridge.System``, a zenoh session (or
None).  Produces: a running service until ``request_stop(reason)`` (the CLI calls it on SIGTERM/SIGINT);
then the safe ending (``shutdown.action``: land or hold if the vehicle is flying, within
``shutdown.timeout_s``), components stopped in reverse order, every task ended, the system closed.

Components are objects with ``async start(tg)`` and ``async stop()``; ``app.add(component)`` before
``run()``.  ``start`` may create tasks in ``tg``; anything still running after every ``stop()`` is
cancelled by the group (no stray tasks).  Shared pieces a component may use: ``app.bus``,
``app.zenoh`` (the ``Zenoh`` wrapper), ``app.operator``, ``app.system``, ``app.clock``, ``app.config``.
"""

from __future__ import annotations

import asyncio
import logging
from typing import Any

from companion.bus import Bus, Event, ShutdownRequested
from companion.clock import Clock
from companion.operator import Operator, VehicleVerbs
from companion.telemetry_pub import EventRecorder, SpeedCheck, TelemetryPublisher
from mavlink_bridge.types import LandedState

log = logging.getLogger("asv.companion")


class _Shutdown(Exception):
    pass


class CompanionApp:
    def __init__(self, config, clock: Clock, system, zenoh_session=None, *, run_dir=None, zenoh=None, access=None):
        from companion.zenoh_iface import Zenoh

        self.config = config
        self.clock = clock
        self.system = system
        self.session = zenoh_session
        self.run_dir = run_dir
        vid = config.companion.vehicle_id
        self.vehicle_id = vid
        self.zenoh = zenoh if zenoh is not None else (Zenoh(zenoh_session, vid) if zenoh_session is not None else None)
        self.bus = Bus()
        self.telemetry = None
        self.components: list[Any] = []
        self._stop = asyncio.Event()
        self.stop_reason = ""
        self._early: list = []
        self._wound_down = False
        self.failed = False
        self.events = EventRecorder(self.bus, None if run_dir is None else run_dir / "events.jsonl", self.zenoh,
                                    clock=clock)
        system.on_event(self.events.on_bridge_event)
        self.access = access
        self.operator = Operator(self.zenoh, clock=clock, bus=self.bus, access=access, limits=config.security)
        self.add(self.events)
        self.speed_check = self.add(SpeedCheck(system, self.bus, clock=clock, expected_speed=config.companion.speed))
        if config.operator.enabled:
            self.vehicle_verbs = VehicleVerbs(self.operator, system, config.operator, clock=clock, bus=self.bus)
            self.add(self.vehicle_verbs)
        else:
            self.vehicle_verbs = None
        self.watchdog = None
        wd = getattr(config, "watchdog", None)
        if wd is not None and wd.enabled:
            from companion.watchdog import LoopWatchdog
            self.watchdog = self.add(LoopWatchdog.from_env(system, event=self.event, settings=wd))
        if self.zenoh is not None:
            self.telemetry = self.add(TelemetryPublisher(self.zenoh, system, config.telemetry, clock=clock,
                                                         vehicle_id=vid))
            self.add(self.operator)

    def replay_bridge_events(self, events) -> None:
        """Bridge events from before the app existed (``System.connect``'s), recorded once it starts."""
        self._early = list(events)

    def add(self, component: Any) -> Any:
        if not (hasattr(component, "start") and hasattr(component, "stop")):
            raise TypeError(f"{type(component).__name__} is not a component (needs async start(tg) and stop())")
        self.components.append(component)
        return component

    def event(self, kind: str, **detail) -> None:
        self.bus.publish(Event(kind, self.clock.now_s(), "app", detail))

    def request_stop(self, reason: str) -> None:
        if not self._stop.is_set():
            self.stop_reason = reason
            self.bus.publish(ShutdownRequested(reason, self.clock.now_s()))
            self._stop.set()

    async def run(self) -> None:
        """Run until ``request_stop``; a component that fails (its start, or a task it created, raises)
        ends the run the same safe way, with ``failed`` set and a ``component_failed`` event."""
        started: list[Any] = []
        try:
            async with asyncio.TaskGroup() as tg:
                for c in self.components:
                    await c.start(tg)
                    started.append(c)
                for ev in self._early:
                    self.events.on_bridge_event(ev)
                self.event("started", vehicle_id=self.vehicle_id, components=[type(c).__name__ for c in started])
                await self._stop.wait()
                self.event("stopping", reason=self.stop_reason)
                await self._wind_down(started)
                raise _Shutdown()
        except* _Shutdown:
            pass
        except* Exception as eg:
            self.failed = True
            first = eg.exceptions[0]
            self.stop_reason = self.stop_reason or f"component failed: {type(first).__name__}: {first}"
            log.error("component failed", extra={"fields": {"error": repr(first)}})
            self.event("component_failed", error=f"{type(first).__name__}: {first}")
            await self._wind_down(started)
        finally:
            self.event("stopped", reason=self.stop_reason)
            await self.system.close()
            if self.zenoh is not None:
                self.zenoh.close()
            self.events.close()

    async def _wind_down(self, started: list[Any]) -> None:
        if self._wound_down:
            return
        self._wound_down = True
        await self.safe_ending()
        for c in reversed(started):
            try:
                await c.stop()
            except Exception as exc:
                log.error("component stop failed", extra={"fields": {"component": type(c).__name__,
                                                                      "error": repr(exc)}})

    async def safe_ending(self) -> None:
        """Land or hold (``shutdown.action``) when the vehicle is flying; never raises.  The mode is commanded
        first and only then does the setpoint stream stop (whoever holds it), so PX4 never sees offboard
        loss in between."""
        action = self.config.shutdown.action
        st = self.system.state
        flying = st.armed and st.landed_state != LandedState.ON_GROUND
        if not flying or action == "none" or not st.link_ok:
            await self.system.offboard.shutdown()
            self.event("safe_ending", action="none", flying=flying, link_ok=st.link_ok)
            return
        try:
            async with asyncio.timeout(self.config.shutdown.timeout_s):
                if action == "land":
                    await self.system.action.land()
                else:
                    await self.system.action.hold()
                await self.system.offboard.shutdown()
            self.event("safe_ending", action=action, flying=True, ok=True)
        except Exception as exc:   # the vehicle's own failsafes still act: streaming stops anyway
            await self.system.offboard.shutdown()
            self.event("safe_ending", action=action, flying=True, ok=False, error=str(exc))
