"""Unknown space within the braking horizon is an obstacle, beyond it only a cost; clearance is measured
from the vehicle's body; one planner serves many plans (planner/horizon.py, planner/rrt.py)."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from mapper.config import MapperConfig
from mapper.occupancy import OccupancyMap
from asv_common.world import GeoOrigin, World, WorldObject
from planner.config import PlannerConfig
from planner.cost import densify
from planner.horizon import StartState
from planner.rrt import RefineRRT
from planner.segments import stopping_distance_m
from planner.types import PlanStatus, Pose4D
from planner.worldmap import SdfMap, box_unknown

OPEN = World("open", GeoOrigin(0, 0, 0), (0.0, 0.0, -8.0), (20.0, 20.0, 0.0), ())
CFG = PlannerConfig()


def box_distance(p: np.ndarray, lo, hi) -> np.ndarray:
    """Exact distance from points to an axis-aligned box (0 inside)."""
    d = np.maximum(np.maximum(np.asarray(lo) - p, 0.0), p - np.asarray(hi))
    return np.linalg.norm(d, axis=1)


def dense_path(res) -> np.ndarray:
    return densify(np.array([q.pos_ned_m for q in res.path]), 0.02)[0]


@settings(max_examples=25, deadline=None, derandomize=True)
@given(x0=st.floats(2.5, 5.0), depth=st.floats(0.6, 4.0), speed=st.floats(0.3, 4.0),
       decel=st.floats(0.5, 3.0), jerk=st.sampled_from([6.0, 10.0, 2000.0]), latency=st.floats(0.0, 0.4),
       heading=st.floats(-0.6, 0.6))
def test_no_path_point_within_the_braking_distance_comes_near_unknown_space(x0, depth, speed, decel, jerk,
                                                                            latency, heading):
    # a slab of never-observed space across the way, x0 m ahead of a vehicle flying towards it
    lo, hi = (x0, 0.0, -8.0), (x0 + depth, 20.0, 0.0)
    cmap = SdfMap(OPEN.signed_distance_m, OPEN.bounds_min_ned_m, OPEN.bounds_max_ned_m, 0.1,
                  unknown=box_unknown(lo, hi))
    start, goal = Pose4D(1.0, 10.0, -4.0, 0.0), Pose4D(12.0, 10.0, -4.0, 0.0)
    v = (speed * math.cos(heading), speed * math.sin(heading), 0.0)
    ss = StartState(v, decel, jerk, latency)
    res = RefineRRT(cmap, CFG).plan(start, goal, timeout_s=2.0, seed=3, threshold=math.inf, start_state=ss)
    assert res.status is PlanStatus.SOLVED, res.message
    assert res.horizon_m == pytest.approx(stopping_distance_m(speed, decel, jerk, latency))
    d = dense_path(res)
    near = np.linalg.norm(d - np.array(start.pos_ned_m), axis=1) <= res.horizon_m
    # inside the horizon unknown space counts as an obstacle: body radius + clearance from it
    assert np.all(box_distance(d[near], lo, hi) >= CFG.centre_clearance_m - 1e-6)
    # and the whole path still keeps its clearance from real obstacles (none here) and ends at the goal
    assert np.allclose(d[-1], goal.pos_ned_m)


def test_at_rest_unknown_space_is_only_a_cost_and_moving_fast_it_is_kept_away_within_the_horizon():
    lo, hi = (2.2, 0.0, -8.0), (4.0, 20.0, 0.0)
    cmap = SdfMap(OPEN.signed_distance_m, OPEN.bounds_min_ned_m, OPEN.bounds_max_ned_m, 0.1,
                  unknown=box_unknown(lo, hi))
    planner = RefineRRT(cmap, CFG)
    s, g = Pose4D(1.0, 10.0, -4.0, 0.0), Pose4D(8.0, 10.0, -4.0, 0.0)
    rest = planner.plan(s, g, timeout_s=1.0, seed=1, threshold=math.inf)
    assert rest.status is PlanStatus.SOLVED and rest.horizon_m == 0.0
    assert rest.cost.unknown_m > 1.0                      # straight through: c_unk is its only price
    fast = planner.plan(s, g, timeout_s=1.0, seed=1, threshold=math.inf,
                        start_state=StartState((2.0, 0.0, 0.0), 1.0, 10.0, 0.2))
    assert fast.status is PlanStatus.SOLVED, fast.message
    assert fast.horizon_m > 2.0
    d = dense_path(fast)
    near = np.linalg.norm(d - np.array(s.pos_ned_m), axis=1) <= fast.horizon_m
    assert np.all(box_distance(d[near], lo, hi) >= CFG.centre_clearance_m - 1e-6)


def test_a_goal_next_to_unknown_space_inside_the_horizon_is_refused_with_the_reason():
    cmap = SdfMap(OPEN.signed_distance_m, OPEN.bounds_min_ned_m, OPEN.bounds_max_ned_m, 0.1,
                  unknown=box_unknown((3.0, 0.0, -8.0), (5.0, 20.0, 0.0)))
    res = RefineRRT(cmap, CFG).plan(Pose4D(1.0, 10.0, -4.0), Pose4D(2.6, 10.0, -4.0), timeout_s=1.0,
                                    start_state=StartState((1.5, 0.0, 0.0), 0.5, 10.0, 0.2))
    assert res.status is PlanStatus.GOAL_INVALID
    assert "braking horizon" in res.message


def test_the_mappers_unknown_space_is_honoured():
    """On a real OccupancyMap: everything observed free except a never-observed slab across the way."""
    m = OccupancyMap.from_world(OPEN, MapperConfig())
    g = np.stack(np.meshgrid(*[np.arange(a + 0.05, b, 0.1) for a, b in
                               zip(m.bounds_min_ned_m, m.bounds_max_ned_m)], indexing="ij"), -1).reshape(-1, 3)
    unseen = (g[:, 0] >= 3.0) & (g[:, 0] <= 5.0)
    flat, inside = m._flat_index(g)
    m.set_values(flat[inside & ~unseen], -2.0)
    s, goal = Pose4D(1.0, 10.0, -4.0, 0.0), Pose4D(8.0, 10.0, -4.0, 0.0)
    ss = StartState((2.5, 0.0, 0.0), 1.0, 10.0, 0.2)
    res = RefineRRT(m, CFG).plan(s, goal, timeout_s=2.0, seed=2, threshold=math.inf, start_state=ss)
    assert res.status is PlanStatus.SOLVED, res.message
    assert res.horizon_m == pytest.approx(ss.braking_distance_m) and res.horizon_m > 3.0
    d = dense_path(res)
    near = np.linalg.norm(d - np.array(s.pos_ned_m), axis=1) <= ss.braking_distance_m
    assert m.unknown_mask(np.array([[4.0, 10.0, -4.0]]))[0] and not m.unknown_mask(np.array([[2.0, 10.0, -4.0]]))[0]
    assert res.cost.unknown_m > 1.5                     # it had to cross the slab (beyond the horizon)
    dist = np.maximum(m.bounds_min_ned_m[0] + 0.1 * np.floor((3.0 - m.bounds_min_ned_m[0]) / 0.1 + 0.5) - d[near][:, 0],
                      0.0)                              # to the slab's first cell face (x = 3.0 on the map's lattice)
    assert np.all(dist >= CFG.centre_clearance_m - 1e-6)


def test_bad_start_state_is_invalid_input_before_anything_else():
    planner = RefineRRT(SdfMap(OPEN.signed_distance_m, OPEN.bounds_min_ned_m, OPEN.bounds_max_ned_m, 0.1), CFG)
    s, g = Pose4D(1.0, 10.0, -4.0), Pose4D(8.0, 10.0, -4.0)
    for bad in (StartState((math.nan, 0.0, 0.0), 1.0), StartState((1.0, 0.0, 0.0), 0.0),
                StartState((1.0, 0.0, 0.0), 1.0, -1.0), StartState((1.0, 0.0, 0.0), 1.0, latency_s=-0.1)):
        res = planner.plan(s, g, timeout_s=1.0, start_state=bad)
        assert res.status is PlanStatus.INVALID_INPUT and "start_state" in res.message


def test_clearance_is_kept_from_the_body_not_the_centre():
    # a wall with a 1.5 m window: a point keeping 0.5 m passes (1.0 m tube), a 0.3 m body with 0.5 m does not
    h, t = 0.75, 0.4
    objs = (WorldObject("l", "box", (10.0, (10.0 - h) / 2, -4.0), (t, 10.0 - h, 8.0)),
            WorldObject("r", "box", (10.0, (10.0 + h + 20.0) / 2, -4.0), (t, 10.0 - h, 8.0)),
            WorldObject("t", "box", (10.0, 10.0, (-8.0 - 4.0 - h) / 2), (t, 2 * h, 4.0 - h)),
            WorldObject("b", "box", (10.0, 10.0, (-4.0 + h) / 2), (t, 2 * h, 4.0 - h)))
    w = World("window", GeoOrigin(0, 0, 0), (0.0, 0.0, -8.0), (20.0, 20.0, 0.0), objs)
    cmap = SdfMap(w.signed_distance_m, w.bounds_min_ned_m, w.bounds_max_ned_m, 0.1)
    s, g = Pose4D(5.0, 10.0, -4.0), Pose4D(15.0, 10.0, -4.0)
    point = RefineRRT(cmap, CFG.with_(body_radius_m=0.0)).plan(s, g, timeout_s=2.0, seed=1, threshold=math.inf)
    assert point.status is PlanStatus.SOLVED and point.min_clearance_m >= 0.5
    body = RefineRRT(cmap, CFG).plan(s, g, timeout_s=1.0, seed=1, threshold=math.inf)
    assert body.status in (PlanStatus.TIMEOUT, PlanStatus.NO_PATH, PlanStatus.APPROXIMATE)
    assert body.status is not PlanStatus.SOLVED


def test_one_planner_serves_many_plans_with_per_call_configs_on_cached_grids():
    box = WorldObject("b", "box", (10.0, 10.0, -4.0), (2.0, 6.0, 8.0))
    w = World("box", GeoOrigin(0, 0, 0), (0.0, 0.0, -8.0), (20.0, 20.0, 0.0), (box,))
    cmap = SdfMap(w.signed_distance_m, w.bounds_min_ned_m, w.bounds_max_ned_m, 0.1)
    s, g = Pose4D(2.0, 10.0, -4.0), Pose4D(18.0, 10.0, -4.0)
    planner = RefineRRT(cmap, CFG)
    wide = CFG.with_(min_clearance_m=1.2)
    a = planner.plan(s, g, timeout_s=5.0, seed=4, max_iterations=2, config=wide)
    fills = planner.grid(wide).block_fills
    b = planner.plan(s, g, timeout_s=5.0, seed=4, max_iterations=2, config=wide)
    assert planner.grid(wide).block_fills == fills          # the second plan filled nothing new
    fresh = RefineRRT(cmap, wide).plan(s, g, timeout_s=5.0, seed=4, max_iterations=2)
    assert a.status is PlanStatus.SOLVED and a.path == b.path == fresh.path   # same answer as a new planner
    assert a.min_clearance_m >= 1.2
    # the planner's own config is untouched by the per-call one
    c = planner.plan(s, g, timeout_s=5.0, seed=4, max_iterations=2)
    assert c.status is PlanStatus.SOLVED and c.min_clearance_m >= CFG.min_clearance_m
    assert planner.config == CFG
    # another map object drops the grids; the same object again keeps them
    planner.set_map(cmap)
    assert planner.grid(wide).block_fills == fills
    other = SdfMap(w.signed_distance_m, w.bounds_min_ned_m, w.bounds_max_ned_m, 0.1)
    planner.set_map(other)
    assert planner.grid(wide).block_fills == 0
