"""Refine_RRT on the mapper's real OccupancyMap: planning on a prior, and keeping its lookup grids right as
the map learns of a new obstacle (incremental update through the map's change record)."""

from __future__ import annotations

import math

import numpy as np
import pytest

from mapper.config import MapperConfig
from mapper.occupancy import OccupancyMap
from asv_common.world import GeoOrigin, World, WorldObject
from planner.config import PlannerConfig
from planner.cost import ClearanceGrid
from planner.rrt import RefineRRT
from planner.types import PlanStatus, Pose4D

CFG = PlannerConfig()          # the planner's defaults (= the shipped companion.yaml's planner section)
WORLD = World("yard", GeoOrigin(0, 0, 0), (0.0, -6.0, -6.0), (16.0, 6.0, 0.0),
              (WorldObject("pillar", "cylinder", (5.0, 0.0, -3.0), radius_m=0.5, height_m=6.0),))


def free_map() -> OccupancyMap:
    m = OccupancyMap.from_world(WORLD, MapperConfig())
    g = np.stack(np.meshgrid(*[np.arange(a + 0.05, b, 0.1) for a, b in
                               zip(m.bounds_min_ned_m, m.bounds_max_ned_m)], indexing="ij"), -1).reshape(-1, 3)
    flat, inside = m._flat_index(g)
    occ = WORLD.signed_distance_m(g) <= 0.0
    m.set_values(flat[inside & ~occ], -2.0)
    m.set_values(flat[inside & occ], 3.0)
    return m


def add_box(m: OccupancyMap, lo, hi) -> None:
    g = np.stack(np.meshgrid(*[np.arange(a + 0.05, b, 0.1) for a, b in zip(lo, hi)], indexing="ij"), -1).reshape(-1, 3)
    flat, inside = m._flat_index(g)
    m.set_values(flat[inside], 3.0)


def test_plans_on_an_occupancy_map_and_follows_its_changes():
    m = free_map()
    planner = RefineRRT(m, CFG)
    s, g = Pose4D(1.0, 0.0, -3.0, 0.0), Pose4D(15.0, 0.0, -3.0, 0.0)
    r1 = planner.plan(s, g, timeout_s=20.0, seed=1, threshold=math.inf)
    assert r1.status is PlanStatus.SOLVED, r1.message
    assert r1.min_clearance_m >= CFG.min_clearance_m
    # a wall appears across the middle of the yard, leaving a gap at east > 3.5 m
    add_box(m, (9.8, -6.0, -6.0), (10.2, 3.5, 0.0))
    r2 = planner.plan(s, g, timeout_s=20.0, seed=1, threshold=math.inf)
    assert r2.status is PlanStatus.SOLVED, r2.message
    pts = np.array([q.pos_ned_m for q in r2.path])
    dense = np.concatenate([a + (b - a) * np.linspace(0, 1, 100)[:, None] for a, b in zip(pts[:-1], pts[1:])])
    assert m.clearance_m(dense).min() >= CFG.min_clearance_m
    assert np.any(dense[np.abs(dense[:, 0] - 10.0) < 0.3][:, 1] > 3.5)   # it went through the gap
    # the incrementally updated grid equals one built from scratch on the new map
    inc = planner.grid()
    fresh = ClearanceGrid(m, CFG)
    inc.fill_all()
    fresh.fill_all()
    assert np.array_equal(inc.valid_np, fresh.valid_np)
    assert np.allclose(np.nan_to_num(inc.clear, nan=-1), np.nan_to_num(fresh.clear, nan=-1))


def test_start_in_unknown_space_forbidden_is_refused_penalised_is_planned():
    m = OccupancyMap.from_world(WORLD, MapperConfig())   # never observed anything
    s, g = Pose4D(1.0, 0.0, -3.0, 0.0), Pose4D(15.0, 0.0, -3.0, 0.0)
    assert RefineRRT(m, CFG.with_(unknown="forbid")).plan(s, g, timeout_s=1.0).status is PlanStatus.START_INVALID
    r = RefineRRT(m, CFG.with_(unknown="penalise")).plan(s, g, timeout_s=20.0, seed=0, threshold=math.inf)
    assert r.status is PlanStatus.SOLVED
    assert r.cost.unknown_m == pytest.approx(r.cost.length_m, rel=0.05)
    assert all(seg.in_unknown_m > 0 for seg in r.segments)
