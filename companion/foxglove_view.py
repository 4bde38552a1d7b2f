"""The Foxglove view: the companion's state live on a Foxglove WebSocket, and recorded as the run's MCAP.

What it is for: robotics users look at a vehicle in Foxglove (a 3D scene, images, plots, logs; live or from a
recording).  This component logs the companion's state on Foxglove channels (``foxglove-sdk``, MIT) in one
``foxglove.Context`` with two sinks: the run folder's ``run.mcap`` (``record_mcap``, on by default) and, when
``foxglove.enabled``, a WebSocket server on ``host:port`` (loopback by default).  Both sinks see the same
channels and messages, by construction.  ``configs/foxglove/layout.json`` is a layout for the default view.

Channels (well-known Foxglove schemas where one fits; ``companion/viz.py`` builds them):

    /tf                     FrameTransforms   world (ENU) -> local_ned -> body_frd -> camera_optical
    /vehicle/pose           PoseInFrame       the vehicle in local_ned
    /vehicle/track          SceneUpdate       the flown track (line chunks: only the newest is re-sent)
    /vehicle/reference      SceneUpdate       the reference the supervisor committed to the autopilot (setpoints)
    /planner/path           SceneUpdate       each path the executor planned (one message per path)
    /map/occupied           SceneUpdate       occupancy map: the changed blocks (cubes), all of it now and then
    /world/objects          SceneUpdate       the world's objects (the prior map's in grey, unknown ones fainter)
    /camera/left/compressed CompressedImage   the left stereo image, decimated to ``image_hz``, JPEG
    /camera/left/calibration CameraCalibration
    /log                    Log               every companion event as a log line
    /events, /executive/events, /executive/intentions, /monitor/decisions, /planner/calls,
    /vehicle/state, /vehicle/battery, /vehicle/link, /control, /map/summary      JSON (with JSON schemas)

Time: every message's log time and header stamp is ``start_unix_ns + companion clock`` (the vehicle's time,
``companion.clock``), so a recording plays back at the mission's own pace and all channels share one base;
the server advertises the Time capability and broadcasts that time.

Who may watch: the Foxglove WebSocket protocol (and the SDK) has no authentication; a client can only watch
(no client publishing, services or parameters are offered), i.e. it has at most the viewer role.  So the server
is refused (``check_live_access``, at start-up, exit 2) when it would let someone watch whom the operator
interface would not admit: on a non-loopback host, or while zenoh authentication is on, or when unauthenticated
local peers have no role (``security.anonymous_role: none``) — unless ``foxglove.allow_unauthenticated_viewers``
says so explicitly.

Consumes: the app (clock, bus, zenoh session, system state, run folder), the settings (``foxglove:``), and the
parts it shows (occupancy map, executor, supervisor, control manager, executive, world).  Produces: the two
sinks, ``counts`` (messages per topic) and, at stop, ``viz.json`` (the counts and the MCAP's name) and
``camera.json`` (the stereo camera's calibration and mount, from its first frame, for the report's coverage).
Cost: ``asv bench viz`` measures the setpoint stream with and without it.
"""

from __future__ import annotations

import asyncio
import json
import logging
import math
import threading
import time
from collections import deque
from pathlib import Path
from typing import Any, Callable

from companion import viz
from companion.bus import Event
from mavlink_bridge.aio import cancel_and_wait

log = logging.getLogger("asv.companion")

TOPICS_TYPED = {
    "/tf": "FrameTransforms", "/vehicle/pose": "PoseInFrame", "/vehicle/track": "SceneUpdate",
    "/vehicle/reference": "SceneUpdate", "/planner/path": "SceneUpdate", "/map/occupied": "SceneUpdate",
    "/world/objects": "SceneUpdate", "/camera/left/compressed": "CompressedImage",
    "/camera/left/calibration": "CameraCalibration", "/log": "Log",
}


def is_loopback_host(host: str) -> bool:
    h = host.strip().strip("[]")
    return h in ("localhost", "::1") or h.startswith("127.")


def check_live_access(settings, access) -> None:
    """``SecurityError`` (naming the setting) when the live server would admit viewers the operator interface
    would not; nothing when ``foxglove.enabled`` is off.  ``access``: ``companion.security.Access`` or None
    (no zenoh: nobody is authenticated)."""
    from companion.security import RANK, SecurityError
    if not settings.enabled or settings.allow_unauthenticated_viewers:
        return
    why = None
    if not is_loopback_host(settings.host):
        why = f"foxglove.host {settings.host} is not loopback"
    elif access is not None and access.authenticated:
        why = "zenoh authentication is on (security.users_file or mutual TLS)"
    elif access is not None and RANK.get(access.anonymous_role, -1) < RANK["viewer"]:
        why = f"security.anonymous_role is {access.anonymous_role!r} (unauthenticated peers may not even watch)"
    if why:
        raise SecurityError(f"{why}, but a Foxglove WebSocket client cannot authenticate (the protocol has no "
                            "authentication): serve loopback only, or set foxglove.allow_unauthenticated_viewers "
                            "if anyone who reaches the port may watch", field="foxglove.allow_unauthenticated_viewers")


def _q_of(state) -> tuple[float, float, float, float]:
    from asv_common.mathx import quat_from_euler
    a = state.attitude
    if a is None:
        y = state.yaw_rad
        return quat_from_euler(0.0, 0.0, y) if y is not None else (1.0, 0.0, 0.0, 0.0)
    return quat_from_euler(a.roll_rad, a.pitch_rad, a.yaw_rad)


def _mcap_name(run_dir: Path) -> Path:
    p = run_dir / "run.mcap"
    k = 1
    while p.exists():                      # a resumed run folder: the earlier recording stays
        p = run_dir / f"run-{k}.mcap"
        k += 1
    return p


class FoxgloveView:
    def __init__(self, app, settings, *, occupancy=None, executor=None, supervisor=None, control=None,
                 executive=None, world=None, sensor_key: str = "sensors/stereo", access=None,
                 wall_time_s: Callable[[], float] = time.time):
        check_live_access(settings, access)
        self.app = app
        self.s = settings
        self.occupancy = occupancy
        self.executor = executor
        self.supervisor = supervisor
        self.control = control
        self.executive = executive
        self.world = world
        self.sensor_key = sensor_key.strip("/")
        self.clock = app.clock
        self._wall_time_s = wall_time_s
        self.run_dir: Path | None = Path(app.run_dir) if app.run_dir is not None else None
        self.mcap_path: Path | None = None
        self.counts: dict[str, int] = {}
        self._count_lock = threading.Lock()
        self._ctx = None
        self._mcap = None
        self.server = None
        self._ch: dict[str, Any] = {}
        self._tasks: list[asyncio.Task] = []
        self._unsub = None
        self._sub = None
        self._anchor_ns = 0
        self._track = viz.TrackChunks(settings.track_chunk)
        self._seen = {"paths": 0, "calls": 0, "decisions": 0, "notes": 0}
        self._intentions_base = None
        self._blocks = None
        self._map_version = 0
        self._full_due = True
        self._next_image_s = 0.0
        self._camera_written = False
        self._camera: dict | None = None
        self._stopping = False
        self.url: str | None = None
        if supervisor is not None and getattr(supervisor, "setpoints", None) is None:
            # the supervisor's documented record of fed samples, bounded: the reference of the last reference_s
            n = int(settings.reference_s / max(1e-3, supervisor.cfg.dt_s)) + 1
            supervisor.setpoints = deque(maxlen=n)

    # ------------------------------------------------------------------ time
    def t_ns(self, now_s: float | None = None) -> int:
        now = self.clock.now_s() if now_s is None else now_s
        return self._anchor_ns + int(round(now * 1e9))

    # ------------------------------------------------------------------ channels
    def _open_channels(self) -> None:
        import foxglove
        from foxglove import channels as fc
        ctx = self._ctx
        typed = {"FrameTransforms": fc.FrameTransformsChannel, "PoseInFrame": fc.PoseInFrameChannel,
                 "SceneUpdate": fc.SceneUpdateChannel, "CompressedImage": fc.CompressedImageChannel,
                 "CameraCalibration": fc.CameraCalibrationChannel, "Log": fc.LogChannel}
        for topic, kind in TOPICS_TYPED.items():
            if topic != "/map/occupied":
                self._ch[topic] = typed[kind](topic, context=ctx)
        # the map's SceneUpdates are encoded with numpy (companion.viz.MapBlocks): a raw channel, same schema
        from foxglove.messages import SceneUpdate
        self._ch["/map/occupied"] = foxglove.Channel("/map/occupied", schema=SceneUpdate.get_schema(),
                                                     message_encoding="protobuf", context=ctx)
        for topic, schema in viz.SCHEMAS.items():
            self._ch[topic] = foxglove.Channel(topic, schema=foxglove.Schema(
                name=schema["title"], encoding="jsonschema", data=json.dumps(schema).encode()),
                message_encoding="json", context=ctx)

    def _log(self, topic: str, msg, t_ns: int) -> None:
        ch = self._ch.get(topic)
        if ch is None or self._stopping:
            return
        if isinstance(msg, dict):
            msg = json.dumps(msg, default=str, separators=(",", ":")).encode()
        ch.log(msg, log_time=t_ns)
        with self._count_lock:
            self.counts[topic] = self.counts.get(topic, 0) + 1

    # ------------------------------------------------------------------ lifecycle
    async def start(self, tg: asyncio.TaskGroup) -> None:
        import foxglove
        self._anchor_ns = int(self._wall_time_s() * 1e9) - int(round(self.clock.now_s() * 1e9))
        self._ctx = foxglove.Context()
        if self.s.record_mcap and self.run_dir is not None:
            self.run_dir.mkdir(parents=True, exist_ok=True)
            self.mcap_path = _mcap_name(self.run_dir)
            self._mcap = foxglove.open_mcap(self.mcap_path, context=self._ctx)
            self._mcap.write_metadata("asv", {"vehicle_id": self.app.vehicle_id,
                                              "world": getattr(self.world, "name", "") or "",
                                              "time_base": "unix start of the run + companion (vehicle) seconds"})
        self._open_channels()
        if self.s.enabled:
            from foxglove.websocket import Capability
            try:
                self.server = foxglove.start_server(name=f"asv {self.app.vehicle_id}", host=self.s.host,
                                                    port=self.s.port, context=self._ctx,
                                                    capabilities=[Capability.Time], server_listener=_Listener(self))
            except Exception as exc:            # the SDK raises its own error (port in use, bad host): say which
                raise RuntimeError(f"foxglove: cannot serve on {self.s.host}:{self.s.port}: {exc}") from None
            self.url = f"ws://{self.s.host}:{self.server.port}"
            log.info("foxglove: live view on %s (open it in Foxglove as a Foxglove WebSocket connection)", self.url)
        self._unsub = self.app.bus.subscribe(Event, self._on_event)
        if self.app.session is not None and (self.s.image_hz > 0 or self.run_dir is not None):
            self._sub = self.app.session.declare_subscriber(f"asv/{self.app.vehicle_id}/{self.sensor_key}",
                                                            self._on_frame)
        if self.occupancy is not None:
            self._blocks = viz.MapBlocks(self.occupancy, block_cells=self.s.map_block_cells)
        self._static()
        self._tasks = [tg.create_task(self._fast_loop(), name="foxglove-pose"),
                       tg.create_task(self._slow_loop(), name="foxglove-status")]
        if self._blocks is not None:
            self._tasks.append(tg.create_task(self._map_loop(), name="foxglove-map"))

    async def stop(self) -> None:
        for t in self._tasks:
            await cancel_and_wait(t)
        self._tasks = []
        try:
            self._slow_tick()                   # the last news (paths, calls, events) before the file closes
        except Exception as exc:
            log.error("foxglove: last update failed: %s", exc)
        self._stopping = True
        if self._unsub is not None:
            self._unsub()
            self._unsub = None
        if self._sub is not None:
            try:
                self._sub.undeclare()
            except Exception as exc:            # the session may be closing
                log.debug("foxglove: undeclare failed: %s", exc)
            self._sub = None
        if self.server is not None:
            self.server.stop()
            self.server = None
        if self._mcap is not None:
            self._mcap.close()
            self._mcap = None
        if self.run_dir is not None:
            try:
                with self._count_lock:
                    counts = dict(sorted(self.counts.items()))
                (self.run_dir / "viz.json").write_text(json.dumps(
                    {"mcap": self.mcap_path.name if self.mcap_path else None, "live_url": self.url,
                     "counts": counts, "map_cubes_sent": self._blocks.cubes_sent if self._blocks else 0},
                    indent=1))
            except OSError as exc:
                log.error("foxglove: viz.json not written: %s", exc)

    # ------------------------------------------------------------------ content
    def _static(self) -> None:
        t = self.t_ns()
        self._log("/tf", viz.transforms([viz.world_transform(t)] + self._camera_tf(t)), t)
        if self.world is not None:
            self._log("/world/objects", viz.scene(viz.world_entities(t, self.world)), t)

    def _camera_tf(self, t: int) -> list:
        c = self._camera
        return [] if c is None else [viz.camera_transform(t, c["mount"]["t_body_m"], c["mount"]["r_body_cam"])]

    async def _fast_loop(self) -> None:
        period = 1.0 / self.s.pose_hz
        while True:
            self._fast_tick()
            await self.clock.sleep(period)

    def _fast_tick(self) -> None:
        st = self.app.system.state
        p = st.position_ned_m
        t = self.t_ns()
        if self.server is not None:
            self.server.broadcast_time(t)
        if p is None:
            return
        q = _q_of(st)
        self._log("/tf", viz.transforms([viz.body_transform(t, p, q)]), t)
        self._log("/vehicle/pose", viz.vehicle_pose(t, p, q), t)
        self._track.add(p)

    async def _slow_loop(self) -> None:
        period = 1.0 / self.s.status_hz
        n = 0
        while True:
            self._slow_tick()
            n += 1
            if n % max(1, int(round(self.s.status_hz * 5))) == 0:
                self._static()                  # frames and the world again every ~5 s, for late viewers
            await self.clock.sleep(period)

    def _slow_tick(self) -> None:
        from companion.telemetry_pub import snapshot
        t = self.t_ns()
        now = self.clock.now_s()
        snap = snapshot(self.app.system, self.clock, self.app.vehicle_id)
        self._log("/vehicle/battery", snap["battery"], t)
        self._log("/vehicle/link", snap["link"], t)
        st = self.app.system.state
        p, v = st.position_ned_m, st.velocity_ned_m_s
        self._log("/vehicle/state", {
            "time_s": round(now, 3), "north_m": None if p is None else round(p[0], 3),
            "east_m": None if p is None else round(p[1], 3), "down_m": None if p is None else round(p[2], 3),
            "height_m": None if p is None else round(-p[2], 3),
            "speed_m_s": None if v is None else round(math.sqrt(v[0] ** 2 + v[1] ** 2 + v[2] ** 2), 3),
            "yaw_rad": None if st.yaw_rad is None else round(st.yaw_rad, 4), "mode": st.mode, "armed": st.armed}, t)
        if self.control is not None and self.supervisor is not None:
            prof = self.control.active
            self._log("/control", {"time_s": round(now, 3), "profile": prof.name if prof else None,
                                   "e_max_m": prof.e_max_m if prof else None, "primitive": self.supervisor.running,
                                   "tracking_error_m": round(float(self.supervisor.last_error_m), 4)}, t)
        if self._track.dirty:
            ent = self._track.current(t)
            if ent is not None:
                self._log("/vehicle/track", viz.scene([ent]), t)
        ref = getattr(self.supervisor, "setpoints", None) if self.supervisor is not None else None
        if ref:
            pts = [s.pos_ned_m for s in list(ref)[::5]]
            if len(pts) >= 2:
                self._log("/vehicle/reference", viz.scene([viz.line_entity(t, "reference", pts, viz.REFERENCE_COLOR,
                                                                           thickness_px=4.0)]), t)
        self._news(t)

    def _news(self, t: int) -> None:
        ex = self.executor
        if ex is not None:
            paths = ex.planned_paths
            for label, path in paths[self._seen["paths"]:]:
                self._log("/planner/path", viz.scene([viz.line_entity(t, "planned", path, label=label)]), t)
            self._seen["paths"] = len(paths)
            calls = ex.plan_stats
            for c in calls[self._seen["calls"]:]:
                self._log("/planner/calls", {"time_s": round(self.clock.now_s(), 3), **c}, t)
            self._seen["calls"] = len(calls)
            dec = ex.monitor_decisions
            for d in dec[self._seen["decisions"]:]:
                self._log("/monitor/decisions", d, t)
            self._seen["decisions"] = len(dec)
        if self.executive is not None:
            rt = self.executive.runtime
            notes = rt.notes
            for n in notes[self._seen["notes"]:]:
                d = {"kind": n.kind, "source": "executive", **n.data}
                self._log("/executive/events", d, t)
                self._log("/log", viz.log_message(t, n.kind, "executive", viz.event_text(d)), t)
            self._seen["notes"] = len(notes)
            if rt.base is not self._intentions_base:
                from companion.executive import intentions as I
                self._intentions_base = rt.base
                self._log("/executive/intentions", I.summary(rt.base), t)

    def _on_event(self, ev: Event) -> None:
        d = ev.as_dict()
        t = self.t_ns(ev.time_s)
        self._log("/events", d, t)
        self._log("/log", viz.log_message(t, ev.kind, ev.source, viz.event_text(d)), t)

    # ------------------------------------------------------------------ the map
    async def _map_loop(self) -> None:
        last_full = -1e18
        while True:
            now = self.clock.now_s()
            full = self._full_due or now - last_full >= self.s.map_full_period_s
            if full:
                self._full_due = False
                last_full = now
            t = self.t_ns(now)
            w0 = time.perf_counter()
            data, n_blocks, n_cubes = await asyncio.to_thread(self._map_update, full, t)
            log.debug("foxglove: map update %.3f s (full %s): %d blocks, %d bytes", time.perf_counter() - w0, full,
                      n_blocks, len(data))
            if data:
                self._log("/map/occupied", data, t)
            if n_blocks or full:
                occ = self.occupancy.counts()[0]
                self._log("/map/summary", {"version": self._map_version, "occupied": occ, "blocks": n_blocks,
                                           "cubes": n_cubes, "full": full}, t)
            await self.clock.sleep(self.s.map_period_s)

    def _map_update(self, full: bool, t: int) -> tuple[bytes, int, int]:
        m = self.occupancy
        if full:
            self._map_version = m.version
            return self._blocks.full(t)
        ch = m.changes_since(self._map_version)
        self._map_version = ch.version
        if ch.empty:
            return b"", 0, 0
        return self._blocks.update(ch.dirty_min_ned_m, ch.dirty_max_ned_m, t)

    def map_subscribed(self) -> None:
        """A viewer subscribed to the map: send the whole map at the next map update."""
        self._full_due = True

    # ------------------------------------------------------------------ camera (zenoh's thread)
    def _on_frame(self, sample) -> None:
        if self._stopping:
            return
        now = self.clock.now_s()
        want_image = self.s.image_hz > 0 and now >= self._next_image_s
        if not want_image and self._camera_written:
            return
        from mapper.frames import FrameError, StereoFrame
        try:
            frame = StereoFrame.decode(sample.payload.to_bytes())
        except FrameError as exc:
            log.debug("foxglove: frame not shown: %s", exc)
            return
        if not self._camera_written:
            self._write_camera(frame)
        if not want_image:
            return
        self._next_image_s = now + 1.0 / self.s.image_hz
        t = self.t_ns(frame.timestamp_us * 1e-6)
        try:
            self._log("/camera/left/compressed", viz.jpeg_image(t, frame.left, self.s.jpeg_quality), t)
        except ValueError as exc:
            log.debug("foxglove: image not encoded: %s", exc)
            return
        self._log("/camera/left/calibration", viz.camera_calibration(t, frame.calibration, frame.width,
                                                                     frame.height), t)

    def _write_camera(self, frame) -> None:
        c = frame.calibration
        self._camera = {"width_px": frame.width, "height_px": frame.height, "fx_px": c.fx, "fy_px": c.fy,
                        "cx_px": c.cx, "cy_px": c.cy, "baseline_m": c.baseline_m, "encoding": frame.encoding,
                        "mount": {"t_body_m": list(frame.mount.t_body_m),
                                  "r_body_cam": [list(r) for r in frame.mount.r_body_cam]},
                        "source": "the stereo frames' calibration (mapper.frames)"}
        self._camera_written = True
        if self.run_dir is not None:
            try:
                (self.run_dir / "camera.json").write_text(json.dumps(self._camera, indent=1))
            except OSError as exc:
                log.error("foxglove: camera.json not written: %s", exc)


class _Listener:
    """The server's callbacks (``foxglove.websocket.ServerListener``): a map subscription asks for the whole map.
    Clients cannot publish, call services or set parameters: those capabilities are not offered."""

    def __init__(self, view: FoxgloveView):
        self.view = view

    def on_subscribe(self, client, channel) -> None:
        if channel.topic == "/map/occupied":
            self.view.map_subscribed()

    def on_unsubscribe(self, client, channel) -> None:
        return None

    def on_client_advertise(self, client, channel) -> None:
        return None

    def on_client_unadvertise(self, client, client_channel_id) -> None:
        return None

    def on_message_data(self, client, client_channel_id, data) -> None:
        return None

    def on_get_parameters(self, client, param_names, request_id=None):
        return []

    def on_set_parameters(self, client, parameters, request_id=None):
        return []

    def on_parameters_subscribe(self, param_names) -> None:
        return None

    def on_parameters_unsubscribe(self, param_names) -> None:
        return None

    def on_connection_graph_subscribe(self) -> None:
        return None

    def on_connection_graph_unsubscribe(self) -> None:
        return None

    def on_playback_control_request(self, request):
        return None


__all__ = ["FoxgloveView", "TOPICS_TYPED", "check_live_access", "is_loopback_host"]
