"""Geometry of the motion primitives (planner.primitives): circles through three points, arcs, approach
and docking poses; bad geometry is a clear error before anything is planned."""

from __future__ import annotations

import math

import numpy as np
import pytest

from planner.motion_types import ArcPath, MotionError, TrajectoryState, Waypoint
from planner.primitives import (Approach, Brake, Docking, Escape, FlyArc, FlyCircular, FlyLinearTo, Land, TakeOff,
                                UnDocking, YawMode, arc_path, circle_path, circle_through, plan_items)

HERE = TrajectoryState((0.0, 0.0, -2.0), yaw_rad=0.3)


def test_circle_through_three_points_has_the_right_centre_and_radius():
    c = circle_through((1, 0, -2), (0, 1, -2), (-1, 0, -2))
    assert np.allclose(c.center_ned_m, (0, 0, -2)) and c.radius_m == pytest.approx(1.0)
    assert np.allclose(c.u_ned, (1, 0, 0))
    # travel p1 -> p2: from north towards east, i.e. about +down
    assert np.allclose(c.normal_ned, (0, 0, 1))


def test_random_circles_pass_through_their_points():
    rng = np.random.default_rng(7)
    for _ in range(2000):
        p = rng.uniform(-5, 5, (3, 3))
        try:
            c = circle_through(*p)
        except MotionError:
            continue
        for q in p:
            assert np.linalg.norm(q - np.asarray(c.center_ned_m)) == pytest.approx(c.radius_m, rel=1e-9, abs=1e-9)
            assert abs(np.dot(q - np.asarray(c.center_ned_m), c.normal_ned)) < 1e-9


@pytest.mark.parametrize("pts", [((0, 0, 0), (1, 1, 1), (2, 2, 2)), ((0, 0, -1), (1, 0, -1), (5, 0, -1)),
                                 ((0, 0, 0), (0, 0, 0), (1, 0, 0))])
def test_collinear_or_coincident_points_are_refused(pts):
    with pytest.raises(MotionError, match="collinear|coincide"):
        circle_through(*pts)
    with pytest.raises(MotionError):
        FlyCircular(*pts)
    with pytest.raises(MotionError):
        FlyArc(*pts)


def test_nan_points_are_refused():
    with pytest.raises(MotionError, match="p2"):
        FlyCircular((1, 0, -2), (0, float("nan"), -2), (-1, 0, -2))
    with pytest.raises(MotionError, match="waypoints\\[1\\]"):
        FlyLinearTo([(1, 0, -2), (math.inf, 0, -2)])
    with pytest.raises(MotionError, match="at least one"):
        FlyLinearTo([])


def test_arc_goes_from_p1_to_p2_through_p3():
    s2 = math.sqrt(0.5)
    # quarter arc from north to east, through the point in between
    a = arc_path((1, 0, -2), (0, 1, -2), (s2, s2, -2))
    assert a.sweep_rad == pytest.approx(math.pi / 2)
    # three-quarter arc: from north to east the long way, through south
    b = arc_path((1, 0, -2), (0, 1, -2), (-1, 0, -2))
    assert b.sweep_rad == pytest.approx(3 * math.pi / 2)
    assert b.length_m == pytest.approx(3 * math.pi / 2)


def test_full_circle_sweeps_two_pi_and_face_center_turns_the_yaw_once():
    c = circle_path((2, 0, -2), (0, 2, -2), (-2, 0, -2), YawMode.FACE_CENTER, 0.0)
    assert c.sweep_rad == pytest.approx(2 * math.pi)
    assert abs(c.yaw_end_rad - c.yaw_start_rad) == pytest.approx(2 * math.pi)
    # at p1 = (2, 0) the centre is to the south: yaw pi
    assert abs(math.remainder(c.yaw_start_rad - math.pi, 2 * math.pi)) < 1e-9
    with pytest.raises(MotionError, match="horizontal"):
        circle_path((0, 0, -1), (0, 1, -2), (0, 0, -3), YawMode.FACE_CENTER, 0.0)


def test_plan_items_of_each_primitive():
    assert plan_items(TakeOff(3.0), HERE) == [Waypoint((0.0, 0.0, -3.0), 0.3)]
    assert plan_items(FlyLinearTo([(1, 2, -3), (1, 2, -4, 0.5)]), HERE) == [Waypoint((1, 2, -3)),
                                                                           Waypoint((1, 2, -4), 0.5)]
    assert isinstance(plan_items(FlyCircular((2, 0, -2), (0, 2, -2), (-2, 0, -2)), HERE)[0], ArcPath)
    assert plan_items(Escape([(0, -3, -2)]), HERE) == [Waypoint((0, -3, -2))]
    assert plan_items(Brake(), HERE) == [] and plan_items(Land(), HERE) == []


def test_approach_hovers_at_distance_facing_the_wall_point():
    wall = (5.0, 0.0, -2.0)
    [w] = plan_items(Approach(wall, 1.5, normal_ned=(-1, 0, 0)), HERE)
    assert np.allclose(w.pos_ned_m, (3.5, 0, -2)) and w.yaw_rad == pytest.approx(0.0)
    [w2] = plan_items(Approach(wall, 1.0), TrajectoryState((5.0, -4.0, -2.0)))   # along the line of sight
    assert np.linalg.norm(np.subtract(w2.pos_ned_m, wall)) == pytest.approx(1.0)
    assert w2.yaw_rad == pytest.approx(math.pi / 2)
    with pytest.raises(MotionError, match="distance_m"):
        Approach(wall, 0.0)
    with pytest.raises(MotionError, match="distance_m"):
        Approach(wall, -1.0)


def test_docking_and_undocking_move_along_the_normal():
    [d] = plan_items(Docking((5.0, 0.0, -2.0), (-1, 0, 0), preload_m=0.02), HERE)
    assert np.allclose(d.pos_ned_m, (5.02, 0, -2))
    [u] = plan_items(UnDocking((-1, 0, 0), 1.0), TrajectoryState((5.0, 0.0, -2.0)))
    assert np.allclose(u.pos_ned_m, (4.0, 0, -2))
    with pytest.raises(MotionError, match="zero vector"):
        Docking((5, 0, -2), (0, 0, 0))
