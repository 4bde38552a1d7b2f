"""Path monitor (companion/monitor.py) and Algorithm 3 replanning (planner/replan.py).

A straight inspection leg through open space; then the map learns of an obstacle on it.  What the
vehicle does depends on how soon it would reach it: far → REPLAN, near → ESCAPE, imminent → BRAKE,
none → CONTINUE.  Maps are real: exact world geometry (SdfMap) and the mapper's OccupancyMap.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import pytest

from companion.monitor import MonitorAction, MonitorLimits, PathMonitor, assess
from asv_common.world import GeoOrigin, World, WorldObject
from planner.config import PlannerConfig
from planner.replan import replan, select_deviation_wp, set_threshold, estimated_rep_time
from planner.rrt import RefineRRT, warm_up
from planner.types import PlanStatus, Pose4D
from planner.worldmap import SdfMap


@pytest.fixture(autouse=True, scope="module")
def _compiled_planner():
    # the companion compiles the planner's kernels before it links to the autopilot; a replan under a
    # 0.24 s budget must not spend it compiling on a fresh checkout either
    warm_up()

CFG = PlannerConfig()          # the planner's defaults (= the shipped companion.yaml's planner section)
G = 9.80665
LIMITS = MonitorLimits.from_config(CFG, max_decel_m_s2=0.2 * G)   # Cont.1: 0.2 g
PATH = (Pose4D(0.0, 0.0, -3.0, 0.0), Pose4D(10.0, 0.0, -3.0, 0.0), Pose4D(20.0, 0.0, -3.0, 0.0))
OPEN = World("open", GeoOrigin(0, 0, 0), (-5.0, -10.0, -10.0), (25.0, 10.0, 0.0), ())
CRATE = WorldObject("crate", "box", (12.0, 0.0, -3.0), (1.0, 2.0, 2.0))     # near face at north 11.5
WITH_CRATE = World("open+crate", OPEN.origin, OPEN.bounds_min_ned_m, OPEN.bounds_max_ned_m, (CRATE,))


@dataclass(frozen=True)
class State:
    position_ned_m: tuple
    velocity_ned_m_s: tuple
    yaw_rad: float = 0.0


def sdf(world: World) -> SdfMap:
    return SdfMap(world.signed_distance_m, world.bounds_min_ned_m, world.bounds_max_ned_m, 0.1)


def test_clear_path_continues():
    d = assess(PATH, State((2.0, 0.0, -3.0), (0.5, 0.0, 0.0)), sdf(OPEN), LIMITS, CFG)
    assert d.action is MonitorAction.CONTINUE and math.isinf(d.t_c_s)


def test_far_obstacle_replans_from_a_deviation_waypoint_before_it():
    m = sdf(WITH_CRATE)
    d = assess(PATH, State((1.0, 0.0, -3.0), (0.5, 0.0, 0.0)), m, LIMITS, CFG)
    assert d.action is MonitorAction.REPLAN, d.reason
    assert d.t_c_s >= d.t_e_s > d.t_b_s
    assert d.collision_ned_m[0] == pytest.approx(11.5 - CFG.min_clearance_m, abs=0.06)
    wp = d.deviation.waypoint
    assert d.deviation.feasible
    assert 1.0 < wp.north_m < d.collision_ned_m[0] - d.brake_distance_m   # ahead, but short of the obstacle
    assert float(m.clearance_m(np.array([wp.pos_ned_m]))[0]) >= CFG.min_clearance_m


def test_near_obstacle_escapes_backwards_through_free_space():
    m = sdf(WITH_CRATE)
    # 1.5 m from the collision point at 0.5 m/s: 3 s — enough to stop (t_b ~ 0.33 s), not to replan + escape
    d = assess(PATH, State((9.5, 0.0, -3.0), (0.5, 0.0, 0.0)), m, LIMITS, CFG)
    assert d.action is MonitorAction.ESCAPE, d.reason
    assert d.t_b_s <= d.t_c_s < d.t_e_s
    wps = np.array([w.pos_ned_m for w in d.escape_waypoints])
    assert len(wps) >= 2
    assert wps[-1][0] < 9.5 + 0.5                                   # it ends up backing away, not closer
    assert np.linalg.norm(wps[-1] - np.array(d.collision_ned_m)) > np.linalg.norm(
        np.array([9.5, 0.0, -3.0]) - np.array(d.collision_ned_m))
    assert WITH_CRATE.signed_distance_m(wps).min() >= CFG.min_clearance_m


def test_imminent_obstacle_brakes():
    m = sdf(WITH_CRATE)
    # 2 m/s, the collision point 0.8 m ahead: stopping distance 2²/(2·1.96) + 2·0.2 = 1.42 m
    d = assess(PATH, State((10.2, 0.0, -3.0), (2.0, 0.0, 0.0)), m, LIMITS, CFG)
    assert d.action is MonitorAction.BRAKE, d.reason
    assert d.t_c_s < d.t_b_s and d.brake_distance_m == pytest.approx(4 / (2 * 0.2 * G) + 0.4)


def test_the_same_obstacle_by_speed_brake_escape_replan():
    """At one spot, only the speed changes the answer: the seed's ordering t_b < t_e."""
    m = sdf(WITH_CRATE)
    acts = [assess(PATH, State((7.0, 0.0, -3.0), (v, 0.0, 0.0)), m, LIMITS, CFG).action
            for v in (4.0, 1.5, 0.3)]
    assert acts == [MonitorAction.BRAKE, MonitorAction.ESCAPE, MonitorAction.REPLAN]


def test_deviation_from_the_path_replans_from_here():
    d = assess(PATH, State((5.0, 2.0, -3.0), (0.5, 0.0, 0.0)), sdf(OPEN), LIMITS, CFG)
    assert d.action is MonitorAction.REPLAN and "off the path" in d.reason
    assert d.deviation.waypoint.pos_ned_m == (5.0, 2.0, -3.0)


def test_bad_state_or_path_brakes_and_bad_limits_are_refused():
    m = sdf(OPEN)
    assert assess(PATH, State((float("nan"), 0.0, -3.0), (0.5, 0, 0)), m, LIMITS, CFG).action is MonitorAction.BRAKE
    assert assess(PATH, object(), m, LIMITS, CFG).action is MonitorAction.BRAKE
    assert assess((), State((0.0, 0.0, -3.0), (0, 0, 0)), m, LIMITS, CFG).action is MonitorAction.BRAKE
    with pytest.raises(ValueError, match="max_decel_m_s2"):
        MonitorLimits(max_decel_m_s2=0.0)
    with pytest.raises(ValueError, match="latency_s"):
        MonitorLimits(max_decel_m_s2=1.0, latency_s=float("nan"))


def test_occupancy_map_obstacle_seen_on_the_path_triggers_replan():
    """The mapper's real OccupancyMap: free prior, then occupied cells of a crate appear on the path."""
    from mapper.occupancy import OccupancyMap
    om = OccupancyMap.from_world(OPEN)
    om.fill_unknown(-2.0)
    assert assess(PATH, State((1.0, 0.0, -3.0), (0.5, 0.0, 0.0)), om, LIMITS, CFG).action is MonitorAction.CONTINUE
    g = np.stack(np.meshgrid(np.arange(11.55, 12.5, 0.1), np.arange(-0.95, 1.0, 0.1), np.arange(-3.95, -2.0, 0.1),
                             indexing="ij"), -1).reshape(-1, 3)
    flat, inside = om._flat_index(g)
    om.set_values(flat[inside], 3.0)
    d = assess(PATH, State((1.0, 0.0, -3.0), (0.5, 0.0, 0.0)), om, LIMITS, CFG)
    assert d.action is MonitorAction.REPLAN, d.reason
    assert d.collision_ned_m[0] == pytest.approx(11.5 - CFG.min_clearance_m, abs=0.25)


def test_algorithm3_replan_goes_round_the_new_obstacle():
    m = sdf(WITH_CRATE)
    here = Pose4D(1.0, 0.0, -3.0, 0.0)
    d = assess(PATH, State(here.pos_ned_m, (0.5, 0.0, 0.0)), m, LIMITS, CFG)
    assert d.action is MonitorAction.REPLAN
    planner = RefineRRT(m, CFG)
    r = replan(planner, PATH[-1], PATH, d.collision_ned_m, d.t_c_s, q_c=here, speed_m_s=0.5,
               brake_distance_m=d.brake_distance_m, seed=3)
    assert r.status is PlanStatus.SOLVED, r.message
    assert r.deviation.waypoint == d.deviation.waypoint
    pts = np.array([q.pos_ned_m for q in r.path])
    assert np.allclose(pts[0], here.pos_ned_m) and np.allclose(pts[-1], PATH[-1].pos_ned_m)
    # the kept prefix is the old path up to the deviation waypoint
    assert all(abs(q.east_m) < 1e-9 for q in r.deviation.prefix)
    dense = np.concatenate([a + (b - a) * np.linspace(0, 1, 200)[:, None] for a, b in zip(pts[:-1], pts[1:])])
    assert WITH_CRATE.signed_distance_m(dense).min() >= CFG.min_clearance_m - 1e-6
    assert 0 < r.t_rp_s <= CFG.replan_time_max_s
    assert r.threshold > CFG.weights.length * r.deviation.waypoint.distance_m(PATH[-1])


def test_replan_helpers_follow_the_seed():
    here, goal = Pose4D(0.0, 0.0, -3.0, 0.0), Pose4D(20.0, 0.0, -3.0, 0.0)
    t_near = estimated_rep_time(here, Pose4D(2.0, 0.0, -3.0, 0.0), PATH, None, CFG)
    t_far = estimated_rep_time(here, goal, PATH, None, CFG)
    assert CFG.replan_time_min_s <= t_near <= t_far <= CFG.replan_time_max_s
    # less time to collision → a looser threshold (accept sooner)
    assert set_threshold(here, goal, 0.2, 1.0, CFG) > set_threshold(here, goal, 0.2, 20.0, CFG)
    # too little room between vehicle and obstacle: the deviation is reported infeasible
    dev = select_deviation_wp(Pose4D(9.0, 0.0, -3.0, 0.0), (11.0, 0.0, -3.0), PATH, 1.0, speed_m_s=2.0, config=CFG,
                              brake_distance_m=1.4)
    assert not dev.feasible and "no room" in dev.reason


def test_path_monitor_component_reports_a_new_obstacle_under_a_manual_clock():
    import asyncio

    from companion.clock import ManualClock

    async def main():
        clock = ManualClock()
        maps = {"m": sdf(OPEN)}
        seen = []
        mon = PathMonitor(state_source=lambda: State((1.0, 0.0, -3.0), (0.5, 0.0, 0.0)),
                          map_source=lambda: maps["m"], limits_source=lambda: LIMITS,
                          on_decision=seen.append, clock=clock, config=CFG, period_s=0.1)
        async with asyncio.TaskGroup() as tg:
            await mon.start(tg)
            mon.set_path(PATH)
            for _ in range(3):
                await asyncio.sleep(0)
                clock.advance(0.1)
                await asyncio.sleep(0)
            assert mon.assessments >= 1 and not seen       # clear path: nothing to report
            maps["m"] = sdf(WITH_CRATE)                    # the map learns of the crate
            mon.poke()
            for _ in range(5):
                await asyncio.sleep(0)
            await mon.stop()
        return seen

    seen = asyncio.run(main())
    assert seen and seen[0].action is MonitorAction.REPLAN


URGENCY = {MonitorAction.CONTINUE: 0, MonitorAction.REPLAN: 1, MonitorAction.ESCAPE: 2, MonitorAction.BRAKE: 3}


def test_faster_or_closer_is_never_less_urgent():
    """Property over a grid of positions and speeds: speeding up, or being nearer the obstacle, never
    turns a more urgent decision into a less urgent one."""
    m = sdf(WITH_CRATE)
    speeds = [0.05, 0.2, 0.5, 1.0, 1.5, 2.0, 3.0, 4.0]
    norths = [0.0, 2.0, 4.0, 6.0, 7.0, 8.0, 9.0, 9.5, 10.0, 10.5]
    table = {(x, v): URGENCY[assess(PATH, State((x, 0.0, -3.0), (v, 0.0, 0.0)), m, LIMITS, CFG).action]
             for x in norths for v in speeds}
    for x in norths:
        row = [table[(x, v)] for v in speeds]
        assert row == sorted(row), (x, row)
    for v in speeds:
        col = [table[(x, v)] for x in norths]
        assert col == sorted(col), (v, col)
    assert set(table.values()) >= {1, 2, 3}


def test_unseen_space_within_the_stopping_distance_is_an_obstacle_beyond_it_is_not():
    """The vehicle never moves into space it has not seen free: unknown space inside the braking distance
    stops it; the same unknown space farther ahead leaves the flight alone (the planner pays c_unk for it)."""
    from companion.monitor import braking_distance_m

    class Open:
        bounds_min_ned_m = np.array([-50.0, -50.0, -20.0])
        bounds_max_ned_m = np.array([50.0, 50.0, 0.0])
        resolution_m = 0.1

        def clearance_m(self, pts):
            return np.full(len(pts), 10.0)

    class St:
        position_ned_m = (0.0, 0.0, -3.0)
        velocity_ned_m_s = (1.0, 0.0, 0.0)
        yaw_rad = 0.0

    lim = MonitorLimits(max_decel_m_s2=1.0, latency_s=0.2, min_clearance_m=0.5)
    path = [Pose4D(0, 0, -3, 0), Pose4D(20, 0, -3, 0)]
    d_b = braking_distance_m(1.0, lim)
    near = assess(path, St(), Open(), lim, CFG, unknown_fn=lambda p: np.asarray(p)[:, 0] > 0.3)
    assert near.action is MonitorAction.BRAKE and near.collision_along_m <= d_b + 0.5
    far = assess(path, St(), Open(), lim, CFG, unknown_fn=lambda p: np.asarray(p)[:, 0] > d_b + 2.0)
    assert far.action is MonitorAction.CONTINUE
