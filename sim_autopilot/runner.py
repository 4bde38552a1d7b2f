"""The I/O loop of ``asv sim``: paces simulation time against the wall clock, steps the vehicle, runs
the MAVLink server, offers states to the camera publisher.

For: ``sim_autopilot.cli`` builds the parts and calls ``Runner.run(stop)``.  Consumes: a vehicle
(``step(dt_s, FlightCommand) -> VehicleState``), the ``MavlinkServer``, an optional sensor publisher
(``offer(state, time_us)``), an injected wall clock and a stop condition.  Produces: the simulation.

Timing: control ticks run at ``control_rate_hz`` of simulation time (the vehicle substeps its own
physics rate inside each tick); simulation time is tied to the wall clock as sim = speed x wall since
start, on an absolute schedule, so it does not drift: when the loop falls behind it runs ticks back to
back (batches) until it has caught up.  If it falls more than ``max_lag_s`` wall seconds behind (the
machine cannot run this fast), it drops the backlog and counts it in ``stats.dropped_sim_s``; the real
time factor actually reached is ``stats.rtf``.  Between ticks it waits on the links' sockets, so
packets are handled as they arrive.
"""

from __future__ import annotations

import logging
import math
import select
import time
from dataclasses import dataclass
from typing import Callable

from sim_autopilot.mavlink_server import MavlinkServer
from sim_autopilot.types import CommandKind, FlightCommand


@dataclass(slots=True)
class RunStats:
    ticks: int = 0
    sim_s: float = 0.0
    wall_s: float = 0.0
    dropped_sim_s: float = 0.0
    max_batch: int = 0
    vehicle_errors: int = 0
    offer_errors: int = 0
    server_errors: int = 0

    @property
    def rtf(self) -> float:
        return self.sim_s / self.wall_s if self.wall_s > 0 else float("nan")


class Runner:
    def __init__(self, vehicle, server: MavlinkServer, *, speed: float = 1.0, control_rate_hz: float = 50.0,
                 publisher=None, clock: Callable[[], float] = time.monotonic, max_lag_s: float = 1.0,
                 duration_s: float | None = None, log: logging.Logger | None = None,
                 wait: Callable[[list[int], float], bool] | None = None):
        """``wait(fds, timeout_s) -> readable`` blocks until a socket is readable or the timeout ends
        (default: ``select``); tests inject it with a manual clock."""
        if not (math.isfinite(speed) and speed > 0):
            raise ValueError(f"speed must be a finite number > 0, got {speed!r}")
        self.vehicle = vehicle
        self.server = server
        self.speed = float(speed)
        self.tick_s = 1.0 / control_rate_hz
        self.publisher = publisher
        self.clock = clock
        self.max_lag_s = max_lag_s
        self.duration_s = duration_s
        self.log = log or logging.getLogger("asv.sim")
        self.stats = RunStats()
        self.sim_t_s = 0.0
        self._cmd = FlightCommand(CommandKind.IDLE)
        self._logged_vehicle_error = False
        self.wait = wait or _select_wait

    def tick(self, now_wall_s: float | None = None) -> None:
        """One control tick: commander (with the commands received before ``now_wall_s``; all when None) →
        vehicle step → state to the server and the camera."""
        srv = self.server
        state = self.vehicle.state
        try:
            # the autopilot knows the estimate (VehicleState.estimated); the camera renders the truth
            cmd = srv.control(self.sim_t_s, _estimated(state), now_wall_s)
            self._cmd = cmd
        except Exception:   # noqa: BLE001 - a bug in the commander must not drop the vehicle out of the sky
            self.stats.server_errors += 1
            if self.stats.server_errors == 1:
                self.log.exception("commander failed; holding the last command")
            cmd = self._cmd
        faults = getattr(getattr(srv, "commander", None), "faults", None)
        if faults is not None and hasattr(self.vehicle, "apply_faults"):
            self.vehicle.apply_faults(faults.effects, faults.pending_remaining)
            faults.pending_remaining = None
        try:
            state = self.vehicle.step(self.tick_s, cmd)
        except ValueError as exc:
            # a command the vehicle refuses: it must not move because of it; hold with motors as they were
            self.stats.vehicle_errors += 1
            if not self._logged_vehicle_error:
                self._logged_vehicle_error = True
                self.log.error("vehicle refused command %r: %s", cmd, exc)
            state = self.vehicle.step(self.tick_s, FlightCommand(CommandKind.IDLE) if state.on_ground else
                                      FlightCommand(CommandKind.TRAJECTORY, pos_ned_m=state.pos_ned_m,
                                                    vel_ned_m_s=(0.0, 0.0, 0.0)))
        self.sim_t_s += self.tick_s
        self.stats.ticks += 1
        self.stats.sim_s = self.sim_t_s
        srv.observe(self.sim_t_s, _estimated(state))
        if self.publisher is not None:
            try:
                self.publisher.offer(state, int(self.sim_t_s * 1e6))
            except Exception as exc:   # noqa: BLE001 - the camera never stops the vehicle
                self.stats.offer_errors += 1
                if self.stats.offer_errors == 1:
                    self.log.error("camera publisher failed: %r", exc)

    def _io(self, now_s: float, send: bool = True) -> None:
        """Take in packets and send what is due; an error here is logged, never fatal."""
        try:
            self.server.receive(now_s)
            if send:
                self.server.service(now_s)
        except Exception:   # noqa: BLE001
            self.stats.server_errors += 1
            if self.stats.server_errors <= 3:
                self.log.exception("MAVLink server error (continuing)")

    def run(self, stop: Callable[[], bool], on_ready: Callable[[], None] | None = None) -> RunStats:
        srv = self.server
        fds = srv.fileno_list()
        wall0 = start = self.clock()
        srv.observe(0.0, _estimated(self.vehicle.state))
        srv.service(wall0)
        if on_ready is not None:
            on_ready()
        while not stop():
            now = self.clock()
            target_sim = (now - wall0) * self.speed
            lag_wall = (target_sim - self.sim_t_s) / self.speed
            if lag_wall > self.max_lag_s:
                drop = target_sim - self.sim_t_s - self.tick_s
                self.stats.dropped_sim_s += drop
                wall0 += drop / self.speed
                target_sim = (now - wall0) * self.speed
            batch = 0
            while self.sim_t_s + self.tick_s <= target_sim + 1e-9:
                self.tick(self.clock())
                batch += 1
                if batch % 10 == 0:       # keep the links responsive during a long catch-up
                    self._io(self.clock())
                if self.duration_s is not None and self.sim_t_s >= self.duration_s:
                    break
            self.stats.max_batch = max(self.stats.max_batch, batch)
            self._io(self.clock())
            if self.duration_s is not None and self.sim_t_s >= self.duration_s:
                break
            next_tick_wall = wall0 + (self.sim_t_s + self.tick_s) / self.speed
            wake = min(next_tick_wall, srv.next_wake_s())
            timeout = max(0.0, min(wake - self.clock(), 0.05))
            if timeout > 0 and self.wait(fds, timeout):
                self._io(self.clock(), send=False)
        self.stats.wall_s = self.clock() - start
        return self.stats


def _estimated(state):
    est = getattr(state, "estimated", None)
    return est() if est is not None else state


def _select_wait(fds: list[int], timeout_s: float) -> bool:
    try:
        ready, _, _ = select.select(fds, [], [], timeout_s)
    except (InterruptedError, OSError):
        return False
    return bool(ready)
