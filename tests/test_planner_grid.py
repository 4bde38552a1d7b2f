"""The planner's lookup grid and cost (planner/cost.py): soundness properties on random worlds.

A cell or motion the grid calls valid must truly keep the clearance (checked with the world's exact SDF),
and the cost terms must mean what the config says.
"""

from __future__ import annotations

import math

import numpy as np
from hypothesis import given, settings, strategies as st

from asv.bench.planner import random_world
from planner.config import PlannerConfig
from planner.cost import ClearanceGrid, angular_variation_rad, densify, path_cost
from planner.rrt import _Checker
from planner.worldmap import SdfMap, box_unknown

CFG = PlannerConfig()


def test_grid_valid_points_truly_keep_the_clearance():
    for seed in range(3):
        w = random_world(200 + seed, 14, 10)
        m = SdfMap(w.signed_distance_m, w.bounds_min_ned_m, w.bounds_max_ned_m, 0.1)
        g = ClearanceGrid(m, CFG)
        rng = np.random.default_rng(seed)
        pts = rng.uniform(w.bounds_min_ned_m, w.bounds_max_ned_m, size=(20000, 3))
        ok = g.valid_points(pts)
        assert ok.any() and not ok.all()
        assert w.signed_distance_m(pts[ok]).min() >= CFG.min_clearance_m
        # and the grid is not absurdly conservative: most truly roomy points are valid
        roomy = w.signed_distance_m(pts) > CFG.min_clearance_m + 0.4
        assert ok[roomy].mean() > 0.95


def test_grid_motions_truly_keep_the_clearance_and_limits():
    w = random_world(300, 20, 14)
    m = SdfMap(w.signed_distance_m, w.bounds_min_ned_m, w.bounds_max_ned_m, 0.1)
    g = ClearanceGrid(m, CFG)
    chk = _Checker(g, m, CFG, [])
    rng = np.random.default_rng(1)
    n_ok = 0
    for _ in range(400):
        a = np.concatenate([rng.uniform(w.bounds_min_ned_m, w.bounds_max_ned_m), [rng.uniform(-3, 3)]])
        b = a + np.concatenate([rng.normal(0, 2.0, 3), [rng.normal(0, 1.0)]])
        if not chk.motion_ok(a, b):
            continue
        n_ok += 1
        seg = a[:3] + (b[:3] - a[:3]) * np.linspace(0, 1, 400)[:, None]
        assert w.signed_distance_m(seg).min() >= CFG.min_clearance_m
        assert abs(b[3] - a[3]) <= CFG.max_yaw_change_rad + 1e-9
        h = math.hypot(b[0] - a[0], b[1] - a[1])
        assert math.atan2(abs(b[2] - a[2]), h) <= CFG.max_climb_angle_rad + 1e-9
    assert n_ok > 50


def test_forbidden_unknown_cells_never_touch_unknown_space():
    w = random_world(301, 4, 4)
    unk = box_unknown((6.3, 4.1, -5.7), (9.9, 8.05, -1.33))
    m = SdfMap(w.signed_distance_m, w.bounds_min_ned_m, w.bounds_max_ned_m, 0.1, unknown=unk)
    g = ClearanceGrid(m, CFG.with_(unknown="forbid"))
    pts = np.random.default_rng(2).uniform((5.0, 3.0, -7.0), (11.0, 9.0, -0.5), size=(30000, 3))
    ok = g.valid_points(pts)
    assert ok.any() and not unk(pts[ok]).any()


@settings(max_examples=60, deadline=None)
@given(st.lists(st.tuples(st.floats(-20, 20), st.floats(-20, 20), st.floats(-10, 0)), min_size=2, max_size=8),
       st.floats(0.01, 1.0))
def test_densify_keeps_ends_spacing_and_length(pts, step):
    p = np.array(pts)
    d, w = densify(p, step)
    assert np.allclose(d[0], p[0]) and np.allclose(d[-1], p[-1])
    assert np.all(np.linalg.norm(np.diff(d, axis=0), axis=1) <= step + 1e-9)
    assert w.sum() == np.float64(np.linalg.norm(np.diff(p, axis=0), axis=1).sum()) or math.isclose(
        w.sum(), np.linalg.norm(np.diff(p, axis=0), axis=1).sum(), rel_tol=1e-9, abs_tol=1e-9)


@settings(max_examples=60, deadline=None)
@given(st.floats(-3, 3), st.floats(-3, 3), st.floats(0.5, 10))
def test_cost_terms(yaw0, yaw1, L):
    path = np.array([[0.0, 0.0, -2.0, yaw0], [L, 0.0, -2.0, yaw1]])
    c = path_cost(path, lambda d: np.full(len(d), 10.0), lambda d: np.zeros(len(d), bool), CFG)
    assert math.isclose(c.length_m, L) and c.waypoints == 0 and c.obstacle_m == 0 and c.unknown_m == 0
    assert math.isclose(c.angular_rad, abs(yaw1 - yaw0), abs_tol=1e-12)
    near = path_cost(path, lambda d: np.zeros(len(d)), lambda d: np.ones(len(d), bool), CFG)
    assert math.isclose(near.obstacle_m, L, rel_tol=1e-9) and math.isclose(near.unknown_m, L, rel_tol=1e-9)
    # a right-angle turn adds pi/2 of angular variation
    turn = np.array([[0, 0, -2, 0.0], [L, 0, -2, 0.0], [L, L, -2, 0.0]])
    assert math.isclose(angular_variation_rad(turn), math.pi / 2, rel_tol=1e-9)
