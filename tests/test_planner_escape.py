"""A start inside the clearance margin is not a planner failure: START_INVALID carries the seed's Escape, the
shortest move out, and planning from its end succeeds (planner/escape.py)."""

from __future__ import annotations

import math

import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st

from asv_common.world import GeoOrigin, World, WorldObject
from planner.config import PlannerConfig
from planner.cost import densify
from planner.escape import escape_from
from planner.rrt import RefineRRT
from planner.types import PlanStatus, Pose4D
from planner.worldmap import SdfMap, box_unknown

CFG = PlannerConfig()
GOAL = Pose4D(2.0, 2.0, -3.0, 0.0)


def world_with(*objs) -> tuple[World, SdfMap]:
    w = World("w", GeoOrigin(0, 0, 0), (0.0, 0.0, -8.0), (20.0, 20.0, 0.0), tuple(objs))
    return w, SdfMap(w.signed_distance_m, w.bounds_min_ned_m, w.bounds_max_ned_m, 0.1)


def run_of(start: Pose4D, wps) -> np.ndarray:
    return densify(np.array([start.pos_ned_m] + [q.pos_ned_m for q in wps]), 0.01)[0]


def test_a_start_too_close_to_a_wall_escapes_then_plans():
    w, cmap = world_with(WorldObject("wall", "box", (10.0, 10.0, -4.0), (0.4, 20.0, 8.0)))
    planner = RefineRRT(cmap, CFG)
    start = Pose4D(9.4, 12.0, -4.0, 0.4)           # centre 0.2 m from the face: inside the body + margin
    res = planner.plan(start, GOAL, timeout_s=1.0, seed=1)
    assert res.status is PlanStatus.START_INVALID
    assert res.escape, res.message
    end = res.escape[-1]
    assert planner.check_pose(end) == ""           # a start the planner accepts
    assert all(q.yaw_rad == start.yaw_rad for q in res.escape)   # heading held
    run = run_of(start, res.escape)
    c = w.signed_distance_m(run)
    assert np.all(np.diff(c) >= -1e-6)             # it only ever moves away from the wall
    # the shortest way out of a plane is straight back: as long as the clearance it lacked, plus the margin
    lack = CFG.centre_clearance_m - float(w.signed_distance_m(np.array([start.pos_ned_m]))[0])
    length = float(np.sum(np.linalg.norm(np.diff(run, axis=0), axis=1)))
    assert lack <= length <= lack + CFG.check_step_m + 0.05
    again = planner.plan(end, GOAL, timeout_s=2.0, seed=1, threshold=math.inf)
    assert again.status is PlanStatus.SOLVED, again.message


@settings(max_examples=30, deadline=None, derandomize=True)
@given(kind=st.sampled_from(["pillar", "box"]), bearing=st.floats(-math.pi, math.pi),
       gap=st.floats(0.02, 0.75), dz=st.floats(-1.0, 1.0))
def test_escape_from_one_obstacle_is_short_and_never_closer(kind, bearing, gap, dz):
    if kind == "pillar":
        obj = WorldObject("p", "cylinder", (10.0, 10.0, -4.0), radius_m=0.6, height_m=8.0)
        r = 0.6
    else:
        obj = WorldObject("b", "box", (10.0, 10.0, -4.0), (1.2, 1.2, 8.0))
        r = 0.6
    w, cmap = world_with(obj)
    # a point `gap` m from the obstacle's surface (the box: along a face normal or a corner direction)
    u = np.array([math.cos(bearing), math.sin(bearing)])
    if kind == "box":
        u = u / np.max(np.abs(u))                # onto the square's boundary
    p = np.array([10.0, 10.0]) + u * r
    d_surf = float(w.signed_distance_m(np.array([[p[0], p[1], -4.0 + dz]]))[0])
    p = p + u / np.linalg.norm(u) * (gap - d_surf)
    start = Pose4D(float(p[0]), float(p[1]), -4.0 + dz, 0.0)
    c0 = float(w.signed_distance_m(np.array([start.pos_ned_m]))[0])
    esc = escape_from(cmap, start, CFG)
    assert esc.ok, esc.message
    run = run_of(start, esc.waypoints)
    assert np.min(w.signed_distance_m(run)) >= c0 - 1e-6          # never closer than it started
    assert RefineRRT(cmap, CFG).check_pose(esc.waypoints[-1]) == ""
    # close to the shortest move out (straight away from the nearest surface point)
    lack = CFG.centre_clearance_m - c0
    assert esc.distance_m <= 1.15 * lack + CFG.check_step_m + 0.06


def test_no_escape_is_reported_not_invented():
    # a closed slot 1.2 m wide: the centre can never be 0.8 m from both walls, nor leave the slot
    walls = (WorldObject("a", "box", (10.0, 9.0, -4.0), (6.0, 0.8, 8.0)),
             WorldObject("b", "box", (10.0, 11.0, -4.0), (6.0, 0.8, 8.0)),
             WorldObject("c", "box", (7.2, 10.0, -4.0), (0.4, 1.2, 8.0)),
             WorldObject("d", "box", (12.8, 10.0, -4.0), (0.4, 1.2, 8.0)))
    w, cmap = world_with(*walls)
    start = Pose4D(10.0, 10.0, -4.0)
    res = RefineRRT(cmap, CFG).plan(start, GOAL, timeout_s=1.0)
    assert res.status is PlanStatus.START_INVALID
    assert res.escape == ()
    assert "escape: no move" in res.message


def test_escape_keeps_out_of_forbidden_unknown_space():
    w, cmap0 = world_with(WorldObject("wall", "box", (10.0, 10.0, -4.0), (0.4, 20.0, 8.0)))
    # everything west of the vehicle is unseen: with unknown forbidden it must not retreat there
    cmap = SdfMap(w.signed_distance_m, w.bounds_min_ned_m, w.bounds_max_ned_m, 0.1,
                  unknown=box_unknown((0.0, 0.0, -8.0), (9.0, 20.0, 0.0)))
    start = Pose4D(9.5, 12.0, -4.0)
    esc = escape_from(cmap, start, CFG.with_(unknown="forbid"))
    assert not esc.ok and "unknown space" in esc.message     # the only way out is into unseen space
    free = escape_from(cmap0, start, CFG)
    assert free.ok and free.waypoints[-1].north_m < 9.5       # with nothing unseen it backs off west
