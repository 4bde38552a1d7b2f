"""The companion's mapping component: stereo frames from zenoh → the occupancy map, summaries and snapshots.

What it is for: the seed's "3D grid-map continuously updated from stereo" running inside the companion.
It subscribes to ``asv/<vehicle_id>/sensors/stereo`` (the ``mapper.frames`` wire format, from
``asv sim`` or a camera driver), integrates each frame at its capture pose in a worker thread
(``asyncio.to_thread``: stereo matching and ray insertion never block the event loop), keeps only the
latest frame when it falls behind (the skipped ones are counted as ``behind``), publishes a JSON summary
on ``asv/<vehicle_id>/map/summary`` and answers queries on ``asv/<vehicle_id>/map/snapshot`` with the
map as bytes (``{"format": "npz"}``, lossless, default, or ``{"format": "ply"}``), and on
``asv/<vehicle_id>/map/planes`` with the planes (walls) near a viewpoint (``mapper.planes``) as JSON.

Consumes: a zenoh session, the vehicle id, an ``OccupancyMap`` (shared with the planner and monitor,
which query it from other threads: the map locks itself), the companion clock (``now_s``/``sleep``), and
optionally ``vehicle_time_us()`` (the vehicle's clock, for dropping stale frames) and listeners called in
the event loop with each non-empty ``MapChange``.  Produces: the updated map, ``stats()``, zenoh output.
Independent of the rest of the companion: everything comes through the constructor.
With ``refresh_clearance`` (default) the worker thread also brings the clearance field up to date after
each frame (and once at start for the prior), so queries from the planner and the monitor stay fast.
Lifecycle: ``await start(tg)`` declares the subscriber and queryable and starts two tasks in the
caller's ``TaskGroup``; ``await stop()`` ends them and undeclares everything.
"""

from __future__ import annotations

import asyncio
import json
import logging
import os
import tempfile
import threading
import time
from typing import Callable

from mapper.frames import FrameError, StereoFrame
from mapper.occupancy import OccupancyMap
from mapper.pipeline import MapUpdater
from mapper.types import DropReason, MapChange

log = logging.getLogger("asv.mapping")


class MappingComponent:
    def __init__(self, zenoh_session, vehicle_id: str, occupancy: OccupancyMap, clock, *,
                 updater: MapUpdater | None = None, matcher=None, summary_period_s: float = 1.0,
                 vehicle_time_us: Callable[[], int] | None = None,
                 listeners: tuple[Callable[[MapChange], None], ...] = (), refresh_clearance: bool = True,
                 sensor_key: str = "sensors/stereo"):
        if not vehicle_id or any(c in vehicle_id for c in "/*$?#@ "):
            raise ValueError(f"vehicle_id must be a plain non-empty name, got {vehicle_id!r}")
        if not summary_period_s > 0:
            raise ValueError(f"summary_period_s must be positive, got {summary_period_s!r}")
        self.session = zenoh_session
        self.vehicle_id = vehicle_id
        self.map = occupancy
        self.clock = clock
        self.updater = updater or MapUpdater(occupancy, matcher)
        self.summary_period_s = float(summary_period_s)
        self.vehicle_time_us = vehicle_time_us
        self.listeners = list(listeners)
        self.refresh_clearance = bool(refresh_clearance)
        self.prefix = f"asv/{vehicle_id}"
        self.sensor_key = sensor_key.strip("/")
        self._slot: bytes | None = None          # the latest frame not yet integrated
        self._slot_lock = threading.Lock()
        self._received = 0
        self._behind = 0
        self._wake: asyncio.Event | None = None
        self._loop: asyncio.AbstractEventLoop | None = None
        self._sub = None
        self._queryable = None
        self._planes_q = None
        self._pub = None
        self._tasks: list[asyncio.Task] = []
        self._stopping = False
        self._integrated_times: list[float] = []
        self._last_latency_s = 0.0
        self._last_change: MapChange | None = None
        self.snapshots_served = 0
        self._ready = False

    def add_listener(self, fn: Callable[[MapChange], None]) -> None:
        self.listeners.append(fn)

    # ------------------------------------------------------------------ lifecycle
    async def start(self, tg: asyncio.TaskGroup) -> None:
        import zenoh

        self._loop = asyncio.get_running_loop()
        self._wake = asyncio.Event()
        self._pub = self.session.declare_publisher(f"{self.prefix}/map/summary",
                                                   congestion_control=zenoh.CongestionControl.DROP)
        self._sub = self.session.declare_subscriber(f"{self.prefix}/{self.sensor_key}", self._on_sample)
        self._queryable = self.session.declare_queryable(f"{self.prefix}/map/snapshot", self._on_query)
        self._planes_q = self.session.declare_queryable(f"{self.prefix}/map/planes", self._on_planes_query)
        self._tasks = [tg.create_task(self._integrate_loop(), name="mapping-integrate"),
                       tg.create_task(self._summary_loop(), name="mapping-summary")]
        log.info("mapping: subscribed to %s/%s, map %s cells at %.2f m",
                 self.prefix, self.sensor_key, self.map.shape, self.map.resolution_m)

    async def stop(self) -> None:
        self._stopping = True
        for obj in (self._sub, self._queryable, self._planes_q):
            if obj is not None:
                try:
                    obj.undeclare()
                except Exception:  # noqa: BLE001 - session may be closing
                    pass
        self._sub = self._queryable = self._planes_q = None
        if self._wake is not None:
            self._wake.set()
        for t in self._tasks:
            t.cancel()
        for t in self._tasks:
            try:
                await t
            except (asyncio.CancelledError, Exception):  # noqa: BLE001
                pass
        self._tasks = []
        if self._pub is not None:
            try:
                self._pub.undeclare()
            except Exception:  # noqa: BLE001
                pass
            self._pub = None

    # ------------------------------------------------------------------ zenoh threads
    def _on_sample(self, sample) -> None:
        data = sample.payload.to_bytes()
        with self._slot_lock:
            self._received += 1
            if self._slot is not None:
                self._behind += 1  # replaced before it was integrated
            self._slot = data
        loop = self._loop
        if loop is not None and not loop.is_closed() and not self._stopping:
            try:
                loop.call_soon_threadsafe(self._wake.set)
            except RuntimeError:  # the loop closed in between: nothing left to wake
                pass

    def _on_query(self, query) -> None:
        loop = self._loop
        if loop is None or loop.is_closed() or self._stopping:
            return
        raw = query.payload.to_bytes() if query.payload is not None else b""
        try:
            asyncio.run_coroutine_threadsafe(self._serve_snapshot(query, raw), loop)
        except RuntimeError:  # the loop closed in between: the query gets no reply (it times out)
            pass

    def _on_planes_query(self, query) -> None:
        loop = self._loop
        if loop is None or loop.is_closed() or self._stopping:
            return
        raw = query.payload.to_bytes() if query.payload is not None else b""
        try:
            asyncio.run_coroutine_threadsafe(self._serve_planes(query, raw), loop)
        except RuntimeError:
            pass

    # ------------------------------------------------------------------ tasks
    def _take(self) -> bytes | None:
        with self._slot_lock:
            data, self._slot = self._slot, None
        return data

    def _integrate_bytes(self, data: bytes):
        try:
            frame = StereoFrame.decode(data)
        except FrameError as exc:
            self.updater.count_drop(DropReason.INVALID)
            return None, str(exc)
        now_us = self.vehicle_time_us() if self.vehicle_time_us is not None else None
        t0 = time.perf_counter()
        res = self.updater.integrate(frame, now_us=now_us)
        self._last_latency_s = time.perf_counter() - t0
        if res.accepted and self.refresh_clearance:
            self.map.refresh_clearance()  # here, so that planner and monitor queries find it current
        return res, res.reason

    @property
    def ready(self) -> bool:
        """True once the compiled kernels are loaded and the prior's clearance is computed."""
        return self._ready

    def _prepare(self) -> None:
        from mapper.occupancy import warm_up
        warm_up()
        if self.refresh_clearance:
            self.map.refresh_clearance()  # the prior's clearance

    async def _integrate_loop(self) -> None:
        await asyncio.to_thread(self._prepare)  # off the loop: compiling takes seconds the first time
        self._ready = True
        while not self._stopping:
            await self._wake.wait()
            self._wake.clear()
            while not self._stopping:
                data = self._take()
                if data is None:
                    break
                try:
                    res, why = await asyncio.to_thread(self._integrate_bytes, data)
                except Exception:  # noqa: BLE001 - one bad frame must never stop the mapping loop
                    log.exception("mapping: frame integration failed")
                    self.updater.count_drop(DropReason.INVALID)
                    continue
                if res is None or not res.accepted:
                    log.debug("mapping: frame dropped: %s", why)
                    continue
                self._integrated_times.append(self.clock.now_s())
                if len(self._integrated_times) > 1000:
                    del self._integrated_times[:500]
                change = res.change
                self._last_change = change
                if change is not None and not change.empty:
                    for fn in list(self.listeners):
                        try:
                            fn(change)
                        except Exception:  # noqa: BLE001 - a listener bug must not stop mapping
                            log.exception("mapping: map-change listener failed")

    async def _summary_loop(self) -> None:
        while not self._stopping:
            try:
                self._pub.put(json.dumps(self.stats()).encode())
            except Exception as exc:  # noqa: BLE001 - zenoh closing
                log.debug("mapping: summary not published: %s", exc)
            await self.clock.sleep(self.summary_period_s)

    async def _serve_snapshot(self, query, raw: bytes) -> None:
        try:
            req = json.loads(raw) if raw else {}
            fmt = req.get("format", "npz") if isinstance(req, dict) else None
            if fmt not in ("npz", "ply"):
                raise ValueError(f"format must be 'npz' or 'ply', got {fmt!r}")
            data = await asyncio.to_thread(self._snapshot_bytes, fmt)
            query.reply(query.key_expr, data)
            self.snapshots_served += 1
        except Exception as exc:  # noqa: BLE001 - a bad request gets an error reply, never a crash
            try:
                query.reply_err(json.dumps({"accepted": False, "reason": str(exc)}).encode())
            except Exception:  # noqa: BLE001
                pass
        finally:
            try:
                query.drop()
            except Exception:  # noqa: BLE001
                pass

    async def _serve_planes(self, query, raw: bytes) -> None:
        """``{"viewpoint_ned_m": [n, e, d], "radius_m": 8}`` → JSON ``{"accepted": true, "planes": [...]}``."""
        import math

        from mapper.planes import planes_near
        try:
            try:
                req = json.loads(raw) if raw else None
            except ValueError:
                req = None
            if not isinstance(req, dict):
                raise ValueError('payload must be JSON like {"viewpoint_ned_m": [n, e, d], "radius_m": 8}')
            vp = req.get("viewpoint_ned_m")
            radius = req.get("radius_m", 8.0)
            if (not isinstance(vp, list) or len(vp) != 3
                    or not all(isinstance(v, (int, float)) and math.isfinite(v) for v in vp)):
                raise ValueError(f"viewpoint_ned_m must be 3 finite numbers, got {vp!r}")
            if not isinstance(radius, (int, float)) or not 0.5 <= radius <= 50.0:
                raise ValueError(f"radius_m must be within [0.5, 50], got {radius!r}")
            planes = await asyncio.to_thread(planes_near, self.map, [float(v) for v in vp], float(radius))
            reply = {"accepted": True, "reason": "", "version": self.map.version,
                     "planes": [{"normal_ned": list(p.normal_ned), "offset_m": p.offset_m,
                                 "centroid_ned_m": list(p.centroid_ned_m), "axis_u_ned": list(p.axis_u_ned),
                                 "axis_v_ned": list(p.axis_v_ned), "extent_m": list(p.extent_m),
                                 "distance_m": p.distance_m, "n_inliers": p.n_inliers, "rms_m": p.rms_m}
                                for p in planes]}
        except Exception as exc:  # noqa: BLE001 - a bad request is a rejection, never a crash
            reply = {"accepted": False, "reason": str(exc)}
        try:
            query.reply(query.key_expr, json.dumps(reply).encode())
        except Exception:  # noqa: BLE001
            pass
        finally:
            try:
                query.drop()
            except Exception:  # noqa: BLE001
                pass

    def _snapshot_bytes(self, fmt: str) -> bytes:
        from mapper import snapshot
        if fmt == "npz":
            return snapshot.to_npz_bytes(self.map)
        fd, name = tempfile.mkstemp(suffix=".ply")
        os.close(fd)
        try:
            snapshot.save_ply(self.map, name)
            with open(name, "rb") as f:
                return f.read()
        finally:
            os.unlink(name)

    # ------------------------------------------------------------------ status
    def rate_hz(self, window_s: float = 5.0) -> float:
        now = self.clock.now_s()
        self._integrated_times = [t for t in self._integrated_times if now - t <= window_s]
        return len(self._integrated_times) / window_s

    def stats(self) -> dict:
        s = self.map.summary().as_dict()
        counts = self.updater.counts
        drops = dict(counts.by_reason)
        with self._slot_lock:
            received, behind = self._received, self._behind
        if behind:
            drops[DropReason.BEHIND.value] = drops.get(DropReason.BEHIND.value, 0) + behind
        ch = self._last_change
        s.update({
            "vehicle_id": self.vehicle_id,
            "frames_received": received,
            "frames_integrated": counts.accepted,
            "frames_dropped": sum(drops.values()),
            "drops": drops,
            "rate_hz": round(self.rate_hz(), 3),
            "last_latency_ms": round(self._last_latency_s * 1e3, 2),
            "last_change": None if ch is None or ch.empty else {
                "version": ch.version, "dirty_min_ned_m": list(ch.dirty_min_ned_m),
                "dirty_max_ned_m": list(ch.dirty_max_ned_m), "n_changed": ch.n_changed,
                "n_became_occupied": ch.n_became_occupied,
                "occupied_min_ned_m": None if ch.occupied_min_ned_m is None else list(ch.occupied_min_ned_m),
                "occupied_max_ned_m": None if ch.occupied_max_ned_m is None else list(ch.occupied_max_ned_m)},
            "snapshots_served": self.snapshots_served,
            "ready": self._ready,
        })
        return s
