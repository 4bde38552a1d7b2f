"""The executor's low level: motion primitives through the Primitive Supervisor and its Control Manager.

What it is for: ``executor.MotionExecutor`` talks to a ``Flight`` (takeoff, land, fly_path, fly_circle,
approach, hover, brake, hold, replan_path).  ``SupervisorFlight`` is the one implementation: every motion of
the companion — a mission's, the operator's, a takeover's — goes through the Primitive Supervisor
(``companion/supervisor``), which holds the setpoint stream's lease, lets the Control Manager choose the
controller profile, streams the jerk-limited trajectory and watches e_max; this adapter turns its typed
``PrimitiveResult`` into the executive's ``Outcome``.

Consumes: a ``PrimitiveSupervisor``, a ``mavlink_bridge.System`` (for the vehicle's position), a clock.
Produces: ``runtime.Outcome`` for every primitive.
"""

from __future__ import annotations

import logging
import math

from companion.executive.runtime import Outcome

log = logging.getLogger("asv.executive.flight")


class SupervisorFlight:
    """The executor's motion primitives through the Primitive Supervisor (and its Control Manager).

    Demands: the task's constraints (``max_speed_m_s``; ``profile`` when the mission names one) and,
    for planned paths, the tightest of the planner's per-segment constraints (clearance, e_max), so the
    Control Manager picks the profile (transit in the open, the seed's Cont.1/2/3 near surfaces).
    Approach runs in the APPROACH operative mode.  ``hold`` brakes the running primitive; the
    supervisor then holds the reference (OFFBOARD).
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

    async def dock(self, wall_point, normal, force_n: float, dwell_s: float, cons: dict) -> Outcome:
        from companion.control_manager import OperativeMode
        from planner.motion_types import MotionError
        from planner.primitives import Docking
        try:
            prim = Docking(tuple(wall_point), tuple(normal), force_n=float(force_n), dwell_s=float(dwell_s))
        except MotionError as exc:
            return Outcome(False, f"bad_args: {exc}")
        c = dict(cons)
        c.pop("profile", None)        # the contact mode's own profile (cont3) decides
        return await self._exec(prim, c, mode=OperativeMode.CONTACT)

    async def undock(self, cons: dict) -> Outcome:
        from companion.control_manager import OperativeMode
        from planner.primitives import UnDocking
        sup = self.sup
        if sup.contact is None:
            return Outcome(True, data={"note": "not docked"})
        n = tuple(-x for x in sup.contact.u)
        c = dict(cons)
        c.pop("profile", None)
        return await self._exec(UnDocking(n, sup.contact_config.standoff_m), c, mode=OperativeMode.CONTACT)

    async def wallslide(self, direction, distance_m: float, speed_m_s, cons: dict) -> Outcome:
        from companion.control_manager import OperativeMode
        from planner.motion_types import MotionError
        from planner.primitives import WallSlide
        try:
            prim = WallSlide(direction, float(distance_m), None if speed_m_s is None else float(speed_m_s))
        except MotionError as exc:
            return Outcome(False, f"bad_args: {exc}")
        c = dict(cons)
        c.pop("profile", None)
        return await self._exec(prim, c, mode=OperativeMode.CONTACT)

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

    def reference_pos_ned_m(self):
        """Where the streamed reference is now (the join of a replan starts there), or None."""
        r = self.sup.reference
        return None if r is None else tuple(r.pos_ned_m)

    async def replan_path(self, poses) -> None:
        """Fly ``poses`` instead of the running path, from the current reference (no stop, no jump)."""
        from planner.motion_types import Waypoint
        self.sup.replan([Waypoint(tuple(q[:3]), (q[3] if len(q) > 3 else None)) for q in poses])

    async def hold(self, reason: str) -> None:
        """Brake the running primitive; the supervisor then holds the reference (OFFBOARD)."""
        await self.sup.hold()


__all__ = ["SupervisorFlight"]
