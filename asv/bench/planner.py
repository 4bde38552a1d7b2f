"""``asv bench planner``: Refine_RRT against OMPL's plain RRTConnect + simplify and an OMPL optimal planner,
and the replan stage against a naive stop-and-plan.

For: choosing the planner's default algorithm and showing the targets (first-solution p95 <= 30 ms in every
world, the narrow passage included; success >= 99 % where a path exists; our cost at 200 ms no worse than
either baseline at 1000 ms; the replan stage's time).
Consumes: fixed, seeded worlds built here (random boxes and pillars at three densities, two narrow
passages, the plant world, two with a block of unknown space), planned on with ``planner.worldmap.SdfMap``
over the world's exact signed distance; for the replan stage the plant's prior in the mapper's
``OccupancyMap``, into which pillars appear on the path being flown.
Produces: ``Figure`` rows per method and world: success rate, time to first solution p50/p95 (warm
clearance grid), cost after 50 / 200 / 1000 ms, min clearance; the one-off grid preparation time; and
``replan_*`` / ``naive_*`` p50 / p95 / max: from the obstacle in the map to a new path.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass

import numpy as np

from asv.bench.report import Figure, percentile
from companion.config import load_config
from asv_common.resources import config_path
from asv_common.world import GeoOrigin, World, WorldObject, load_world
from planner.config import PlannerConfig
from planner.rrt import RefineRRT
from planner.types import Pose4D
from planner.worldmap import SdfMap, box_unknown



@dataclass(frozen=True, slots=True)
class BenchWorld:
    name: str
    world: World
    queries: tuple[tuple[Pose4D, Pose4D], ...]
    unknown_box: tuple[tuple[float, float, float], tuple[float, float, float]] | None = None

    def map(self) -> SdfMap:
        unk = box_unknown(*self.unknown_box) if self.unknown_box else None
        return SdfMap(self.world.signed_distance_m, self.world.bounds_min_ned_m, self.world.bounds_max_ned_m,
                      0.1, unknown=unk)


def random_world(seed: int, n_boxes: int, n_pillars: int, size_m=(20.0, 20.0, 8.0)) -> World:
    """Boxes and vertical pillars scattered in a size_m volume (north, east from 0; down from -size to 0)."""
    rng = np.random.default_rng(seed)
    sx, sy, sz = size_m
    objs = []
    for i in range(n_boxes):
        size = rng.uniform([0.5, 0.5, 0.5], [3.0, 3.0, min(4.0, sz)])
        c = rng.uniform([3.0, 0.0, -sz], [sx - 3.0, sy, 0.0])
        objs.append(WorldObject(name=f"box{i}", type="box", center_ned_m=tuple(c), size_m=tuple(size),
                                yaw_rad=float(rng.uniform(-math.pi, math.pi))))
    for i in range(n_pillars):
        c = rng.uniform([3.0, 0.0], [sx - 3.0, sy])
        objs.append(WorldObject(name=f"pillar{i}", type="cylinder", center_ned_m=(float(c[0]), float(c[1]), -sz / 2),
                                radius_m=float(rng.uniform(0.2, 0.6)), height_m=sz))
    return World(name=f"random{seed}", origin=GeoOrigin(0, 0, 0), bounds_min_ned_m=(0.0, 0.0, -sz),
                 bounds_max_ned_m=(sx, sy, 0.0), objects=tuple(objs))


def narrow_passage_world(gap_m: float = 2.2) -> World:
    """A wall across the whole volume at north = 10 m with one square window of side gap_m."""
    sy, sz = 20.0, 8.0
    gy, gz = 10.0, -4.0
    h = gap_m / 2
    t = 0.4
    objs = (
        WorldObject("w_left", "box", (10.0, (gy - h) / 2, -sz / 2), (t, gy - h, sz)),
        WorldObject("w_right", "box", (10.0, (gy + h + sy) / 2, -sz / 2), (t, sy - gy - h, sz)),
        WorldObject("w_top", "box", (10.0, gy, (-sz + gz - h) / 2), (t, gap_m, (gz - h) + sz)),
        WorldObject("w_bottom", "box", (10.0, gy, (gz + h) / 2), (t, gap_m, -(gz + h))),
    )
    return World(name="narrow", origin=GeoOrigin(0, 0, 0), bounds_min_ned_m=(0.0, 0.0, -sz),
                 bounds_max_ned_m=(20.0, sy, 0.0), objects=objs)


def _queries(world: World, rng: np.random.Generator, n: int, r: float, lo_n=(1.0, 19.0)) -> tuple:
    """n start/goal pairs: start near north = lo_n[0], goal near north = lo_n[1], both with clearance."""
    out = []
    b0, b1 = np.asarray(world.bounds_min_ned_m), np.asarray(world.bounds_max_ned_m)
    tries = 0
    while len(out) < n and tries < 10000:
        tries += 1
        s = np.array([lo_n[0], rng.uniform(b0[1] + 1, b1[1] - 1), rng.uniform(b0[2] + 1, -1.0)])
        g = np.array([lo_n[1], rng.uniform(b0[1] + 1, b1[1] - 1), rng.uniform(b0[2] + 1, -1.0)])
        d = world.signed_distance_m(np.stack([s, g]))
        if np.all(d > r + 0.5):
            out.append((Pose4D(*s, float(rng.uniform(-math.pi, math.pi))),
                        Pose4D(*g, float(rng.uniform(-math.pi, math.pi)))))
    return tuple(out)


def bench_worlds(n_queries: int = 3, r: float = 0.5) -> list[BenchWorld]:
    rng = np.random.default_rng(7)
    worlds = []
    for label, nb, npil in (("sparse", 6, 6), ("medium", 14, 12), ("dense", 24, 20)):
        w = random_world({"sparse": 11, "medium": 12, "dense": 13}[label], nb, npil)
        worlds.append(BenchWorld(f"boxes_{label}", w, _queries(w, rng, n_queries, r)))
    nw = narrow_passage_world()
    worlds.append(BenchWorld("narrow_passage", nw, _queries(nw, rng, n_queries, r)))
    # the same wall with a wider window: the free tube for the vehicle's centre (window - 2 x (body radius
    # + clearance)) is 1.2 m wide, as the 2.2 m window's was before clearance counted the body
    nw2 = narrow_passage_world(2.8)
    worlds.append(BenchWorld("narrow_passage_2.8", nw2, _queries(nw2, rng, n_queries, r)))
    plant = load_world(config_path("worlds", "plant.yaml"))
    pq = (
        (Pose4D(0.0, 0.0, -3.0, 0.0), Pose4D(18.0, 2.0, -3.0, 0.0)),         # to the wall, past the pallets
        (Pose4D(0.0, -8.0, -2.0, 0.0), Pose4D(22.0, -8.0, -4.0, math.pi)),   # under/through the pipe rack
        (Pose4D(8.0, 6.0, -3.0, 1.57), Pose4D(30.0, 10.0, -6.0, -1.57)),     # round the tank, behind the wall
    )
    worlds.append(BenchWorld("plant", plant, pq[:max(1, n_queries)]))
    # the same medium world and the plant with a block of never-observed space in the way
    wm = worlds[1]
    worlds.append(BenchWorld("boxes_medium+unknown", wm.world, wm.queries, ((8.0, 5.0, -8.0), (12.0, 15.0, 0.0))))
    worlds.append(BenchWorld("plant+unknown", plant, pq[:max(1, n_queries)], ((10.0, -6.0, -8.0), (14.0, 6.0, 0.0))))
    return worlds


METHODS = {
    "refine_rrt": dict(algorithm="refine_rrt"),
    "refine_rrt(no guide)": dict(algorithm="refine_rrt", guide_max_expansions=0),   # the RRT solves alone
    "rrtconnect+simplify": dict(algorithm="rrtconnect", range_m=0.0),   # plain: OMPL's own defaults
    "bitstar": dict(algorithm="bitstar"),
    "bitstar(length)": dict(algorithm="bitstar", ompl_objective="length"),
}
DEFAULT_METHODS = ("refine_rrt", "refine_rrt(no guide)", "rrtconnect+simplify", "bitstar")


def add_arguments(parser) -> None:
    parser.add_argument("--trials", type=int, default=3, help="seeds per query (default 3)")
    parser.add_argument("--queries", type=int, default=2, help="start/goal pairs per world (default 2)")
    parser.add_argument("--methods", default=",".join(DEFAULT_METHODS),
                        help=f"comma list of {', '.join(METHODS)} (default: {', '.join(DEFAULT_METHODS)})")
    parser.add_argument("--worlds", default="", help="comma list of world names (default all)")
    parser.add_argument("--unknown", default="penalise", choices=("forbid", "penalise"),
                        help="unknown-space mode for the worlds with unknown space")
    parser.add_argument("--clock", default="wall", choices=("wall", "cpu"),
                        help="clock for budgets and timings: wall (default) or this process's CPU time "
                             "(steadier on a shared machine)")
    parser.add_argument("--body-radius-m", type=float, default=None,
                        help="the vehicle's body radius for the planner (default: configs/companion.yaml's; 0 = a "
                             "point keeping min_clearance_m, as clearance was counted before the body was)")
    parser.add_argument("--replan-trials", type=int, default=12,
                        help="pop-up obstacles for the replan stage (default 12; 0 = skip it)")


def run(args) -> list[Figure]:
    base = load_config(None).planner          # the companion's shipped planner settings
    if getattr(args, "body_radius_m", None) is not None:
        base = base.with_(body_radius_m=float(args.body_radius_m))
    worlds = bench_worlds(args.queries, base.min_clearance_m)
    if args.worlds:
        keep = set(args.worlds.split(","))
        worlds = [w for w in worlds if w.name in keep]
    methods = [m for m in args.methods.split(",") if m in METHODS]
    clock = time.process_time if args.clock == "cpu" else time.perf_counter
    budgets = (0.05, 0.2, 1.0)
    figs: list[Figure] = []
    agg: dict[str, dict[str, list]] = {m: {"first": [], "ok": [], "n": [], "c200": [], "c1000": []} for m in methods}
    for bw in worlds:
        cmap = bw.map()
        cfg0 = base.with_(unknown=args.unknown) if bw.unknown_box else base
        # what a caller sees with a fresh planner: grid set-up and lazy fills inside the first plan
        s0, g0 = bw.queries[0]
        cold = RefineRRT(cmap, cfg0).plan(s0, g0, timeout_s=10.0, threshold=math.inf, seed=0, clock=clock)
        figs.append(Figure("first_plan_cold", cold.elapsed_s * 1e3, "ms",
                           {"world": bw.name, "method": "refine_rrt", "solved": cold.status.value}))
        cache: dict = {}
        t = time.perf_counter()
        warm = RefineRRT(cmap, cfg0, grid_cache=cache)
        g = warm.grid()
        figs.append(Figure("grid_setup", time.perf_counter() - t, "s", {"world": bw.name, "method": "all",
                                                                        "cells": int(g.nx * g.ny * g.nz)}))
        t = time.perf_counter()
        blocks = warm.prepare()
        figs.append(Figure("grid_fill_all", time.perf_counter() - t, "s", {"world": bw.name, "method": "all",
                                                                           "cells": blocks * g.B ** 3}))
        for m in methods:
            cfg = cfg0.with_(**METHODS[m])
            pl = RefineRRT(cmap, cfg, grid_cache=cache)
            firsts, oks, costs, clear = [], 0, {b: [] for b in budgets}, []
            n = 0
            for qi, (s, goal) in enumerate(bw.queries):
                for trial in range(args.trials):
                    seed = 1000 * qi + trial
                    for b in budgets:
                        r = pl.plan(s, goal, timeout_s=b, seed=seed, clock=clock)
                        costs[b].append(r.cost.total if r.status.has_path and r.status.name == "SOLVED" else math.inf)
                        if b == budgets[-1]:
                            n += 1
                            if r.status.name == "SOLVED":
                                oks += 1
                                firsts.append(r.time_to_first_s)
                                clear.append(r.min_clearance_m)
            ctx = {"world": bw.name, "method": m}
            figs.append(Figure("success_rate", 100.0 * oks / max(n, 1), "%", {**ctx, "runs": n}))
            figs.append(Figure("first_solution_p50", percentile(firsts, 50) * 1e3, "ms", ctx))
            figs.append(Figure("first_solution_p95", percentile(firsts, 95) * 1e3, "ms", ctx))
            for b in budgets:
                fin = [c for c in costs[b] if math.isfinite(c)]
                figs.append(Figure(f"cost_at_{int(b * 1000)}ms", float(np.median(fin)) if fin else math.nan, "",
                                   {**ctx, "solved": f"{len(fin)}/{len(costs[b])}"}))
            figs.append(Figure("min_clearance", min(clear) if clear else math.nan, "m", ctx))
            a = agg[m]
            a["first"] += firsts
            a["ok"].append(oks)
            a["n"].append(n)
            a["c200"] += costs[0.2]
            a["c1000"] += costs[1.0]
    for m in methods:
        a = agg[m]
        ctx = {"world": "ALL", "method": m}
        figs.append(Figure("success_rate", 100.0 * sum(a["ok"]) / max(sum(a["n"]), 1), "%", ctx))
        figs.append(Figure("first_solution_p95", percentile(a["first"], 95) * 1e3, "ms", ctx))
    if "refine_rrt" in methods and worlds:
        figs += _loop_lateness(worlds[min(2, len(worlds) - 1)], base)
    if args.replan_trials > 0:
        figs += replan_stage(base, clock, args.replan_trials)
    # our cost at 200 ms vs each baseline at 1000 ms, query by query (median ratio; < 1 = we are cheaper)
    if "refine_rrt" in agg:
        ours = np.array(agg["refine_rrt"]["c200"])
        for m in methods:
            if m == "refine_rrt":
                continue
            theirs = np.array(agg[m]["c1000"])
            both = np.isfinite(ours) & np.isfinite(theirs)
            ratio = float(np.median(ours[both] / theirs[both])) if both.any() else math.nan
            worse = int(np.sum(ours[both] > theirs[both] * 1.0001))
            figs.append(Figure("cost_ratio_ours200_vs_1000", ratio, "x",
                               {"world": "ALL", "method": f"refine_rrt vs {m}",
                                "worse_runs": f"{worse}/{int(both.sum())}"}))
    return figs


def replan_stage(cfg: PlannerConfig, clock, trials: int, seed: int = 5) -> list[Figure]:
    """From an obstacle in the map to a new path, for a vehicle flying a planned path through the plant.

    Each trial: the path from a start to a goal planned on the plant's prior (the mapper's OccupancyMap,
    free space known); the vehicle part-way along it at 1 m/s (cont1-like braking 1.96 m/s², jerk 10 m/s³,
    latency 0.2 s); a pillar appears on the path 4–8 m ahead (cells set occupied: a new map version).
    Timed from that moment:
    - ours: the decision (the first point of the remaining path that lost its clearance, on the map), then
      Algorithm 3 (``planner.replan.replan``) from the deviation waypoint with the planner kept for the map
      (its grids brought up to date from the map's change record), the budget t_rp from the measured
      first-solution times of the replans before (the vehicle flies on meanwhile: the new path is
      committed when Refine_RRT returns, below the threshold or at t_rp; ``replan_first_path`` is when
      the first valid one existed).
    - naive: stop, then plan from scratch: a new planner (no cached grids) from the stopping point to the
      goal, the first valid path; its total adds the time the stop takes (v/a + a/j + latency).
    """
    from mapper.config import MapperConfig
    from mapper.prior import map_from_world
    from mapper.types import PriorFreeSpace
    from planner.horizon import StartState
    from planner.replan import dense_path, remaining_path, replan
    from planner.segments import stopping_distance_m

    world = load_world(config_path("worlds", "plant.yaml")).known_only()
    mcfg = MapperConfig(prior_free_space=PriorFreeSpace.FREE)
    rng = np.random.default_rng(seed)
    speed, decel, jerk, latency = 1.0, 1.96133, 10.0, cfg.monitor_latency_s
    d_b = stopping_distance_m(speed, decel, jerk, latency)
    t_stop = latency + speed / decel + decel / jerk
    queries = ((Pose4D(0.0, 0.0, -3.0, 0.0), Pose4D(18.0, 2.0, -3.0, 0.0)),
               (Pose4D(0.0, -8.0, -2.0, 0.0), Pose4D(22.0, -8.0, -4.0, math.pi)),
               (Pose4D(-5.0, 15.0, -5.0, 0.0), Pose4D(30.0, 15.0, -5.0, 0.0)))
    ours, ours_first, naive_plan, naive_total, history = [], [], [], [], []
    ok_ours = ok_naive = n = 0
    for t in range(trials):
        s, g = queries[t % len(queries)]
        cmap = map_from_world(world, mcfg)
        planner = RefineRRT(cmap, cfg)
        base = planner.plan(s, g, timeout_s=2.0, seed=100 + t, threshold=math.inf, clock=clock)
        if not base.ok:
            continue
        if not history:   # planning times seen so far: a plan on the kept planner (warm grids)
            history.append(planner.plan(s, g, timeout_s=2.0, seed=150 + t, threshold=math.inf,
                                        clock=clock).time_to_first_s)
        path = list(base.path)
        pts, arc = dense_path(path, 0.05)
        L = float(arc[-1])
        s_vehicle = float(rng.uniform(0.15, 0.35)) * L
        s_obs = min(L - 2.0, s_vehicle + float(rng.uniform(4.0, 8.0)))
        if s_obs - s_vehicle < 3.0:
            continue
        here_p = pts[int(np.searchsorted(arc, s_vehicle))]
        obs_p = pts[int(np.searchsorted(arc, s_obs))]
        seg = pts[min(len(pts) - 1, int(np.searchsorted(arc, s_vehicle)) + 1)] - here_p
        u = seg / max(float(np.linalg.norm(seg)), 1e-9)
        here = Pose4D(*here_p, 0.0)
        planner.grid()                                # the planner was planning on this map version
        # the pillar appears (a new map version); the clock starts
        r = 0.4
        g3 = np.stack(np.meshgrid(*[np.arange(c - r - 0.1, c + r + 0.1, 0.05) for c in obs_p[:2]],
                                  np.arange(-8.0, 0.0, 0.05), indexing="ij"), -1).reshape(-1, 3)
        g3 = g3[np.hypot(g3[:, 0] - obs_p[0], g3[:, 1] - obs_p[1]) <= r]
        flat, inside = cmap._flat_index(g3)
        cmap.set_values(np.unique(flat[inside]), 3.0)
        n += 1
        t0 = clock()
        rem = remaining_path(path, here.pos_ned_m)
        dp, ds = dense_path(rem, 0.1)
        blocked = np.asarray(cmap.clearance_m(dp)) < cfg.centre_clearance_m
        if not blocked.any():
            continue
        k = int(np.argmax(blocked))
        t_ttc = float(ds[k]) / speed
        res = replan(planner, g, path, tuple(dp[k]), t_ttc, q_c=here, speed_m_s=speed, brake_distance_m=d_b,
                     clock=clock, seed=200 + t, start_state=StartState(tuple(u * speed), decel, jerk, latency),
                     history_s=history[-8:])
        if res.status.has_path:
            ok_ours += 1
            ours.append(clock() - t0)
            ours_first.append(res.plan.time_to_first_s)
            history.append(res.plan.time_to_first_s)
        # naive: stop, then plan from scratch from where the vehicle stops
        t1 = clock()
        stop_p = here_p + u * d_b
        fresh = RefineRRT(cmap, cfg).plan(Pose4D(*stop_p, 0.0), g, timeout_s=2.0, seed=300 + t,
                                          threshold=math.inf, clock=clock)
        dt_plan = clock() - t1
        if fresh.ok:
            ok_naive += 1
            naive_plan.append(dt_plan)
            naive_total.append(t_stop + dt_plan)
    out = []
    ctx = {"world": "plant+pillar", "runs": n}
    for name, vals, method in (("replan_total", ours, "algorithm3 (kept planner)"),
                               ("replan_first_path", ours_first, "algorithm3 (kept planner)"),
                               ("naive_plan", naive_plan, "stop + plan from scratch"),
                               ("naive_total", naive_total, "stop + plan from scratch (with the stop)")):
        for q, tag in ((50, "p50"), (95, "p95"), (100, "max")):
            out.append(Figure(f"{name}_{tag}", percentile(vals, q) * 1e3, "ms", {**ctx, "method": method}))
    out.append(Figure("replan_success", 100.0 * ok_ours / max(n, 1), "%", {**ctx, "method": "algorithm3"}))
    out.append(Figure("naive_success", 100.0 * ok_naive / max(n, 1), "%", {**ctx, "method": "naive"}))
    return out


def _loop_lateness(bw: BenchWorld, cfg: PlannerConfig) -> list[Figure]:
    """How late a 20 ms asyncio tick runs while Refine_RRT plans in a worker thread (the companion's
    set-up: planning shares the GIL with the event loop that streams setpoints), against idle."""
    import asyncio

    pl = RefineRRT(bw.map(), cfg)
    pl.prepare()
    s, g = bw.queries[0]

    async def ticker(lat, stop):
        while not stop.is_set():
            t = time.perf_counter()
            await asyncio.sleep(0.02)
            lat.append(time.perf_counter() - t - 0.02)

    async def main():
        out = {}
        for mode in ("idle", "planning"):
            lat, stop = [], asyncio.Event()
            task = asyncio.create_task(ticker(lat, stop))
            if mode == "planning":
                for i in range(3):
                    await asyncio.to_thread(pl.plan, s, g, timeout_s=0.7, seed=i, threshold=0.0)
            else:
                await asyncio.sleep(2.0)
            stop.set()
            await task
            out[mode] = lat
        return out

    res = asyncio.run(main())
    return [Figure("loop_tick_late_p99", percentile(v, 99) * 1e3, "ms",
                   {"world": bw.name, "method": f"refine_rrt ({k})"})
            for k, v in res.items()]
