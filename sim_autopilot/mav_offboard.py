"""Offboard setpoints off the wire: SET_POSITION_TARGET_LOCAL_NED and SET_ATTITUDE_TARGET → setpoints.

For: the MAVLink server, which hands the result to the commander.  Pure functions: a message's fields
and the vehicle's current position and yaw in, an ``OffboardSetpoint`` (local NED, PX4
trajectory_setpoint semantics: NaN = axis not controlled) or a ``SetpointRejected`` with the reason out.

Spec: MAVLink common ``POSITION_TARGET_TYPEMASK`` and ``ATTITUDE_TARGET_TYPEMASK``; PX4's
mavlink_receiver: every combination of ignored position / velocity / acceleration axes, yaw and yaw
rate is accepted (MAVSDK sends 2552 for position + yaw, 2503 for velocity + yaw); the force bit is
not supported.  Frames: MAV_FRAME_LOCAL_NED (1); MAV_FRAME_LOCAL_OFFSET_NED (7, position relative to
the vehicle); MAV_FRAME_BODY_NED (8, position as LOCAL_NED, velocity/acceleration rotated by the
vehicle's heading); MAV_FRAME_BODY_OFFSET_NED (9) and MAV_FRAME_BODY_FRD (12): position offset,
velocity and acceleration in the heading frame, yaw relative to the current heading.
Non-finite values in a used field reject the whole setpoint (nothing moves because of it).
"""

from __future__ import annotations

import math

from sim_autopilot.mav_types import OffboardSetpoint

NAN = float("nan")

TM_X, TM_Y, TM_Z = 1, 2, 4
TM_VX, TM_VY, TM_VZ = 8, 16, 32
TM_AX, TM_AY, TM_AZ = 64, 128, 256
TM_FORCE = 512
TM_YAW = 1024
TM_YAW_RATE = 2048

FRAME_LOCAL_NED = 1
FRAME_LOCAL_OFFSET_NED = 7
FRAME_BODY_NED = 8
FRAME_BODY_OFFSET_NED = 9
FRAME_BODY_FRD = 12
SUPPORTED_FRAMES = (FRAME_LOCAL_NED, FRAME_LOCAL_OFFSET_NED, FRAME_BODY_NED, FRAME_BODY_OFFSET_NED, FRAME_BODY_FRD)

ATT_TM_ROLL_RATE, ATT_TM_PITCH_RATE, ATT_TM_YAW_RATE = 1, 2, 4
ATT_TM_THRUST_BODY = 32
ATT_TM_THROTTLE = 64
ATT_TM_ATTITUDE = 128


class SetpointRejected(ValueError):
    """The setpoint is ignored; the message says why (sent to the client as STATUSTEXT)."""


def _axes(vals, mask, bits) -> tuple | None:
    out = tuple(NAN if mask & b else float(v) for v, b in zip(vals, bits))
    if all(mask & b for b in bits):
        return None
    return out


def _check_finite(name: str, vec) -> None:
    if vec is None:
        return
    for v, b in zip(vec, "xyz"):
        if isinstance(v, float) and math.isnan(v):
            continue
        if not math.isfinite(v):
            raise SetpointRejected(f"{name}.{b} is not finite")


def _rot_yaw(vec, yaw: float):
    if vec is None:
        return None
    c, s = math.cos(yaw), math.sin(yaw)
    x, y, z = vec
    return (c * x - s * y, s * x + c * y, z)


def decode_position_target(*, type_mask: int, frame: int, x: float, y: float, z: float, vx: float, vy: float,
                           vz: float, afx: float, afy: float, afz: float, yaw: float, yaw_rate: float,
                           pos_ned_m, yaw_rad: float, now_s: float) -> OffboardSetpoint:
    """SET_POSITION_TARGET_LOCAL_NED fields → setpoint, given the vehicle's position and yaw."""
    tm = int(type_mask)
    if frame not in SUPPORTED_FRAMES:
        raise SetpointRejected(f"offboard frame {frame} unsupported")
    if tm & TM_FORCE:
        raise SetpointRejected("force setpoints unsupported")
    pos = _axes((x, y, z), tm, (TM_X, TM_Y, TM_Z))
    vel = _axes((vx, vy, vz), tm, (TM_VX, TM_VY, TM_VZ))
    acc = _axes((afx, afy, afz), tm, (TM_AX, TM_AY, TM_AZ))
    # NaN in a field that is not masked: PX4 takes NaN as "not controlled" there; inf is an error
    for name, vec in (("position", pos), ("velocity", vel), ("acceleration", acc)):
        _check_finite(name, vec)
    yaw_sp = None if tm & TM_YAW else float(yaw)
    yaw_rate_sp = None if tm & TM_YAW_RATE else float(yaw_rate)
    if yaw_sp is not None and math.isnan(yaw_sp):
        yaw_sp = None
    if yaw_rate_sp is not None and math.isnan(yaw_rate_sp):
        yaw_rate_sp = None
    if yaw_sp is not None and not math.isfinite(yaw_sp):
        raise SetpointRejected("yaw is not finite")
    if yaw_rate_sp is not None and not math.isfinite(yaw_rate_sp):
        raise SetpointRejected("yaw_rate is not finite")
    if pos is None and vel is None and acc is None and yaw_sp is None and yaw_rate_sp is None:
        raise SetpointRejected("setpoint controls nothing (all fields ignored)")
    if all(v is None or all(math.isnan(c) for c in v) for v in (pos, vel, acc)):
        if yaw_sp is None and yaw_rate_sp is None:
            raise SetpointRejected("setpoint controls nothing (all values NaN)")
    cur = tuple(float(c) for c in pos_ned_m)
    if frame == FRAME_LOCAL_OFFSET_NED and pos is not None:
        pos = tuple(c + o if not math.isnan(o) else NAN for c, o in zip(cur, pos))
    elif frame == FRAME_BODY_NED:
        vel, acc = _rot_yaw(vel, yaw_rad), _rot_yaw(acc, yaw_rad)
    elif frame in (FRAME_BODY_OFFSET_NED, FRAME_BODY_FRD):
        if pos is not None:
            r = _rot_yaw(tuple(0.0 if math.isnan(c) else c for c in pos), yaw_rad)
            no_xy = math.isnan(pos[0]) and math.isnan(pos[1])
            pos = (NAN if no_xy else cur[0] + r[0], NAN if no_xy else cur[1] + r[1],
                   NAN if math.isnan(pos[2]) else cur[2] + pos[2])
        vel, acc = _rot_yaw(vel, yaw_rad), _rot_yaw(acc, yaw_rad)
        if yaw_sp is not None:
            yaw_sp = yaw_sp + yaw_rad
    if yaw_sp is not None:
        yaw_sp = (yaw_sp + math.pi) % (2 * math.pi) - math.pi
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
