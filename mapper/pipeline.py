"""Frame → points → map: the mapper's pipeline, with the guard that keeps bad frames out of the map.

What it is for: the companion's mapping component (and tests, benchmarks) call
``MapUpdater.integrate(frame)`` for every stereo frame; it checks the frame, runs the stereo front end
(``mapper.stereo.StereoMatcher.points_from_frame``: disparity → depth → NED points and the camera
origin) and inserts the rays into the ``OccupancyMap`` at the frame's capture pose.

Consumes: ``mapper.frames.StereoFrame`` (or already-computed points with ``integrate_points``) and,
optionally, the caller's current time for the staleness check.  Produces: ``IntegrateResult`` (the
``MapChange`` or the drop reason) and running counts per ``DropReason``.

Bad input (issue 4): frames that fail validation (wrong sizes, missing calibration, bad encoding),
non-finite poses, timestamps not after the last accepted one (out of order or repeated; a jump back by
more than ``clock_reset_s`` is taken as the sender's clock restarting, as after a reboot), frames older
than ``max_frame_age_s`` against the caller's clock, and frames with no valid disparity are counted and
dropped, and never touch the map.  Pure and synchronous; time comes from the caller.
"""

from __future__ import annotations

import math
import threading
import time
from collections import Counter

import numpy as np

from mapper.frames import FrameError, StereoFrame
from mapper.occupancy import OccupancyMap
from mapper.types import DropCounts, DropReason, IntegrateResult


class MapUpdater:
    """Guards and feeds one ``OccupancyMap``.  ``matcher``: anything with ``points_from_frame(frame)``
    returning ``(points_ned_m, origin_ned_m)``; a default ``StereoMatcher`` when None."""

    def __init__(self, occupancy: OccupancyMap, matcher=None, *, max_frame_age_s: float | None = None,
                 clock_reset_s: float = 10.0, perf_clock=time.perf_counter):
        if matcher is None:
            from mapper.stereo import StereoMatcher
            matcher = StereoMatcher()
        self.map = occupancy
        self.matcher = matcher
        self.max_frame_age_s = occupancy.config.max_frame_age_s if max_frame_age_s is None else max_frame_age_s
        self._perf = perf_clock
        self.clock_reset_s = float(clock_reset_s)
        self.clock_resets = 0
        self._last_ts_us: int | None = None
        self._accepted = 0
        self._drops: Counter = Counter()
        self._count_lock = threading.Lock()  # counts are read from other threads (status, summaries)
        self.last_stereo_s = 0.0
        self.last_insert_s = 0.0

    # ------------------------------------------------------------------ counts
    @property
    def counts(self) -> DropCounts:
        with self._count_lock:
            return DropCounts(self._accepted, {r.value: int(n) for r, n in self._drops.items() if n})

    def count_drop(self, reason: DropReason) -> None:
        """Count a frame dropped before it reached here (e.g. one that could not be decoded)."""
        with self._count_lock:
            self._drops[reason] += 1

    def _drop(self, reason: DropReason, why: str, n_points: int = 0) -> IntegrateResult:
        self.count_drop(reason)
        return IntegrateResult(False, None, reason, why, n_points)

    # ------------------------------------------------------------------ checks
    def check(self, frame, now_us: int | None = None) -> tuple[DropReason, str] | None:
        """Why this frame would be dropped, or None if it is acceptable (does not count anything)."""
        if not isinstance(frame, StereoFrame):
            return DropReason.INVALID, f"expected a StereoFrame, got {type(frame).__name__}"
        try:
            pose = [float(v) for v in tuple(frame.position_ned_m) + tuple(frame.q_body_to_ned_wxyz)]
        except (TypeError, ValueError) as exc:
            return DropReason.INVALID, f"pose is not numeric: {exc}"
        if len(pose) != 7:
            return DropReason.INVALID, f"pose must have 3 + 4 numbers, got {len(pose)}"
        if not all(math.isfinite(v) for v in pose):
            return DropReason.NAN_POSE, f"pose is not finite: {pose}"
        try:
            frame.validate()
        except FrameError as exc:
            return DropReason.INVALID, str(exc)
        except (TypeError, ValueError, AttributeError) as exc:
            return DropReason.INVALID, f"frame is malformed: {exc}"
        return self._check_time(int(frame.timestamp_us), now_us)

    def _check_time(self, ts_us: int, now_us: int | None) -> tuple[DropReason, str] | None:
        if ts_us < 0:
            return DropReason.INVALID, f"negative timestamp {ts_us}"
        if self._last_ts_us is not None and ts_us <= self._last_ts_us:
            if (self._last_ts_us - ts_us) * 1e-6 > self.clock_reset_s:
                return None  # far back: the sender's clock restarted (a reboot), not a late frame
            return DropReason.OUT_OF_ORDER, f"timestamp {ts_us} us is not after the last one {self._last_ts_us} us"
        if now_us is not None:
            age_s = (int(now_us) - ts_us) * 1e-6
            if age_s > self.max_frame_age_s:
                return DropReason.STALE, f"frame is {age_s:.3f} s old (max {self.max_frame_age_s} s)"
            if age_s < -self.max_frame_age_s:
                return DropReason.INVALID, f"frame timestamp is {-age_s:.3f} s in the future"
        return None

    # ------------------------------------------------------------------ integration
    def integrate(self, frame, now_us: int | None = None) -> IntegrateResult:
        """Check one frame, compute its points and insert them; never raises on bad frames."""
        bad = self.check(frame, now_us)
        if bad is not None:
            return self._drop(*bad)
        t0 = self._perf()
        try:
            points, origin = self.matcher.points_from_frame(frame)
        except FrameError as exc:
            return self._drop(DropReason.INVALID, str(exc))
        except Exception as exc:  # noqa: BLE001 - a matcher failure must not take the map down
            return self._drop(DropReason.INVALID, f"stereo matching failed: {exc!r}")
        self.last_stereo_s = self._perf() - t0
        return self._insert(points, origin, int(frame.timestamp_us))

    def integrate_points(self, points_ned_m, origin_ned_m, timestamp_us: int,
                         now_us: int | None = None) -> IntegrateResult:
        """The same guard for a depth source that already gives NED points (e.g. a depth camera)."""
        o = np.asarray(origin_ned_m, dtype=float).reshape(-1)
        if o.shape != (3,) or not np.all(np.isfinite(o)):
            return self._drop(DropReason.NAN_POSE, f"sensor origin is not 3 finite numbers: {o.tolist()}")
        bad = self._check_time(int(timestamp_us), now_us)
        if bad is not None:
            return self._drop(*bad)
        self.last_stereo_s = 0.0
        return self._insert(points_ned_m, o, int(timestamp_us))

    def _insert(self, points, origin, ts_us: int) -> IntegrateResult:
        p = np.asarray(points, dtype=float)
        if p.ndim != 2 or p.shape[1] != 3:
            return self._drop(DropReason.INVALID, f"points must be (N, 3), got {p.shape}")
        p = p[np.all(np.isfinite(p), axis=1)]
        if len(p) == 0:
            return self._drop(DropReason.EMPTY, "no valid disparity in the frame")
        t0 = self._perf()
        cfg = self.map.config
        if cfg.rolling_window:
            centre = (self.map.bounds_min_ned_m + self.map.bounds_max_ned_m) / 2.0
            if np.any(np.abs(np.asarray(origin, dtype=float) - centre) > cfg.recenter_distance_m):
                self.map.recenter(origin)
        try:
            change = self.map.insert_rays(origin, p)
        except ValueError as exc:
            return self._drop(DropReason.INVALID, f"cannot insert: {exc}", len(p))
        self.last_insert_s = self._perf() - t0
        if self._last_ts_us is not None and ts_us <= self._last_ts_us:
            self.clock_resets += 1
        self._last_ts_us = ts_us
        with self._count_lock:
            self._accepted += 1
        return IntegrateResult(True, change, None, "", int(len(p)))
