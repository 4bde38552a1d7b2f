"""Assisted teleoperation: an operator's velocity commands, filtered in 3D against the map, flown by the supervisor.

What it is for: the seed's teleoperation under sliding autonomy, as safe as autonomous motion.  Commands arrive
as a zenoh stream (``asv/<id>/teleop``, or ``asv/<id>/teleop/@<user>`` with authentication; ``asv op teleop``
sends them from the keyboard, a joystick driver can too):

    {"vel_frd_m_s": [forward, right, down]  |  "vel_ned_m_s": [north, east, down],
     "yaw_rate_rad_s": r,  "seq": n}

Only the operator who holds control (autonomy level ``assisted``; ``companion.autonomy``) is obeyed.  Each
command goes through ``filter_velocity`` (pure): along the commanded direction it finds the free distance — the
first point where the vehicle's body would come within ``min_clearance_m`` of an obstacle, or would enter space the
map has never seen free — and allows only the speed from which the active profile can still stop before it
(v²/2a + v·a/2j + v·latency ≤ free distance − margin), like Nav2's collision monitor or PX4's collision
prevention, but in 3D.  The filtered velocity is the target of the supervisor's ``Teleop`` primitive (a
jerk-limited velocity follower within the active profile).  A dead-man brings the vehicle to rest when no
command has arrived for ``deadman_s``.

Consumes: zenoh samples, the authority (``OperatorMotion``), the supervisor, the map, the vehicle state.
Produces: the supervisor's velocity targets; ``stats()`` (commands, refusals, filter interventions, latencies).
"""

from __future__ import annotations

import asyncio
import json
import logging
import math
import time
from dataclasses import dataclass
from typing import Any

import numpy as np

from companion.monitor import MonitorLimits, braking_distance_m

log = logging.getLogger("asv.teleop")


@dataclass(frozen=True, slots=True)
class FilterResult:
    vel_ned_m_s: tuple[float, float, float]
    free_distance_m: float        # along the commanded direction (inf when nothing is in reach)
    allowed_speed_m_s: float
    limited: bool                 # the command was slowed or stopped
    reason: str = ""


def frd_to_ned(vel_frd, yaw_rad: float) -> np.ndarray:
    """Forward-right-down velocity (heading only; the operator's view) -> local NED."""
    f, r, d = (float(x) for x in vel_frd)
    c, s = math.cos(yaw_rad), math.sin(yaw_rad)
    return np.array([c * f - s * r, s * f + c * r, d])


def filter_velocity(pos_ned_m, vel_cmd_ned_m_s, cmap, limits: MonitorLimits, *, horizon_m: float = 8.0,
                    step_m: float = 0.05, margin_m: float = 0.1, unknown_is_obstacle: bool = True) -> FilterResult:
    """The command slowed to what the vehicle can still stop from before the first obstacle (or unseen space)
    along its direction.  Pure: the map is only queried."""
    v = np.asarray(vel_cmd_ned_m_s, dtype=float).reshape(3)
    p = np.asarray(pos_ned_m, dtype=float).reshape(3)
    speed = float(np.linalg.norm(v))
    if not np.all(np.isfinite(v)) or not np.all(np.isfinite(p)):
        return FilterResult((0.0, 0.0, 0.0), 0.0, 0.0, True, "command or position not finite")
    if speed < 1e-6:
        return FilterResult((0.0, 0.0, 0.0), math.inf, 0.0, False)
    u = v / speed
    # the farthest we may need to look: the stopping distance at this speed, and some
    reach = min(horizon_m, braking_distance_m(speed, limits) + margin_m + 1.0)
    n = max(2, int(math.ceil(reach / step_m)) + 1)
    s = np.linspace(0.0, reach, n)
    pts = p[None, :] + s[:, None] * u[None, :]
    clear = np.asarray(cmap.clearance_m(pts), dtype=float)
    blocked = clear < limits.min_clearance_m
    why = "obstacle"
    lo = np.asarray(cmap.bounds_min_ned_m, dtype=float)
    hi = np.asarray(cmap.bounds_max_ned_m, dtype=float)
    outside = np.any((pts < lo) | (pts > hi), axis=1)
    if unknown_is_obstacle and hasattr(cmap, "unknown_mask"):
        unk = np.asarray(cmap.unknown_mask(pts), dtype=bool)
        unk[0] = False                      # where the vehicle is, it is
        if unk.any() and (not blocked.any() or int(np.argmax(unk)) < int(np.argmax(blocked))):
            why = "unseen space"
        blocked = blocked | unk
    if outside.any() and (not blocked.any() or int(np.argmax(outside)) < int(np.argmax(blocked))):
        why = "the geofence"
    blocked = blocked | outside
    if blocked[0] and clear[0] < limits.min_clearance_m:
        # already inside the margin: only moving away (clearance growing) is allowed
        ahead = clear[min(len(clear) - 1, max(1, int(0.2 / step_m)))]
        if ahead > clear[0] + 1e-3:
            return FilterResult(tuple(v), 0.0, speed, False, "leaving the margin")
        return FilterResult((0.0, 0.0, 0.0), 0.0, 0.0, True, f"inside the clearance margin ({clear[0]:.2f} m)")
    if not blocked.any():
        return FilterResult(tuple(v), math.inf, speed, False)
    free = max(0.0, float(s[int(np.argmax(blocked))]) - margin_m)
    # the largest speed whose stopping distance fits in the free distance (braking_distance_m is monotonic)
    lo_v, hi_v = 0.0, speed
    if braking_distance_m(speed, limits) <= free:
        return FilterResult(tuple(v), free, speed, False)
    for _ in range(30):
        mid = 0.5 * (lo_v + hi_v)
        if braking_distance_m(mid, limits) <= free:
            lo_v = mid
        else:
            hi_v = mid
    allowed = lo_v if lo_v > 0.005 else 0.0
    return FilterResult(tuple(u * allowed), free, allowed, True, f"{why} {free + margin_m:.2f} m ahead")


class TeleopComponent:
    """The teleop stream: zenoh in, filtered velocity targets to the supervisor's Teleop primitive."""

    def __init__(self, app, motion, supervisor, executor, *, limits_source, max_speed_m_s: float = 1.0,
                 deadman_s: float = 0.5, max_payload_bytes: int = 1024):
        self.app = app
        self.motion = motion
        self.sup = supervisor
        self.executor = executor
        self.limits_source = limits_source
        self.max_speed_m_s = float(max_speed_m_s)
        self.deadman_s = float(deadman_s)
        self.max_payload_bytes = int(max_payload_bytes)
        self._follower = None
        self._task = None
        self._subs: list[Any] = []
        self._last_cmd_s: float | None = None
        self._watch = None
        self.commands = 0
        self.refused = 0
        self.limited = 0
        self.latencies_s: list[float] = []        # command received (wall) -> its first setpoint on the wire
        self.hop_s: list[float] = []              # command sent (the sender's t_wall, same machine) -> received
        self.filter_cost_s: list[float] = []
        self._pending: float | None = None        # wall time (monotonic) the newest command arrived
        self._refusal_noted: dict[str, float] = {}
        supervisor.feed_listeners.append(self._on_fed)
        app.operator.register("teleop_stats", self._stats_verb, (), doc="teleop figures (commands, refusals, "
                              "filter interventions, latencies)")

    # ------------------------------------------------------------------ lifecycle
    async def start(self, tg) -> None:
        z = self.app.zenoh
        if z is None:
            return
        access = self.app.operator.access
        keys = [("teleop", "anonymous")] if not access.authenticated else \
            [(f"teleop/@{u}", u) for u, r in sorted(access.roles.items()) if r in ("operator", "admin")]
        loop = asyncio.get_running_loop()
        for key, user in keys:
            def on_sample(sample, user=user) -> None:
                raw = sample.payload.to_bytes()
                t_wall = time.monotonic()
                try:
                    loop.call_soon_threadsafe(self._on_command, user, raw, t_wall)
                except RuntimeError:          # the loop closed: the companion is stopping
                    pass
            self._subs.append(z.session.declare_subscriber(z.key(key), on_sample))
        self._watch = tg.create_task(self._deadman(), name="teleop-deadman")

    async def stop(self) -> None:
        for s in self._subs:
            try:
                s.undeclare()
            except Exception as exc:      # the session is closing
                log.debug("teleop: undeclare failed: %s", exc)
        self._subs.clear()
        if self._watch is not None:
            self._watch.cancel()

    # ------------------------------------------------------------------ commands
    def _note_refusal(self, user: str, why: str) -> None:
        self.refused += 1
        now = self.app.clock.now_s()
        if now - self._refusal_noted.get(user, -1e9) > 5.0:        # an event now and then, not per command
            self._refusal_noted[user] = now
            self.app.event("teleop_refused", sender=user, reason=why)

    def _on_command(self, user: str, raw: bytes, t_wall: float) -> None:
        from companion.autonomy import Level
        self.commands += 1
        if len(raw) > self.max_payload_bytes:
            return self._note_refusal(user, f"payload of {len(raw)} bytes")
        try:
            cmd = json.loads(raw)
            if not isinstance(cmd, dict):
                raise ValueError("not an object")
            sent = cmd.get("t_wall")
            if isinstance(sent, (int, float)) and math.isfinite(sent):
                self.hop_s.append(max(0.0, time.time() - float(sent) - (time.monotonic() - t_wall)))
                del self.hop_s[:-2000]
            yaw_rate = float(cmd.get("yaw_rate_rad_s", 0.0))
            if "vel_ned_m_s" in cmd:
                v = np.asarray(cmd["vel_ned_m_s"], dtype=float).reshape(3)
            else:
                st = self.app.system.state
                v = frd_to_ned(np.asarray(cmd.get("vel_frd_m_s", (0, 0, 0)), dtype=float).reshape(3),
                               float(st.yaw_rad or 0.0))
            if not (np.all(np.isfinite(v)) and math.isfinite(yaw_rate)):
                raise ValueError("non-finite value")
        except (ValueError, TypeError) as exc:
            return self._note_refusal(user, f"bad teleop command: {str(exc)[:80]}")
        a = self.motion.authority
        if a.holder != user or a.level is not Level.ASSISTED:
            if not a.operator_holds and not self.motion._mission_flying():
                # nobody flies: the first operator to command takes control (as goto does)
                asyncio.ensure_future(self._take_then(user, v, yaw_rate, t_wall))
                return
            return self._note_refusal(user, f"{a.holder} holds control ({a.level.value}); take over first")
        self._apply(v, yaw_rate, t_wall)

    async def _take_then(self, user: str, v, yaw_rate: float, t_wall: float) -> None:
        from companion.autonomy import Level
        why = await self.motion.take(user, Level.ASSISTED, "teleop")
        if why:
            self._note_refusal(user, why)
            return
        self._apply(v, yaw_rate, t_wall)

    def _apply(self, v, yaw_rate: float, t_wall: float) -> None:
        st = self.app.system.state
        if st.position_ned_m is None:
            return
        self._last_cmd_s = self.app.clock.now_s()
        t0 = time.perf_counter()
        res = filter_velocity(st.position_ned_m, v, self.executor.current_map(), self.limits_source({}),
                              margin_m=self._margin_m())
        self.filter_cost_s.append(time.perf_counter() - t0)
        del self.filter_cost_s[:-2000]
        if res.limited:
            self.limited += 1
        if self._follower is None or self._task is None or self._task.done():
            asyncio.ensure_future(self._start_flight(res, yaw_rate, t_wall))
            return
        self._follower.set_target(res.vel_ned_m_s, yaw_rate)
        self._pending = t_wall

    async def _start_flight(self, res: FilterResult, yaw_rate: float, t_wall: float) -> None:
        await self.motion.cancel()
        try:
            self._follower, self._task = await self.sup.teleop(max_speed_m_s=self.max_speed_m_s)
        except Exception as exc:          # ControlError / MotionError: the vehicle cannot be teleoperated now
            self._note_refusal(self.motion.authority.holder, f"teleop not started: {str(exc)[:120]}")
            self._follower = self._task = None
            return
        self.app.event("teleop_started", sender=self.motion.authority.holder, profile=self._task.get_name())
        self._follower.set_target(res.vel_ned_m_s, yaw_rate)
        self._pending = t_wall

    def _on_fed(self) -> None:
        """A setpoint went out: the newest command has now reached the wire."""
        if self._pending is not None:
            self.latencies_s.append(time.monotonic() - self._pending)
            del self.latencies_s[:-2000]
            self._pending = None

    async def _stats_verb(self):
        from companion.operator import accepted
        return accepted("teleop", **self.stats())

    async def _deadman(self) -> None:
        """No command for ``deadman_s``: come to rest (the Teleop primitive holds there)."""
        while True:
            await self.app.clock.sleep(self.deadman_s / 2)
            f = self._follower
            if f is None or self._last_cmd_s is None:
                continue
            moving = f.target_vel_ned_m_s != (0.0, 0.0, 0.0) or f.target_yaw_rate_rad_s != 0.0
            if self.app.clock.now_s() - self._last_cmd_s > self.deadman_s and moving:
                f.set_target((0.0, 0.0, 0.0), 0.0)
                self.app.event("teleop_deadman", silent_s=round(self.app.clock.now_s() - self._last_cmd_s, 3))
            elif moving and self._task is not None and not self._task.done():
                # between commands the vehicle moves on: check the target again against the map
                st = self.app.system.state
                if st.position_ned_m is not None:
                    res = filter_velocity(st.position_ned_m, f.target_vel_ned_m_s, self.executor.current_map(),
                                          self.limits_source({}), margin_m=self._margin_m())
                    if res.limited:
                        self.limited += 1
                        f.set_target(res.vel_ned_m_s, f.target_yaw_rate_rad_s)

    def _margin_m(self) -> float:
        """The reference stops short by the active profile's e_max too: the vehicle itself keeps the clearance."""
        prof = self.sup.control.active
        return 0.05 + (prof.e_max_m if prof is not None else 0.25)

    def stats(self) -> dict:
        def pct(xs, q):
            return None if not xs else round(float(np.percentile(xs, q)) * 1e3, 3)
        return {"commands": self.commands, "refused": self.refused, "limited": self.limited,
                "zenoh_hop_ms_p50": pct(self.hop_s, 50), "zenoh_hop_ms_p95": pct(self.hop_s, 95),
                "to_setpoint_ms_p50": pct(self.latencies_s, 50), "to_setpoint_ms_p95": pct(self.latencies_s, 95),
                "to_setpoint_ms_max": pct(self.latencies_s, 100),
                "filter_ms_p50": pct(self.filter_cost_s, 50), "filter_ms_p95": pct(self.filter_cost_s, 95)}


__all__ = ["FilterResult", "TeleopComponent", "filter_velocity", "frd_to_ned"]
