"""Publishes the probe's force/torque sensor readings over zenoh, as a sensor driver on the companion would.

For: ``asv sim``'s I/O loop, which calls ``offer(state, time_us)`` every control tick (50 Hz); each call
takes the readings the vehicle's sensor made since the last one (``SimVehicle.take_wrench_samples``,
200 Hz of sim time) and publishes them as one batch on ``asv/<vehicle_id>/sensors/wrench`` in the
``asv_common.wrench`` layout (docs/contracts.md), timestamps on the vehicle's clock.

Consumes: the vehicle (``take_wrench_samples()``), an open zenoh session (not owned).  Produces: zenoh
messages and counters (``published``, ``samples``, ``errors``).  A batch is small (4 samples = 124 bytes),
so it is put from the loop directly (CongestionControl.DROP, priority DATA_HIGH: a stale reading is
worth less than the next); a failure is counted and never stops the vehicle.
"""

from __future__ import annotations

import logging

from asv_common.wrench import encode_batch, wrench_key

log = logging.getLogger(__name__)


class WrenchPublisher:
    def __init__(self, zenoh_session, vehicle_id: str, vehicle) -> None:
        import zenoh
        self.key = wrench_key(vehicle_id)
        self.vehicle = vehicle
        self._pub = zenoh_session.declare_publisher(
            self.key, congestion_control=zenoh.CongestionControl.DROP, priority=zenoh.Priority.DATA_HIGH,
            encoding=zenoh.Encoding.APPLICATION_OCTET_STREAM)
        self.published = 0
        self.samples = 0
        self.errors = 0

    def offer(self, state, time_us: int) -> bool:
        batch = self.vehicle.take_wrench_samples()
        if not batch:
            return False
        try:
            self._pub.put(encode_batch(batch, self.published))
        except Exception as exc:  # noqa: BLE001 - the sensor never stops the vehicle
            self.errors += 1
            if self.errors == 1 or self.errors % 1000 == 0:
                log.warning("wrench batch not published (%d so far): %r", self.errors, exc)
            return False
        self.published += 1
        self.samples += len(batch)
        return True

    def close(self) -> None:
        try:
            self._pub.undeclare()
        except Exception as exc:  # noqa: BLE001 - the session may be closed
            log.debug("undeclaring the wrench publisher: %r", exc)


class Publishers:
    """Several publishers offered each tick (the camera's and the force sensor's)."""

    def __init__(self, *pubs) -> None:
        self.pubs = [p for p in pubs if p is not None]

    def offer(self, state, time_us: int) -> None:
        for p in self.pubs:
            try:
                p.offer(state, time_us)
            except Exception as exc:  # noqa: BLE001 - one sensor's fault never starves another
                log.error("sensor publisher %s failed: %r", type(p).__name__, exc)

    def close(self) -> None:
        for p in self.pubs:
            p.close()


__all__ = ["Publishers", "WrenchPublisher"]
