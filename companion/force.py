"""The companion's force sensor component: the probe's force/torque readings from zenoh, tared, as a normal force.

What it is for: the contact controller (``companion.supervisor.contact``) regulates the normal force it
reads here, as the mapper integrates the camera's frames: the sensor is a payload sensor on the companion
(a driver on a real vehicle, ``asv sim`` in simulation) publishing ``asv/<vehicle_id>/sensors/wrench``
(``asv_common.wrench`` layout, docs/contracts.md).

Consumes: a zenoh session, the vehicle id, the companion clock (``now_s``).  Produces: ``latest()``,
``force_frd_n()`` (the mean of the newest ``average_n`` readings, tared), ``normal_force_n(attitude,
normal_ned)`` (the compressive force along a surface's outward normal: the probe's force rotated to NED by
the vehicle's attitude), ``tare()`` (the bias = the mean over the last ``tare_window_s`` of vehicle time,
taken in free flight), ``fresh()`` and ``stats()``.  Readings arrive on zenoh's thread; a lock guards them.
Lifecycle: ``await start(tg)`` declares the subscriber; ``await stop()`` undeclares it.
"""

from __future__ import annotations

import asyncio
import collections
import logging
import math
import threading

import numpy as np

from asv_common.mathx import quat_from_euler, quat_to_rotmat
from asv_common.wrench import WireError, WrenchSample, decode_batch

log = logging.getLogger("asv.force")


class ForceSensorComponent:
    def __init__(self, zenoh_session, vehicle_id: str, clock, *, sensor_key: str = "sensors/wrench",
                 average_n: int = 4, tare_window_s: float = 0.5, stale_s: float = 0.3, history: int = 4000):
        if not vehicle_id or any(c in vehicle_id for c in "/*$?#@ "):
            raise ValueError(f"vehicle_id must be a plain non-empty name, got {vehicle_id!r}")
        self.session = zenoh_session
        self.key = f"asv/{vehicle_id}/{sensor_key}"
        self.clock = clock
        self.average_n = int(average_n)
        self.tare_window_s = float(tare_window_s)
        self.stale_s = float(stale_s)
        self._lock = threading.Lock()
        self._samples: collections.deque[WrenchSample] = collections.deque(maxlen=history)
        self._bias = np.zeros(3)
        self._rx_s: float | None = None
        self._sub = None
        self.received = 0
        self.bad = 0
        self.gaps = 0
        self._seq: int | None = None

    async def start(self, tg: asyncio.TaskGroup | None = None) -> None:
        self._sub = self.session.declare_subscriber(self.key, self._on_sample)
        log.info("force sensor: subscribed to %s", self.key)

    async def stop(self) -> None:
        if self._sub is not None:
            try:
                self._sub.undeclare()
            except Exception:  # noqa: BLE001 - the session may be closing
                pass
            self._sub = None

    # ------------------------------------------------------------------ zenoh thread
    def _on_sample(self, sample) -> None:
        self.feed(sample.payload.to_bytes())

    def feed(self, data: bytes) -> None:
        """One wire message (also for tests and replay)."""
        try:
            seq, batch = decode_batch(data)
        except WireError as exc:
            self.bad += 1
            if self.bad == 1:
                log.warning("force sensor: bad message: %s", exc)
            return
        with self._lock:
            if self._seq is not None and seq != (self._seq + 1) & 0xFFFFFFFF:
                self.gaps += 1
            self._seq = seq
            self._samples.extend(batch)
            self.received += len(batch)
            self._rx_s = self.clock.now_s()

    # ------------------------------------------------------------------ readings
    def latest(self) -> WrenchSample | None:
        with self._lock:
            return self._samples[-1] if self._samples else None

    def fresh(self) -> bool:
        with self._lock:
            return self._rx_s is not None and self.clock.now_s() - self._rx_s <= self.stale_s

    def tare(self) -> tuple[float, float, float] | None:
        """Take the bias from the last ``tare_window_s`` (call in free flight); None without readings."""
        with self._lock:
            if not self._samples:
                return None
            t_end = self._samples[-1].timestamp_us
            win = [s.force_frd_n for s in self._samples if s.timestamp_us >= t_end - self.tare_window_s * 1e6]
            self._bias = np.mean(np.asarray(win), axis=0)
            return tuple(float(x) for x in self._bias)

    def force_frd_n(self) -> np.ndarray | None:
        """The tared force on the probe (sensor frame), the mean of the newest readings; None when stale."""
        if not self.fresh():
            return None
        with self._lock:
            xs = list(self._samples)[-self.average_n:]
            return np.mean(np.asarray([s.force_frd_n for s in xs]), axis=0) - self._bias

    def normal_force_n(self, attitude, normal_ned) -> float | None:
        """Compressive force along a surface's outward ``normal_ned``: the world's push on the probe, rotated
        to NED by ``attitude`` (``roll_rad``/``pitch_rad``/``yaw_rad`` or a quaternion w, x, y, z)."""
        f = self.force_frd_n()
        if f is None or attitude is None:
            return None
        q = attitude if isinstance(attitude, (tuple, list)) else quat_from_euler(
            attitude.roll_rad, attitude.pitch_rad, attitude.yaw_rad)
        n = np.asarray(normal_ned, float)
        n = n / max(float(np.linalg.norm(n)), 1e-12)
        v = float((quat_to_rotmat(q) @ f) @ n)
        return v if math.isfinite(v) else None

    def stats(self) -> dict:
        with self._lock:
            return {"received": self.received, "bad": self.bad, "gaps": self.gaps,
                    "bias_n": [round(float(x), 4) for x in self._bias]}


__all__ = ["ForceSensorComponent"]
