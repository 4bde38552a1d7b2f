"""The executor of the executive's motion primitives: task geometry → path planner → Primitive Supervisor.

What it is for: the seed's path-planner layer between the task planner and the low level.  The engine
issues symbolic primitives (``FlyLinearTo(to=viewpoint, face=valve_panel)``, ``Approach(target=wall_a,
standoff_m=2.5)``, ``ScanPass(surface=wall_a, …)``, ``FlyCircular(center=tank, radius_m=5)``, ``Hover``,
``TakeOff``, ``Land``, ``Brake``).  This module resolves their geometry (geometry.py, over the known
world), plans the free-flight parts with Refine_RRT (``planner.rrt.RefineRRT``) on the current map
(the mapper's occupancy map when the mapping component runs, else the known world's exact geometry),
and hands motion primitives with their constraints to a ``Flight`` (the Primitive Supervisor adapter,
flight.py).  Every planned path is kept (``planned_paths``) for the report.

Failure reasons returned to the engine (they choose the alternative plan): ``bad_args``,
``start_invalid``, ``goal_invalid``, ``no_path``, ``timeout`` (from the planner's status),
``circle_blocked`` (the circle of that radius is not clear), and whatever the Flight reports
(``tracking_error``, ``denied``, ``offboard_lost``, …).

Consumes: ``Execute`` actions, ``Beliefs``, a live state source (position, yaw), a world, an optional map
source.  Produces: ``Outcome`` values.
"""

from __future__ import annotations

import asyncio
import logging
import math
import threading
from dataclasses import dataclass
from typing import Any, Callable, Protocol

import numpy as np

from companion.executive import geometry as G
from companion.executive.runtime import Outcome
from companion.executive.types import Beliefs, Execute
from asv_common.world import World

log = logging.getLogger("asv.executive.executor")


class Flight(Protocol):
    """What the executor needs from the low level (the Primitive Supervisor, through flight.py)."""

    async def takeoff(self, alt_m: float, constraints: dict) -> Outcome: ...

    async def land(self, constraints: dict) -> Outcome: ...

    async def fly_path(self, poses: list, constraints: dict, segments=None) -> Outcome: ...

    async def fly_circle(self, p1, p2, p3, face_center: bool, constraints: dict, arc: bool = False) -> Outcome: ...

    async def approach(self, wall_point, distance_m: float, normal, constraints: dict) -> Outcome: ...

    async def hover(self, duration_s: float, yaw_rad: float | None, constraints: dict) -> Outcome: ...

    async def brake(self) -> Outcome: ...

    async def hold(self, reason: str) -> None: ...


@dataclass(frozen=True, slots=True)
class _Seg:
    """Segment constraints of a path the planner did not produce (scan rows): its known clearance."""

    max_speed_m_s: float | None
    min_clearance_m: float | None
    e_max_m: float | None


class ObservedWorldMap:
    """The map the executor plans on: the known world's exact geometry, tightened by every cell the
    mapper has seen occupied that the prior does not explain (a pallet stack nobody put in the world
    file).  ``current()`` gives a ``planner.worldmap.SdfMap`` (cached per map version): exact and fast for
    the planner's clearance grid, where planning on the dense voxel map itself took tens of seconds."""

    def __init__(self, world: World, occupancy, *, explained_m: float = 0.6, min_rebuild_s: float = 2.0):
        self.world = world.known_only()
        self.occupancy = occupancy
        self.explained_m = explained_m
        self.min_rebuild_s = min_rebuild_s      # wall seconds between rebuilds (the mapper updates often)
        self._cache = None
        self._key = None
        self._built_at = -1e9
        self.extra_cells = 0
        # the cells occupied when the map was seeded from the prior: never "new" (a flat index set)
        self._prior_flat = None
        grid = getattr(occupancy, "occupied_grid", None)
        if grid is not None and hasattr(occupancy, "cell_centers_ned_m"):
            self._prior_flat = np.flatnonzero(grid().reshape(-1))

    def current(self):
        from planner.worldmap import SdfMap
        from scipy.spatial import cKDTree
        import time
        ver = getattr(self.occupancy, "version", None)
        if self._cache is not None and (ver == self._key or time.monotonic() - self._built_at < self.min_rebuild_s):
            return self._cache
        self._built_at = time.monotonic()
        w = self.world
        if self._prior_flat is not None:
            flat = np.flatnonzero(self.occupancy.occupied_grid().reshape(-1))
            flat = flat[~np.isin(flat, self._prior_flat, assume_unique=True)]
            pts = np.asarray(self.occupancy.cell_centers_ned_m(flat), dtype=float).reshape(-1, 3)
        else:
            pts = np.asarray(self.occupancy.occupied_centers_ned_m(), dtype=float).reshape(-1, 3)
        if len(pts):
            pts = pts[(w.signed_distance_m(pts, include_ground=False) > self.explained_m) & (pts[:, 2] < -0.15)]
        self.extra_cells = int(len(pts))
        half = 0.5 * float(getattr(self.occupancy, "resolution_m", 0.1)) * math.sqrt(3.0)
        tree = cKDTree(pts) if len(pts) else None

        def sdf(p: np.ndarray) -> np.ndarray:
            d = w.signed_distance_m(p)
            if tree is not None:
                dm, _ = tree.query(p, k=1, distance_upper_bound=5.0)
                d = np.minimum(d, np.where(np.isfinite(dm), dm - half, np.inf))
            return d

        self._cache = SdfMap(sdf, w.bounds_min_ned_m, w.bounds_max_ned_m, 0.1, version=int(ver or 0))
        self._key = ver
        return self._cache


class MotionExecutor:
    def __init__(self, flight: Flight, world: World, *, state_source: Callable[[], Any],
                 map_source: Callable[[], Any] | None = None, planner_config=None, seed: int = 1,
                 planner_timeout_s: float = 3.0, approach_lead_m: float = 1.5, monitor_period_s: float = 0.5,
                 max_replans: int = 3, on_event: Callable[..., None] | None = None, clock=None,
                 monitor_limits: Callable[[dict], Any] | None = None,
                 unknown_fn: Callable[[np.ndarray], np.ndarray] | None = None):
        from planner.config import PlannerConfig
        self.flight = flight
        self.world = world.known_only()
        self.state_source = state_source
        self.map_source = map_source
        self.base_config = planner_config if planner_config is not None else PlannerConfig(unknown="penalise")
        self.seed = seed
        self.planner_timeout_s = planner_timeout_s
        self.approach_lead_m = approach_lead_m
        self.planned_paths: list[tuple[str, list]] = []
        self.plan_stats: list[dict] = []
        self._prior = None
        self.monitor_period_s = monitor_period_s
        self.clock = clock
        self.max_replans = max_replans
        self.on_event = on_event or (lambda kind, **detail: None)
        self.replans = 0
        self.escapes = 0
        self.docked_surface: str | None = None   # the surface the last Docking docked to (WallSlide's checks)
        self.monitor_decisions: list[dict] = []
        self._planner = None                     # one Refine_RRT for the executor's life (planner.rrt)
        # the mapper's never-observed space: legs through it are flown facing the way (lookahead.py)
        self.unknown_fn = unknown_fn
        # facing the way through unseen space (companion/executive/lookahead.py) is off: flown in the default
        # mission it turns the camera onto stereo noise the mapper keeps as obstacles (phantoms at 0-0.6 m)
        # and the return home fails (measured); it goes on once the mapper clears phantoms
        self.look_ahead = False
        self.first_solution_s: list[float] = []  # recent first-solution times (Algorithm 3's estimate)
        # the path monitor's figures (braking deceleration and jerk of the active profile, measured latency):
        # ``monitor_limits(constraints) -> companion.monitor.MonitorLimits``; the composition root supplies it
        self.monitor_limits = monitor_limits or self._default_monitor_limits
        # supervised autonomy: ``approve(kind, reason, detail, timeout_s) -> bool`` before a replan or an
        # escape when time allows; None = autonomous.  Brake never asks.
        self.approve: Callable[..., Any] | None = None

    # ---------------------------------------------------------------- helpers

    def _pose(self) -> tuple[np.ndarray, float]:
        st = self.state_source()
        pos = getattr(st, "position_ned_m", None)
        if pos is None:
            raise ValueError("no vehicle position yet")
        p = np.asarray(pos, dtype=float)[:3]
        yaw = float(getattr(st, "yaw_rad", 0.0) or 0.0)
        return p, yaw

    def _map(self):
        m = self.map_source() if self.map_source is not None else None
        if m is not None:
            return m
        if self._prior is None:
            from planner.worldmap import SdfMap
            w = self.world
            self._prior = SdfMap(lambda p: w.signed_distance_m(p), w.bounds_min_ned_m, w.bounds_max_ned_m, 0.1)
        return self._prior

    def current_map(self):
        """The map the planner and the monitor use now (the observed map, or the known world's geometry)."""
        return self._map()

    def _config(self, constraints: dict):
        from dataclasses import replace
        cfg = self.base_config
        if "min_clearance_m" in constraints:
            cfg = replace(cfg, min_clearance_m=float(constraints["min_clearance_m"]))
        return cfg

    def _planner_on(self, cmap):
        """The one planner, on ``cmap`` (its lookup grids are kept while the map is the same object)."""
        from planner.rrt import RefineRRT
        if self._planner is None:
            self._planner = RefineRRT(cmap, self.base_config)
        else:
            self._planner.set_map(cmap)
        return self._planner

    def _start_state(self, cons: dict):
        """The vehicle's velocity and braking (the active profile, the measured latency) for the planner's
        braking horizon: unknown space within it is an obstacle."""
        from planner.horizon import StartState
        st = self.state_source()
        v = getattr(st, "velocity_ned_m_s", None)
        if v is None:
            return None
        lim = self.monitor_limits(cons)
        return StartState(tuple(float(x) for x in v), lim.max_decel_m_s2, lim.max_jerk_m_s3, lim.latency_s)

    async def _plan(self, goal_xyz, goal_yaw: float, constraints: dict, label: str):
        """Refine_RRT from the current pose to the goal, in a worker thread (cancellable).  Returns
        ``(path or None, failure reason, segments, escape waypoints)``."""
        from planner.types import PlanStatus, Pose4D
        p, yaw = self._pose()
        goal = np.asarray(goal_xyz, dtype=float)
        if np.linalg.norm(goal - p) < 0.15:
            return [(float(goal[0]), float(goal[1]), float(goal[2]), goal_yaw)], "", (), ()
        stop = threading.Event()
        budget = float(constraints.get("planner_timeout_s", self.planner_timeout_s))
        self.seed += 1
        seed, cfg = self.seed, self._config(constraints)
        start_state = self._start_state(constraints)
        t_call = self.clock.now_s() if self.clock is not None else None

        def work():           # the map snapshot and the search both run off the event loop
            planner = self._planner_on(self._map())
            return planner.plan(Pose4D(*p, yaw), Pose4D(*goal, goal_yaw), threshold=0.0, timeout_s=budget,
                                stop=stop.is_set, seed=seed, config=cfg, start_state=start_state)
        try:
            res = await asyncio.to_thread(work)
        except asyncio.CancelledError:
            stop.set()
            raise
        if math.isfinite(res.time_to_first_s):
            self.first_solution_s.append(res.time_to_first_s)
            del self.first_solution_s[:-50]
        rec = {"label": label, "status": res.status.value, "elapsed_s": round(res.elapsed_s, 3),
               "waypoints": len(res.path)}
        if t_call is not None:
            rec["t_s"] = round(t_call, 3)
        self.plan_stats.append(rec)
        if res.status is not PlanStatus.SOLVED:
            return None, res.status.value, (), tuple(getattr(res, "escape", ()) or ())
        path = [(q.north_m, q.east_m, q.down_m, q.yaw_rad) for q in res.path]
        self.planned_paths.append((label, [q[:3] for q in path]))
        rest = path[1:] if len(path) > 1 else path
        if self.unknown_fn is not None and self.look_ahead:
            from companion.executive.lookahead import look_where_you_go
            rest = look_where_you_go(p, yaw, rest, self.unknown_fn)
        return rest, "", tuple(res.segments), ()

    async def _transit(self, goal_xyz, goal_yaw: float, constraints: dict, label: str, *,
                       on_planned: Callable[[list], None] | None = None) -> Outcome:
        """Plan, fly under the path monitor; when the monitor stops the flight for a new obstacle, plan
        again from where the vehicle stopped (at most ``max_replans`` times)."""
        out = Outcome(False, "no_path")
        for attempt in range(self.max_replans + 1):
            path, why, segments, escape = await self._plan(goal_xyz, goal_yaw, constraints,
                                                           label if attempt == 0 else f"{label} (replan {attempt})")
            if path is None and why == "start_invalid" and escape:
                # too close to something (a surprise, a gust): the seed's Escape out of the margin, then plan
                moved = await self._escape(escape, constraints, label)
                if not moved.ok:
                    return Outcome(False, f"start_invalid: escape failed: {moved.reason}")
                continue
            if path is None:
                return Outcome(False, why)
            if on_planned is not None:
                on_planned(path)
                on_planned = None
            out = await self._fly_monitored(path, constraints, segments, (goal_xyz, goal_yaw))
            if out.ok or not out.reason.startswith("obstacle"):
                return out
            self.replans += 1
            self.on_event("replan", label=label, reason=out.reason, attempt=attempt + 1, strategy="brake_replan")
        return out

    def _default_monitor_limits(self, cons: dict):
        """Without a composition root (unit tests): the slowest profile's braking (0.05 g) and 0.3 s latency."""
        from companion.monitor import MonitorLimits
        need = float(cons.get("min_clearance_m", self.base_config.min_clearance_m))
        return MonitorLimits(max_decel_m_s2=0.49, latency_s=0.3, min_clearance_m=max(0.2, 0.5 * need),
                             max_deviation_m=2.0, check_step_m=0.1)

    async def goto(self, goal_xyz, goal_yaw: float, constraints: dict, label: str, *,
                   on_planned: Callable[[list], None] | None = None) -> Outcome:
        """A planned, monitored transit to ``goal_xyz`` (the operator's goto flies this way too);
        ``on_planned(path)`` once the first path is planned, before it is flown."""
        return await self._transit(goal_xyz, goal_yaw, constraints, label, on_planned=on_planned)

    async def _escape(self, waypoints, cons: dict, label: str) -> Outcome:
        """Fly the planner's Escape (out along the clearance gradient) and say so."""
        pts = [(q.north_m, q.east_m, q.down_m, q.yaw_rad) for q in waypoints]
        p, _ = self._pose()
        self.escapes += 1
        self.on_event("escape", label=label, reason="start inside the clearance margin",
                      from_ned_m=[round(float(x), 3) for x in p], to_ned_m=[round(x, 3) for x in pts[-1][:3]],
                      waypoints=len(pts))
        self.planned_paths.append((f"escape ({label})", [list(p)] + [q[:3] for q in pts]))
        return await self.flight.fly_path(pts, cons, None)

    async def _fly_monitored(self, path: list, cons: dict, segments, goal) -> Outcome:
        """``fly_path`` with the seed's path monitor alongside (companion.monitor.assess, time to
        collision): Replan → Algorithm 3 from a deviation waypoint, flown on without stopping when the
        flight supports it; Escape → brake, retreat, report; Brake → brake, report."""
        from companion.monitor import MonitorAction, assess
        from planner.types import Pose4D
        p0, yaw0 = self._pose()
        poses = [Pose4D(*p0, yaw0)] + [Pose4D(*q[:4]) for q in path]
        fly = asyncio.ensure_future(self.flight.fly_path(path, cons, segments))
        stop_reason = ""
        try:
            while not fly.done():
                if self.clock is not None:
                    tick = asyncio.ensure_future(self.clock.sleep(self.monitor_period_s))
                    await asyncio.wait({fly, tick}, return_when=asyncio.FIRST_COMPLETED)
                    tick.cancel()
                else:
                    await asyncio.wait({fly}, timeout=self.monitor_period_s)
                if fly.done():
                    break
                st = self.state_source()
                if getattr(st, "position_ned_m", None) is None or getattr(st, "velocity_ned_m_s", None) is None:
                    continue
                cfg = self._config(cons)
                limits = self.monitor_limits(cons)
                # unknown space is checked at plan time (the planner's braking horizon), not here: in open
                # air the stereo camera returns nothing at the vehicle's height, so the cells just ahead stay
                # unknown and a per-cycle unknown check stops every transit (assess(unknown_fn=...) is ready
                # for a mapper that carves free space from rays without a return)
                d = await asyncio.to_thread(
                    lambda poses=poses, st=st, limits=limits, cfg=cfg: assess(poses, st, self._map(), limits, cfg))
                if d.action is MonitorAction.CONTINUE:
                    continue
                if d.action is MonitorAction.REPLAN and d.collision_ned_m is None:
                    continue          # off the path but nothing in the way: the supervisor copes with tracking
                detail = self._decision_detail(d)
                self.monitor_decisions.append({"reason": d.reason, **detail})
                self.on_event(f"monitor_{d.action.value}", reason=d.reason,
                              **{k: v for k, v in detail.items() if k != "action"})
                if d.action is MonitorAction.REPLAN and self.approve is not None:
                    # ask while there is time: the answer must come before braking would have to start
                    window = (d.t_c_s - d.t_b_s) - 2 * self.monitor_period_s
                    if window < 1.0 or not await self.approve(
                            "replan", d.reason, self._decision_detail(d), min(window, 20.0)):
                        stop_reason = f"obstacle: replan not approved: {d.reason}"
                        await self.flight.hold("monitor")
                        break
                if d.action is MonitorAction.REPLAN and hasattr(self.flight, "replan_path"):
                    new = await self._replan(poses, st, d, cons, goal)
                    if new is not None:
                        poses = new
                        self.replans += 1
                        self.on_event("replan", reason=d.reason, strategy="algorithm3_in_flight",
                                      waypoints=len(new))
                        continue
                stop_reason = f"obstacle: {d.action.value}: {d.reason}"
                await self.flight.hold("monitor")
                if d.action is MonitorAction.ESCAPE and d.escape_waypoints:
                    await asyncio.wait({fly}, timeout=5.0)
                    if self.approve is None or await self.approve("escape", d.reason, self._decision_detail(d)):
                        await self.flight.fly_path([(q.north_m, q.east_m, q.down_m, q.yaw_rad)
                                                    for q in d.escape_waypoints], cons, None)
                    else:
                        stop_reason = f"obstacle: escape not approved: {d.reason}"
                break
        finally:
            if not fly.done() and stop_reason:
                await asyncio.wait({fly}, timeout=10.0)
            if not fly.done():
                if stop_reason:
                    fly.cancel()
        if stop_reason:
            if fly.done() and not fly.cancelled():
                fly.exception()       # consume it
            return Outcome(False, stop_reason)
        return fly.result()

    @staticmethod
    def _decision_detail(d) -> dict:
        """The numbers that decided a monitor decision, for the operator and the logs."""
        def r(x):
            return None if x is None or not math.isfinite(x) else round(float(x), 3)
        out = {"action": d.action.value, "t_c_s": r(d.t_c_s), "t_b_s": r(d.t_b_s), "t_e_s": r(d.t_e_s),
               "brake_distance_m": r(d.brake_distance_m), "replan_time_s": r(d.replan_time_s)}
        if d.collision_ned_m is not None:
            out["collision_ned_m"] = [round(float(x), 3) for x in d.collision_ned_m]
        if d.escape_waypoints:
            out["escape_path_ned_m"] = [[round(q.north_m, 3), round(q.east_m, 3), round(q.down_m, 3)]
                                        for q in d.escape_waypoints]
        return out

    async def _replan(self, poses, st, d, cons, goal):
        """Algorithm 3 (planner.replan.replan) from the vehicle's position; the new path or None."""
        from planner.replan import replan
        from planner.types import PlanStatus, Pose4D
        p = np.asarray(st.position_ned_m, dtype=float)
        v = np.asarray(st.velocity_ned_m_s, dtype=float)
        here = Pose4D(*p, float(getattr(st, "yaw_rad", 0.0) or 0.0))
        q_goal = Pose4D(*np.asarray(goal[0], dtype=float), float(goal[1]))
        self.seed += 1
        seed, cfg = self.seed, self._config(cons)

        start_state = self._start_state(cons)
        history = list(self.first_solution_s)

        def work():
            planner = self._planner_on(self._map())
            return replan(planner, q_goal, poses, d.collision_ned_m, d.t_c_s, q_c=here,
                          speed_m_s=float(np.linalg.norm(v)), brake_distance_m=d.brake_distance_m, seed=seed,
                          start_state=start_state, history_s=history, config=cfg)
        try:
            res = await asyncio.to_thread(work)
        except Exception as exc:            # a planner fault: fall back to brake-and-plan, said out loud
            log.exception("replan failed")
            self.on_event("replan_failed", reason=f"{type(exc).__name__}: {exc}")
            return None
        if res.status is not PlanStatus.SOLVED or not res.path:
            self.on_event("replan_failed", reason=res.status.value)
            return None
        from planner.replan import join
        ref = self.flight.reference_pos_ned_m() if hasattr(self.flight, "reference_pos_ned_m") else None
        j = join(res, ref if ref is not None else p)
        try:       # the running trajectory turns onto the new path without stopping (continuous to acceleration)
            await self.flight.replan_path([(*w.pos_ned_m, w.yaw_rad) for w in j.waypoints])
        except Exception as exc:            # MotionError (bad join) or no running primitive: brake and plan
            self.on_event("replan_failed", reason=f"{type(exc).__name__}: {exc}")
            return None
        dev = res.deviation.waypoint
        self.on_event("replan_joined", deviation_ned_m=[round(x, 3) for x in dev.pos_ned_m],
                      t_rp_s=round(res.t_rp_s, 3), threshold=round(res.threshold, 3), late=j.late,
                      message=j.message, plan_s=round(res.plan.elapsed_s, 3))
        self.planned_paths.append(("replan", [q.pos_ned_m for q in res.path]))
        return [here] + list(res.path)

    # ---------------------------------------------------------------- primitives

    async def hold(self, reason: str) -> None:
        await self.flight.hold(reason)

    async def execute(self, a: Execute, beliefs: Beliefs) -> Outcome:
        try:
            fn = getattr(self, f"_do_{a.primitive}")
        except AttributeError:
            return Outcome(False, f"bad_args: primitive {a.primitive} is not implemented")
        try:
            return await fn(a.args, a.constraints)
        except (G.GeometryError, ValueError, TypeError, KeyError, IndexError) as exc:
            return Outcome(False, f"bad_args: {exc}")

    async def _do_TakeOff(self, args, cons) -> Outcome:
        return await self.flight.takeoff(float(args["alt_m"]), cons)

    async def _do_Land(self, args, cons) -> Outcome:
        return await self.flight.land(cons)

    async def _do_Brake(self, args, cons) -> Outcome:
        return await self.flight.brake()

    def _face_yaw(self, at_xyz, face, default: float) -> float:
        if face is None:
            return default
        return G.yaw_facing(at_xyz, G.face_point(self.world, face, at_xyz))

    async def _do_FlyLinearTo(self, args, cons) -> Outcome:
        to = args["to"]
        if isinstance(to, str):
            to = G.center_of(self.world, to)
        to = [float(x) for x in to]
        if len(to) not in (3, 4) or not all(math.isfinite(x) for x in to):
            return Outcome(False, f"bad_args: `to` must be [n, e, d] or [n, e, d, yaw], got {to}")
        p, yaw = self._pose()
        goal_yaw = to[3] if len(to) == 4 else (args.get("yaw_rad") if args.get("yaw_rad") is not None else yaw)
        goal_yaw = self._face_yaw(to[:3], args.get("face"), goal_yaw)
        return await self._transit(to[:3], goal_yaw, cons, f"FlyLinearTo {to[:3]}")

    async def _do_Approach(self, args, cons) -> Outcome:
        p, _ = self._pose()
        standoff = float(args["standoff_m"])
        hover, yaw, wall_pt, n = G.approach_pose(self.world, args["target"], p, standoff)
        lead = hover + n * self.approach_lead_m
        if float(np.dot(p - wall_pt, n)) > standoff + self.approach_lead_m + 0.3 or \
                np.linalg.norm((p - wall_pt) - np.dot(p - wall_pt, n) * n) > 0.5:
            out = await self._transit(lead, yaw, cons, f"to Approach {args['target']}")
            if not out.ok:
                return out
        return await self.flight.approach(tuple(wall_pt), standoff, tuple(n), cons)

    async def _do_Docking(self, args, cons) -> Outcome:
        """Dock where the probe's tip meets the surface of ``target`` on the vehicle's approach line (the tip
        rides ``probe_above_cg_m`` above the CG)."""
        p, _ = self._pose()
        above = self.flight.sup.contact_config.probe_above_cg_m
        tip = np.asarray(p, dtype=float) - np.array([0.0, 0.0, above])
        wp, n = G.surface_point(self.world, args["target"], tip)
        out = await self.flight.dock(tuple(wp), tuple(n), float(args.get("force_n") or 5.0),
                                     float(args.get("dwell_s") or 0.0), cons)
        self.docked_surface = args["target"] if out.ok else None
        return out

    async def _do_UnDocking(self, args, cons) -> Outcome:
        out = await self.flight.undock(cons)
        self.docked_surface = None
        return out

    def _slide_clear(self, surface: str, start, tangent, distance_m: float) -> str | None:
        """Why a slide from the surface point ``start`` along ``tangent`` cannot be flown (None: it can): the
        tip's wheels must stay on the face, and neither the tip nor the airframe (the guards' sphere about the
        CG, ``probe_reach_m`` off the face) may meet another object on the way (a valve panel on the wall)."""
        cc = self.flight.sup.contact_config
        o = self.world.object(surface)
        start, t = np.asarray(start, float), np.asarray(tangent, float)
        _, n = G.surface_point(self.world, surface, start)
        edge = 0.12                                # the wheels' half track and radius, and a margin
        body_r = 0.3                               # the guards' sphere (configs/vehicle.yaml contact.body_radius_m)
        ks = np.linspace(0.0, distance_m + edge, max(2, int((distance_m + edge) / 0.05) + 1))
        pts = start[None, :] + ks[:, None] * t[None, :]
        on_face = np.asarray(o.signed_distance_m(pts + 0.03 * n[None, :]))
        off = (on_face > 0.04) | (on_face < 0.02)
        if np.any(off):
            k = float(ks[int(np.argmax(off))])
            return f"the slide leaves {surface!r}'s face {max(0.0, k - edge):.2f} m along (asked {distance_m:g} m)"
        cg = pts + n[None, :] * cc.probe_reach_m + np.array([0.0, 0.0, cc.probe_above_cg_m])
        for other in self.world.objects:
            if other.name == surface:
                continue
            d_tip = np.asarray(other.signed_distance_m(pts + 0.02 * n[None, :]))
            d_cg = np.asarray(other.signed_distance_m(cg))
            if np.any(d_tip < 0.05) or np.any(d_cg < body_r + 0.05):
                return f"{other.name!r} is in the way of the slide"
        return None

    async def _do_WallSlide(self, args, cons) -> Outcome:
        """Slide the docked tip along the surface (the supervisor refuses it when not docked)."""
        from planner.motion_types import MotionError
        from planner.primitives import WallSlide
        direction = args.get("direction") or "right"
        distance = float(args["distance_m"])
        speed = args.get("speed_m_s")
        fol = getattr(self.flight.sup, "contact", None)
        surface = self.docked_surface
        if fol is not None and surface is not None:
            try:
                t = WallSlide(direction, distance, speed).tangent_ned(fol.n)
            except MotionError as exc:
                return Outcome(False, f"bad_args: {exc}")
            why = self._slide_clear(surface, fol.surface_point_ned_m, t, distance)
            if why is not None:
                return Outcome(False, f"slide_blocked: {why}")
        return await self.flight.wallslide(direction, distance, speed, cons)

    def contact_rows(self, surface: str, from_ned_m, rows: int, spacing_m: float, length_m: float):
        """The rows of a contact scan of box ``surface`` seen from ``from_ned_m`` (the CG): row 0 at the tip's
        height, centred on it along the face; the next rows ``spacing_m`` lower (higher when there is no room
        below), alternating direction, so each row starts straight below (above) the end of the last one.
        Returns (surface normal, [(start point on the face, direction, tangent), ...]); ``GeometryError`` when
        they do not fit on the face."""
        from planner.primitives import WallSlide
        if rows < 1 or not (spacing_m > 0 and length_m > 0):
            raise G.GeometryError("a contact scan needs rows >= 1, spacing_m > 0 and length_m > 0")
        o = self.world.object(surface)
        if o.type != "box":
            raise G.GeometryError(f"a contact scan is defined for box surfaces; {surface!r} is a {o.type}")
        cc = self.flight.sup.contact_config
        tip = np.asarray(from_ned_m, float)[:3] - np.array([0.0, 0.0, cc.probe_above_cg_m])
        wp, n = G.surface_point(self.world, surface, tip)
        right = np.asarray(WallSlide("right", 1.0).tangent_ned(n))
        lo, hi = o.aabb_ned_m()
        corners = np.array([[x, y, z] for x in (lo[0], hi[0]) for y in (lo[1], hi[1]) for z in (lo[2], hi[2])])
        edge = 0.15
        s_lo = float(np.min((corners - wp) @ right)) + edge
        s_hi = float(np.max((corners - wp) @ right)) - edge
        top = float(lo[2]) + edge
        bottom = min(float(hi[2]) - edge, -1.5)               # the lowest row 1.5 m above the ground
        if s_hi - s_lo < length_m:
            raise G.GeometryError(f"rows of {length_m:g} m do not fit on {surface!r}'s face ({s_hi - s_lo:.2f} m)")
        a = float(np.clip(-0.5 * length_m, s_lo, s_hi - length_m))
        step = spacing_m if wp[2] + spacing_m * (rows - 1) <= bottom else -spacing_m
        downs = [float(wp[2] + step * k) for k in range(rows)]
        if min(downs) < top or max(downs) > bottom:
            raise G.GeometryError(f"{rows} rows {spacing_m:g} m apart do not fit on {surface!r}'s face")
        out = []
        for k, d in enumerate(downs):
            s0 = a if k % 2 == 0 else a + length_m
            start = wp + right * s0 + np.array([0.0, 0.0, d - wp[2]])
            out.append((start, "right" if k % 2 == 0 else "left", right if k % 2 == 0 else -right))
        return n, out

    async def _do_ContactScanPass(self, args, cons) -> Outcome:
        """A contact scan: each row docked (``force_n``, ``dwell_s``), slid (WallSlide, ``speed_m_s``) and undocked;
        between rows the vehicle moves at the stand-off (tip ``standoff_m`` off the face), along the face."""
        surface = args["surface"]
        length = float(args["length_m"])
        force = float(args.get("force_n") or 5.0)
        dwell = float(args.get("dwell_s") or 2.0)
        speed = args.get("speed_m_s")
        cc = self.flight.sup.contact_config
        p, _ = self._pose()
        n, rows = self.contact_rows(surface, p, int(args.get("rows") or 2), float(args.get("spacing_m") or 1.0),
                                    length)
        for k, (start, _direction, tangent) in enumerate(rows):
            why = self._slide_clear(surface, start, tangent, length)
            if why is not None:
                return Outcome(False, f"slide_blocked: row {k}: {why}")
        yaw = math.atan2(-n[1], -n[0])                 # facing the surface (along its inward normal)
        off = n * (cc.probe_reach_m + cc.standoff_m) + np.array([0.0, 0.0, cc.probe_above_cg_m])
        self.planned_paths.append((f"ContactScan {surface}", [list(r[0]) for r in rows]))
        slid = []
        for k, (start, direction, _t) in enumerate(rows):
            hover = start + off
            here, _ = self._pose()
            leg = np.linspace(np.asarray(here, float), hover, 12)
            clear = await asyncio.to_thread(lambda pts=leg: self._map().clearance_m(pts))
            if float(np.min(clear)) < 0.35:
                return Outcome(False, f"scan_blocked: the move to row {k} comes within {float(np.min(clear)):.2f} m "
                                      f"of an obstacle")
            self.on_event("contact_scan_row", surface=surface, row=k, direction=direction, length_m=length,
                          start_ned_m=[round(float(x), 3) for x in start])
            out = await self.flight.fly_path([(*hover, yaw)], cons, (_Seg(None, 0.35, None),))
            if not out.ok:
                return out
            out = await self._do_Docking({"target": surface, "force_n": force, "dwell_s": dwell}, cons)
            if not out.ok:
                await self._do_UnDocking({}, cons)
                return out
            out = await self._do_WallSlide({"direction": direction, "distance_m": length, "speed_m_s": speed}, cons)
            stats = getattr(getattr(self.flight.sup, "contact", None), "slide_stats", None)
            undone = await self._do_UnDocking({}, cons)
            if not out.ok:
                return out
            if not undone.ok:
                return undone
            if stats:
                slid.append({"row": k, "distance_m": round(stats["distance_m"], 3),
                             "in_band_m": round(stats["in_band_m"], 3), "max_err_n": round(stats["max_err_n"], 2)})
        return Outcome(True, data={"rows": slid})

    async def _do_ScanPass(self, args, cons) -> Outcome:
        p, _ = self._pose()
        rows = G.scan_rows(self.world, args["surface"], p, float(args["standoff_m"]),
                           float(args.get("spacing_m") or 1.5), margin_m=float(args.get("margin_m") or 1.0),
                           rows=int(args["rows"]) if args.get("rows") else None,
                           max_alt_m=-float(self.world.bounds_min_ned_m[2]) - 0.5)
        pts = np.asarray([r[:3] for r in rows])
        clear = await asyncio.to_thread(lambda: self._map().clearance_m(pts))
        need = float(cons.get("min_clearance_m", self.base_config.min_clearance_m))
        if float(np.min(clear)) < need:
            return Outcome(False, f"scan_blocked: a scan row point has clearance {float(np.min(clear)):.2f} m")
        out = await self._transit(rows[0][:3], rows[0][3], cons, f"to Scan {args['surface']}")
        if not out.ok:
            return out
        self.planned_paths.append((f"Scan {args['surface']}", [r[:3] for r in rows]))
        return await self.flight.fly_path(rows[1:], cons, (_Seg(None, float(args["standoff_m"]), None),))

    async def _circle(self, args, cons, arc: bool) -> Outcome:
        p, yaw = self._pose()
        c = G.center_of(self.world, args["center"])
        r = float(args["radius_m"])
        down = float(args["down_m"]) if args.get("down_m") is not None else float(p[2])
        p1, p2, p3 = G.circle_points(c, r, down, p)
        if arc:
            a0, a1 = float(args["from_rad"]), float(args["to_rad"])
            am = 0.5 * (a0 + a1)
            p1, p2, p3 = ((c[0] + r * math.cos(a), c[1] + r * math.sin(a), down) for a in (a0, a1, am))
        ang = np.linspace(0, 2 * math.pi, 90, endpoint=False)
        ring = np.stack([c[0] + r * np.cos(ang), c[1] + r * np.sin(ang), np.full_like(ang, down)], axis=1)
        need = float(cons.get("min_clearance_m", self.base_config.min_clearance_m))
        clear = await asyncio.to_thread(lambda: self._map().clearance_m(ring))
        if float(np.min(clear)) < need:
            return Outcome(False, f"circle_blocked: radius {r:g} m comes within {float(np.min(clear)):.2f} m "
                                  f"of an obstacle")
        lo, hi = self.world.bounds_min_ned_m, self.world.bounds_max_ned_m
        if np.any(ring < np.asarray(lo)) or np.any(ring > np.asarray(hi)):
            return Outcome(False, f"circle_blocked: radius {r:g} m leaves the map bounds")
        face = bool(args.get("face_center", True))
        yaw1 = G.yaw_facing(p1, c) if face else yaw
        out = await self._transit(p1, yaw1, cons, f"to circle {args['center']}")
        if not out.ok:
            return out
        self.planned_paths.append((f"circle {args['center']} r={r:g}", ring.tolist() + [ring[0].tolist()]))
        return await self.flight.fly_circle(p1, p2, p3, face, cons, arc=arc)

    async def _do_FlyCircular(self, args, cons) -> Outcome:
        return await self._circle(args, cons, arc=False)

    async def _do_FlyArc(self, args, cons) -> Outcome:
        return await self._circle(args, cons, arc=True)

    async def _do_Hover(self, args, cons) -> Outcome:
        p, yaw = self._pose()
        return await self.flight.hover(float(args["duration_s"]), self._face_yaw(p, args.get("face"), yaw), cons)


__all__ = ["Flight", "MotionExecutor"]
