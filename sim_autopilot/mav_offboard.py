"""Offboard setpoints off the wire: SET_POSITION_TARGET_LOCAL_NED and SET_ATTITUDE_TARGET → setpoints.

For: the MAVLink server, which hands the result to the commander.  Pure functions: a message's fields
and the vehicle's current position and yaw in, an ``OffboardSetpoint`` (local NED, PX4
trajectory_setpoint semantics: NaN = axis not controlled) or a ``SetpointRejected`` with the reason out.

Spec: MAVLink common ``POSITION_TARGET_TYPEMASK`` and ``ATTITUDE_TARGET_TYPEMASK``; PX4's
mavlink_receiver.  SET_POSITION_TARGET_LOCAL_NED is decoded by the codec the companion encodes with
(``asv_common.setpoint.from_position_target``): every combination of ignored position / velocity /
acceleration axes, yaw and yaw rate (MAVSDK sends 2552 for position + yaw, 2503 for velocity + yaw), a
setpoint that controls no position, velocity or acceleration refused, force refused, inf refused.  On
top of the codec's MAV_FRAME_LOCAL_NED (1), this vehicle takes MAV_FRAME_LOCAL_OFFSET_NED (7, position
relative to the vehicle); MAV_FRAME_BODY_NED (8, position as LOCAL_NED, velocity/acceleration rotated
by the vehicle's heading); MAV_FRAME_BODY_OFFSET_NED (9) and MAV_FRAME_BODY_FRD (12): position offset,
velocity and acceleration in the heading frame, yaw relative to the current heading.  Non-finite
values in a used field reject the whole setpoint (nothing moves because of it).
"""

from __future__ import annotations

import math

from asv_common.mathx import rotate_yaw, wrap_pi
from asv_common.mavlink import mavlink
from asv_common.setpoint import SetpointError, from_position_target
from sim_autopilot.mav_types import OffboardSetpoint

NAN = float("nan")

SUPPORTED_FRAMES = (mavlink.MAV_FRAME_LOCAL_NED, mavlink.MAV_FRAME_LOCAL_OFFSET_NED, mavlink.MAV_FRAME_BODY_NED,
                    mavlink.MAV_FRAME_BODY_OFFSET_NED, mavlink.MAV_FRAME_BODY_FRD)

ATT_TM_ROLL_RATE = mavlink.ATTITUDE_TARGET_TYPEMASK_BODY_ROLL_RATE_IGNORE
ATT_TM_PITCH_RATE = mavlink.ATTITUDE_TARGET_TYPEMASK_BODY_PITCH_RATE_IGNORE
ATT_TM_YAW_RATE = mavlink.ATTITUDE_TARGET_TYPEMASK_BODY_YAW_RATE_IGNORE
ATT_TM_THROTTLE = mavlink.ATTITUDE_TARGET_TYPEMASK_THROTTLE_IGNORE
ATT_TM_ATTITUDE = mavlink.ATTITUDE_TARGET_TYPEMASK_ATTITUDE_IGNORE


class SetpointRejected(ValueError):
    """The setpoint is ignored; the message says why (sent to the client as STATUSTEXT)."""


def _or_none(vec):
    """A vector with no controlled axis is None (the commander's "not given")."""
    return None if all(math.isnan(c) for c in vec) else vec


def _rot_yaw(vec, yaw: float):
    return None if vec is None else rotate_yaw(vec, yaw)


def decode_position_target(*, type_mask: int, frame: int, x: float, y: float, z: float, vx: float, vy: float,
                           vz: float, afx: float, afy: float, afz: float, yaw: float, yaw_rate: float,
                           pos_ned_m, yaw_rad: float, now_s: float) -> OffboardSetpoint:
    """SET_POSITION_TARGET_LOCAL_NED fields → setpoint, given the vehicle's position and yaw."""
    if frame not in SUPPORTED_FRAMES:
        raise SetpointRejected(f"offboard frame {frame} unsupported")
    fields = dict(type_mask=type_mask, coordinate_frame=mavlink.MAV_FRAME_LOCAL_NED, x=x, y=y, z=z, vx=vx,
                  vy=vy, vz=vz, afx=afx, afy=afy, afz=afz, yaw=yaw, yaw_rate=yaw_rate)
    try:
        # the fields as if in local NED: the codec masks, checks and refuses; the frame is applied below
        sp = from_position_target(fields, timestamp_s=now_s)
    except SetpointError as exc:
        raise SetpointRejected(str(exc)) from None
    pos = _or_none(sp.position_ned_m)
    vel = _or_none(sp.velocity_ned_m_s)
    acc = _or_none(sp.acceleration_ned_m_s2)
    yaw_sp = sp.yaw_rad if sp.controls_yaw else None
    yaw_rate_sp = sp.yaw_rate_rad_s if sp.controls_yaw_rate else None
    cur = tuple(float(c) for c in pos_ned_m)
    if frame == mavlink.MAV_FRAME_LOCAL_OFFSET_NED and pos is not None:
        pos = tuple(c + o if not math.isnan(o) else NAN for c, o in zip(cur, pos))
    elif frame == mavlink.MAV_FRAME_BODY_NED:
        vel, acc = _rot_yaw(vel, yaw_rad), _rot_yaw(acc, yaw_rad)
    elif frame in (mavlink.MAV_FRAME_BODY_OFFSET_NED, mavlink.MAV_FRAME_BODY_FRD):
        if pos is not None:
            r = rotate_yaw(tuple(0.0 if math.isnan(c) else c for c in pos), yaw_rad)
            no_xy = math.isnan(pos[0]) and math.isnan(pos[1])
            pos = (NAN if no_xy else cur[0] + r[0], NAN if no_xy else cur[1] + r[1],
                   NAN if math.isnan(pos[2]) else cur[2] + pos[2])
        vel, acc = _rot_yaw(vel, yaw_rad), _rot_yaw(acc, yaw_rad)
        if yaw_sp is not None:
            yaw_sp = yaw_sp + yaw_rad
    if yaw_sp is not None:
        yaw_sp = wrap_pi(yaw_sp)
    return OffboardSetpoint("trajectory", now_s, pos_ned_m=pos, vel_ned_m_s=vel, acc_ned_m_s2=acc,
                            yaw_rad=yaw_sp, yaw_rate_rad_s=yaw_rate_sp)


def decode_attitude_target(*, type_mask: int, q, body_roll_rate: float, body_pitch_rate: float,
                           body_yaw_rate: float, thrust: float, now_s: float) -> OffboardSetpoint:
    """SET_ATTITUDE_TARGET fields → setpoint (quaternion w, x, y, z body → NED; thrust 0..1)."""
    tm = int(type_mask)
    quat = None
    if not tm & ATT_TM_ATTITUDE:
        qv = tuple(float(c) for c in q)
        if len(qv) != 4 or not all(math.isfinite(c) for c in qv):
            raise SetpointRejected("attitude quaternion is not finite")
        n = math.sqrt(sum(c * c for c in qv))
        if abs(n - 1.0) > 0.05:
            raise SetpointRejected(f"attitude quaternion is not unit (norm {n:.3f})")
        quat = tuple(c / n for c in qv)
    rates = None
    rate_bits = (ATT_TM_ROLL_RATE, ATT_TM_PITCH_RATE, ATT_TM_YAW_RATE)
    if not all(tm & b for b in rate_bits):
        rates = tuple(0.0 if tm & b else float(v)
                      for v, b in zip((body_roll_rate, body_pitch_rate, body_yaw_rate), rate_bits))
        if not all(math.isfinite(c) for c in rates):
            raise SetpointRejected("body rates are not finite")
    if tm & ATT_TM_THROTTLE:
        raise SetpointRejected("attitude setpoint without thrust unsupported")
    th = float(thrust)
    if not math.isfinite(th) or th < 0.0 or th > 1.0:
        raise SetpointRejected(f"thrust {th!r} outside [0, 1]")
    if quat is None and rates is None:
        raise SetpointRejected("attitude setpoint controls neither attitude nor rates")
    return OffboardSetpoint("attitude", now_s, q_wxyz=quat, body_rates_rad_s=rates, thrust=th)


def setpoint_fence_check(sp: OffboardSetpoint, violation) -> str | None:
    """Apply the commander's ``fence_violation(pos)`` (NaN axes are not checked) to a position setpoint."""
    if sp.pos_ned_m is None or all(math.isnan(c) for c in sp.pos_ned_m):
        return None
    return violation(sp.pos_ned_m)
