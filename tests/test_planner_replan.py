"""Algorithm 3 in flight without stopping (planner/replan.py): the deviation waypoint and the threshold from
the estimated replanning time, and the join from the running trajectory onto the new path, continuous in
position, velocity and acceleration (over random moving states)."""

from __future__ import annotations

import math

import numpy as np
import pytest

from asv_common.world import GeoOrigin, World, WorldObject
from planner.config import PlannerConfig
from planner.horizon import StartState
from planner.motion_types import MotionLimits, TrajectoryState, Waypoint
from planner.replan import (Deviation, ReplanResult, estimated_rep_time, join, remaining_path, replan,
                            select_deviation_wp, point_at)
from planner.rrt import RefineRRT
from planner.trajectory import TrajectoryGenerator
from planner.types import PlanResult, PlanStatus, Pose4D
from planner.worldmap import SdfMap
from tests.test_trajectory import assert_within, random_limits, run

CFG = PlannerConfig()


def _synthetic_result(old: list[Pose4D], here, s_dev: float, new_tail: list[Pose4D]) -> ReplanResult:
    """A ReplanResult as ``replan`` builds it: the old path to a deviation waypoint s_dev m ahead, then a new path."""
    rem = remaining_path(old, here)
    wp, seg = point_at(rem, s_dev)
    prefix = tuple(rem[: seg + 1]) + (wp,)
    if len(prefix) >= 2 and prefix[-2].distance_m(wp) < 1e-9:
        prefix = prefix[:-1]
    dev = Deviation(wp, s_dev, prefix, True)
    plan = PlanResult(PlanStatus.SOLVED, path=(wp, *new_tail))
    return ReplanResult(PlanStatus.SOLVED, dev, plan, prefix + tuple(new_tail), 0.1, math.inf)


@pytest.mark.parametrize("seed", range(3))
def test_the_join_onto_a_new_path_is_continuous_from_random_moving_states(seed):
    rng = np.random.default_rng(7000 + seed)
    for _case in range(60):
        lim = random_limits(rng)
        dt = float(rng.choice([0.01, 0.02]))
        p0 = rng.uniform(-1, 1, 3)
        old = [Pose4D(*p0, 0.0)] + [Pose4D(*rng.uniform(-4, 4, 3), float(rng.uniform(-3, 3)))
                                    for _ in range(int(rng.integers(1, 4)))]
        g = TrajectoryGenerator(lim, dt, start=TrajectoryState(tuple(p0)))
        g.set_waypoints([Waypoint(q.pos_ned_m, q.yaw_rad) for q in old[1:]])
        pre = [g.update() for _ in range(int(rng.integers(1, 120)))]
        if g.done:
            continue
        ref = g.state
        res = _synthetic_result(old, ref.pos_ned_m, float(rng.uniform(0.0, 2.0)),
                                [Pose4D(*rng.uniform(-4, 4, 3), float(rng.uniform(-3, 3)))
                                 for _ in range(int(rng.integers(1, 3)))])
        j = join(res, ref.pos_ned_m)
        assert j.waypoints
        before = g.sample_at(g.time_s)
        g.set_waypoints(j.waypoints)
        after = g.sample_at(g.time_s)
        # at the join itself: the same position, velocity and acceleration (nothing jumps)
        for a, b in ((before.pos_ned_m, after.pos_ned_m), (before.vel_ned_m_s, after.vel_ned_m_s),
                     (before.acc_ned_m_s2, after.acc_ned_m_s2)):
            assert np.allclose(a, b, atol=1e-9)
        post = run(g)
        # and on: within the limits, continuous per cycle, at the new goal in the end
        assert_within(pre + post, lim, dt)
        assert np.allclose(post[-1].pos_ned_m, res.path[-1].pos_ned_m, atol=1e-6)


def test_a_late_join_flies_on_from_where_the_reference_is():
    old = [Pose4D(0, 0, -3), Pose4D(10, 0, -3)]
    res = _synthetic_result(old, (0.0, 0.0, -3.0), 2.0, [Pose4D(4, 3, -3), Pose4D(8, 3, -3)])
    on_time = join(res, (1.0, 0.0, -3.0))
    assert not on_time.late and on_time.waypoints[0].pos_ned_m == pytest.approx((2.0, 0.0, -3.0))
    late = join(res, (3.0, 0.0, -3.0))     # already 1 m past the deviation waypoint
    assert late.late and late.waypoints[0].pos_ned_m == pytest.approx((4.0, 3.0, -3.0))


def test_estimated_replanning_time_from_measurements_sets_the_deviation_waypoint():
    here, goal = Pose4D(0, 0, -3), Pose4D(30, 0, -3)
    path = [here, goal]
    measured = [0.010, 0.012, 0.015, 0.030]
    t_rp = estimated_rep_time(here, goal, path, None, CFG, measured)
    assert t_rp == pytest.approx(max(CFG.replan_time_min_s,
                                     CFG.replan_time_factor * float(np.percentile(measured, 95))))
    assert estimated_rep_time(here, goal, path, None, CFG, [5.0]) == CFG.replan_time_max_s
    assert estimated_rep_time(here, goal, path, None, CFG) == pytest.approx(
        CFG.replan_time_min_s + CFG.replan_time_per_m_s * 30.0)
    # the deviation waypoint: where the vehicle is when the plan is ready, v (t_rp + latency), plus the
    # braking distance it needs there to turn onto the new path
    dev = select_deviation_wp(here, (20.0, 0.0, -3.0), path, t_rp, speed_m_s=2.0, config=CFG, brake_distance_m=1.2)
    assert dev.feasible and dev.along_m == pytest.approx(2.0 * (t_rp + CFG.monitor_latency_s) + 1.2)


def test_algorithm3_in_flight_the_new_path_is_joined_without_stopping():
    """A pillar appears on the path ahead of a vehicle cruising at 1 m/s; Algorithm 3 replans from a
    deviation waypoint and the running trajectory is switched onto it: no stop, no jump, clear of the
    pillar."""
    lim = MotionLimits((1.0, 1.0, 0.5), (1.0, 1.0, 1.0), (10.0, 10.0, 10.0), 0.5, 1.0, 10.0, e_max_m=0.25,
                       max_speed_xy_m_s=1.0, max_acc_xy_m_s2=1.0)
    pillar = WorldObject("p", "cylinder", (12.0, 10.0, -4.0), radius_m=0.5, height_m=8.0)
    empty = World("e", GeoOrigin(0, 0, 0), (0.0, 0.0, -8.0), (24.0, 20.0, 0.0), ())
    w = World("w", GeoOrigin(0, 0, 0), (0.0, 0.0, -8.0), (24.0, 20.0, 0.0), (pillar,))
    old = [Pose4D(2.0, 10.0, -4.0), Pose4D(22.0, 10.0, -4.0)]
    dt = 0.02
    g = TrajectoryGenerator(lim, dt, start=TrajectoryState(old[0].pos_ned_m))
    g.set_waypoints([Waypoint(old[1].pos_ned_m, 0.0)])
    pre = [g.update() for _ in range(int(6.0 / dt))]          # cruising by now, 8 m short of the pillar
    ref = g.state
    assert np.linalg.norm(ref.vel_ned_m_s) == pytest.approx(1.0, abs=1e-6)
    planner = RefineRRT(SdfMap(w.signed_distance_m, w.bounds_min_ned_m, w.bounds_max_ned_m, 0.1), CFG)
    planner.prepare()        # the planner kept for this map: its grids are warm when the replan comes
    here = Pose4D(*ref.pos_ned_m, 0.0)
    res = replan(planner, old[1], old, (11.5, 10.0, -4.0), 6.0, q_c=here, speed_m_s=1.0,
                 brake_distance_m=0.7, seed=3, start_state=StartState(ref.vel_ned_m_s, 1.0, 10.0, 0.2),
                 history_s=[0.02, 0.03])
    assert res.status is PlanStatus.SOLVED, res.message
    assert res.deviation.feasible and res.deviation.along_m > 0
    # the plan took some time: the reference flew on meanwhile (as it would in flight)
    pre += [g.update() for _ in range(int(res.t_rp_s / dt))]
    j = join(res, g.state.pos_ned_m)
    assert not j.late
    g.set_waypoints(j.waypoints)
    post = run(g)
    assert_within(pre + post, lim, dt)
    P = np.array([s.pos_ned_m for s in post])
    speed = np.linalg.norm([s.vel_ned_m_s for s in post], axis=1)
    # no stop on the way to (and through) the deviation waypoint
    wp = np.asarray(res.deviation.waypoint.pos_ned_m)
    k = int(np.argmin(np.linalg.norm(P - wp, axis=1)))
    assert np.min(speed[:k + 1]) > 0.2
    # clear of the pillar with the body and the margin (the reference, within the corner tolerance)
    assert np.min(w.signed_distance_m(P)) >= CFG.centre_clearance_m - lim.path_tolerance_m
    assert np.min(empty.signed_distance_m(P)) >= 0.0
    assert np.allclose(P[-1], old[1].pos_ned_m, atol=1e-6)
