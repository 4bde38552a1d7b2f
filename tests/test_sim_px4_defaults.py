"""``asv sim`` boots as PX4 does (issue 11): PX4's parameter table, limits and gains from the MPC_* parameters,
PX4's velocity limit rule, and the optional estimator wander.  Pure, no sockets."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings, strategies as st

from asv_common.px4 import px4_param_table
from sim_autopilot.control import constrain_xy
from sim_autopilot.params import NO_PROFILE, PROFILE_PARAM, ParamStore, limits_profile, position_gains
from sim_autopilot.types import CommandKind, FlightCommand


def test_boots_with_every_value_and_range_of_px4s_table():
    table = px4_param_table()
    ps = ParamStore()
    assert len(table) > 100
    for name, p in table.items():
        assert name in ps, name
        d = ps.definition(name)
        assert d.default == p.value and d.type == p.type, name
        assert d.min == (-math.inf if p.min is None else p.min) and d.max == (math.inf if p.max is None else p.max)
    assert ps.get("MPC_XY_VEL_MAX") == 12.0 and ps.get("MPC_JERK_MAX") == 8.0 and ps.get("MPC_XY_CRUISE") == 5.0
    assert ps.get_int(PROFILE_PARAM) == NO_PROFILE          # no profile of the seed's table is imposed


def test_the_vehicle_flies_its_mpc_parameters_clamped_into_px4s_ranges():
    ps = ParamStore()
    lp = limits_profile(ps)
    assert lp.max_vel_m_s == (12.0, 12.0, 1.5)               # vertical: the smaller of up (3) and down (1.5)
    assert lp.max_acc_m_s2 == (3.0, 3.0, 3.0) and lp.max_jerk_m_s3 == (8.0, 8.0, 8.0)
    assert lp.yaw_max_rate_rad_s == pytest.approx(math.radians(45.0))
    ps.set("MPC_XY_VEL_MAX", 25.0)                           # PX4 stores it (max 20) ...
    ps.set("MPC_ACC_HOR", 0.5)                               # ... and this (min 2)
    assert ps.get("MPC_XY_VEL_MAX") == 25.0
    lp = limits_profile(ps)
    assert lp.max_vel_m_s[0] == 20.0 and lp.max_acc_m_s2[0] == 2.0      # flown inside PX4's range
    ps.set("MPC_XY_P", 2.0)
    ps.set("MPC_XY_VEL_I_ACC", 5.0)
    ps.set("MPC_TILTMAX_AIR", 30.0)
    g = position_gains(ps)
    assert (g.pos_p_xy_1_s, g.vel_i_xy_1_s2, g.vel_p_xy_1_s) == (2.0, 5.0, 1.8)
    assert g.tilt_max_rad == pytest.approx(math.radians(30.0))


@settings(max_examples=300, derandomize=True, deadline=None)
@given(st.tuples(st.floats(-20, 20), st.floats(-20, 20)), st.tuples(st.floats(-20, 20), st.floats(-20, 20)),
       st.floats(0.01, 15))
def test_velocity_limit_keeps_the_position_correction_first(v0, v1, vmax):
    out = constrain_xy(v0, v1, vmax)
    n = math.hypot(*out)
    total = (v0[0] + v1[0], v0[1] + v1[1])
    if math.hypot(*total) <= vmax:
        assert out == pytest.approx(total)
    else:
        assert n == pytest.approx(vmax, rel=1e-6, abs=1e-9)
        if math.hypot(*v0) >= vmax:                          # the correction alone fills the limit
            assert out[0] * v0[1] == pytest.approx(out[1] * v0[0], abs=1e-6)


def _hovering(**kw):
    from sim_autopilot.vehicle import SimVehicle
    return SimVehicle(None, limits_profile(ParamStore()), start_pos_ned_m=(0.0, 0.0, -3.0), **kw)


def test_a_client_asking_for_1_m_s_east_gets_1_m_s():
    """What a MAVSDK client sees in offboard with set_velocity_ned(0, 1, 0): PX4's limits, not 0.5 m/s."""
    v = _hovering()
    cmd = FlightCommand(CommandKind.TRAJECTORY, pos_ned_m=(math.nan, math.nan, -3.0), vel_ned_m_s=(0.0, 1.0, math.nan),
                        yaw_rad=0.0)
    for _ in range(300):
        st_ = v.step(0.02, cmd)
    assert st_.vel_ned_m_s[1] == pytest.approx(1.0, abs=0.05)


def test_estimator_wander_is_flown_and_reported_not_the_truth():
    v = _hovering(seed=3)
    v.set_estimator_noise(0.07, 0.5)
    hold = FlightCommand(CommandKind.TRAJECTORY, pos_ned_m=(0.0, 0.0, -3.0), vel_ned_m_s=(0.0, 0.0, 0.0), yaw_rad=0.0)
    errs, est_dev = [], []
    for i in range(1500):
        s = v.step(0.02, hold)
        if i > 250:
            errs.append(s.est_error_ned_m)
            est_dev.append(math.dist(s.estimated().pos_ned_m, (0.0, 0.0, -3.0)))
    e = np.asarray(errs)
    assert 0.04 < float(e.std(axis=0).mean()) < 0.1                 # the wander's standard deviation per axis
    assert 0.1 < float(np.percentile(est_dev, 95)) < 0.35             # PX4 SIH's floor: 0.12-0.27 m p95
    v.set_estimator_noise(0.0)
    assert v.step(0.02, hold).est_error_ned_m == (0.0, 0.0, 0.0)
    with pytest.raises(ValueError):
        v.set_estimator_noise(-1.0)
