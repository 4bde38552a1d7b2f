"""Publishes the simulated stereo camera's frames over zenoh without ever stalling the physics loop.

For: ``asv sim``'s I/O loop, which calls ``offer(state, time_us)`` every physics step; the frames reach
the companion's mapper as they would from a real camera driver (issue 2 section 6, DESIGN "Conventions
on the wire": ``asv/<vehicle_id>/sensors/stereo``, binary layout of ``mapper.frames``).

Consumes: ``VehicleState`` and the sim time (us) at each step, a ``StereoCamera``, an open zenoh
session (not owned: the caller closes it).  Produces: ``StereoFrame.encode()`` bytes on
``asv/<vehicle_id>/sensors/stereo`` at ``rate_hz`` of *sim* time, and counters (``stats``).

Behaviour: ``offer`` only compares times and hands the state to one worker thread; if that thread is
still rendering or sending the previous frame when a frame is due, the frame is dropped and counted
(as a real camera pipeline drops frames), so at ``--speed`` above what rendering can sustain the
frame rate falls, never the physics rate.  The worker publishes RELIABLE with congestion control
BLOCK at priority DATA_LOW: under load zenoh's default (DROP) silently loses frames, whereas blocking
here only delays this worker (turning back-pressure into counted drops at the source), and DATA_LOW
lets telemetry and commands overtake the 0.6 MB images.  Bad states (NaN pose) are rejected and counted.
"""

from __future__ import annotations

import logging
import math
import threading
import time
from dataclasses import dataclass
from typing import Callable

from mapper.frames import FrameError

log = logging.getLogger(__name__)

_BAD_KEY_CHARS = set("/*$#?@ ")


@dataclass(frozen=True, slots=True)
class SensorStats:
    """Counters since start.  ``offered``: calls to offer; ``due``: frames whose capture time came;
    ``published``: frames put on zenoh; ``dropped_busy``: due while the worker was busy;
    ``rejected``: bad state or time; ``errors``: render/encode/put failures (``last_error`` says why);
    ``render_ms_last`` / ``render_ms_mean``: render + encode duration of the worker."""

    offered: int
    due: int
    published: int
    dropped_busy: int
    rejected: int
    errors: int
    last_error: str
    render_ms_last: float
    render_ms_mean: float


def stereo_key(vehicle_id: str) -> str:
    """The zenoh key of a vehicle's stereo frames; ``ValueError`` on an unusable vehicle id."""
    if not isinstance(vehicle_id, str) or not vehicle_id or _BAD_KEY_CHARS & set(vehicle_id):
        raise ValueError(f"vehicle_id must be a non-empty key chunk without / * $ # ? @ or spaces, "
                         f"got {vehicle_id!r}")
    return f"asv/{vehicle_id}/sensors/stereo"


class SensorPublisher:
    """Renders and publishes stereo frames in a worker thread; see the module docstring."""

    def __init__(self, zenoh_session, vehicle_id: str, camera, rate_hz: float | None = None, *,
                 clock: Callable[[], float] = time.perf_counter) -> None:
        import zenoh
        rate = camera.config.rate_hz if rate_hz is None else rate_hz
        if not isinstance(rate, (int, float)) or not math.isfinite(rate) or not 0 < rate <= 1000:
            raise ValueError(f"rate_hz must be in (0, 1000], got {rate!r}")
        self.key = stereo_key(vehicle_id)
        self.camera = camera
        self.rate_hz = float(rate)
        self._period_us = 1e6 / self.rate_hz
        self._clock = clock
        kw = dict(congestion_control=zenoh.CongestionControl.BLOCK, priority=zenoh.Priority.DATA_LOW,
                  express=False, encoding=zenoh.Encoding.APPLICATION_OCTET_STREAM)
        try:
            self._pub = zenoh_session.declare_publisher(self.key, reliability=zenoh.Reliability.RELIABLE, **kw)
        except (TypeError, zenoh.ZError):   # reliability is an unstable option in some builds
            self._pub = zenoh_session.declare_publisher(self.key, **kw)
        self._cv = threading.Condition()
        self._job = None            # (state, time_us) waiting for the worker
        self._busy = False          # worker rendering / publishing
        self._closed = False
        self._next_due_us: float | None = None
        self._last_time_us: int | None = None
        self._n = dict(offered=0, due=0, published=0, dropped_busy=0, rejected=0, errors=0)
        self._last_error = ""
        self._ms_last = 0.0
        self._ms_sum = 0.0
        self._thread = threading.Thread(target=self._run, name=f"stereo-pub-{vehicle_id}", daemon=True)
        self._thread.start()

    # ------------------------------------------------------------- physics-loop side
    def offer(self, state, time_us: int) -> bool:
        """Called every physics step.  Returns True when a frame was due and handed to the worker;
        never waits for rendering or the network."""
        with self._cv:
            self._n["offered"] += 1
            if self._closed:
                return False
            if not isinstance(time_us, (int, float)) or not math.isfinite(time_us) or time_us < 0:
                self._n["rejected"] += 1
                return False
            if self._last_time_us is not None and time_us < self._last_time_us:
                self._next_due_us = None            # sim time went back (reset): start again
            self._last_time_us = time_us
            if self._next_due_us is not None and time_us < self._next_due_us:
                return False
            # schedule the next capture; after a long gap resynchronise instead of bursting
            if self._next_due_us is None or time_us >= self._next_due_us + self._period_us:
                self._next_due_us = time_us + self._period_us
            else:
                self._next_due_us += self._period_us
            self._n["due"] += 1
            if not _pose_ok(state):
                self._n["rejected"] += 1
                return False
            if self._busy or self._job is not None:
                self._n["dropped_busy"] += 1
                return False
            self._job = (state, int(time_us))
            self._cv.notify()
            return True

    # ------------------------------------------------------------- worker side
    def _run(self) -> None:
        while True:
            with self._cv:
                while self._job is None and not self._closed:
                    self._cv.wait()
                if self._closed:
                    return
                state, time_us = self._job
                self._job = None
                self._busy = True
            try:
                t0 = self._clock()
                data = self.camera.render(state, time_us).encode()
                ms = (self._clock() - t0) * 1e3
                self._pub.put(data)
                with self._cv:
                    self._n["published"] += 1
                    self._ms_last = ms
                    self._ms_sum += ms
            except (FrameError, ValueError, RuntimeError, OSError) as exc:
                self._error(f"{type(exc).__name__}: {exc}")
            except Exception as exc:                 # keep the worker alive whatever the cause
                self._error(f"unexpected {type(exc).__name__}: {exc}")
            finally:
                with self._cv:
                    self._busy = False
                    self._cv.notify_all()

    def _error(self, msg: str) -> None:
        with self._cv:
            self._n["errors"] += 1
            first = self._n["errors"] == 1
            self._last_error = msg
        if first or self._n["errors"] % 100 == 0:
            log.warning("stereo frame not published (%d so far): %s", self._n["errors"], msg)

    # ------------------------------------------------------------- control
    @property
    def stats(self) -> SensorStats:
        with self._cv:
            n = dict(self._n)
            pub = n["published"]
            return SensorStats(**n, last_error=self._last_error, render_ms_last=self._ms_last,
                               render_ms_mean=self._ms_sum / pub if pub else 0.0)

    @property
    def busy(self) -> bool:
        with self._cv:
            return self._busy or self._job is not None

    def wait_idle(self, timeout_s: float) -> bool:
        """Block until no frame is in flight (for tests and orderly shutdown); False on timeout."""
        with self._cv:
            return self._cv.wait_for(lambda: not self._busy and self._job is None, timeout_s)

    def close(self, timeout_s: float = 5.0) -> None:
        """Stop the worker (a frame in flight is finished first) and undeclare the publisher."""
        with self._cv:
            if self._closed:
                return
            self._closed = True
            self._job = None
            self._cv.notify_all()
        self._thread.join(timeout_s)
        try:
            self._pub.undeclare()
        except Exception as exc:  # the session may already be closed
            log.debug("undeclaring the stereo publisher: %s", exc)

    def __enter__(self) -> "SensorPublisher":
        return self

    def __exit__(self, *exc) -> None:
        self.close()


def _pose_ok(state) -> bool:
    try:
        vals = [float(v) for v in state.pos_ned_m] + [float(v) for v in state.q_wxyz]
    except (AttributeError, TypeError, ValueError):
        return False
    return len(vals) == 7 and all(math.isfinite(v) for v in vals)


__all__ = ["SensorPublisher", "SensorStats", "stereo_key"]
