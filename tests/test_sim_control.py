"""Pure low-level control of the simulated autopilot: profiles, PX4 parameter mapping, set-point
shaping within the profile limits, bumpless limit changes, attitude construction, mixer.
No JSBSim, no MAVLink here (tests/test_sim_vehicle.py flies the whole vehicle)."""

from __future__ import annotations

import math

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from asv_common.yamlio import ConfigError
from asv_common.mathx import quat_from_euler, quat_rotate, quat_to_euler
from sim_autopilot.control import AttitudeControl, ControlLimits, Mixer, SetpointShaper, attitude_from_body_z
from sim_autopilot.dynamics import F450_AIRFRAME
from asv_common.profiles import (PX4_PROFILE_PARAMS, UnknownProfileError, load_profiles, load_profiles_text,
                                 params_to_profile)
from sim_autopilot.params import PROFILE_PARAM, profile_params

from .conftest import CONFIGS

G = 9.80665


# --- profiles -------------------------------------------------------------------------------------

def test_default_profiles_hold_the_seed_table_and_transit():
    t = load_profiles(CONFIGS / "profiles.yaml")
    assert t.names == ("transit", "cont1", "cont2", "cont3")
    c1, c2, c3 = t.by_name("cont1"), t.by_name("cont2"), t.by_name("cont3")
    assert (c1.e_max_m, c2.e_max_m, c3.e_max_m) == (0.25, 0.15, 0.1)
    assert c1.max_acc_m_s2[0] == pytest.approx(0.2 * G)
    assert c3.max_acc_m_s2[0] == pytest.approx(0.05 * G)
    assert c1.max_vel_m_s == (0.5, 0.5, 0.3)
    assert c1.yaw_max_rate_rad_s == 0.2 and c1.yaw_max_step_rad == 0.1
    tr = t.by_index(0)
    assert tr.name == "transit" and tr.max_vel_m_s[0] == 2.0
    assert t.default.name == "cont1"
    with pytest.raises(UnknownProfileError, match="unknown controller profile 'cont9'"):
        t.by_name("cont9")


BAD = """\
yaw: {max_step_rad: 0.1, max_rate_rad_s: 0.2, max_acc_rad_s2: 1.9, max_jerk_rad_s3: 2000}
profiles:
  - name: a
    index: 1
    e_max_m: 0.2
    max_vel_m_s: [0.5, 0.5, -0.3]
    max_acc_m_s2: [1, 1, 1]
    max_jerk_m_s3: [5, 5, 5]
default: a
"""


def test_bad_profile_file_names_file_line_and_field():
    with pytest.raises(ConfigError) as e:
        load_profiles_text(BAD, "p.yaml")
    assert str(e.value).startswith("p.yaml:6: profiles[0].max_vel_m_s:")
    with pytest.raises(ConfigError, match=r"p.yaml:\d+: profiles\[0\].colour: unknown field"):
        load_profiles_text(BAD.replace("[0.5, 0.5, -0.3]", "[0.5, 0.5, 0.3]\n    colour: red"), "p.yaml")
    with pytest.raises(ConfigError, match="default: 'b' is not a profile name"):
        load_profiles_text(BAD.replace("-0.3", "0.3").replace("default: a", "default: b"), "p.yaml")


def test_profile_to_px4_params_and_back():
    t = load_profiles(CONFIGS / "profiles.yaml")
    for p in t.profiles:
        params = profile_params(p)
        assert set(params) == set(PX4_PROFILE_PARAMS) | {PROFILE_PARAM}
        assert params["ASV_CTRL_PROF"] == p.index
        assert params["MPC_YAWRAUTO_MAX"] == pytest.approx(math.degrees(p.yaw_max_rate_rad_s))
        back = params_to_profile(params, p)
        assert back.max_vel_m_s == pytest.approx(p.max_vel_m_s)
        assert back.max_acc_m_s2 == pytest.approx(p.max_acc_m_s2)
        assert back.yaw_max_rate_rad_s == pytest.approx(p.yaw_max_rate_rad_s)
    c1 = t.by_name("cont1")
    faster = params_to_profile({"MPC_XY_VEL_MAX": 1.5, "MPC_Z_VEL_MAX_DN": 0.2}, c1)
    assert faster.max_vel_m_s == (1.5, 1.5, 0.2)
    for bad in (math.nan, -1.0, 0.0, "2", math.inf):
        with pytest.raises(ValueError, match="MPC_XY_VEL_MAX"):
            params_to_profile({"MPC_XY_VEL_MAX": bad}, c1)


# --- set-point shaping ----------------------------------------------------------------------------

def _run_shaper(lim: ControlLimits, target, seconds: float, dt=0.004):
    sh = SetpointShaper(lim, dt)
    sh.reset((0.0, 0.0, 0.0), (0.0, 0.0, 0.0), (0.0, 0.0, 0.0), 0.0)
    refs = [sh.update(target, None, None, target_yaw, None)
            for target_yaw in [0.0] for _ in range(int(seconds / dt))]
    return sh, refs


@settings(max_examples=30, deadline=None)
@given(st.tuples(st.floats(-6, 6), st.floats(-6, 6), st.floats(-3, 3)),
       st.sampled_from(["transit", "cont1", "cont2", "cont3"]))
def test_position_step_reference_stays_within_profile_limits(target, name):
    p = load_profiles(CONFIGS / "profiles.yaml").by_name(name)
    lim = ControlLimits.from_profile(p)
    t_move = max(math.hypot(target[0], target[1]) / p.max_vel_m_s[0], abs(target[2]) / p.max_vel_m_s[2])
    sh, refs = _run_shaper(lim, target, seconds=t_move + 8.0)
    for r in refs:
        # horizontal speed: a norm limit (within the 0.125 % the per-axis floor allows)
        assert math.hypot(r.vel_ned_m_s[0], r.vel_ned_m_s[1]) <= p.max_vel_m_s[0] * 1.00125 + 1e-9
        for i in range(3):
            assert abs(r.vel_ned_m_s[i]) <= p.max_vel_m_s[i] * (1 + 1e-6) + 1e-9
            assert abs(r.acc_ned_m_s2[i]) <= p.max_acc_m_s2[i] * (1 + 1e-6) + 1e-9
    assert refs[-1].pos_ned_m == pytest.approx(target, abs=1e-3)
    assert sh.failures == 0


def test_shaper_limits_jerk_of_the_reference():
    p = load_profiles(CONFIGS / "profiles.yaml").by_name("transit")
    dt = 0.004
    _, refs = _run_shaper(ControlLimits.from_profile(p), (5.0, 0.0, 0.0), 6.0, dt)
    jerks = [abs(b.acc_ned_m_s2[0] - a.acc_ned_m_s2[0]) / dt for a, b in zip(refs, refs[1:])]
    assert max(jerks) <= p.max_jerk_m_s3[0] * 1.01


def test_profile_change_mid_motion_is_bumpless():
    """From transit (2 m/s) to cont3 (0.1 m/s, 0.05 g) while cruising: the reference acceleration
    never jumps and stays within the larger profile's limit."""
    t = load_profiles(CONFIGS / "profiles.yaml")
    dt = 0.004
    sh = SetpointShaper(ControlLimits.from_profile(t.by_name("transit")), dt)
    sh.reset((0.0, 0.0, 0.0), (0.0, 0.0, 0.0), (0.0, 0.0, 0.0), 0.0)
    refs = []
    for k in range(int(12.0 / dt)):
        if k == int(2.0 / dt):
            sh.set_limits(ControlLimits.from_profile(t.by_name("cont3")))
        refs.append(sh.update((30.0, 0.0, 0.0), None, None, 0.0, None))
    acc = [r.acc_ned_m_s2[0] for r in refs]
    steps = [abs(b - a) for a, b in zip(acc, acc[1:])]
    assert max(steps) <= 6.0 * dt * 1.05 + 1e-6         # transit's jerk bound, also across the switch
    assert max(abs(a) for a in acc) <= 0.3 * G * 1.001
    assert abs(refs[-1].vel_ned_m_s[0]) <= 0.1 + 1e-3  # it slowed to cont3's speed
    assert sh.failures == 0


def test_velocity_setpoint_is_rate_limited():
    p = load_profiles(CONFIGS / "profiles.yaml").by_name("cont1")
    sh = SetpointShaper(ControlLimits.from_profile(p), 0.004)
    sh.reset((0.0, 0.0, 0.0), (0.0, 0.0, 0.0), (0.0, 0.0, 0.0), 0.0)
    refs = [sh.update(None, (3.0, 0.0, math.nan), None, None, None) for _ in range(1000)]
    assert refs[-1].vel_ned_m_s[0] == pytest.approx(0.5, abs=1e-3)   # clipped to the profile's max
    assert max(abs(r.acc_ned_m_s2[0]) for r in refs) <= p.max_acc_m_s2[0] * 1.001


def test_yaw_target_takes_the_short_way_within_yaw_rate():
    p = load_profiles(CONFIGS / "profiles.yaml").by_name("cont1")
    sh = SetpointShaper(ControlLimits.from_profile(p), 0.004)
    sh.reset((0.0, 0.0, 0.0), (0.0, 0.0, 0.0), (0.0, 0.0, 0.0), 3.0)
    refs = [sh.update((0.0, 0.0, 0.0), None, None, -3.0, None) for _ in range(3000)]
    # from 3.0 to -3.0 the short way is +0.283 rad through pi
    assert max(abs(r.yaw_rate_rad_s) for r in refs) <= 0.2 + 1e-9
    assert all(r.yaw_rate_rad_s >= -1e-9 for r in refs)
    assert math.cos(refs[-1].yaw_rad - (-3.0)) == pytest.approx(1.0, abs=1e-6)


def test_shaper_rejects_bad_dt():
    p = load_profiles(CONFIGS / "profiles.yaml").default
    for dt in (0.0, -1.0, math.nan):
        with pytest.raises(ValueError, match="dt_s"):
            SetpointShaper(ControlLimits.from_profile(p), dt)


# --- attitude -------------------------------------------------------------------------------------

@settings(max_examples=60, deadline=None)
@given(st.floats(-0.6, 0.6), st.floats(-0.6, 0.6), st.floats(-3.1, 3.1))
def test_attitude_from_body_z_has_that_axis_and_heading(roll, pitch, yaw):
    q = quat_from_euler(roll, pitch, yaw)
    z = quat_rotate(q, (0.0, 0.0, 1.0))
    q2 = attitude_from_body_z(z, yaw)
    z2 = quat_rotate(q2, (0.0, 0.0, 1.0))
    assert z2 == pytest.approx(z, abs=1e-9)
    x2 = quat_rotate(q2, (1.0, 0.0, 0.0))
    # the body x axis lies in the vertical plane of the heading
    assert -math.sin(yaw) * x2[0] + math.cos(yaw) * x2[1] == pytest.approx(0.0, abs=1e-9)
    r, p, y = quat_to_euler(q2)
    assert math.cos(y - yaw) > 0.99


def test_attitude_control_turns_toward_the_setpoint():
    ac = AttitudeControl()
    level = quat_from_euler(0.0, 0.0, 0.0)
    assert ac.update(level, level) == pytest.approx((0.0, 0.0, 0.0), abs=1e-12)
    rx, ry, rz = ac.update(level, quat_from_euler(0.1, 0.0, 0.0))
    assert rx > 0 and abs(ry) < 1e-9 and abs(rz) < 1e-9
    rx, ry, rz = ac.update(level, quat_from_euler(0.0, -0.1, 0.0))
    assert ry < 0
    rx, ry, rz = ac.update(level, quat_from_euler(0.0, 0.0, 0.5))
    assert rz > 0 and rz < ac.update(level, quat_from_euler(0.5, 0.0, 0.0))[0]  # yaw weighted less


# --- mixer ----------------------------------------------------------------------------------------

def test_mixer_hover_and_torque_directions():
    m = Mixer(F450_AIRFRAME)
    w = F450_AIRFRAME.mass_kg * G
    out = m.mix(w, (0.0, 0.0, 0.0))
    assert sum(out.rotor_thrust_n) == pytest.approx(w, rel=1e-6)
    assert len(set(round(t, 9) for t in out.rotor_thrust_n)) == 1
    assert 0.35 < out.collective < 0.5          # hover throttle of this airframe
    fr, al, fl, ar = m.mix(w, (0.2, 0.0, 0.0)).rotor_thrust_n   # roll right: left rotors push harder
    assert fl > fr and al > ar
    fr, al, fl, ar = m.mix(w, (0.0, 0.2, 0.0)).rotor_thrust_n   # pitch up: front rotors harder
    assert fr > ar and fl > al
    fr, al, fl, ar = m.mix(w, (0.0, 0.0, 0.05)).rotor_thrust_n  # yaw right: +1 sense rotors harder
    assert fr > fl and al > ar
    assert sum((fr, al, fl, ar)) == pytest.approx(w, rel=1e-6)


@settings(max_examples=100, deadline=None)
@given(st.floats(0.0, 100.0), st.floats(-5, 5), st.floats(-5, 5), st.floats(-2, 2))
def test_mixer_output_always_within_rotor_range(thrust, tx, ty, tz):
    m = Mixer(F450_AIRFRAME)
    out = m.mix(thrust, (tx, ty, tz))
    assert all(m.t_min - 1e-9 <= t <= m.t_max + 1e-9 for t in out.rotor_thrust_n)
    assert all(0.0 <= u <= 1.0 for u in out.throttles)
    # roll/pitch keep their direction even when saturated
    fr, al, fl, ar = out.rotor_thrust_n
    if tx > 0.5:
        assert fl + al >= fr + ar
    if ty > 0.5:
        assert fr + fl >= al + ar


def test_thrust_curve_inverse():
    af = F450_AIRFRAME
    for u in (0.1, 0.25, 0.41, 0.6, 0.95):
        assert af.throttle_for(af.thrust_at(u)) == pytest.approx(u, abs=1e-9)


@pytest.mark.parametrize("direction_deg", [0.0, 30.0, 45.0, 80.0])
def test_horizontal_speed_is_a_norm_limit(direction_deg):
    p = load_profiles(CONFIGS / "profiles.yaml").by_name("transit")
    a = math.radians(direction_deg)
    target = (8.0 * math.cos(a), 8.0 * math.sin(a), 0.0)
    _, refs = _run_shaper(ControlLimits.from_profile(p), target, 10.0)
    speeds = [math.hypot(r.vel_ned_m_s[0], r.vel_ned_m_s[1]) for r in refs]
    assert max(speeds) <= p.max_vel_m_s[0] * 1.05
    assert max(speeds) >= p.max_vel_m_s[0] * 0.95          # and it does use the allowed speed
    assert refs[-1].pos_ned_m == pytest.approx(target, abs=1e-3)
    # nearly a straight line (acceleration is limited per axis, as in PX4: the path bows a little)
    for r in refs[::25]:
        cross = r.pos_ned_m[0] * math.sin(a) - r.pos_ned_m[1] * math.cos(a)
        assert abs(cross) < 0.15
