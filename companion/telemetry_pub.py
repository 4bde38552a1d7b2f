"""Telemetry and events over zenoh, and the run folder's events.jsonl.

``TelemetryPublisher``: reads ``System.state`` (and link health) and publishes JSON on
``asv/<id>/telemetry/<topic>`` at the configured rates (vehicle time, the injected clock): pose,
velocity, attitude, battery, mode, armed, landed, link; mode/armed/landed also at once when they
change.  It also answers ``asv/<id>/status`` (a query) with one full snapshot, which ``asv op status
--once`` prints.  ``EventRecorder``: bridge events and bus ``Event``s -> events.jsonl (one JSON object a
line, flushed), ``asv/<id>/events`` (reliable) and the structured log.
Consumes: a ``mavlink_bridge.System``, a ``Zenoh``, a ``Bus``, ``TelemetrySettings``.  Produces: JSON.
"""

from __future__ import annotations

import asyncio
import json
import logging
import time
from pathlib import Path
from typing import Any

from companion.bus import Bus, Event
from companion.clock import Clock
from mavlink_bridge.types import BridgeEvent
from mavlink_bridge.aio import cancel_and_wait

log = logging.getLogger("asv.companion")


def _r(v, nd=4):
    return None if v is None else round(float(v), nd)


def snapshot(system, clock: Clock, vehicle_id: str) -> dict[str, dict[str, Any]]:
    """Every telemetry topic's payload from the current state."""
    st = system.state
    now = clock.now_s()
    p = st.position_ned_m
    v = st.velocity_ned_m_s
    a = st.attitude
    b = st.battery
    lh = system.link_health
    hb_age = None if lh.last_heartbeat_time_s is None else now - lh.last_heartbeat_time_s
    return {
        "pose": {"time_s": _r(now), "north_m": _r(p and p[0]), "east_m": _r(p and p[1]), "down_m": _r(p and p[2]),
                 "yaw_rad": _r(st.yaw_rad), "frame": "local_ned"},
        "velocity": {"time_s": _r(now), "north_m_s": _r(v and v[0]), "east_m_s": _r(v and v[1]),
                     "down_m_s": _r(v and v[2])},
        "attitude": {"time_s": _r(now), "roll_rad": _r(a and a.roll_rad), "pitch_rad": _r(a and a.pitch_rad),
                     "yaw_rad": _r(a and a.yaw_rad)},
        "battery": {"time_s": _r(now), "voltage_v": _r(b and b.voltage_v, 3), "current_a": _r(b and b.current_a, 3),
                    "remaining": _r(b and b.remaining, 3)},
        "mode": {"time_s": _r(now), "mode": st.mode},
        "armed": {"time_s": _r(now), "armed": st.armed},
        "landed": {"time_s": _r(now), "landed_state": st.landed_state.name, "in_air": st.in_air},
        "link": {"time_s": _r(now), "ok": lh.ok, "heartbeat_age_s": _r(hb_age, 3), "received": lh.received,
                 "sent": lh.sent, "bad_packets": lh.bad_packets, "foreign_packets": lh.foreign_packets,
                 "rejected_signature": lh.rejected_signature,
                 "losses": lh.losses, "loss_fraction": _r(lh.loss_fraction, 4),
                 "offboard": system.offboard.state.value},
    }


class TelemetryPublisher:
    TOPICS = ("pose", "velocity", "attitude", "battery", "mode", "armed", "landed", "link")

    def __init__(self, zenoh, system, settings, *, clock: Clock, vehicle_id: str):
        self.z = zenoh
        self.system = system
        self.clock = clock
        self.vehicle_id = vehicle_id
        rates = {"pose": settings.pose_hz, "velocity": settings.velocity_hz, "attitude": settings.attitude_hz,
                 "battery": settings.battery_hz, "mode": settings.mode_hz, "armed": settings.mode_hz,
                 "landed": settings.mode_hz, "link": settings.link_hz}
        self.periods = {t: 1.0 / hz for t, hz in rates.items() if hz > 0}
        self._task: asyncio.Task | None = None
        self._last_change: tuple | None = None
        self.extra: dict[str, Any] = {}       # topic -> () -> dict, published with the others (add_topic)

    def add_topic(self, topic: str, source, hz: float) -> None:
        """Another ``telemetry/<topic>`` from another component (e.g. the active controller and primitive)."""
        if hz > 0:
            self.extra[topic] = source
            self.periods[topic] = 1.0 / hz

    async def start(self, tg: asyncio.TaskGroup) -> None:
        self.z.queryable("status", self._status)
        self._task = tg.create_task(self._run(), name="telemetry-publisher")

    async def stop(self) -> None:
        await cancel_and_wait(self._task)

    async def _status(self, _payload, _raw) -> dict:
        snap = snapshot(self.system, self.clock, self.vehicle_id)
        for t, fn in self.extra.items():
            snap[t] = fn()
        return {"accepted": True, "reason": "status", "vehicle_id": self.vehicle_id, **snap}

    async def _run(self) -> None:
        if not self.periods:
            return
        due = {t: self.clock.now_s() for t in self.periods}
        tick = min(self.periods.values())
        while True:
            now = self.clock.now_s()
            st = self.system.state
            change = (st.mode, st.armed, st.landed_state)
            changed = change != self._last_change
            self._last_change = change
            snap = None
            for t, period in self.periods.items():
                if now >= due[t] or (changed and t in ("mode", "armed", "landed")):
                    snap = snap or snapshot(self.system, self.clock, self.vehicle_id)
                    try:
                        self.z.publish(f"telemetry/{t}", self.extra[t]() if t in self.extra else snap[t])
                    except Exception as exc:   # zenoh closed under us at shutdown
                        log.debug("telemetry publish failed: %s", exc)
                    due[t] = max(due[t] + period, now)
            await self.clock.sleep(tick)


class SpeedCheck:
    """Report once when the vehicle's clock runs at another rate than the companion's ``--speed`` (e.g.
    ``asv sim --speed 4`` with a companion at speed 1).  A companion on a ``VehicleClock`` follows the
    vehicle anyway (its rate comes from TIMESYNC); then the event says so, and only ``--speed`` was off."""

    def __init__(self, system, bus: Bus, *, clock: Clock, expected_speed: float, tolerance: float = 0.25):
        self.system = system
        self.bus = bus
        self.clock = clock
        self.expected = expected_speed
        self.tolerance = tolerance
        self.measured: float | None = None
        self._task: asyncio.Task | None = None

    async def start(self, tg: asyncio.TaskGroup) -> None:
        self._task = tg.create_task(self._run(), name="speed-check")

    async def stop(self) -> None:
        await cancel_and_wait(self._task)

    def _rate(self) -> float | None:
        fitted = getattr(self.clock, "fitted_rate", None)     # VehicleClock: the TIMESYNC fit
        if fitted is not None:
            return fitted
        return self.system.telemetry.vehicle_time_rate

    async def _run(self) -> None:
        seen = 0
        while True:
            await asyncio.sleep(1.0)
            rate = self._rate()
            if rate is None:
                continue
            seen += 1
            if seen < 3:              # a few seconds of readings first (start-up is noisy)
                continue
            self.measured = rate
            follows = getattr(self.clock, "synced", False)
            if abs(rate / self.expected - 1.0) > self.tolerance:
                self.bus.publish(Event("speed_mismatch", self.clock.now_s(), "app", {
                    "vehicle_time_rate": round(rate, 2), "companion_speed": self.expected,
                    "following_vehicle_clock": bool(follows),
                    "hint": "the companion follows the vehicle's clock; give it the vehicle's --speed so it "
                            "starts at the right pace" if follows else
                            "run the companion with the same --speed as the vehicle"}))
            return


class EventRecorder:
    """events.jsonl + ``asv/<id>/events`` + the log, from bridge events and bus ``Event``s."""

    def __init__(self, bus: Bus, path: Path | None, zenoh=None, *, clock: Clock):
        self.bus = bus
        self.path = path
        self.zenoh = zenoh
        self.clock = clock
        self._f = None
        self.count = 0
        self._unsub = None

    def on_bridge_event(self, ev: BridgeEvent) -> None:
        d = ev.as_dict()
        kind = d.pop("kind")
        d.pop("time_s", None)
        self.bus.publish(Event(kind, ev.time_s, "bridge", d))

    def _write(self, ev: Event) -> None:
        rec = {"wall_time": round(time.time(), 3), **ev.as_dict()}
        if self._f is not None:
            self._f.write(json.dumps(rec, default=str) + "\n")
            self._f.flush()
        if self.zenoh is not None:
            try:
                self.zenoh.publish("events", rec, reliable=True)
            except Exception:
                pass
        self.count += 1
        level = logging.WARNING if ev.kind in ("link_lost", "deadman", "signature_rejected", "speed_mismatch",
                                               "foreign_packet", "autopilot_moved",
                                               "component_failed") else logging.INFO
        log.log(level, "event", extra={"fields": ev.as_dict()})

    async def start(self, tg: asyncio.TaskGroup) -> None:
        if self.path is not None:
            self.path.parent.mkdir(parents=True, exist_ok=True)
            self._f = open(self.path, "a", encoding="utf-8")
        self._unsub = self.bus.subscribe(Event, self._write)

    async def stop(self) -> None:
        pass

    def close(self) -> None:
        if self._unsub is not None:
            self._unsub()
        if self._f is not None:
            self._f.close()
            self._f = None
