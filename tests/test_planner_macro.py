"""Macro-action expansion (planner/macro.py) in the plant world: every waypoint keeps the planner's
clearance, faces what it should, and what had to move or go is reported."""

from __future__ import annotations

import math
from dataclasses import replace

import numpy as np
import pytest

from asv_common.world import WorldObject, load_world
from planner.config import PlannerConfig
from planner.macro import MacroExpander
from planner.rrt import RefineRRT, wrap_pi
from planner.types import PlanStatus, Pose4D
from planner.worldmap import SdfMap
from tests.conftest import CONFIGS

CFG = PlannerConfig()          # the planner's defaults (= the shipped companion.yaml's planner section)
PLANT = load_world(CONFIGS / "worlds" / "plant.yaml").known_only()


def expander(world=PLANT) -> tuple[MacroExpander, SdfMap]:
    m = SdfMap(world.signed_distance_m, world.bounds_min_ned_m, world.bounds_max_ned_m, 0.1)
    return MacroExpander(m, CFG), m


def assert_clear(world, wps, r=CFG.min_clearance_m):
    p = np.array([w.pos_ned_m for w in wps])
    assert world.signed_distance_m(p).min() >= r - 1e-9
    assert np.all(world.in_bounds(p))


def test_scan_wall_is_a_lawnmower_facing_the_wall_at_standoff():
    ex, _ = expander()
    wall = PLANT.object("wall_a")
    surf = ex.surface_of_box(wall.center_ned_m, wall.size_m, wall.yaw_rad, "-x")
    assert surf.center_ned_m[0] == pytest.approx(19.8)
    e = ex.scan(surf, standoff_m=1.5, lane_spacing_m=1.5)
    assert e.ok and not e.dropped
    assert_clear(PLANT, e.waypoints)
    for w in e.waypoints:
        assert w.north_m == pytest.approx(19.8 - 1.5)  # facing the near face at the stand-off
        assert abs(wrap_pi(w.yaw_rad - 0.0)) < 1e-9   # looking north, at the wall
        assert -8.0 <= w.down_m <= -1.0
    downs = sorted({round(w.down_m, 6) for w in e.waypoints})
    assert len(downs) >= 4 and all(b - a <= 1.5 + 1e-9 for a, b in zip(downs[:-1], downs[1:]))
    easts = [w.east_m for w in e.waypoints]
    assert min(easts) == pytest.approx(-8.0) and max(easts) == pytest.approx(8.0)
    # rows alternate direction (a lawnmower, not a raster that flies back)
    assert e.waypoints[0].east_m == pytest.approx(-e.waypoints[2].east_m)
    assert all(e.leg_clear)


def test_scan_too_close_is_shifted_out_and_reported():
    ex, _ = expander()
    wall = PLANT.object("wall_a")
    surf = ex.surface_of_box(wall.center_ned_m, wall.size_m, wall.yaw_rad, "-x")
    e = ex.scan(surf, standoff_m=0.2, lane_spacing_m=2.0)
    assert e.ok and e.shifted and len(e.shifted) == len(e.waypoints)
    assert_clear(PLANT, e.waypoints)
    assert all(m >= 0.3 - 1e-9 for _, m in e.shifted)


def test_scan_infeasible_points_are_dropped_when_shifting_cannot_help():
    ex, _ = expander()
    wall = PLANT.object("wall_a")
    surf = ex.surface_of_box(wall.center_ned_m, wall.size_m, wall.yaw_rad, "-x")
    blocker = WorldObject("crate", "box", (18.3, -8.0, -2.0), (3.0, 1.0, 1.0))
    w2 = replace(PLANT, objects=PLANT.objects + (blocker,))
    ex2, _ = expander(w2)
    e = ex2.scan(surf, standoff_m=1.5, lane_spacing_m=1.5, max_shift_m=0.5)
    assert e.ok and e.dropped
    assert all("clearance" in why for _, why in e.dropped)
    assert_clear(w2, e.waypoints)
    assert not all(e.leg_clear) or len(e.waypoints) > 0


def test_move_circular_around_the_tank_picks_a_feasible_radius_facing_the_centre():
    ex, _ = expander()
    tank = PLANT.object("tank")
    e = ex.move_circular(tank.center_ned_m, 2.0, 5.0, down_m=-3.0, spacing_m=1.0)
    assert e.ok and not e.dropped
    assert 2.5 - 1e-9 <= e.radius_m <= 5.0
    assert_clear(PLANT, e.waypoints)
    c = np.array(tank.center_ned_m)
    for w in e.waypoints:
        assert math.hypot(w.north_m - c[0], w.east_m - c[1]) == pytest.approx(e.radius_m)
        assert abs(wrap_pi(w.yaw_rad - math.atan2(c[1] - w.east_m, c[0] - w.north_m))) < 1e-9
    assert e.waypoints[0] == e.waypoints[-1]


def test_inspect_valve_panel_and_alternative_when_first_viewpoint_blocked():
    ex, m = expander()
    panel = PLANT.object("valve_panel")
    e = ex.inspect(panel.center_ned_m, distance_m=1.5, normal_ned=(-1.0, 0.0, 0.0))
    assert e.ok
    v = e.waypoints[0]
    assert v.pos_ned_m == pytest.approx((panel.center_ned_m[0] - 1.5, 4.0, -2.0))
    assert abs(wrap_pi(v.yaw_rad)) < 1e-9 and e.alternatives
    # without a normal, from the vehicle's side
    e_side = ex.inspect(panel.center_ned_m, distance_m=1.5, from_ned_m=(10.0, 4.0, -2.0))
    assert e_side.ok and e_side.waypoints[0].north_m == pytest.approx(panel.center_ned_m[0] - 1.5)
    blocker = WorldObject("scaffold", "box", (18.2, 4.0, -2.0), (0.6, 0.6, 4.0))
    w2 = replace(PLANT, objects=PLANT.objects + (blocker,))
    ex2, m2 = expander(w2)
    e2 = ex2.inspect(panel.center_ned_m, distance_m=1.5, normal_ned=(-1.0, 0.0, 0.0))
    assert e2.ok and e2.dropped[0][0] == 0
    assert_clear(w2, e2.waypoints + e2.alternatives)
    p = np.array(e2.waypoints[0].pos_ned_m)
    assert np.linalg.norm(p - np.array(panel.center_ned_m)) == pytest.approx(1.5)
    # the planner reaches the chosen viewpoint from the start
    res = RefineRRT(m2, CFG).plan(Pose4D(0.0, 0.0, -3.0, 0.0), e2.waypoints[0], timeout_s=20.0, seed=1,
                                  threshold=math.inf)
    assert res.status is PlanStatus.SOLVED


def test_bad_macro_arguments_are_refused_not_crashed():
    ex, _ = expander()
    assert not ex.move_circular((8.0, 12.0, -3.0), 3.0, 2.0).ok
    assert not ex.move_circular((float("nan"), 12.0, -3.0), 2.0, 3.0).ok
    assert not ex.inspect((19.7, 4.0, -2.0), distance_m=-1.0).ok
    e = ex.move_to(Pose4D(20.0, 0.0, -4.0, 0.0))  # inside wall_a
    assert not e.ok and "clearance" in e.dropped[0][1]
    with pytest.raises(ValueError, match="side"):
        ex.surface_of_box((0, 0, 0), (1, 1, 1), 0.0, "top")
    wall = PLANT.object("wall_a")
    surf = ex.surface_of_box(wall.center_ned_m, wall.size_m, wall.yaw_rad, "-x")
    assert not ex.scan(surf, standoff_m=0.0).ok
