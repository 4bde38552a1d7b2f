"""The fleet's deconfliction rule (companion/deconflict.py): trajectories compared in time, the right of way."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from companion.deconflict import (SharedTrajectory, conflicts_with_right_of_way, first_conflict, has_right_of_way,
                                  priority_key)


def line(vid: str, a, b, *, t0: float = 0.0, duration_s: float = 10.0, dt: float = 0.25, moving: bool = True):
    n = int(duration_s / dt) + 1
    pts = tuple(tuple(float(x) for x in np.asarray(a) + (np.asarray(b) - np.asarray(a)) * k / (n - 1))
                for k in range(n))
    return SharedTrajectory(vid, t0, dt, pts, 0.3, moving)


def test_crossing_at_the_same_time_is_a_conflict_at_the_crossing():
    a = line("asv1", (0, -5, -3), (10, 5, -3))
    b = line("asv2", (0, 5, -3), (10, -5, -3))
    c = first_conflict(b, a, required_m=2.5, start_s=0.0, horizon_s=10.0, step_s=0.1)
    assert c is not None and c.other == "asv1"
    assert c.separation_m < 2.5
    assert 3.5 < c.own_ned_m[0] < 5.0          # just before the crossing at north 5
    assert c.t_s < 5.0


def test_the_same_paths_at_other_times_do_not_conflict_unless_within_the_slack():
    a = line("asv1", (0, -5, -3), (10, 5, -3))
    b = line("asv2", (0, 5, -3), (10, -5, -3), t0=8.0)      # reaches the crossing 8 s later
    assert first_conflict(b, a, required_m=2.5, start_s=0.0, horizon_s=20.0, step_s=0.1) is None
    assert first_conflict(b, a, required_m=2.5, start_s=0.0, horizon_s=20.0, step_s=0.1, slack_s=9.0) is not None


def test_a_vehicle_holding_stays_where_its_trajectory_ends():
    a = line("asv1", (0, 0, -3), (10, 0, -3), duration_s=5.0)
    hover = SharedTrajectory("asv2", 0.0, 0.25, ((10.0, 1.0, -3.0),), 0.3, False)
    c = first_conflict(hover, a, required_m=2.0, start_s=0.0, horizon_s=20.0, step_s=0.25)
    assert c is not None and c.separation_m < 2.0 and c.t_s < 5.0     # before asv1 arrives beside it
    # long after its last sample asv1 is still at its end point
    assert a.positions_at(np.array([100.0]))[0] == pytest.approx((10.0, 0.0, -3.0))


def test_right_of_way_is_natural_order_and_only_vehicles_with_it_count():
    assert [v for v in sorted(["asv10", "asv2", "asv1"], key=priority_key)] == ["asv1", "asv2", "asv10"]
    assert has_right_of_way("asv2", "asv10") and not has_right_of_way("asv10", "asv2")
    a = line("asv1", (0, -5, -3), (10, 5, -3))
    b = line("asv2", (0, 5, -3), (10, -5, -3))
    kw = dict(required_m=2.5, start_s=0.0, horizon_s=10.0, step_s=0.1, slack_s=0.5)
    assert [c.other for c in conflicts_with_right_of_way("asv2", b, {"asv1": a}, **kw)] == ["asv1"]
    assert conflicts_with_right_of_way("asv1", a, {"asv2": b}, **kw) == []      # asv1 goes first


def test_a_malformed_trajectory_message_is_refused_with_a_short_reason():
    good = line("asv1", (0, 0, -3), (1, 0, -3)).as_dict()
    assert SharedTrajectory.from_dict(good).samples_ned_m[0] == (0.0, 0.0, -3.0)
    for bad in ({}, {**good, "samples_ned_m": []}, {**good, "samples_ned_m": [[0, 0]]},
                {**good, "samples_ned_m": [[0, 0, float("nan")]]}, {**good, "dt_s": 0}, {**good, "vehicle_id": 3},
                {**good, "samples_ned_m": [[0, 0, 0]] * 5000}, [1, 2]):
        with pytest.raises(ValueError) as e:
            SharedTrajectory.from_dict(bad)
        assert len(str(e.value)) < 120


pts = st.tuples(*[st.floats(-20, 20, allow_nan=False)] * 3)


@settings(max_examples=150, deadline=None)
@given(a0=pts, a1=pts, b0=pts, b1=pts, offset=st.floats(-5, 5), required=st.floats(0.5, 6))
def test_first_conflict_agrees_with_a_brute_force_check(a0, a1, b0, b1, offset, required):
    a = line("asv1", a0, a1)
    b = line("asv2", b0, b1, t0=offset)
    t = np.arange(0.0, 10.0 + 1e-9, 0.1)
    d = np.linalg.norm(b.positions_at(t) - a.positions_at(t), axis=1)
    c = first_conflict(b, a, required_m=required, start_s=0.0, horizon_s=10.0, step_s=0.1)
    if np.all(d >= required):
        assert c is None
    else:
        assert c is not None
        assert c.t_s == pytest.approx(t[np.argmax(d < required)])
        assert math.isclose(c.separation_m, float(d[np.argmax(d < required)]), abs_tol=1e-9)
