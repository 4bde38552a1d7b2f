"""Flight adapters: how the executor's motion primitives reach the vehicle.

What it is for: ``executor.MotionExecutor`` talks to a ``Flight`` (takeoff, land, fly_path, fly_circle,
approach, hover, brake, hold).  Two implementations:

- ``SupervisorFlight``: through the Primitive Supervisor and Control Manager (``companion/supervisor.py``,
  ``companion/control_manager.py``), when they are installed — they choose the controller profile,
  stream the jerk-limited trajectory, monitor e_max and report typed results.
- ``DirectFlight``: the executive's own minimal low level, used when no supervisor is available: the
  same jerk-limited generator (``planner.trajectory.TrajectoryGenerator``) and motion-primitive geometry
  (``planner.primitives``), streamed as offboard setpoints through ``mavlink_bridge`` with the limits of
  the task's controller profile (``configs/profiles.yaml``), a tracking-error watch, PX4's own take-off
  and landing, and AUTO.LOITER to hold.  It does not switch the autopilot's controller profile.

Consumes: a ``mavlink_bridge.System``, a clock (``now_s``, ``sleep``), motion limits.  Produces:
``runtime.Outcome`` for every primitive.
"""

from __future__ import annotations

import asyncio
import logging
import math
from pathlib import Path

import numpy as np

from companion.executive.runtime import Outcome
from asv_common.resources import config_path
from asv_common.yamlio import Fields, load_yaml
from mavlink_bridge.aio import cancel_and_wait

log = logging.getLogger("asv.executive.flight")


def load_motion_limits(path: str | Path) -> dict:
    """``{profile name: planner.motion_types.MotionLimits}`` from ``configs/profiles.yaml``."""
    from planner.motion_types import MotionLimits
    data = load_yaml(path)
    top = Fields(data, str(path))
    yaw = top.sub("yaw")
    yr, ya, yj = yaw.float("max_rate_rad_s"), yaw.float("max_acc_rad_s2"), yaw.float("max_jerk_rad_s3")
    out = {}
    for i, item in enumerate(top.list("profiles")):
        f = Fields(item, str(path), f"profiles[{i}]")
        out[f.str("name")] = MotionLimits(f.vec("max_vel_m_s", 3), f.vec("max_acc_m_s2", 3), f.vec("max_jerk_m_s3", 3),
                                          yr, ya, yj, e_max_m=f.float("e_max_m"), profile_name=f.str("name"))
    return out


def default_profiles_path() -> Path:
    return config_path("profiles.yaml")


class DirectFlight:
    def __init__(self, system, clock, limits: dict, *, default_profile: str = "cont1", dt_s: float = 0.05,
                 takeoff_timeout_s: float = 60.0, land_timeout_s: float = 90.0, settle_timeout_s: float = 15.0,
                 geofence_ned_m=None):
        if default_profile not in limits:
            raise ValueError(f"default profile {default_profile!r} not in {sorted(limits)}")
        self.system = system
        self.clock = clock
        self.limits = limits
        self.default_profile = default_profile
        self.dt_s = dt_s
        self.takeoff_timeout_s = takeoff_timeout_s
        self.land_timeout_s = land_timeout_s
        self.settle_timeout_s = settle_timeout_s
        self.geofence_ned_m = geofence_ned_m
        self.max_tracking_error_m = 0.0
        self._ref = None            # last reference state handed out (continuity between primitives)
        self._active = False        # a primitive is streaming its trajectory
        self._idle: asyncio.Task | None = None

    # ---------------------------------------------------------------- helpers

    def _limits(self, cons: dict):
        from dataclasses import replace
        name = cons.get("profile", self.default_profile)
        lim = self.limits.get(name, self.limits[self.default_profile])
        vmax = cons.get("max_speed_m_s")
        if vmax is not None:
            lim = replace(lim, max_vel_ned_m_s=tuple(min(v, float(vmax)) for v in lim.max_vel_ned_m_s))
        # the autopilot bounds the horizontal speed norm (PX4 MPC_XY_VEL_MAX): per-axis limits of
        # 1/sqrt(2) of it keep a diagonal leg within it, so the vehicle never falls behind the reference
        v = lim.max_vel_ned_m_s
        a = lim.max_acc_ned_m_s2
        k = 1.0 / math.sqrt(2.0)
        return replace(lim, max_vel_ned_m_s=(v[0] * k, v[1] * k, v[2]), max_acc_ned_m_s2=(a[0] * k, a[1] * k, a[2]))

    def _measured(self):
        from planner.motion_types import TrajectoryState
        st = self.system.state
        p = st.position_ned_m or (0.0, 0.0, 0.0)
        yaw = st.yaw_rad if st.yaw_rad is not None else 0.0
        return TrajectoryState(tuple(p), (0.0, 0.0, 0.0), (0.0, 0.0, 0.0), float(yaw))

    def _start_state(self):
        """Continue from the last reference when the vehicle is still near it (no setpoint jump)."""
        m = self._measured()
        if self._ref is not None and self.system.offboard.streaming and \
                np.linalg.norm(np.subtract(self._ref.pos_ned_m, m.pos_ned_m)) < 1.0:
            return self._ref
        return m

    def _setpoint(self, s):
        from asv_common.setpoint import TrajectorySetpoint
        # position + velocity feed-forward; no acceleration feed-forward: asv sim's setpoint shaper
        # (ruckig) raises on targets at v_max with a > 0, which the end of a cruise segment produces
        return TrajectorySetpoint(self.clock.now_s(), position_ned_m=tuple(s.pos_ned_m),
                                  velocity_ned_m_s=tuple(s.vel_ned_m_s), yaw_rad=float(s.yaw_rad))

    async def _idle_feed(self) -> None:
        """Between primitives (while the executor plans the next one) keep holding the last reference,
        so the dead-man does not fire; stops when nothing is streaming or the hold is released."""
        from planner.motion_types import TrajectoryState
        while True:
            await self.clock.sleep(self.dt_s * 2)
            if self._active or self._ref is None or not self.system.offboard.streaming:
                continue
            r = self._ref
            self.system.offboard.feed(self._setpoint(TrajectoryState(r.pos_ned_m, yaw_rad=r.yaw_rad)))

    async def _ensure_offboard(self, first) -> None:
        if self._idle is None or self._idle.done():
            self._idle = asyncio.get_running_loop().create_task(self._idle_feed(), name="flight-idle-hold")
        self.system.offboard.feed(self._setpoint(first))
        if not self.system.offboard.streaming or self.system.state.mode != "OFFBOARD":
            await self.system.offboard.start()

    async def _run(self, items, cons: dict, *, hold_s: float = 0.0) -> Outcome:
        self._active = True
        try:
            return await self._run_inner(items, cons, hold_s=hold_s)
        finally:
            self._active = False

    async def close(self) -> None:
        await cancel_and_wait(self._idle)
        self._idle = None

    async def _run_inner(self, items, cons: dict, *, hold_s: float = 0.0) -> Outcome:
        from planner.motion_types import MotionError
        from planner.trajectory import TrajectoryGenerator
        lim = self._limits(cons)
        start = self._start_state()
        try:
            gen = TrajectoryGenerator(lim, self.dt_s, start=start, geofence_ned_m=self.geofence_ned_m)
            if items:
                gen.set_waypoints(items)
        except MotionError as exc:
            return Outcome(False, f"bad_args: {exc}")
        first = gen.update()
        try:
            await self._ensure_offboard(first)
            await self.system.wait_for(lambda st: st.mode == "OFFBOARD", 5.0)
        except Exception as exc:
            return Outcome(False, f"denied: offboard refused: {exc!r}")
        bad_since = None
        err_lim = max(4.0 * lim.e_max_m, 1.0)
        s = first
        t_end_hold = None
        t_done = None
        last_t = None
        while True:
            st = self.system.state
            if st.mode != "OFFBOARD":
                return Outcome(False, f"offboard_lost: vehicle in {st.mode}")
            # advance the reference by the time that really passed (a late loop catches up, bounded)
            now = self.clock.now_s()
            due = 1 if last_t is None else max(1, int(round((now - last_t) / self.dt_s)))
            steps = min(due, 10)
            last_t = now if (last_t is None or due > steps) else last_t + steps * self.dt_s
            for _ in range(steps):
                s = gen.update()
            self._ref = s.state()
            self.system.offboard.feed(self._setpoint(s))
            pos = np.asarray(st.position_ned_m or s.pos_ned_m)
            err = float(np.linalg.norm(pos - np.asarray(s.pos_ned_m)))
            self.max_tracking_error_m = max(self.max_tracking_error_m, err)
            now = self.clock.now_s()
            if err > err_lim:
                bad_since = now if bad_since is None else bad_since
                if now - bad_since > 3.0:
                    return Outcome(False, f"tracking_error: {err:.2f} m from the reference")
            else:
                bad_since = None
            if gen.done:
                t_done = now if t_done is None else t_done
                if err < max(2.0 * lim.e_max_m, 0.3):
                    if t_end_hold is None:
                        t_end_hold = now + hold_s
                    if now >= t_end_hold:
                        return Outcome(True, data={"tracking_error_m": round(err, 3)})
                elif now - t_done > self.settle_timeout_s:
                    return Outcome(False, f"tracking_error: did not settle ({err:.2f} m)")
            await self.clock.sleep(self.dt_s)

    # ---------------------------------------------------------------- Flight

    async def takeoff(self, alt_m: float, cons: dict) -> Outcome:
        from planner.motion_types import Waypoint
        st = self.system.state
        if st.armed and st.in_air:
            p = st.position_ned_m or (0.0, 0.0, 0.0)
            return await self._run([Waypoint((p[0], p[1], -alt_m), None)], cons)
        try:
            await self.system.action.arm()
            await self.system.action.takeoff(alt_m)
        except Exception as exc:
            return Outcome(False, f"denied: {exc}")
        try:
            await self.system.wait_for(lambda s: s.position_ned_m is not None and -s.position_ned_m[2] > alt_m - 0.3,
                                       self.takeoff_timeout_s)
        except (asyncio.TimeoutError, TimeoutError):
            return Outcome(False, "timeout: take-off height not reached")
        self._ref = None
        await self.clock.sleep(1.0)
        return Outcome(True)

    async def land(self, cons: dict) -> Outcome:
        try:
            await self.system.action.land()
        except Exception as exc:
            return Outcome(False, f"denied: {exc}")
        if self.system.offboard.streaming:
            await self.system.offboard.stop()
        self._ref = None
        from mavlink_bridge.types import LandedState
        try:
            await self.system.wait_for(lambda s: s.landed_state == LandedState.ON_GROUND and not s.armed,
                                       self.land_timeout_s)
        except (asyncio.TimeoutError, TimeoutError):
            return Outcome(False, "timeout: not landed")
        return Outcome(True)

    async def fly_path(self, poses, cons: dict, segments=None) -> Outcome:
        from planner.motion_types import Waypoint
        items = [Waypoint(tuple(q[:3]), (q[3] if len(q) > 3 else None)) for q in poses]
        return await self._run(items, cons)

    async def fly_circle(self, p1, p2, p3, face_center: bool, cons: dict, arc: bool = False) -> Outcome:
        from planner.motion_types import MotionError
        from planner.primitives import YawMode, arc_path, circle_path
        mode = YawMode.FACE_CENTER if face_center else YawMode.HOLD
        try:
            yaw = self._start_state().yaw_rad
            item = (arc_path if arc else circle_path)(p1, p2, p3, mode, yaw)
        except MotionError as exc:
            return Outcome(False, f"bad_args: {exc}")
        return await self._run([item], cons)

    async def approach(self, wall_point, distance_m: float, normal, cons: dict) -> Outcome:
        from planner.motion_types import MotionError
        from planner.primitives import Approach, plan_items
        try:
            items = plan_items(Approach(tuple(wall_point), float(distance_m), tuple(normal)), self._measured())
        except MotionError as exc:
            return Outcome(False, f"bad_args: {exc}")
        near = dict(cons)
        near.setdefault("profile", "cont2" if "cont2" in self.limits else self.default_profile)
        return await self._run(items, near)

    async def hover(self, duration_s: float, yaw_rad, cons: dict) -> Outcome:
        from planner.motion_types import Waypoint
        s = self._start_state()
        return await self._run([Waypoint(tuple(s.pos_ned_m), yaw_rad)], cons, hold_s=float(duration_s))

    async def brake(self) -> Outcome:
        from planner.trajectory import TrajectoryGenerator
        lim = self._limits({})
        gen = TrajectoryGenerator(lim, self.dt_s, start=self._start_state())
        gen.brake()
        while not gen.done:
            s = gen.update()
            self._ref = s.state()
            self.system.offboard.feed(self._setpoint(s))
            await self.clock.sleep(self.dt_s)
        return Outcome(True)

    async def hold(self, reason: str) -> None:
        """Stop where we are: PX4's AUTO.LOITER (position hold), the stream stopped."""
        st = self.system.state
        self._ref = None
        if not (st.armed and st.in_air):
            if self.system.offboard.streaming:
                await self.system.offboard.stop()
            return
        try:
            await self.system.offboard.stop(mode="AUTO.LOITER")
        except Exception as exc:
            log.warning("hold: %s", exc)
            await self.system.offboard.stop()


class SupervisorFlight:
    """The executor's motion primitives through the Primitive Supervisor (and its Control Manager).

    Demands: the task's constraints (``max_speed_m_s``; ``profile`` when the mission names one) and,
    for planned paths, the tightest of the planner's per-segment constraints (clearance, e_max), so the
    Control Manager picks the profile (transit in the open, the seed's Cont.1/2/3 near surfaces).
    Approach runs in the APPROACH operative mode.  ``hold`` brakes the running primitive; the
    supervisor then holds the reference (OFFBOARD).  ``release`` (operator takeover) stops streaming and
    puts the vehicle in AUTO.LOITER so the operator's own commands fly it.
    """

    def __init__(self, supervisor, system, clock):
        self.sup = supervisor
        self.system = system
        self.clock = clock
        self.max_tracking_error_m = 0.0
        self.results: list = []

    def _demand(self, cons: dict, segments=()):
        from companion.control_manager import SegmentDemand
        speed = cons.get("max_speed_m_s")
        clear = None
        e_max = None
        for s in segments or ():
            if s.max_speed_m_s and s.max_speed_m_s > 0:
                speed = s.max_speed_m_s if speed is None else min(speed, s.max_speed_m_s)
            if s.min_clearance_m and s.min_clearance_m > 0 and math.isfinite(s.min_clearance_m):
                clear = s.min_clearance_m if clear is None else min(clear, s.min_clearance_m)
            if s.e_max_m and s.e_max_m > 0:
                e_max = s.e_max_m if e_max is None else min(e_max, s.e_max_m)
        return SegmentDemand(speed, clear, e_max)

    def _outcome(self, res) -> Outcome:
        self.results.append(res)
        self.max_tracking_error_m = max(self.max_tracking_error_m, float(res.max_tracking_error_m or 0.0))
        if res.ok:
            return Outcome(True, data={"profile": res.profile, "max_tracking_error_m":
                                       round(float(res.max_tracking_error_m or 0.0), 3)})
        return Outcome(False, f"{res.status.value}: {res.message}" if res.message else res.status.value)

    async def _exec(self, prim, cons: dict, segments=(), mode=None) -> Outcome:
        from companion.control_manager import ControlError, OperativeMode
        try:
            demand = self._demand(cons, segments)
        except ControlError as exc:
            return Outcome(False, f"bad_args: {exc}")
        res = await self.sup.execute(prim, demand, mode or OperativeMode.FREE_FLIGHT, profile=cons.get("profile"))
        return self._outcome(res)

    async def takeoff(self, alt_m: float, cons: dict) -> Outcome:
        from planner.primitives import TakeOff
        return await self._exec(TakeOff(alt_m), cons)

    async def land(self, cons: dict) -> Outcome:
        from planner.primitives import Land
        return await self._exec(Land(), cons)

    async def fly_path(self, poses, cons: dict, segments=None) -> Outcome:
        from planner.motion_types import MotionError, Waypoint
        from planner.primitives import FlyLinearTo
        try:
            prim = FlyLinearTo(tuple(Waypoint(tuple(q[:3]), (q[3] if len(q) > 3 else None)) for q in poses))
        except MotionError as exc:
            return Outcome(False, f"bad_args: {exc}")
        return await self._exec(prim, cons, segments or ())

    async def fly_circle(self, p1, p2, p3, face_center: bool, cons: dict, arc: bool = False) -> Outcome:
        from planner.motion_types import MotionError
        from planner.primitives import FlyArc, FlyCircular, YawMode
        mode = YawMode.FACE_CENTER if face_center else YawMode.HOLD
        try:
            prim = (FlyArc if arc else FlyCircular)(tuple(p1), tuple(p2), tuple(p3), mode)
        except MotionError as exc:
            return Outcome(False, f"bad_args: {exc}")
        return await self._exec(prim, cons)

    async def approach(self, wall_point, distance_m: float, normal, cons: dict) -> Outcome:
        from companion.control_manager import OperativeMode
        from planner.motion_types import MotionError
        from planner.primitives import Approach
        try:
            prim = Approach(tuple(wall_point), float(distance_m), tuple(normal))
        except MotionError as exc:
            return Outcome(False, f"bad_args: {exc}")
        c = dict(cons)
        if c.get("profile") in ("transit", "cont1"):
            c.pop("profile")          # the approach mode's own profiles (cont2/cont3) decide
        return await self._exec(prim, c, mode=OperativeMode.APPROACH)

    async def hover(self, duration_s: float, yaw_rad, cons: dict) -> Outcome:
        from planner.motion_types import Waypoint
        from planner.primitives import FlyLinearTo
        p = self.system.state.position_ned_m
        if p is None:
            return Outcome(False, "denied: no vehicle position")
        out = await self._exec(FlyLinearTo((Waypoint(tuple(p), yaw_rad),)), cons)
        if not out.ok:
            return out
        await self.clock.sleep(float(duration_s))       # the supervisor holds the reference meanwhile
        return out

    async def brake(self) -> Outcome:
        return self._outcome(await self.sup.brake())

    async def replan_path(self, poses) -> None:
        """Fly ``poses`` instead of the running path, from the current reference (no stop, no jump)."""
        from planner.motion_types import Waypoint
        self.sup.replan([Waypoint(tuple(q[:3]), (q[3] if len(q) > 3 else None)) for q in poses])

    async def hold(self, reason: str) -> None:
        if self.sup.running is not None:
            self.sup.preempt_operator()
            for _ in range(200):
                if self.sup.running is None:
                    break
                await self.clock.sleep(0.05)

    async def release(self) -> None:
        await self.hold("takeover")
        await self.sup.stop()
        try:
            await self.system.offboard.stop(mode="AUTO.LOITER")
        except Exception as exc:
            log.warning("release: %s", exc)
            await self.system.offboard.stop()

    async def close(self) -> None:
        pass


__all__ = ["DirectFlight", "SupervisorFlight", "default_profiles_path", "load_motion_limits"]
