"""The shared leaf: the setpoint type and its SET_POSITION_TARGET_LOCAL_NED codec, the PX4 mode table and
parameter codec, controller profiles and their PX4 parameters, small math.  Pure; seeded property tests
where a rule holds for every input."""

from __future__ import annotations

import math
import struct

import pytest
from hypothesis import given, settings, strategies as st

from asv_common.mathx import (quat_from_euler, quat_mul, quat_conj, quat_rotate, quat_to_euler, quat_to_rotmat,
                              rotate_yaw, wrap_pi)
from asv_common.mavlink import MAVLINK_MSG_ID_PROTOCOL_VERSION, enum_name, mavlink
from asv_common.profiles import (PX4_PROFILE_PARAMS, ControllerProfile, UnknownProfileError, load_profiles_text,
                                 params_to_profile, px4_params)
from asv_common.px4 import (HASH_CHECK_PARAM, PX4_MODES, ParamCodecError, base_mode, custom_mode,
                            decode_hash_check, decode_param_value, encode_hash_check, encode_param_value,
                            mode_from_custom, mode_from_main_sub, mode_name, set_mode_params)
from asv_common.setpoint import (NAN3, SetpointError, TrajectorySetpoint, encode_set_position_target,
                                 from_position_target, to_position_target)
from asv_common.yamlio import ConfigError

NAN = math.nan
INT32 = mavlink.MAV_PARAM_TYPE_INT32
REAL32 = mavlink.MAV_PARAM_TYPE_REAL32


# ---- setpoint --------------------------------------------------------------------------------------------

def _fields(mask, **kw):
    d = dict(type_mask=mask, coordinate_frame=mavlink.MAV_FRAME_LOCAL_NED, x=1.0, y=2.0, z=-3.0, vx=0.1, vy=0.2,
             vz=0.3, afx=0.01, afy=0.02, afz=0.03, yaw=0.5, yaw_rate=0.1, time_boot_ms=1500)
    d.update(kw)
    return d


def test_mavsdk_masks_decode_as_mavsdk_means_them():
    sp = from_position_target(_fields(2552))                 # set_position_ned: position + yaw
    assert sp.position_ned_m == (1.0, 2.0, -3.0) and not sp.controls_velocity and not sp.controls_acceleration
    assert sp.yaw_rad == 0.5 and not sp.controls_yaw_rate and sp.timestamp_s == 1.5
    sp = from_position_target(_fields(2503))                 # set_velocity_ned: velocity + yaw
    assert not sp.controls_position and sp.velocity_ned_m_s == (0.1, 0.2, 0.3) and sp.yaw_rad == 0.5
    sp = from_position_target(_fields(3576))                 # position only, no yaw
    assert sp.position_ned_m == (1.0, 2.0, -3.0) and not sp.controls_yaw and not sp.controls_yaw_rate
    # and what the companion sends for them is exactly those masks
    assert to_position_target(TrajectorySetpoint(0.0, (1, 2, -3), yaw_rad=0.5))[0] == 2552
    assert to_position_target(TrajectorySetpoint(0.0, velocity_ned_m_s=(1, 0, 0), yaw_rad=0.0))[0] == 2503
    assert to_position_target(TrajectorySetpoint(0.0, (1, 2, -3)))[0] == 3576


def test_per_axis_nan_is_an_uncontrolled_axis_on_the_wire():
    sp = TrajectorySetpoint(2.0, position_ned_m=(NAN, NAN, -3.0), yaw_rad=0.2)   # altitude only
    mask, f = to_position_target(sp)
    assert mask & mavlink.POSITION_TARGET_TYPEMASK_X_IGNORE and mask & mavlink.POSITION_TARGET_TYPEMASK_Y_IGNORE
    assert not mask & mavlink.POSITION_TARGET_TYPEMASK_Z_IGNORE
    assert f["x"] == 0.0 and f["z"] == -3.0 and f["coordinate_frame"] == mavlink.MAV_FRAME_LOCAL_NED
    back = from_position_target({**f, "type_mask": mask}, timestamp_s=2.0)
    assert math.isnan(back.position_ned_m[0]) and back.position_ned_m[2] == -3.0


def test_construction_refuses_what_px4_refuses_and_allows_yaw_with_yaw_rate():
    with pytest.raises(SetpointError, match="controls nothing"):
        TrajectorySetpoint(0.0)
    with pytest.raises(SetpointError, match="controls nothing"):
        TrajectorySetpoint(0.0, yaw_rad=1.0)                 # PX4: "SET_POSITION_TARGET_LOCAL_NED invalid"
    with pytest.raises(SetpointError, match=r"position_ned_m\[1\]: must be finite or NaN"):
        TrajectorySetpoint(0.0, (0, math.inf, 0))
    with pytest.raises(SetpointError, match="yaw_rate_rad_s"):
        TrajectorySetpoint(0.0, (0, 0, 0), yaw_rate_rad_s=-math.inf)
    with pytest.raises(SetpointError, match="3 numbers"):
        TrajectorySetpoint(0.0, (0, 0))
    with pytest.raises(SetpointError, match="timestamp_s"):
        TrajectorySetpoint(NAN, (0, 0, 0))
    with pytest.raises(SetpointError, match="expected a number"):
        TrajectorySetpoint(0.0, (0, "1", True))
    both = TrajectorySetpoint(0.0, (1, 2, -3), yaw_rad=0.3, yaw_rate_rad_s=0.1)   # yaw + yawspeed feed-forward
    mask, f = to_position_target(both)
    assert not mask & (mavlink.POSITION_TARGET_TYPEMASK_YAW_IGNORE | mavlink.POSITION_TARGET_TYPEMASK_YAW_RATE_IGNORE)
    assert (f["yaw"], f["yaw_rate"]) == (0.3, pytest.approx(0.1))
    with pytest.raises(AttributeError):
        both.yaw_rad = 1.0                                  # frozen
    assert not hasattr(both, "__dict__")                    # slotted


def test_decoder_refuses_force_other_frames_and_infinities_with_a_reason():
    with pytest.raises(SetpointError, match="force"):
        from_position_target(_fields(mavlink.POSITION_TARGET_TYPEMASK_FORCE_SET))
    # PX4 refuses force only with an acceleration: with the acceleration ignored the bit is moot
    ok = from_position_target(_fields(2552 | mavlink.POSITION_TARGET_TYPEMASK_FORCE_SET))
    assert ok.controls_position
    for frame in (mavlink.MAV_FRAME_BODY_NED, mavlink.MAV_FRAME_LOCAL_OFFSET_NED, mavlink.MAV_FRAME_GLOBAL):
        with pytest.raises(SetpointError, match=rf"frame {frame} .*only MAV_FRAME_LOCAL_NED"):
            from_position_target(_fields(2552, coordinate_frame=frame))
    with pytest.raises(SetpointError, match="position x is not finite"):
        from_position_target(_fields(2552, x=math.inf))
    from_position_target(_fields(2503, x=math.inf))          # an ignored field may hold anything
    with pytest.raises(SetpointError, match="yaw is not finite"):
        from_position_target(_fields(2552, yaw=-math.inf))
    with pytest.raises(SetpointError, match="controls nothing"):
        from_position_target(_fields(0b110111111111))
    with pytest.raises(SetpointError, match="no field 'yaw_rate'"):
        from_position_target({k: v for k, v in _fields(2552).items() if k != "yaw_rate"})


vals = st.one_of(st.floats(-1e4, 1e4, width=32), st.just(NAN))
vec3 = st.tuples(vals, vals, vals)


@settings(max_examples=500, derandomize=True)
@given(vec3, vec3, vec3, vals, vals)
def test_codec_round_trip_through_a_real_mavlink_packet(p, v, a, yaw, yaw_rate):
    try:
        sp = TrajectorySetpoint(12.5, p, v, a, yaw, yaw_rate)
    except SetpointError:
        assert all(math.isnan(c) for c in (*p, *v, *a))       # only "controls nothing" is refused here
        return
    mav = mavlink.MAVLink(None, srcSystem=255, srcComponent=190)
    msg = encode_set_position_target(mav, sp, time_boot_ms=12_500, target_system=1, target_component=1)
    wire = mav.parse_char(msg.pack(mav))                      # through bytes, as the vehicle reads it
    back = from_position_target(wire)
    assert back.timestamp_s == 12.5
    for x, y in zip((*sp.position_ned_m, *sp.velocity_ned_m_s, *sp.acceleration_ned_m_s2, sp.yaw_rad,
                     sp.yaw_rate_rad_s),
                    (*back.position_ned_m, *back.velocity_ned_m_s, *back.acceleration_ned_m_s2, back.yaw_rad,
                     back.yaw_rate_rad_s)):
        assert (math.isnan(x) and math.isnan(y)) or x == pytest.approx(y, rel=1e-6, abs=1e-6)
    assert not wire.type_mask & mavlink.POSITION_TARGET_TYPEMASK_FORCE_SET


def test_check_catches_a_setpoint_changed_behind_its_back():
    sp = TrajectorySetpoint(0.0, (1, 2, -3))
    object.__setattr__(sp, "position_ned_m", NAN3)
    with pytest.raises(SetpointError, match="controls nothing"):
        sp.check()
    object.__setattr__(sp, "position_ned_m", (1.0, math.inf, 0.0))
    with pytest.raises(SetpointError):
        to_position_target(sp)


# ---- PX4 modes and parameters ----------------------------------------------------------------------------

def test_mode_table_matches_px4():
    assert custom_mode("OFFBOARD") == 6 << 16
    assert custom_mode("AUTO.LOITER") == (4 << 16) | (3 << 24)
    for name in PX4_MODES:
        assert mode_from_custom(custom_mode(name)) == name == mode_name(custom_mode(name))
        flag, main, sub = set_mode_params(name)
        assert flag == mavlink.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED and mode_from_main_sub(main, sub) == name
    with pytest.raises(ValueError, match="unknown PX4 mode 'FLY'"):
        custom_mode("FLY")
    assert mode_name((6 << 16) | (1 << 24)) == "OFFBOARD"   # PX4 ignores a sub mode outside AUTO
    assert mode_name(9 << 16) == "UNKNOWN(9/0)" and mode_from_custom(9 << 16) is None
    assert mode_from_main_sub(4, 0) is None and mode_from_main_sub(6.5, 0) is None
    assert mode_from_main_sub(NAN, 0) is None


def test_heartbeat_base_mode_flags_are_pymavlinks():
    armed_offboard = base_mode("OFFBOARD", True)
    assert armed_offboard & mavlink.MAV_MODE_FLAG_SAFETY_ARMED
    assert armed_offboard & mavlink.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED
    assert armed_offboard & mavlink.MAV_MODE_FLAG_AUTO_ENABLED and armed_offboard & mavlink.MAV_MODE_FLAG_GUIDED_ENABLED
    assert not base_mode("MANUAL", False) & mavlink.MAV_MODE_FLAG_SAFETY_ARMED
    assert base_mode("MANUAL", False) & mavlink.MAV_MODE_FLAG_MANUAL_INPUT_ENABLED


@settings(max_examples=2000, derandomize=True)
@given(st.integers(-2**31, 2**31 - 1))
def test_int32_params_survive_px4_bytewise_encoding(v):
    wire = encode_param_value(v, INT32)
    # what goes on the wire is a float32 whose bytes are the int's bytes
    assert struct.pack("<f", wire) == struct.pack("<i", v) or math.isnan(wire)
    if not math.isnan(wire):
        assert decode_param_value(wire, INT32) == v


@settings(max_examples=500, derandomize=True)
@given(st.floats(width=32, allow_nan=False, allow_infinity=False))
def test_real32_params_are_plain_floats(v):
    assert decode_param_value(encode_param_value(v, REAL32), REAL32) == v


def test_small_integer_types_and_hash_check():
    for t, v in ((mavlink.MAV_PARAM_TYPE_UINT8, 200), (mavlink.MAV_PARAM_TYPE_INT8, -5),
                 (mavlink.MAV_PARAM_TYPE_UINT16, 65000), (mavlink.MAV_PARAM_TYPE_INT16, -300),
                 (mavlink.MAV_PARAM_TYPE_UINT32, 4_000_000_000)):
        assert decode_param_value(encode_param_value(v, t), t) == v
    with pytest.raises(ParamCodecError, match="outside"):
        encode_param_value(300, mavlink.MAV_PARAM_TYPE_UINT8)
    with pytest.raises(ParamCodecError, match="integer parameter cannot take 1.5"):
        encode_param_value(1.5, INT32)
    assert struct.pack("<f", encode_hash_check(0xDEADBEEF)) == struct.pack("<I", 0xDEADBEEF)
    assert decode_hash_check(encode_hash_check(123456)) == 123456 and HASH_CHECK_PARAM == "_HASH_CHECK"


def test_dialect_names():
    assert enum_name("MAV_RESULT", mavlink.MAV_RESULT_DENIED, "MAV_RESULT_") == "DENIED"
    assert enum_name("MAV_RESULT", 99, "MAV_RESULT_") == "MAV_RESULT_99"
    assert MAVLINK_MSG_ID_PROTOCOL_VERSION == 300 and not hasattr(mavlink, "MAVLINK_MSG_ID_PROTOCOL_VERSION")


# ---- controller profiles ---------------------------------------------------------------------------------

TABLE = """\
yaw: {max_step_rad: 0.1, max_rate_rad_s: 0.2, max_acc_rad_s2: 1.0, max_jerk_rad_s3: 100}
profiles:
  - {name: slow, index: 3, e_max_m: 0.1, max_vel_m_s: [0.1, 0.2, 0.05], max_acc_m_s2: [0.5, 0.4, 0.3],
     max_jerk_m_s3: [5, 6, 7]}
  - {name: fast, index: 1, e_max_m: 0.4, max_vel_m_s: [2, 2, 1], max_acc_m_s2: [3, 3, 2], max_jerk_m_s3: [9, 9, 9],
     yaw_max_rate_rad_s: 0.8, description: transit}
"""


def test_profile_table_parses_sorts_and_names_unknowns():
    t = load_profiles_text(TABLE, "p.yaml")
    assert t.names == ("fast", "slow") and t.default.name == "slow"        # sorted by index; default: first listed
    fast = t.by_name("fast")
    assert isinstance(fast, ControllerProfile) and fast.yaw_max_rate_rad_s == 0.8 and fast.yaw_max_step_rad == 0.1
    assert t.by_index(3).name == "slow"
    with pytest.raises(UnknownProfileError, match="unknown controller profile 'mid' .known: fast, slow"):
        t.by_name("mid")
    with pytest.raises(UnknownProfileError, match="no controller profile with index 2"):
        t.by_index(2)
    with pytest.raises(ConfigError, match=r"p.yaml:3: profiles\[0\].max_vel_m_s: 20 m/s exceeds"):
        load_profiles_text(TABLE.replace("[0.1, 0.2, 0.05]", "[20, 0.2, 0.05]"), "p.yaml")
    with pytest.raises(ConfigError, match="exceeds 1 g"):
        load_profiles_text(TABLE.replace("[3, 3, 2]", "[3, 10, 2]"), "p.yaml")
    with pytest.raises(ConfigError, match="duplicate profile index 3"):
        load_profiles_text(TABLE.replace("index: 1", "index: 3"), "p.yaml")


def test_px4_params_and_back():
    t = load_profiles_text(TABLE, "p.yaml")
    slow = t.by_name("slow")
    params = px4_params(slow)
    assert tuple(params) == PX4_PROFILE_PARAMS and "ASV_CTRL_PROF" not in params     # the sim adds its own
    assert params["MPC_XY_VEL_MAX"] == 0.1 and params["MPC_ACC_HOR"] == 0.4      # horizontal: the smaller of x, y
    assert params["MPC_Z_VEL_MAX_UP"] == params["MPC_Z_VEL_MAX_DN"] == 0.05
    assert params["MPC_JERK_MAX"] == 5.0 and params["MPC_XY_ERR_MAX"] == 0.1
    assert params["MPC_YAWRAUTO_MAX"] == pytest.approx(math.degrees(0.2))
    back = params_to_profile(params, slow)
    assert back.max_vel_m_s == (0.1, 0.1, 0.05) and back.max_acc_m_s2 == (0.4, 0.4, 0.3)
    assert back.max_jerk_m_s3 == (5.0, 5.0, 5.0) and back.yaw_max_rate_rad_s == pytest.approx(0.2)
    assert px4_params(back) == pytest.approx(params)                            # a fixed point
    vertical = params_to_profile({"MPC_Z_VEL_MAX_UP": 0.5, "MPC_Z_VEL_MAX_DN": 0.02, "OTHER": 1}, slow)
    assert vertical.max_vel_m_s[2] == 0.02                                   # up and down: the smaller
    for bad in (NAN, -1.0, 0.0, "2", math.inf, True):
        with pytest.raises(ValueError, match="MPC_ACC_HOR"):
            params_to_profile({"MPC_ACC_HOR": bad}, slow)


def test_motion_limits_from_a_profile():
    from planner.motion_types import MotionLimits
    fast = load_profiles_text(TABLE, "p.yaml").by_name("fast")
    lim = MotionLimits.from_profile(fast, 1.5, max_jerk_cap_m_s3=8.0, speed_margin=0.5)
    assert lim.max_vel_ned_m_s == (1.0, 1.0, 0.5) and lim.max_jerk_ned_m_s3 == (8.0, 8.0, 8.0)
    assert lim.e_max_m == 0.4 and lim.profile_name == "fast" and lim.yaw_e_max_rad == 0.1
    assert lim.max_speed_xy_m_s == 1.0 and lim.max_acc_xy_m_s2 == 3.0 and lim.yaw_max_rate_rad_s == 0.4
    assert MotionLimits.from_profile(fast, 0.3).max_vel_ned_m_s == (0.3, 0.3, 0.3)


# ---- math ------------------------------------------------------------------------------------------------

angles = st.floats(-3.0, 3.0)


@settings(max_examples=300, derandomize=True)
@given(st.floats(-1.5, 1.5), st.floats(-1.5, 1.5), angles, st.tuples(*[st.floats(-10, 10)] * 3))
def test_quaternion_euler_and_rotation_agree(roll, pitch, yaw, v):
    q = quat_from_euler(roll, pitch, yaw)
    r2, p2, y2 = quat_to_euler(q)
    assert (r2, p2) == (pytest.approx(roll, abs=1e-9), pytest.approx(pitch, abs=1e-9))
    assert abs(wrap_pi(y2 - yaw)) < 1e-9
    assert quat_rotate(q, v) == pytest.approx(tuple(quat_to_rotmat(q) @ v), abs=1e-9)
    w, x, y, z = quat_mul(q, quat_conj(q))
    assert (w, x, y, z) == pytest.approx((1.0, 0.0, 0.0, 0.0), abs=1e-12)
    assert rotate_yaw(v, yaw) == pytest.approx(quat_rotate(quat_from_euler(0, 0, yaw), v), abs=1e-9)


@settings(max_examples=300, derandomize=True)
@given(st.floats(-1e6, 1e6))
def test_wrap_pi_range_and_equivalence(a):
    w = wrap_pi(a)
    assert -math.pi <= w < math.pi
    assert math.cos(w) == pytest.approx(math.cos(a), abs=1e-6) and math.sin(w) == pytest.approx(math.sin(a), abs=1e-6)
