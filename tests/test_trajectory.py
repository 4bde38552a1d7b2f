"""Seeded property tests of the trajectory core (planner.trajectory, planner.polynomial).

Thousands of random cases: limits never exceeded, continuity up to acceleration (discrete: no step in
position, velocity or acceleration bigger than the next derivative's bound allows over one cycle),
appended waypoints leave the earlier plan unchanged, brake stops within the analytic bound, a limit
change in flight gives no jump, arcs stay on their circle.  Bad input: a clear error, nothing changes.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from planner.motion_types import (GeneratorStatus, MotionError, MotionLimits, SegmentKind, TrajectoryState,
                                  Waypoint)
from planner.primitives import arc_path, circle_path
from planner.trajectory import TrajectoryGenerator, brake_bound

REL = 1e-6


def random_limits(rng: np.random.Generator) -> MotionLimits:
    v = rng.uniform(0.05, 2.0, 3)
    a = rng.uniform(0.2, 4.0, 3)
    j = np.exp(rng.uniform(math.log(0.5), math.log(2000.0), 3))
    norms = {}
    if rng.random() < 0.5:        # PX4-style horizontal norms on top of the per-axis limits
        norms = dict(max_speed_xy_m_s=float(min(v[:2]) * rng.uniform(0.7, 1.0)),
                     max_acc_xy_m_s2=float(min(a[:2]) * rng.uniform(0.7, 1.0)))
    return MotionLimits(tuple(v), tuple(a), tuple(j), rng.uniform(0.05, 1.0), rng.uniform(0.2, 3.0),
                        float(np.exp(rng.uniform(0, math.log(2000)))), e_max_m=rng.uniform(0.05, 0.5), **norms)


def random_points(rng, n, span=3.0):
    return [tuple(rng.uniform(-span, span, 3)) for _ in range(n)]


def run(gen: TrajectoryGenerator, max_cycles: int = 200_000):
    out = []
    for _ in range(max_cycles):
        out.append(gen.update())
        if gen.done:
            break
    assert gen.done, "trajectory did not finish"
    return out


def arrays(samples):
    P = np.array([s.pos_ned_m + (s.yaw_rad,) for s in samples])
    V = np.array([s.vel_ned_m_s + (s.yaw_rate_rad_s,) for s in samples])
    A = np.array([s.acc_ned_m_s2 for s in samples])
    return P, V, A


NORM_TRANSIENT = math.sqrt(2) - 1     # per-axis caps at the norms bound the norm by sqrt(2)


def assert_within(samples, lim: MotionLimits, dt: float, *, slack_vel=None, slack_acc=None,
                  norm_rel=NORM_TRANSIENT):
    """Velocity, acceleration within the limits; position/velocity/acceleration continuous per cycle.

    Horizontal norms (when the limits have them) hold to ``norm_rel``: exactly (``REL``) on flights from
    rest and on arcs; a replan, append or brake from a moving, accelerating state may overshoot them by
    the jerk-limited transient, within sqrt(2) (per-axis limits always hold exactly)."""
    P, V, A = arrays(samples)
    vmax = np.asarray(lim.vel4) if slack_vel is None else np.maximum(lim.vel4, slack_vel)
    amax = np.asarray(lim.max_acc_ned_m_s2) if slack_acc is None else np.maximum(lim.max_acc_ned_m_s2, slack_acc)
    jmax = np.asarray(lim.max_jerk_ned_m_s3)
    assert np.all(np.abs(V) <= vmax * (1 + REL) + 1e-9), f"velocity limit exceeded: {np.abs(V).max(0)} > {vmax}"
    assert np.all(np.abs(A) <= amax * (1 + REL) + 1e-9), f"acceleration limit exceeded: {np.abs(A).max(0)} > {amax}"
    dA = np.abs(np.diff(A, axis=0))
    assert np.all(dA <= jmax * dt * (1 + REL) + 1e-9), f"jerk limit exceeded: {(dA / dt).max(0)} > {jmax}"
    dV = np.abs(np.diff(V[:, :3], axis=0))
    assert np.all(dV <= amax * dt * (1 + REL) + 1e-9), "velocity jumps"
    dP = np.abs(np.diff(P[:, :3], axis=0))
    assert np.all(dP <= vmax[:3] * dt * (1 + REL) + 1e-9), "position jumps"
    vxy, axy = lim.horizontal_norm_caps()
    if slack_vel is not None:
        vxy = max(vxy, math.hypot(slack_vel[0], slack_vel[1]))
    if slack_acc is not None:
        axy = max(axy, math.hypot(slack_acc[0], slack_acc[1]))
    assert np.all(np.hypot(V[:, 0], V[:, 1]) <= vxy * (1 + norm_rel) + 1e-9), \
        f"horizontal speed norm exceeded: {np.hypot(V[:, 0], V[:, 1]).max()} > {vxy}"
    assert np.all(np.hypot(A[:, 0], A[:, 1]) <= axy * (1 + norm_rel) + 1e-9), \
        f"horizontal acceleration norm exceeded: {np.hypot(A[:, 0], A[:, 1]).max()} > {axy}"


def moving_generator(rng, lim, dt, engine="ruckig"):
    """A generator part-way along a random flight (so its state is a reachable moving state)."""
    g = TrajectoryGenerator(lim, dt, start=TrajectoryState(tuple(rng.uniform(-1, 1, 3))), engine=engine)
    g.set_waypoints(random_points(rng, int(rng.integers(1, 4))))
    pre = [g.update() for _ in range(int(rng.integers(1, 80)))]
    return g, pre


@pytest.mark.parametrize("seed", range(2))
def test_random_flights_stay_within_limits_and_continuous(seed):
    rng = np.random.default_rng(1000 + seed)
    for _case in range(150):
        lim = random_limits(rng)
        dt = float(rng.choice([0.02, 0.05]))
        g, pre = moving_generator(rng, lim, dt)
        # online: a new target from the moving state (ReplanFlyLinearTo)
        wps = [Waypoint(p, float(rng.uniform(-3, 3))) for p in random_points(rng, int(rng.integers(1, 5)))]
        g.set_waypoints(wps)
        post = run(g)
        assert_within(pre, lim, dt, norm_rel=REL)
        assert_within(pre + post, lim, dt)
        samples = pre + post
        assert np.allclose(samples[-1].pos_ned_m, wps[-1].pos_ned_m, atol=1e-6)
        assert samples[-1].done and np.allclose(samples[-1].vel_ned_m_s, 0)


@pytest.mark.parametrize("seed", range(2))
def test_pass_through_waypoints_are_reached_and_path_within_tolerance(seed):
    rng = np.random.default_rng(2000 + seed)
    for _case in range(100):
        lim = random_limits(rng)
        dt = 0.05
        start = tuple(rng.uniform(-1, 1, 3))
        g = TrajectoryGenerator(lim, dt, start=TrajectoryState(start))
        wps = random_points(rng, int(rng.integers(2, 6)))
        g.set_waypoints(wps)
        samples = run(g)
        assert_within(samples, lim, dt, norm_rel=0.011)    # corners are checked with a 1 % margin
        P = np.array([s.pos_ned_m for s in samples])
        # every waypoint is passed exactly (a segment ends on it)
        for w in wps:
            assert np.min(np.linalg.norm(P - np.asarray(w), axis=1)) < 1e-6
        # and the path stays within tolerance of the polyline
        legs = [np.asarray(start)] + [np.asarray(w) for w in wps]
        for p in P[:: max(1, len(P) // 200)]:
            d = min(_dist_to_segment(p, a, b) for a, b in zip(legs[:-1], legs[1:]))
            assert d <= lim.path_tolerance_m + 1e-6


def _dist_to_segment(p, a, b):
    ab = b - a
    L2 = float(ab @ ab)
    if L2 < 1e-12:
        return float(np.linalg.norm(p - a))
    u = min(1.0, max(0.0, float((p - a) @ ab) / L2))
    return float(np.linalg.norm(p - (a + u * ab)))


@pytest.mark.parametrize("seed", range(2))
def test_append_leaves_earlier_plan_and_samples_unchanged(seed):
    rng = np.random.default_rng(3000 + seed)
    for _case in range(60):
        lim = random_limits(rng)
        dt = 0.02
        g = TrajectoryGenerator(lim, dt, start=TrajectoryState(tuple(rng.uniform(-1, 1, 3))))
        g.set_waypoints(random_points(rng, int(rng.integers(1, 4))))
        emitted = [g.update() for _ in range(int(rng.integers(1, 400)))]
        infos = g.segment_infos()
        last_start = infos[-1].start_time_s
        horizon = max(g.time_s, last_start)
        probe = np.arange(g.time_s, horizon + 1e-9, dt)[:300]     # the plan from now to the final segment
        before = [g.sample_at(t) for t in probe]
        g.append(random_points(rng, int(rng.integers(1, 4))))
        after = [g.sample_at(t) for t in probe]
        for b, a in zip(before, after):
            for f in ("pos_ned_m", "vel_ned_m_s", "acc_ned_m_s2"):
                assert np.allclose(getattr(b, f), getattr(a, f), rtol=0, atol=1e-9), (f, b, a)
        samples = emitted + run(g)
        assert_within(samples, lim, dt)   # no jump across the append either


@pytest.mark.parametrize("seed", range(2))
def test_brake_stops_within_analytic_bound(seed):
    rng = np.random.default_rng(4000 + seed)
    for _case in range(250):
        lim = random_limits(rng)
        dt = float(rng.choice([0.01, 0.02]))
        g, pre = moving_generator(rng, lim, dt)
        s0 = g.state
        bound = g.brake()
        assert g.status is GeneratorStatus.BRAKING or g.done
        t0 = g.time_s
        samples = run(g)
        assert_within(pre + samples, lim, dt)
        end = samples[-1]
        assert np.allclose(end.vel_ned_m_s, 0, atol=1e-9) and np.allclose(end.acc_ned_m_s2, 0, atol=1e-9)
        assert g.time_s - t0 <= bound.time_s + dt + 1e-9
        moved = np.abs(np.asarray(end.pos_ned_m) - np.asarray(s0.pos_ned_m))
        assert np.all(moved <= np.asarray(bound.distance_ned_m) + 1e-6), (moved, bound)


def test_brake_bound_is_exact_from_constant_velocity():
    lim = MotionLimits((1, 1, 1), (1, 1, 1), (10, 10, 10), 1, 1, 10)
    b = brake_bound(TrajectoryState((0, 0, 0), (1.0, 0, 0)), lim)
    assert b.time_s == pytest.approx(1.0 / 1 + 1 / 10)
    assert b.distance_ned_m[0] == pytest.approx(1.0 ** 2 / 2 + 1.0 * 1 / (2 * 10))
    g = TrajectoryGenerator(lim, 0.001, start=TrajectoryState((0, 0, 0), (1.0, 0, 0)))
    g.brake()
    samples = run(g)
    assert samples[-1].pos_ned_m[0] == pytest.approx(b.distance_ned_m[0], abs=1e-6)


@pytest.mark.parametrize("seed", range(2))
def test_limit_change_in_flight_no_jump(seed):
    rng = np.random.default_rng(5000 + seed)
    for _case in range(80):
        lim1, lim2 = random_limits(rng), random_limits(rng)
        dt = 0.02
        g, pre = moving_generator(rng, lim1, dt)
        st = g.state
        g.set_limits(lim2)
        post = run(g)
        # across the switch: the sample after it continues from the state before it
        first = post[0]
        for k in range(3):
            j_bound = max(lim1.max_jerk_ned_m_s3[k], lim2.max_jerk_ned_m_s3[k])
            assert abs(first.acc_ned_m_s2[k] - st.acc_ned_m_s2[k]) <= j_bound * dt * (1 + REL) + 1e-9
            a_bound = max(abs(st.acc_ned_m_s2[k]), lim1.max_acc_ned_m_s2[k], lim2.max_acc_ned_m_s2[k])
            assert abs(first.pos_ned_m[k] - st.pos_ned_m[k]) <= (abs(st.vel_ned_m_s[k]) + a_bound * dt) * dt + 1e-9
        # a state beyond the new limits is brought back within them; jerk always within the new ones
        _, V, A = arrays(post)
        dA = np.abs(np.diff(A, axis=0))
        assert np.all(dA <= np.asarray(lim2.max_jerk_ned_m_s3) * dt * (1 + REL) + 1e-9)
        tail = post[len(post) // 2:]
        # (the velocity may first grow by a0^2 / 2j while the acceleration is brought to zero)
        over = [abs(st.vel_ned_m_s[k]) + st.acc_ned_m_s2[k] ** 2 / (2 * lim2.max_jerk_ned_m_s3[k]) for k in range(3)]
        assert_within(tail, lim2, dt, slack_vel=over + [abs(st.yaw_rate_rad_s)],
                      slack_acc=[abs(x) for x in st.acc_ned_m_s2])
        assert np.all(np.abs(arrays(post[-5:])[1][:, :3]) <= np.asarray(lim2.max_vel_ned_m_s) + 1e-9)


@pytest.mark.parametrize("seed", range(1))
def test_arcs_follow_the_circle_within_limits(seed):
    rng = np.random.default_rng(6000 + seed)
    done = 0
    while done < 40:
        lim = random_limits(rng)
        p1, p2, p3 = random_points(rng, 3, span=2.0)
        try:
            arc = arc_path(p1, p2, p3) if rng.random() < 0.5 else circle_path(p1, p2, p3)
        except MotionError:
            continue
        if arc.circle.radius_m > 5 or arc.length_m > 25:
            continue
        done += 1
        dt = 0.02
        g = TrajectoryGenerator(lim, dt, start=TrajectoryState(tuple(rng.uniform(-1, 1, 3))))
        g.set_waypoints([arc])
        samples = run(g)
        assert_within(samples, lim, dt)
        assert_within([s for s in samples if s.kind is SegmentKind.ARC], lim, dt, norm_rel=REL)
        c, r = np.asarray(arc.circle.center_ned_m), arc.circle.radius_m
        on_arc = [s for s in samples if s.kind is SegmentKind.ARC]
        assert on_arc
        for s in on_arc:
            assert abs(np.linalg.norm(np.asarray(s.pos_ned_m) - c) - r) < 1e-9
            assert abs(float(np.dot(np.asarray(s.pos_ned_m) - c, arc.circle.normal_ned))) < 1e-9


@pytest.mark.parametrize("seed", range(1))
def test_quintic_engine_within_limits(seed):
    rng = np.random.default_rng(7000 + seed)
    for _case in range(12):
        lim = random_limits(rng)
        dt = 0.05
        g, pre = moving_generator(rng, lim, dt, engine="quintic")
        g.append(random_points(rng, 2))
        samples = pre + run(g)
        assert_within(samples, lim, dt)
        g.brake()


# ----------------------------------------------------------------------------------------- bad input

LIM = MotionLimits((0.5, 0.5, 0.3), (2, 2, 2), (2000, 2000, 2000), 0.2, 2, 2000)


@pytest.mark.parametrize("bad", [(0, 0, 0), (-1, 1, 1), (1, float("nan"), 1)])
def test_limits_zero_negative_or_nan_are_refused(bad):
    with pytest.raises(MotionError, match="max_vel_ned_m_s"):
        MotionLimits(bad, (1, 1, 1), (1, 1, 1), 1, 1, 1)
    with pytest.raises(MotionError, match="yaw_max_rate_rad_s"):
        MotionLimits((1, 1, 1), (1, 1, 1), (1, 1, 1), 0.0, 1, 1)


@pytest.mark.parametrize("wps, match", [
    ([(1, float("nan"), -2)], "waypoint\\[0\\]"),
    ([(1, 1, -2), (float("inf"), 0, 0)], "waypoint\\[1\\]"),
    ([(100, 0, -2)], "outside the geofence"),
    ([], "at least one"),
    ([(1, 2)], "waypoint\\[0\\]"),
])
def test_bad_waypoints_error_before_anything_moves(wps, match):
    g = TrajectoryGenerator(LIM, 0.02, start=TrajectoryState((0, 0, -2)), geofence_ned_m=((-10, -10, -10), (10, 10, 0)))
    g.set_waypoints([(1, 0, -2)])
    g.update()
    plan_before = [g.sample_at(t) for t in np.arange(0, 3, 0.1)]
    with pytest.raises(MotionError, match=match):
        g.set_waypoints(wps)
    with pytest.raises(MotionError):
        g.append(wps if wps else [(float("nan"), 0, 0)])
    assert [g.sample_at(t) for t in np.arange(0, 3, 0.1)] == plan_before


def test_bad_generator_arguments():
    with pytest.raises(MotionError, match="dt_s"):
        TrajectoryGenerator(LIM, 0.0)
    with pytest.raises(MotionError, match="engine"):
        TrajectoryGenerator(LIM, 0.02, engine="spline")
    with pytest.raises(MotionError, match="limits"):
        TrajectoryGenerator({"v": 1}, 0.02)
    with pytest.raises(MotionError, match="geofence"):
        TrajectoryGenerator(LIM, 0.02, geofence_ned_m=((0, 0, 0), (0, 0, 0)))


def test_arc_outside_geofence_is_refused():
    g = TrajectoryGenerator(LIM, 0.02, start=TrajectoryState((0, 0, -2)), geofence_ned_m=((-3, -3, -5), (3, 3, 0)))
    with pytest.raises(MotionError, match="geofence"):
        g.set_waypoints([circle_path((2, 0, -2), (4, 2, -2), (2, 4, -2))])    # reaches n=4
    assert g.done and g.state.pos_ned_m == (0.0, 0.0, -2.0)
