"""The trajectory generator's brake, for every controller profile of configs/profiles.yaml, from several
speeds and directions: the distance it takes is within 10 % of the jerk-limited analytic stopping distance
v²/2a + v·a/2j (and never beyond the generator's own bound ``brake_bound``)."""

from __future__ import annotations

import math

import numpy as np
import pytest

from asv_common.profiles import load_profiles
from planner.motion_types import MotionLimits, TrajectoryState, Waypoint
from planner.segments import stopping_distance_m
from planner.trajectory import TrajectoryGenerator, brake_bound
from tests.conftest import CONFIGS

DT = 0.02


def profile_limits(jerk_cap: float | None) -> dict[str, MotionLimits]:
    """The table's rows as the trajectory's limits (``MotionLimits.from_profile``: horizontal speed and
    acceleration also as PX4's norms), with the jerk optionally capped at what the airframe follows (the
    control manager caps it at 10 m/s³ for ``asv sim``)."""
    table = load_profiles(CONFIGS / "profiles.yaml")
    return {p.name: MotionLimits.from_profile(p, max_jerk_cap_m_s3=jerk_cap) for p in table.profiles}


PROFILES = {cap: profile_limits(cap) for cap in (None, 10.0)}
NAMES = ("transit", "cont1", "cont2", "cont3")
DIRECTIONS = {"north": (1.0, 0.0, 0.0), "north-east": (1.0, 1.0, 0.0), "30deg": (math.cos(0.52), math.sin(0.52), 0.0),
              "down": (0.0, 0.0, 1.0), "up": (0.0, 0.0, -1.0)}


def cruise_then_brake(lim: MotionLimits, u: np.ndarray, speed: float):
    """Fly along u at ``speed`` (the limits capped at it) until the reference cruises, then brake."""
    capped = lim.capped(speed)
    gen = TrajectoryGenerator(capped, DT, start=TrajectoryState((0.0, 0.0, -50.0)))
    gen.set_waypoints([Waypoint(tuple(np.array([0.0, 0.0, -50.0]) + u * (30.0 * speed + 5.0)))])
    for _ in range(200_000):
        s = gen.update()
        v = np.linalg.norm(s.vel_ned_m_s)
        if v >= 0.999 * min(speed, _axis_speed(lim, u)) and np.linalg.norm(s.acc_ned_m_s2) < 1e-9:
            break
    else:
        raise AssertionError("never reached cruise")
    at = gen.state
    bound = brake_bound(at, capped)
    gen.brake()
    for _ in range(200_000):
        s = gen.update()
        if gen.done:
            break
    assert gen.done
    moved = np.array(s.pos_ned_m) - np.array(at.pos_ned_m)
    assert np.linalg.norm(s.vel_ned_m_s) == 0.0
    return at, capped, float(np.linalg.norm(moved)), bound, moved


def _axis_speed(lim: MotionLimits, u: np.ndarray) -> float:
    """The fastest cruise along u the limits allow."""
    vxy, _ = lim.horizontal_norm_caps()
    h = math.hypot(u[0], u[1])
    caps = [lim.max_vel_ned_m_s[k] / abs(u[k]) for k in range(3) if abs(u[k]) > 1e-9]
    if h > 1e-9:
        caps.append(vxy / h)
    return min(caps)


def analytic(lim: MotionLimits, u: np.ndarray, speed: float) -> float:
    """v²/2a + v·a/2j along the direction: a = the horizontal norm (or the vertical axis's limit)."""
    if abs(u[2]) > 0.99:
        a, j = lim.max_acc_ned_m_s2[2], lim.max_jerk_ned_m_s3[2]
    else:
        a, j = lim.horizontal_norm_caps()[1], lim.max_jerk_ned_m_s3[0]
    return stopping_distance_m(speed, a, j)


@pytest.mark.parametrize("cap", [None, 10.0], ids=["table jerk", "jerk 10"])
@pytest.mark.parametrize("name", NAMES)
def test_brake_distance_within_ten_percent_of_the_analytic_bound(name, cap):
    lim = PROFILES[cap][name]
    worst = 0.0
    for dname, d in DIRECTIONS.items():
        u = np.asarray(d) / np.linalg.norm(d)
        top = _axis_speed(lim, u)
        for frac in (0.25, 0.5, 0.75, 1.0):
            speed = frac * top
            at, capped, dist, bound, moved = cruise_then_brake(lim, u, speed)
            v = float(np.linalg.norm(at.vel_ned_m_s))
            ref = analytic(lim, u, v)
            err = (dist - ref) / ref
            worst = max(worst, abs(err))
            assert abs(err) <= 0.10, (f"{name} {dname} at {v:.3f} m/s: braked in {dist:.4f} m, "
                                      f"analytic {ref:.4f} m ({100 * err:+.1f} %)")
            assert dist <= float(np.linalg.norm(bound.distance_ned_m)) * (1 + 1e-6) + 1e-9
            # it stops straight: along the way it was going
            assert float(np.dot(moved, u)) >= 0.99 * dist
    assert worst <= 0.10
