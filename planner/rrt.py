"""Refine_RRT: the seed's anytime 4D (north, east, down, yaw) path planner on OMPL.

For: the path planner of the companion (macro-action expansion, replanning in flight).
Consumes: a ``ClearanceMap`` (the mapper's occupancy map or ``planner.worldmap.SdfMap``), a
``PlannerConfig``, start and goal ``Pose4D``, a cost threshold, a time budget, the caller's stop
condition, clock and seed, and optionally the vehicle's motion at the start (``StartState``).
Produces: a ``PlanResult`` (status, path of ``Pose4D``, per-segment ``SegmentConstraints``, the cost broken
down by term, iterations, time to the first solution; for a start inside the clearance margin the seed's
Escape, ``planner.escape``).

Algorithm 1 of the AIRobots seed ("Path Planner", Refine_RRT(q_init, q_goal, threshold, timeout)):
candidates first (the straight line; a grid search on the seed's cost over the lookup grid,
``planner.guide``, which finds narrow passages that uniform sampling only finds by chance), then repeated
RRT solves (OMPL RRTConnect, LaValle & Kuffner 2000) each followed by OMPL's PathSimplifier (shortcutting)
and a cost-aware local refinement; the best path by c(path) is kept, and the search stops when the cost
falls below the threshold, at the timeout, or when the caller preempts.  ``algorithm`` in the config
selects instead plain RRTConnect + simplify (one solve), or an OMPL asymptotically optimal planner
(RRT*, Informed RRT*, BIT*) run on the seed's cost as an OMPL ``OptimizationObjective``.

State space: OMPL ``RealVectorStateSpace(4)``: north, east, down within the map bounds, and the yaw
*unwrapped* around the start yaw and scaled by ``yaw_weight_m_per_rad`` (so that informed samplers,
which need a real-vector space, work, and the metric weighs heading against distance).  Validity is a
lookup in ``planner.cost.ClearanceGrid`` (sound by the Lipschitz margin) done by compiled kernels
(``planner.fastcheck``: one call per OMPL state or motion; in pure Python these checks were ~80 % of the
planning time); motions are checked at ``check_step_m`` with the yaw-change and climb-angle limits of
every segment.  Clearance is kept from the vehicle's body (``body_radius_m`` + ``min_clearance_m`` from
its centre).  With a ``StartState``, unknown space within the braking distance is an obstacle
(``planner.horizon``).  Every returned path is re-checked densely against the map itself
(``planner.cost.verify_path``).

Keep one ``RefineRRT`` per map: the grids are built lazily and kept per config while the map's version is
unchanged (and brought up to date from an ``OccupancyMap``'s change record when it changes).
"""

from __future__ import annotations

import math
import threading
import time
from typing import Callable

import numpy as np
import ompl.base as ob
import ompl.geometric as og
import ompl.util as ou

from asv_common.mathx import wrap_pi
from planner import fastcheck as fc
from planner.config import PlannerConfig, PlannerConfigError, validate
from planner.cost import ClearanceGrid, densify, path_cost, verify_path
from planner.guide import guide_path, warm_up as guide_warm_up
from planner.escape import escape_from
from planner.horizon import Horizon, StartState, build_horizon
from planner.types import ClearanceMap, CostBreakdown, PlanResult, PlanStatus, Pose4D, SegmentConstraints

ou.setLogLevel(ou.LOG_NONE)

TWO_PI = 2.0 * math.pi


class _Checker:
    """State and motion validity on a ClearanceGrid (compiled, ``planner.fastcheck``), with exact map checks
    close to start and goal, and an optional local mask that keeps unknown space away within the braking
    horizon (``planner.horizon``)."""

    def __init__(self, grid: ClearanceGrid, cmap: ClearanceMap, config: PlannerConfig,
                 special: list[tuple[float, float, float]], horizon: Horizon | None = None):
        self.map, self.cfg = cmap, config
        self.w = config.yaw_weight_m_per_rad
        self.max_yaw = config.max_yaw_change_rad + 1e-9
        self.tan2_climb = math.tan(min(config.max_climb_angle_rad, math.pi / 2 - 1e-9)) ** 2 * (1 + 1e-9)
        self.horizon = horizon
        self.use(grid, special)

    def use(self, grid: ClearanceGrid, special: list[tuple[float, float, float]]) -> None:
        """Check on ``grid`` from now on (Refine_RRT alternates between variant grids)."""
        cfg = self.cfg
        self.grid, self.special = grid, special
        self.rho2 = (2.0 * (grid.half_diag + cfg.check_step_m) + grid.res) ** 2
        self.r_near = grid.r_pt                            # near start / goal: what a checked point needs
        self.r_exact = grid.r_pt - cfg.check_step_m / 2.0  # start and goal themselves: the clearance itself
        hz = self.horizon
        self.mask = hz.mask if hz is not None else fc.EMPTY_MASK
        self.P = fc.make_params(grid.lo, grid.hi, grid.res, (grid.nx, grid.ny, grid.nz), grid.r_pt,
                                cfg.check_step_m, self.max_yaw, self.tan2_climb,
                                hz.origin if hz is not None else (0, 0, 0),
                                hz.mask.shape if hz is not None else (0, 0, 0),
                                hz.need_m if hz is not None else 0.0)
        self.valid, self.clear = grid.valid_np, grid.clear_flat

    def exact_ok(self, x: float, y: float, z: float, need: float) -> bool:
        p = np.array([[x, y, z]])
        if float(self.map.clearance_m(p)[0]) < need:
            return False
        if self.cfg.unknown == "forbid" and bool(self.map.unknown_mask(p)[0]):
            return False
        return bool(fc.mask_ok(self.P, self.mask, x, y, z))

    def near_special(self, x: float, y: float, z: float) -> bool:
        for (a, b, c) in self.special:
            if (x - a) ** 2 + (y - b) ** 2 + (z - c) ** 2 <= self.rho2:
                return True
        return False

    def point_ok(self, x: float, y: float, z: float) -> bool:
        while True:
            c = fc.point_code(self.valid, self.clear, self.P, self.mask, x, y, z)
            if c == fc.OK:
                return True
            if c == fc.BLOCKED:
                break
            self.grid.fill_at_index(-c - 1)
        if self.special and self.near_special(x, y, z):
            for (a, b, c) in self.special:
                if a == x and b == y and c == z:
                    return self.exact_ok(x, y, z, self.r_exact)
            return self.exact_ok(x, y, z, self.r_near)
        return False

    def state_ok(self, s) -> bool:
        return self.point_ok(s[0], s[1], s[2])

    def motion_ok(self, a, b) -> bool:
        """a, b: (north, east, down, unwrapped yaw rad) sequences."""
        return self.motion_ok8(float(a[0]), float(a[1]), float(a[2]), float(a[3]),
                               float(b[0]), float(b[1]), float(b[2]), float(b[3]))

    def motion_ok8(self, ax: float, ay: float, az: float, ayaw: float,
                   bx: float, by: float, bz: float, byaw: float) -> bool:
        while True:
            c = fc.motion_code(self.valid, self.clear, self.P, self.mask, ax, ay, az, ayaw, bx, by, bz, byaw)
            if c == fc.OK:
                return True
            if c == fc.BLOCKED:
                break
            self.grid.fill_at_index(-c - 1)
        if not self.special:
            return False
        return self._motion_slow(ax, ay, az, ayaw, bx, by, bz, byaw)

    def _motion_slow(self, ax, ay, az, ayaw, bx, by, bz, byaw) -> bool:
        """Point by point, with the exact checks near start and goal."""
        if abs(byaw - ayaw) > self.max_yaw:
            return False
        dx, dy, dz = bx - ax, by - ay, bz - az
        h2 = dx * dx + dy * dy
        if dz * dz > self.tan2_climb * h2 and dz * dz > 1e-18:
            return False
        n = int(math.sqrt(h2 + dz * dz) / self.cfg.check_step_m) + 1
        for t in range(1, n + 1):
            u = t / n
            if not self.point_ok(ax + dx * u, ay + dy * u, az + dz * u):
                return False
        return True


class _MotionValidator(ob.MotionValidator):
    def __init__(self, si, checker: _Checker):
        super().__init__(si)
        self._c = checker
        self._iw = 1.0 / checker.w

    def checkMotion(self, s1, s2, *rest) -> bool:  # noqa: N802 (OMPL's name)
        iw, c = self._iw, self._c
        return c.motion_ok8(s1[0], s1[1], s1[2], s1[3] * iw, s2[0], s2[1], s2[2], s2[3] * iw)


class _SeedObjective(ob.OptimizationObjective):
    """The seed's c(path) per motion, for OMPL's optimizing planners (length, yaw, proximity, unknown).

    The waypoint and heading-turn terms are path-level and are not additive per motion; they are left
    out here and counted in the final CostBreakdown.
    """

    def __init__(self, si, grid: ClearanceGrid, cmap: ClearanceMap, config: PlannerConfig):
        super().__init__(si)
        self._g, self._m, self._c = grid, cmap, config
        self._w = config.yaw_weight_m_per_rad

    def stateCost(self, s):  # noqa: N802
        return ob.Cost(0.0)

    def motionCost(self, s1, s2):  # noqa: N802
        c, w = self._c, self._w
        a = np.array([s1[0], s1[1], s1[2]])
        b = np.array([s2[0], s2[1], s2[2]])
        L = float(np.linalg.norm(b - a))
        cost = c.weights.length * L + c.weights.angular * abs(s2[3] - s1[3]) / w
        if L > 0 and (c.weights.obstacle > 0 or c.weights.unknown > 0):
            d, ds = densify(np.stack([a, b]), max(0.1, L / 20))
            clr = self._g.clearance_points(d)
            cost += c.weights.obstacle * float((np.clip(1 - (clr - c.body_radius_m) / c.obstacle_range_m, 0, 1)
                                                * ds).sum())
            if c.weights.unknown > 0 and c.unknown == "penalise":
                cost += c.weights.unknown * float((self._m.unknown_mask(d) * ds).sum())
        return ob.Cost(cost)

    def motionCostHeuristic(self, s1, s2):  # noqa: N802
        d = math.dist((s1[0], s1[1], s1[2]), (s2[0], s2[1], s2[2]))
        return ob.Cost(self._c.weights.length * d)


def warm_up() -> None:
    """Compile (or load from numba's cache) the planner's kernels now, not inside the first plan (the
    first compile on a machine takes a few seconds; loading the cache, tens of milliseconds)."""
    fc.warm_up()
    guide_warm_up()


MAX_CACHED_GRIDS = 8   # lookup grids kept per planner (per config and variant); the oldest go first


class RefineRRT:
    """The planner.  Keep one for as long as the map lives and call ``plan`` as often as needed: its
    lookup grids are cached per config and kept while the map's ``version`` is unchanged (an
    ``OccupancyMap``'s change record updates them in place where the map changed).  ``set_map`` hands
    it another map object; ``plan(..., config=...)`` plans one call with another config (e.g. a task's
    clearance) on the same cached grids."""

    def __init__(self, cmap: ClearanceMap, config: PlannerConfig | None = None,
                 grid_cache: dict | None = None):
        """``grid_cache``: a dict shared by planners on the same map (e.g. with different algorithms),
        so that they share the lookup grids."""
        self.map = cmap
        self.config = config if config is not None else PlannerConfig()
        self._grids: dict = grid_cache if grid_cache is not None else {}
        self._lock = threading.RLock()

    def set_map(self, cmap: ClearanceMap) -> None:
        """Plan on ``cmap`` from now on.  The same object again (a newer version of it) keeps the grids
        (updated where it changed); another object drops them."""
        with self._lock:
            if cmap is not self.map:
                self.map = cmap
                self._grids.clear()

    # ---- map preparation -------------------------------------------------------------------------
    def grid(self, config: PlannerConfig | None = None) -> ClearanceGrid:
        """The cached lookup grid for ``config`` (default: the planner's own); rebuilt when the map's
        ``version`` attribute, if any, changes."""
        cfg = config if config is not None else self.config
        mkey = (id(self.map), getattr(self.map, "version", None))
        old = self._grids.get("map")
        if old != mkey or self._grids.get("map_ref") is not self.map:
            if self._grids.get("map_ref") is not self.map or not self._update_grids(old, mkey):
                self._grids.clear()
            self._grids["map"] = mkey
            self._grids["map_ref"] = self.map     # held, so that its id cannot be reused by another map
        base = config is None or config == self.config
        key = (cfg.centre_clearance_m, cfg.body_radius_m, cfg.grid_resolution_m, cfg.block_cells, cfg.check_step_m,
               cfg.unknown, cfg.obstacle_range_m, base)
        g = self._grids.pop(key, None)
        if g is None:
            g = ClearanceGrid(self.map, cfg, with_clearance=base)
        self._grids[key] = g                      # (re)inserted last: the dict's order is the LRU order
        keys = [k for k in self._grids if isinstance(k, tuple)]
        for k in keys[:max(0, len(keys) - MAX_CACHED_GRIDS)]:
            del self._grids[k]
        return g

    def _update_grids(self, old, new) -> bool:
        """Bring cached grids to a newer map version through the map's change record (a mapper
        ``OccupancyMap`` has ``changes_since(version)`` with a dirty box); False = rebuild instead."""
        if old is None or old[0] != new[0] or old[1] is None or new[1] is None or new[1] < old[1]:
            return False
        since = getattr(self.map, "changes_since", None)
        if since is None:
            return False
        try:
            ch = since(old[1])
        except Exception:  # noqa: BLE001 — any failure of the change record: rebuild, never trust stale
            return False
        if getattr(ch, "dirty_min_ned_m", None) is None:
            return bool(getattr(ch, "empty", False))
        reach = float(getattr(self.map, "max_clearance_m", math.inf))
        if not math.isfinite(reach):
            return False
        for g in self._grids.values():
            if isinstance(g, ClearanceGrid):
                g.update_region(ch.dirty_min_ned_m, ch.dirty_max_ned_m, reach + g.res)
        return True

    def variants(self) -> list[PlannerConfig]:
        """The searches Refine_RRT alternates between: the constraints as configured; a wider berth
        (min clearance + half the obstacle range), whose paths score better on the
        proximity term; and, when unknown space is only penalised, a search that avoids it."""
        cfg = self.config
        if cfg.algorithm != "refine_rrt":
            return [cfg]
        wide = cfg.min_clearance_m + 0.5 * cfg.obstacle_range_m
        cap = float(getattr(self.map, "max_clearance_m", math.inf))   # maps whose clearance saturates
        wide = min(wide, cap - 1.0)
        out = [cfg]
        if wide > cfg.min_clearance_m + 0.1:
            out.append(cfg.with_(min_clearance_m=wide))
        if cfg.unknown == "penalise":
            out.append(cfg.with_(unknown="forbid"))
        return out

    def prepare(self) -> int:
        """Fill every lookup grid eagerly (instead of lazily while planning); returns blocks filled."""
        return sum(self.grid(v).fill_all() for v in self.variants())

    def invalidate(self) -> None:
        """Forget the cached grids (call after the map changed if it has no ``version``)."""
        self._grids.clear()

    # ---- checks ------------------------------------------------------------------------------------
    def check_pose(self, p: Pose4D) -> str:
        """Why ``p`` cannot be a start or goal ('' when it can)."""
        return self.check_poses([p])[0]

    def check_poses(self, poses: list[Pose4D]) -> list[str]:
        """``check_pose`` for several poses with one map query (a map's queries cost most per call)."""
        out = ["" if isinstance(p, Pose4D) and p.is_finite() else "pose is not a finite Pose4D" for p in poses]
        idx = [i for i, w in enumerate(out) if not w]
        if not idx:
            return out
        lo = np.asarray(self.map.bounds_min_ned_m, dtype=float)
        hi = np.asarray(self.map.bounds_max_ned_m, dtype=float)
        x = np.array([poses[i].pos_ned_m for i in idx], dtype=float)
        inside = np.all((x >= lo) & (x <= hi), axis=1)
        c = np.asarray(self.map.clearance_m(x), dtype=float) - self.config.body_radius_m
        unk = (np.asarray(self.map.unknown_mask(x), dtype=bool) if self.config.unknown == "forbid"
               else np.zeros(len(x), dtype=bool))
        for n, i in enumerate(idx):
            p = poses[i]
            if not inside[n]:
                out[i] = f"{p.pos_ned_m} is outside the map bounds {lo.tolist()} .. {hi.tolist()}"
            elif c[n] < self.config.min_clearance_m:
                out[i] = (f"{p.pos_ned_m} has clearance {c[n]:.2f} m from the body (radius "
                          f"{self.config.body_radius_m} m) < min_clearance_m {self.config.min_clearance_m} m")
            elif unk[n]:
                out[i] = f"{p.pos_ned_m} is in unknown space (unknown: forbid)"
        return out

    # ---- planning ----------------------------------------------------------------------------------
    def plan(self, start: Pose4D, goal: Pose4D, *, threshold: float = 0.0, timeout_s: float = 1.0,
             stop: Callable[[], bool] = lambda: False, clock: Callable[[], float] = time.monotonic,
             seed: int | None = None, max_iterations: int | None = None, config: PlannerConfig | None = None,
             start_state: StartState | None = None) -> PlanResult:
        """Refine_RRT(start, goal, threshold, timeout).

        ``config``: this call only, instead of the planner's own (the grids are shared through the cache).
        ``start_state``: the vehicle's velocity and braking ability at the start: within its braking
        distance unknown space is an obstacle (``planner.horizon``; only when unknown space is penalised).
        Calls on one planner from several threads run one after the other (the lookup grids are shared
        state); OMPL's seed is process-wide, so seeded determinism needs one planning thread at a time."""
        with self._lock:
            me = self
            if config is not None and config != self.config:
                me = RefineRRT(self.map, config, grid_cache=self._grids)
            return me._plan(start, goal, threshold=threshold, timeout_s=timeout_s, stop=stop, clock=clock,
                            seed=seed, max_iterations=max_iterations, start_state=start_state)

    def _plan(self, start: Pose4D, goal: Pose4D, *, threshold: float, timeout_s: float, stop, clock,
              seed: int | None, max_iterations: int | None, start_state: StartState | None = None) -> PlanResult:
        t0 = clock()
        cfg = self.config

        def fail(status: PlanStatus, msg: str) -> PlanResult:
            return PlanResult(status=status, elapsed_s=clock() - t0, message=msg)

        try:
            validate(cfg)
        except PlannerConfigError as exc:
            return fail(PlanStatus.INVALID_INPUT, f"config: {exc}")
        if not isinstance(timeout_s, (int, float)) or not math.isfinite(timeout_s) or timeout_s <= 0:
            return fail(PlanStatus.INVALID_INPUT, f"timeout_s must be a finite number > 0, got {timeout_s!r}")
        if not isinstance(threshold, (int, float)) or math.isnan(threshold) or threshold < 0:
            return fail(PlanStatus.INVALID_INPUT, f"threshold must be a number >= 0, got {threshold!r}")
        if seed is not None and (not isinstance(seed, int) or isinstance(seed, bool) or seed < 0):
            return fail(PlanStatus.INVALID_INPUT, f"seed must be an int >= 0 or None, got {seed!r}")
        for name, p in (("start", start), ("goal", goal)):
            if not isinstance(p, Pose4D) or not p.is_finite():
                return fail(PlanStatus.INVALID_INPUT, f"{name} must be a finite Pose4D, got {p!r}")
        if start_state is not None:
            if not isinstance(start_state, StartState):
                return fail(PlanStatus.INVALID_INPUT, f"start_state must be a StartState, got {start_state!r}")
            why = start_state.problems()
            if why:
                return fail(PlanStatus.INVALID_INPUT, f"start_state: {why}")
        try:
            grid = self.grid()
        except (ValueError, TypeError) as exc:
            return fail(PlanStatus.INVALID_INPUT, f"map: {exc}")
        why, why_goal = self.check_poses([start, goal])
        if why:
            # not a planner failure: the way out is the seed's Escape, then plan again from there
            esc = escape_from(self.map, start, cfg)
            return PlanResult(status=PlanStatus.START_INVALID, elapsed_s=clock() - t0, escape=esc.waypoints,
                              message=f"start: {why}; escape: {esc.message}")
        if why_goal:
            return fail(PlanStatus.GOAL_INVALID, f"goal: {why_goal}")
        horizon: Horizon | None = None
        horizon_m = 0.0
        if start_state is not None and cfg.unknown == "penalise":
            horizon_m = start_state.braking_distance_m
            horizon = build_horizon(grid, self.map, start.pos_ned_m, horizon_m, cfg.centre_clearance_m,
                                    cfg.body_radius_m)
            if horizon is not None and not horizon.points_ok(np.array([goal.pos_ned_m]))[0]:
                return fail(PlanStatus.GOAL_INVALID, f"goal: within the braking horizon ({horizon_m:.2f} m) and "
                                                     f"closer than {horizon.need_m:.2f} m to unknown space")
        if stop():
            return fail(PlanStatus.PREEMPTED, "stopped before planning")

        deadline = t0 + float(timeout_s)
        s4 = np.array([start.north_m, start.east_m, start.down_m, start.yaw_rad])
        g4 = np.array([goal.north_m, goal.east_m, goal.down_m, start.yaw_rad + wrap_pi(goal.yaw_rad - start.yaw_rad)])
        # exact checks near start / goal only for those the grid's margin would wrongly reject
        def special_for(g: ClearanceGrid) -> list:
            return [tuple(float(v) for v in q[:3]) for q in (s4, g4) if not g.valid_points(q[None, :3])[0]]

        checker = _Checker(grid, self.map, cfg, special_for(grid), horizon)
        rng = np.random.default_rng(seed)
        max_it = max_iterations if max_iterations is not None else cfg.max_iterations

        # the straight line, when it is valid, is a first candidate (and the answer when start == goal)
        candidates: list[np.ndarray] = []
        if checker.motion_ok(s4, g4):
            candidates.append(np.stack([s4, g4]))

        if seed is not None:
            ou.RNG.setSeed(int(seed) % (2 ** 31 - 1) + 1)
        w = cfg.yaw_weight_m_per_rad
        space = ob.RealVectorStateSpace(4)
        bounds = ob.RealVectorBounds(4)
        lo, hi = grid.lo, grid.hi
        for i in range(3):
            bounds.setLow(i, float(lo[i]))
            bounds.setHigh(i, float(hi[i]))
        bounds.setLow(3, float((s4[3] - TWO_PI) * w))
        bounds.setHigh(3, float((s4[3] + TWO_PI) * w))
        space.setBounds(bounds)
        si = ob.SpaceInformation(space)
        si.setStateValidityChecker(checker.state_ok)
        mv = _MotionValidator(si, checker)
        si.setMotionValidator(mv)
        si.setup()
        ompl_start, ompl_goal = space.allocState(), space.allocState()
        for i in range(3):
            ompl_start[i] = float(s4[i])
            ompl_goal[i] = float(g4[i])
        ompl_start[3] = float(s4[3] * w)
        ompl_goal[3] = float(g4[3] * w)
        pdef = ob.ProblemDefinition(si)
        pdef.setStartAndGoalStates(ompl_start, ompl_goal, cfg.goal_tolerance_m)

        algo = cfg.algorithm
        single = algo != "refine_rrt"
        if algo in ("refine_rrt", "rrtconnect"):
            planner = og.RRTConnect(si)
        else:
            pdef.setOptimizationObjective(_SeedObjective(si, grid, self.map, cfg) if cfg.ompl_objective == "seed"
                                          else ob.PathLengthOptimizationObjective(si))
            planner = {"rrtstar": og.RRTstar, "informed_rrtstar": og.InformedRRTstar,
                       "bitstar": og.BITstar}[algo](si)
        if cfg.range_m > 0 and hasattr(planner, "setRange"):
            planner.setRange(cfg.range_m)
        planner.setProblemDefinition(pdef)
        planner.setup()
        simplifier = og.PathSimplifier(si)
        preempted = [False]

        yield_every = [0]

        def terminate() -> bool:
            # called by OMPL once per planner step: also let other Python threads (the companion's event
            # loop, when planning runs in a worker thread) take the GIL now and then
            yield_every[0] += 1
            if yield_every[0] % 16 == 0:
                time.sleep(0)
            if stop():
                preempted[0] = True
                return True
            return clock() >= deadline

        steps = [0, cfg.solve_steps]  # steps taken in this solve, the cap (0 = none)
        variants = self.variants()
        vgrids: list = [grid] + [None] * (len(variants) - 1)   # the others are built when first used
        vspecial: list = [checker.special] + [None] * (len(variants) - 1)
        vcaps = [cfg.solve_steps] * len(variants)
        vfails = [0] * len(variants)
        active = list(range(len(variants)))

        def terminate_solve() -> bool:
            steps[0] += 1
            return terminate() or (steps[1] > 0 and steps[0] > steps[1])

        ptc = ob.PlannerTerminationCondition(terminate)
        ptc_solve = ob.PlannerTerminationCondition(terminate_solve)
        best: np.ndarray | None = None
        best_cost = CostBreakdown()
        approx: np.ndarray | None = None
        history: list[float] = []
        time_to_first = math.nan
        iterations = 0
        improved_at = [0]   # iteration of the last improvement
        stalled = False
        rejected = 0
        last_reason = ""

        def consider(arr: np.ndarray) -> None:
            nonlocal best, best_cost, time_to_first, rejected, last_reason
            c = self._cost(arr, grid)
            if best is not None and not c.total < best_cost.total:
                return   # no better: not worth the dense re-check
            ok, why, _ = verify_path(arr, self.map, cfg, horizon)
            if not ok:
                rejected += 1
                last_reason = why
                return
            if math.isnan(time_to_first):
                time_to_first = clock() - t0
            best, best_cost = arr, c
            history.append(c.total)
            improved_at[0] = iterations

        for arr in candidates:
            consider(arr)
        guide_pending = [algo == "refine_rrt" and cfg.guide_max_expansions > 0]

        def run_guide() -> None:
            # a grid search on the seed's cost: one more candidate, found in milliseconds where uniform
            # sampling must find a narrow passage by chance (planner.guide)
            guide_pending[0] = False
            if best is not None or stop():
                return
            checker.use(grid, vspecial[0])
            gr = guide_path(grid, checker, s4, g4, w_length=cfg.weights.length, w_obstacle=cfg.weights.obstacle,
                            obstacle_range_m=cfg.obstacle_range_m, max_climb_rad=cfg.max_climb_angle_rad,
                            max_expansions=cfg.guide_max_expansions, stop=lambda: stop() or clock() >= deadline)
            if gr.path is not None:
                consider(gr.path)
                if best is not None and not (best_cost.total < threshold):
                    consider(self._refine(best, checker, grid, rng, deadline, clock, stop))

        if guide_pending[0] and cfg.guide_after_steps == 0:
            run_guide()

        while not (best is not None and (best_cost.total < threshold or single)):
            if terminate() or (max_it and iterations >= max_it):
                break
            if (cfg.stall_iterations and best is not None and max_iterations is None
                    and iterations - improved_at[0] >= cfg.stall_iterations):
                stalled = True
                break
            planner.clear()
            pdef.clearSolutionPaths()
            vi = 0
            if single and algo != "rrtconnect":
                # an optimizing planner: stop at its first exact solution (to time it), then resume it
                first = ob.PlannerTerminationCondition(lambda: terminate() or pdef.hasExactSolution())
                if hasattr(planner, "setStopOnSolnImprovement"):
                    planner.setStopOnSolnImprovement(True)   # BIT*: return at its first solution
                status = planner.solve(first)
                if hasattr(planner, "setStopOnSolnImprovement"):
                    planner.setStopOnSolnImprovement(False)
                if status.getStatus() == ob.PlannerStatus.EXACT_SOLUTION:
                    arr0 = self._to_array(pdef.getSolutionPath(), w)
                    good = verify_path(arr0, self.map, cfg, horizon)[0]
                    if math.isnan(time_to_first) and good:
                        time_to_first = clock() - t0
                    if not terminate() and not (good and self._cost(arr0, grid).total < threshold):
                        first_path = og.PathGeometric(pdef.getSolutionPath())
                        pdef.clearSolutionPaths()
                        status = planner.solve(ptc)
                        if not pdef.hasExactSolution():
                            pdef.addSolutionPath(first_path)
            elif single:
                status = planner.solve(ptc)
            else:
                # the configured search alone until there is a path; then alternate with the others
                vi = 0 if best is None else active[iterations % len(active)]
                if vgrids[vi] is None:
                    vgrids[vi] = self.grid(variants[vi])
                    vspecial[vi] = special_for(vgrids[vi])
                checker.use(vgrids[vi], vspecial[vi])
                first_try = guide_pending[0] and best is None
                steps[0], steps[1] = 0, (min(vcaps[vi], cfg.guide_after_steps) if first_try else vcaps[vi])
                status = planner.solve(ptc_solve)
                found = status.getStatus() == ob.PlannerStatus.EXACT_SOLUTION
                if not first_try:
                    vcaps[vi] = cfg.solve_steps if found else vcaps[vi] * 2
                vfails[vi] = 0 if found else vfails[vi] + 1
                if first_try and not found:
                    iterations += 1
                    run_guide()     # a short RRT solve found nothing: search the grid
                    continue
                if vi > 0 and vfails[vi] >= 3 and len(active) > 1:
                    active.remove(vi)   # an extra search that keeps failing (e.g. a narrow start) is dropped
            iterations += 1
            st = status.getStatus()
            if st == ob.PlannerStatus.EXACT_SOLUTION or st == ob.PlannerStatus.APPROXIMATE_SOLUTION:
                path = pdef.getSolutionPath()
                if algo == "refine_rrt" and best is None and st == ob.PlannerStatus.EXACT_SOLUTION:
                    raw = self._to_array(path, w)
                    if np.linalg.norm(raw[-1, :3] - g4[:3]) <= cfg.goal_tolerance_m + 1e-9:
                        raw[-1] = g4
                        consider(raw)   # the first answer as soon as there is one; refined below
                if cfg.simplify and algo in ("refine_rrt", "rrtconnect"):
                    simplifier.simplify(path, ptc, True) if algo == "refine_rrt" else simplifier.simplifyMax(path)
                arr = self._to_array(path, w)
                exact = bool(pdef.hasExactSolution()) and st == ob.PlannerStatus.EXACT_SOLUTION
                if exact and np.linalg.norm(arr[-1, :3] - g4[:3]) > cfg.goal_tolerance_m + 1e-9:
                    exact = False
                if exact:
                    arr[-1] = g4
                    consider(arr)
                    if algo == "refine_rrt":
                        consider(self._refine(arr, checker, grid, rng, deadline, clock, stop))
                elif approx is None and verify_path(arr, self.map, cfg, horizon)[0]:
                    approx = arr
            elif st in (ob.PlannerStatus.INVALID_START, ob.PlannerStatus.INVALID_GOAL):
                if single or vi == 0:
                    which = "start" if st == ob.PlannerStatus.INVALID_START else "goal"
                    return fail(PlanStatus.START_INVALID if which == "start" else PlanStatus.GOAL_INVALID,
                                f"{which}: OMPL found it invalid on the planning grid")
                if vi in active and len(active) > 1:
                    active.remove(vi)
            if single:
                break

        elapsed = clock() - t0
        if best is None and approx is not None and not (preempted[0] or stop()):
            best, status_out, msg = approx, PlanStatus.APPROXIMATE, "only an approximate path was found"
            best_cost = self._cost(best, grid)
            history.append(best_cost.total)
        elif best is None:
            if preempted[0] or stop():
                status_out, msg = PlanStatus.PREEMPTED, "stopped by the caller before a path was found"
            elif rejected:
                status_out, msg = PlanStatus.NO_PATH, f"candidate paths failed the dense re-check: {last_reason}"
            elif max_it and iterations >= max_it and clock() < deadline:
                status_out, msg = PlanStatus.NO_PATH, f"no path in {iterations} RRT solves"
            else:
                status_out, msg = PlanStatus.TIMEOUT, f"no path within {timeout_s:.3f} s ({iterations} solves)"
            return PlanResult(status=status_out, iterations=iterations, elapsed_s=elapsed, message=msg,
                              horizon_m=horizon_m)
        else:
            status_out = PlanStatus.SOLVED
            msg = (f"cost {best_cost.total:.2f} after {iterations} solves"
                   + (" (below threshold)" if best_cost.total < threshold else "")
                   + (f" (no better path in {cfg.stall_iterations} solves)" if stalled else ""))
        pts, segs, min_c = self._segments(best)
        path = tuple(Pose4D(float(p[0]), float(p[1]), float(p[2]), wrap_pi(float(p[3]))) for p in pts)
        return PlanResult(status=status_out, path=path, segments=segs, cost=best_cost, iterations=iterations,
                          time_to_first_s=time_to_first if not math.isnan(time_to_first) else elapsed,
                          elapsed_s=elapsed, min_clearance_m=min_c, cost_history=tuple(history), message=msg,
                          horizon_m=horizon_m)

    # ---- helpers -------------------------------------------------------------------------------------
    @staticmethod
    def _to_array(path, w: float) -> np.ndarray:
        n = path.getStateCount()
        out = np.empty((n, 4))
        for i in range(n):
            s = path.getState(i)
            out[i] = (s[0], s[1], s[2], s[3] / w)
        return out

    def _cost(self, arr: np.ndarray, grid: ClearanceGrid) -> CostBreakdown:
        unk = self.map.unknown_mask if self.config.unknown == "penalise" else (lambda d: np.zeros(len(d), bool))
        return path_cost(arr, grid.clearance_points, unk, self.config)

    def _refine(self, arr: np.ndarray, checker: _Checker, grid: ClearanceGrid, rng: np.random.Generator,
                deadline: float, clock, stop) -> np.ndarray:
        """Cost-aware local refinement: yaw smoothing, shortcuts between random waypoints, perturbation of
        single waypoints away from obstacles.  Accepts only valid changes that lower c(path)."""
        cfg = self.config
        best = arr.copy()
        cost = self._cost(best, grid).total
        # yaw: interpolate between start and goal yaw by arc length (the least total yaw change)
        if len(best) > 2:
            cand = best.copy()
            seg = np.linalg.norm(np.diff(cand[:, :3], axis=0), axis=1)
            s = np.concatenate([[0.0], np.cumsum(seg)])
            if s[-1] > 0:
                cand[:, 3] = cand[0, 3] + (cand[-1, 3] - cand[0, 3]) * s / s[-1]
                if all(checker.motion_ok(a, b) for a, b in zip(cand[:-1], cand[1:])):
                    c = self._cost(cand, grid).total
                    if c < cost:
                        best, cost = cand, c
        sigma = max(grid.res, cfg.obstacle_range_m / 3)
        for _ in range(cfg.refine_passes):
            if clock() >= deadline or stop():
                break
            n = len(best)
            if n <= 2:
                break
            if rng.random() < 0.5:
                i = int(rng.integers(0, n - 2))
                j = int(rng.integers(i + 2, n))
                if not checker.motion_ok(best[i], best[j]):
                    continue
                cand = np.concatenate([best[: i + 1], best[j:]])
            else:
                k = int(rng.integers(1, n - 1))
                q = best[k].copy()
                q[:3] += rng.normal(0.0, sigma, 3)
                q[3] += rng.normal(0.0, 0.1)
                if not (checker.motion_ok(best[k - 1], q) and checker.motion_ok(q, best[k + 1])):
                    continue
                cand = best.copy()
                cand[k] = q
            c = self._cost(cand, grid).total
            if c < cost:
                best, cost = cand, c
        return best

    def _segments(self, arr: np.ndarray) -> tuple[np.ndarray, tuple[SegmentConstraints, ...], float]:
        """Per-segment constraints from the dense clearance (from the vehicle's body), splitting a segment
        where its band changes (so the controller can fly faster away from surfaces).  Split points lie on
        the segment: the geometry, and so the cost, do not change."""
        cfg = self.config
        bands = cfg.speed_bands
        below = np.array([b.below_clearance_m for b in bands])
        out_pts = [arr[0]]
        out = []
        min_all = math.inf
        min_piece = 0.5
        step = min(0.05, cfg.check_step_m)
        pieces = [densify(np.stack([a[:3], b[:3]]), step) for a, b in zip(arr[:-1], arr[1:])]
        if pieces:
            allp = np.concatenate([pc[0] for pc in pieces])
            all_c = np.asarray(self.map.clearance_m(allp), dtype=float) - cfg.body_radius_m   # from the body
            all_u = np.asarray(self.map.unknown_mask(allp), dtype=bool)
        off = 0
        for (a, b), (d, ds) in zip(zip(arr[:-1], arr[1:]), pieces):
            clr, unk = all_c[off:off + len(d)], all_u[off:off + len(d)]
            off += len(d)
            min_all = min(min_all, float(clr.min()))
            band = np.searchsorted(below, clr, side="right")   # first band with clr < below
            band = np.minimum(band, len(bands) - 1)
            # point-pair band = the stricter of its two ends
            pb = np.minimum(band[:-1], band[1:])
            seg_len = np.linalg.norm(np.diff(d, axis=0), axis=1)
            runs = []  # [band, i0, i1] over pair indices
            for i, v in enumerate(pb):
                if runs and runs[-1][0] == v:
                    runs[-1][2] = i + 1
                else:
                    runs.append([int(v), i, i + 1])
            merged = True
            while merged and len(runs) > 1:
                merged = False
                for r_i, r in enumerate(runs):
                    if seg_len[r[1]:r[2]].sum() < min_piece:
                        nb = [x for x in (r_i - 1, r_i + 1) if 0 <= x < len(runs)]
                        t = min(nb, key=lambda x: runs[x][0])
                        lo_i, hi_i = min(r_i, t), max(r_i, t)
                        runs[lo_i] = [min(runs[lo_i][0], runs[hi_i][0]), runs[lo_i][1], runs[hi_i][2]]
                        del runs[hi_i]
                        merged = True
                        break
            total = float(seg_len.sum()) or 1.0
            acc = np.concatenate([[0.0], np.cumsum(seg_len)])
            for k, (_bnd, i0, i1) in enumerate(runs):
                end = b if k == len(runs) - 1 else np.concatenate([d[i1], [a[3] + (b[3] - a[3]) * acc[i1] / total]])
                piece_clr = float(clr[i0:i1 + 1].min())
                piece_unk = float((unk[i0:i1 + 1] * ds[i0:i1 + 1]).sum())
                band_k = bands[min(int(np.searchsorted(below, piece_clr, side="right")), len(bands) - 1)]
                out.append(SegmentConstraints(max_speed_m_s=band_k.max_speed_m_s, min_clearance_m=piece_clr,
                                              e_max_m=band_k.e_max_m, in_unknown_m=piece_unk))
                out_pts.append(np.asarray(end, dtype=float))
        if len(arr) == 1:
            min_all = float(self.map.clearance_m(arr[:1, :3])[0]) - cfg.body_radius_m
        return np.array(out_pts), tuple(out), min_all
