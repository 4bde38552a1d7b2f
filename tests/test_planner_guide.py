"""The A* guide over the planner's lookup grid (planner/guide.py): its paths are valid on the map itself,
it finds the narrow passage, and it stops when asked."""

from __future__ import annotations


import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st

from asv.bench.planner import narrow_passage_world, random_world
from asv_common.world import GeoOrigin, World, WorldObject
from planner.config import PlannerConfig
from planner.cost import verify_path
from planner.guide import GuideStatus, guide_path
from planner.rrt import RefineRRT, _Checker
from planner.types import PlanStatus, Pose4D
from planner.worldmap import SdfMap

CFG = PlannerConfig()


def sdf_map(w: World) -> SdfMap:
    return SdfMap(w.signed_distance_m, w.bounds_min_ned_m, w.bounds_max_ned_m, 0.1)


def run_guide(cmap, s, g, cfg=CFG, **kw):
    planner = RefineRRT(cmap, cfg)
    grid = planner.grid()
    checker = _Checker(grid, cmap, cfg, [])
    return guide_path(grid, checker, np.asarray(s, float), np.asarray(g, float), w_length=cfg.weights.length,
                      w_obstacle=cfg.weights.obstacle, obstacle_range_m=cfg.obstacle_range_m,
                      max_climb_rad=cfg.max_climb_angle_rad, **kw)


def test_the_guide_finds_the_window_in_the_wall():
    w = narrow_passage_world(2.2)                   # a 0.6 m tube for the centre of a 0.3 m body + 0.5 m
    cmap = sdf_map(w)
    r = run_guide(cmap, (2.0, 4.0, -2.0, 0.0), (18.0, 16.0, -6.0, 1.0))
    assert r.status is GuideStatus.FOUND
    ok, why, _ = verify_path(r.path, cmap, CFG)
    assert ok, why
    # it crosses the wall's plane inside the window (east 10 ± 1.1, down -4 ± 1.1)
    p = r.path[:, :3]
    k = int(np.argmax(p[:, 0] > 10.0))
    a, b = p[k - 1], p[k]
    x = a + (b - a) * (10.0 - a[0]) / (b[0] - a[0])
    assert abs(x[1] - 10.0) < 1.1 and abs(x[2] + 4.0) < 1.1
    assert r.path[0, 3] == 0.0 and r.path[-1, 3] == 1.0      # the yaws of start and goal


@settings(max_examples=15, deadline=None, derandomize=True)
@given(seed=st.integers(0, 10_000), density=st.sampled_from([(6, 6), (14, 12), (24, 20)]))
def test_guide_paths_pass_the_dense_recheck_on_random_worlds(seed, density):
    w = random_world(seed, *density)
    cmap = sdf_map(w)
    rng = np.random.default_rng(seed)
    for _ in range(3):
        s = np.array([1.0, rng.uniform(1, 19), rng.uniform(-7, -1), rng.uniform(-3, 3)])
        g = np.array([19.0, rng.uniform(1, 19), rng.uniform(-7, -1), rng.uniform(-3, 3)])
        if np.any(w.signed_distance_m(np.stack([s[:3], g[:3]])) < CFG.centre_clearance_m + 0.3):
            continue
        r = run_guide(cmap, s, g)
        if r.status is GuideStatus.FOUND:
            ok, why, _ = verify_path(r.path, cmap, CFG)
            assert ok, why
            assert np.allclose(r.path[0, :3], s[:3]) and np.allclose(r.path[-1, :3], g[:3])


def test_no_way_through_is_no_path_and_the_planner_still_answers():
    wall = WorldObject("wall", "box", (10.0, 10.0, -4.0), (0.4, 20.0, 8.0))     # floor to ceiling, wall to wall
    w = World("closed", GeoOrigin(0, 0, 0), (0.0, 0.0, -8.0), (20.0, 20.0, 0.0), (wall,))
    cmap = sdf_map(w)
    r = run_guide(cmap, (5.0, 10.0, -4.0, 0.0), (15.0, 10.0, -4.0, 0.0))
    assert r.status is GuideStatus.NO_PATH and r.path is None
    res = RefineRRT(cmap, CFG).plan(Pose4D(5, 10, -4), Pose4D(15, 10, -4), timeout_s=5.0, max_iterations=2, seed=1)
    assert res.status in (PlanStatus.NO_PATH, PlanStatus.TIMEOUT, PlanStatus.APPROXIMATE)
    if res.status is PlanStatus.APPROXIMATE:         # a valid path that ends short: on this side of the wall
        assert res.path[-1].north_m < 10.0


def test_the_guide_stops_when_asked():
    wall = WorldObject("wall", "box", (10.0, 10.0, -4.0), (0.4, 20.0, 8.0))
    w = World("closed", GeoOrigin(0, 0, 0), (0.0, 0.0, -8.0), (20.0, 20.0, 0.0), (wall,))
    asked = []

    def stop() -> bool:
        asked.append(1)
        return True
    r = run_guide(sdf_map(w), (5.0, 10.0, -4.0, 0.0), (15.0, 10.0, -4.0, 0.0), stop=stop)
    assert r.status is GuideStatus.BUDGET and asked
    assert r.expansions <= 4000 + 1                 # one chunk of expansions, then it looked and stopped
