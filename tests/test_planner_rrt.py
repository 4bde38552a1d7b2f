"""Refine_RRT (planner/rrt.py): valid paths on a dense re-check, limits, determinism, monotone cost, bad input.

Worlds are real geometry (asv_common.world objects) planned on through planner.worldmap.SdfMap; the
dense re-check here is independent of the planner's own (its own densification and the world's SDF).
"""

from __future__ import annotations

import math
import time

import numpy as np
import pytest

from asv.bench.planner import narrow_passage_world, random_world
from asv_common.world import GeoOrigin, World, WorldObject, load_world
from planner.config import CostWeights, PlannerConfig, PlannerConfigError, config_from_dict, load_planner_config
from planner.rrt import RefineRRT, wrap_pi
from planner.types import ClearanceMap, PlanStatus, Pose4D
from planner.worldmap import SdfMap, box_unknown
from tests.conftest import CONFIGS

CFG = PlannerConfig()          # the planner's defaults (= the shipped companion.yaml's planner section)


def sdf_map(world: World, unknown=None) -> SdfMap:
    return SdfMap(world.signed_distance_m, world.bounds_min_ned_m, world.bounds_max_ned_m, 0.1, unknown=unknown)


def check_path(world: World, res, start: Pose4D, goal: Pose4D, cfg: PlannerConfig, unknown=None) -> None:
    """What a user relies on: clearance everywhere, limits per segment, ends where asked."""
    assert res.status is PlanStatus.SOLVED, res.message
    p = np.array([[q.north_m, q.east_m, q.down_m] for q in res.path])
    assert np.allclose(p[0], start.pos_ned_m)
    assert np.allclose(p[-1], goal.pos_ned_m, atol=1e-9)
    assert abs(wrap_pi(res.path[0].yaw_rad - start.yaw_rad)) < 1e-9
    assert abs(wrap_pi(res.path[-1].yaw_rad - goal.yaw_rad)) < 1e-6
    dense = []
    for a, b in zip(p[:-1], p[1:]):
        n = max(2, int(np.linalg.norm(b - a) / 0.01) + 2)
        dense.append(a + (b - a) * np.linspace(0, 1, n)[:, None])
    dense = np.concatenate(dense)
    d = world.signed_distance_m(dense)
    assert d.min() >= cfg.min_clearance_m - 1e-6, f"clearance {d.min():.3f} m"
    assert np.all(world.in_bounds(dense))
    if unknown is not None and cfg.unknown == "forbid":
        assert not unknown(dense).any()
    for qa, qb in zip(res.path[:-1], res.path[1:]):
        assert abs(wrap_pi(qb.yaw_rad - qa.yaw_rad)) <= cfg.max_yaw_change_rad + 1e-6
        h = math.hypot(qb.north_m - qa.north_m, qb.east_m - qa.east_m)
        dz = abs(qb.down_m - qa.down_m)
        if dz > 1e-9:
            assert math.atan2(dz, h) <= cfg.max_climb_angle_rad + 1e-6
    assert len(res.segments) == len(res.path) - 1
    assert res.min_clearance_m >= cfg.min_clearance_m - 1e-9
    # cost history never rises and ends at the reported cost
    h = res.cost_history
    assert all(b <= a for a, b in zip(h[:-1], h[1:]))
    assert h[-1] == pytest.approx(res.cost.total)


def free_pose(world: World, rng, lo, hi, margin: float) -> Pose4D:
    for _ in range(1000):
        p = rng.uniform(lo, hi)
        if world.signed_distance_m(p[None])[0] > margin:
            return Pose4D(*map(float, p), float(rng.uniform(-math.pi, math.pi)))
    raise AssertionError("no free pose")


def test_sdfmap_is_a_clearance_map():
    w = load_world(CONFIGS / "worlds" / "plant.yaml")
    m = sdf_map(w)
    assert isinstance(m, ClearanceMap)
    c = m.clearance_m(np.array([[20.0, 0.0, -4.0], [0.0, 0.0, -3.0]]))
    assert c[0] == 0.0 and c[1] == pytest.approx(3.0)


def test_random_worlds_paths_are_valid_and_limits_hold():
    rng = np.random.default_rng(3)
    for k in range(4):
        w = random_world(100 + k, 8 + 3 * k, 6 + 2 * k)
        planner = RefineRRT(sdf_map(w), CFG)
        for _ in range(2):
            s = free_pose(w, rng, [0.5, 0.5, -7.5], [3.0, 19.5, -0.8], 1.0)
            g = free_pose(w, rng, [17.0, 0.5, -7.5], [19.5, 19.5, -0.8], 1.0)
            res = planner.plan(s, g, timeout_s=20.0, threshold=math.inf, seed=k)
            check_path(w, res, s, g, CFG)


def test_narrow_passage_is_found():
    w = narrow_passage_world(2.4)
    planner = RefineRRT(sdf_map(w), CFG)
    s, g = Pose4D(2.0, 5.0, -2.0, 0.0), Pose4D(18.0, 15.0, -6.0, 1.0)
    res = planner.plan(s, g, timeout_s=30.0, threshold=math.inf, seed=1)
    check_path(w, res, s, g, CFG)
    crossing = [q for q in res.path]
    assert any(q.north_m < 10 for q in crossing) and any(q.north_m > 10 for q in crossing)


def test_plant_world_with_refinement_cost_decreases():
    w = load_world(CONFIGS / "worlds" / "plant.yaml")
    planner = RefineRRT(sdf_map(w), CFG)
    s, g = Pose4D(0.0, -8.0, -2.0, 0.0), Pose4D(22.0, -8.0, -4.0, math.pi)
    res = planner.plan(s, g, timeout_s=60.0, seed=4, max_iterations=6)
    check_path(w, res, s, g, CFG)
    assert res.iterations == 6
    assert res.cost.length_m > 22.0 - 1e-6
    terms = res.cost
    wt = CFG.weights
    assert terms.total == pytest.approx(wt.length * terms.length_m + wt.angular * terms.angular_rad
                                        + wt.waypoints * terms.waypoints + wt.obstacle * terms.obstacle_m
                                        + wt.unknown * terms.unknown_m)


def test_same_seed_same_path():
    w = random_world(5, 14, 10)
    m = sdf_map(w)
    s, g = Pose4D(1.0, 2.0, -3.0, 0.0), Pose4D(19.0, 18.0, -4.0, 2.0)
    a = RefineRRT(m, CFG).plan(s, g, timeout_s=30.0, seed=11, max_iterations=3)
    b = RefineRRT(m, CFG).plan(s, g, timeout_s=30.0, seed=11, max_iterations=3)
    assert a.status is PlanStatus.SOLVED
    assert a.path == b.path and a.cost == b.cost


def test_segment_constraints_tighten_near_surfaces():
    wall = WorldObject("wall", "box", (10.0, 10.0, -4.0), (0.4, 20.0, 8.0))
    w = World("wall", GeoOrigin(0, 0, 0), (0.0, 0.0, -8.0), (20.0, 20.0, 0.0), (wall,))
    planner = RefineRRT(sdf_map(w), CFG)
    # along the wall with the vehicle's centre 0.8 m from its face, then away into the open
    s, m_, g = Pose4D(9.0, 2.0, -4.0, 0.0), Pose4D(9.0, 8.0, -4.0, 0.0), Pose4D(4.0, 8.0, -4.0, 0.0)
    near = planner.plan(s, m_, timeout_s=10.0, seed=0, threshold=math.inf)
    far = planner.plan(m_, g, timeout_s=10.0, seed=0, threshold=math.inf)
    assert near.status is PlanStatus.SOLVED and far.status is PlanStatus.SOLVED
    assert near.segments[0].e_max_m == pytest.approx(0.1) and near.segments[0].max_speed_m_s == pytest.approx(0.1)
    assert far.segments[-1].e_max_m == pytest.approx(0.25)
    # clearance is reported from the vehicle's body, as min_clearance_m is set
    assert near.segments[0].min_clearance_m == pytest.approx(0.8 - CFG.body_radius_m, abs=0.02)


def test_unknown_forbidden_is_never_entered_and_penalised_is_avoided():
    w = World("open", GeoOrigin(0, 0, 0), (0.0, 0.0, -8.0), (20.0, 20.0, 0.0), ())
    unk = box_unknown((8.0, 0.0, -8.0), (12.0, 14.0, 0.0))
    s, g = Pose4D(2.0, 5.0, -4.0, 0.0), Pose4D(18.0, 5.0, -4.0, 0.0)
    forbid = RefineRRT(sdf_map(w, unk), CFG.with_(unknown="forbid"))
    res = forbid.plan(s, g, timeout_s=20.0, seed=2, threshold=math.inf)
    check_path(w, res, s, g, CFG, unknown=unk)
    pen = RefineRRT(sdf_map(w, unk), CFG.with_(unknown="penalise"))
    res2 = pen.plan(s, g, timeout_s=60.0, seed=2, max_iterations=12)
    assert res2.status is PlanStatus.SOLVED
    # going round costs ~ 2*9 m extra; crossing 4 m of unknown costs 40 at weight 10: it goes round
    assert res2.cost.unknown_m < 0.5
    goal_in_unknown = Pose4D(10.0, 5.0, -4.0, 0.0)
    assert forbid.plan(s, goal_in_unknown, timeout_s=1.0).status is PlanStatus.GOAL_INVALID
    assert pen.plan(s, goal_in_unknown, timeout_s=10.0, seed=0, threshold=math.inf).status is PlanStatus.SOLVED


def test_optimal_planner_alternative_gives_valid_paths():
    w = random_world(21, 8, 6)
    cfg = CFG.with_(algorithm="bitstar")
    s, g = Pose4D(1.0, 2.0, -3.0, 0.0), Pose4D(19.0, 18.0, -4.0, 1.0)
    res = RefineRRT(sdf_map(w), cfg).plan(s, g, timeout_s=10.0, seed=3, threshold=math.inf)  # first solution
    check_path(w, res, s, g, cfg)


@pytest.mark.parametrize("case", ["start_in_obstacle", "goal_out_of_bounds", "nan", "timeout_zero",
                                  "timeout_negative", "threshold_nan", "not_a_pose", "start_at_clearance_edge"])
def test_bad_input_gives_clear_status_fast(case):
    w = load_world(CONFIGS / "worlds" / "plant.yaml")
    planner = RefineRRT(sdf_map(w), CFG)
    s, g = Pose4D(0.0, 0.0, -3.0, 0.0), Pose4D(18.0, 2.0, -3.0, 0.0)
    kw = dict(timeout_s=1.0)
    expect = PlanStatus.INVALID_INPUT
    if case == "start_in_obstacle":
        s, expect = Pose4D(20.0, 0.0, -4.0, 0.0), PlanStatus.START_INVALID
    elif case == "goal_out_of_bounds":
        g, expect = Pose4D(100.0, 0.0, -4.0, 0.0), PlanStatus.GOAL_INVALID
    elif case == "nan":
        g = Pose4D(float("nan"), 0.0, -4.0, 0.0)
    elif case == "timeout_zero":
        kw["timeout_s"] = 0.0
    elif case == "timeout_negative":
        kw["timeout_s"] = -1.0
    elif case == "threshold_nan":
        kw["threshold"] = float("nan")
    elif case == "not_a_pose":
        s = (0.0, 0.0, -3.0, 0.0)
    elif case == "start_at_clearance_edge":
        s, expect = Pose4D(19.5, 0.0, -4.0, 0.0), PlanStatus.START_INVALID  # 0.3 m from the wall's face
    t = time.monotonic()
    res = planner.plan(s, g, **kw)
    assert res.status is expect, res.message
    assert res.message and not res.path
    assert time.monotonic() - t < 5.0  # a generous bound against hangs, not a speed figure


def test_unreachable_goal_times_out_and_preemption_stops():
    box = [WorldObject(f"f{i}", "box", c, sz) for i, (c, sz) in enumerate([
        ((15.0, 10.0, -2.0), (6.0, 6.0, 0.4)), ((15.0, 10.0, -6.0), (6.0, 6.0, 0.4)),
        ((12.0, 10.0, -4.0), (0.4, 6.0, 4.4)), ((18.0, 10.0, -4.0), (0.4, 6.0, 4.4)),
        ((15.0, 7.0, -4.0), (6.0, 0.4, 4.4)), ((15.0, 13.0, -4.0), (6.0, 0.4, 4.4))])]
    w = World("cage", GeoOrigin(0, 0, 0), (0.0, 0.0, -8.0), (20.0, 20.0, 0.0), tuple(box))
    planner = RefineRRT(sdf_map(w), CFG)
    s, g = Pose4D(2.0, 2.0, -4.0, 0.0), Pose4D(15.0, 10.0, -4.0, 0.0)  # inside the closed cage
    res = planner.plan(s, g, timeout_s=0.3, seed=0)
    assert res.status in (PlanStatus.TIMEOUT, PlanStatus.APPROXIMATE)
    if res.status is PlanStatus.APPROXIMATE:  # an approximate path is valid but ends outside the cage
        assert res.path[-1].distance_m(g) > 1.0
    assert res.status is not PlanStatus.SOLVED
    calls = []

    def stop():
        calls.append(1)
        return len(calls) > 50

    res = planner.plan(s, g, timeout_s=30.0, seed=0, stop=stop)
    assert res.status is PlanStatus.PREEMPTED
    assert planner.plan(Pose4D(2, 2, -4, 0), Pose4D(5, 5, -4, 0), timeout_s=1.0,
                        stop=lambda: True).status is PlanStatus.PREEMPTED


def test_injected_clock_bounds_the_search():
    """The caller's clock drives the timeout: a fake clock that jumps past the budget ends the call."""
    w = random_world(8, 24, 20)
    planner = RefineRRT(sdf_map(w), CFG)
    t = [0.0]

    def clock():
        t[0] += 0.01
        return t[0]

    res = planner.plan(Pose4D(1.0, 1.0, -3.0, 0.0), Pose4D(19.0, 19.0, -5.0, 0.0), timeout_s=0.5, clock=clock,
                       seed=0)
    assert res.elapsed_s <= 0.5 + 0.5  # a few clock reads after the deadline, not a whole new search
    assert res.status in (PlanStatus.SOLVED, PlanStatus.TIMEOUT, PlanStatus.APPROXIMATE)


def test_config_errors_name_the_field(tmp_path):
    with pytest.raises(PlannerConfigError, match="weights.length"):
        PlannerConfig(weights=CostWeights(length=-1.0))
    with pytest.raises(PlannerConfigError, match="weights.obstacle"):
        PlannerConfig(weights=CostWeights(obstacle=float("nan")))
    with pytest.raises(PlannerConfigError, match="at least one weight"):
        PlannerConfig(weights=CostWeights(0, 0, 0, 0, 0))
    with pytest.raises(PlannerConfigError, match="algorithm"):
        config_from_dict({"algorithm": "dijkstra"})
    p = tmp_path / "planner.yaml"
    p.write_text("planner:\n  min_clearance_m: 0.5\n  max_speed: 3\n")
    with pytest.raises(PlannerConfigError, match="max_speed: unknown key"):
        load_planner_config(p)
    p.write_text("planner:\n  weights: {length: -2}\n")
    with pytest.raises(PlannerConfigError, match=str(p)):
        load_planner_config(p)
