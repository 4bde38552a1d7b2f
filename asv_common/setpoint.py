"""The one setpoint type from the Primitive Supervisor to the wire and back, and its MAVLink codec.

``TrajectorySetpoint`` is PX4's ``TrajectorySetpoint`` uORB message in Python (PX4
``msg/TrajectorySetpoint.msg``): position, velocity, acceleration (local NED) and yaw, yaw rate, with
NaN meaning "not controlled", per axis.  The companion's producers (supervisor, operator) build it,
the bridge's streamer encodes it as SET_POSITION_TARGET_LOCAL_NED, and the simulated autopilot decodes
the message back into it, through the same two functions here.

Validation at construction (``SetpointError``, a ``ValueError``): every value is a number, finite or
NaN (an infinity is refused); at least one axis of position, velocity or acceleration is controlled
(PX4's mavlink_receiver ignores a SET_POSITION_TARGET_LOCAL_NED that controls none: "invalid", even
with a yaw).  Yaw and yaw rate may both be given: PX4's receiver publishes both, and its position
controller then tracks the yaw with the yaw rate as feed-forward; either may be NaN alone.  Position
with velocity and acceleration: velocity and acceleration are feed-forward (PX4 semantics).

Codec (MAVLink common ``POSITION_TARGET_TYPEMASK``; PX4 ``MavlinkReceiver::
handle_message_set_position_target_local_ned``): a set type_mask bit = that field is ignored = NaN.
``to_position_target(sp)`` gives ``(type_mask, fields)`` with a bit for every NaN (and 0.0 in its
field); ``from_position_target(msg or fields)`` gives the setpoint back (MAVSDK's masks 2552 =
position + yaw, 2503 = velocity + yaw, 3576 = position only decode as such).  Only
MAV_FRAME_LOCAL_NED is this type's frame: other frames and the force bit (PX4: "force not supported")
are refused with the reason (``SetpointError``); a receiver that supports other frames converts them
to local NED first.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any, Mapping

from asv_common.mavlink import mavlink

Vec3 = tuple[float, float, float]
NAN = math.nan
NAN3: Vec3 = (NAN, NAN, NAN)

# POSITION_TARGET_TYPEMASK bits, from the dialect
_POS_BITS = (mavlink.POSITION_TARGET_TYPEMASK_X_IGNORE, mavlink.POSITION_TARGET_TYPEMASK_Y_IGNORE,
             mavlink.POSITION_TARGET_TYPEMASK_Z_IGNORE)
_VEL_BITS = (mavlink.POSITION_TARGET_TYPEMASK_VX_IGNORE, mavlink.POSITION_TARGET_TYPEMASK_VY_IGNORE,
             mavlink.POSITION_TARGET_TYPEMASK_VZ_IGNORE)
_ACC_BITS = (mavlink.POSITION_TARGET_TYPEMASK_AX_IGNORE, mavlink.POSITION_TARGET_TYPEMASK_AY_IGNORE,
             mavlink.POSITION_TARGET_TYPEMASK_AZ_IGNORE)
_FORCE_BIT = mavlink.POSITION_TARGET_TYPEMASK_FORCE_SET
_YAW_BIT = mavlink.POSITION_TARGET_TYPEMASK_YAW_IGNORE
_YAW_RATE_BIT = mavlink.POSITION_TARGET_TYPEMASK_YAW_RATE_IGNORE

#: The fields of SET_POSITION_TARGET_LOCAL_NED the codec reads and writes (besides the mask).
FIELDS = ("x", "y", "z", "vx", "vy", "vz", "afx", "afy", "afz", "yaw", "yaw_rate")


class SetpointError(ValueError):
    """A setpoint that is not valid, or a message that does not decode to one; the message says why."""


def _number(name: str, v: Any) -> float:
    if isinstance(v, bool):
        raise SetpointError(f"{name}: expected a number, got {v!r}")
    try:
        x = float(v)
    except (TypeError, ValueError):
        raise SetpointError(f"{name}: expected a number, got {v!r}") from None
    if math.isinf(x):
        raise SetpointError(f"{name}: must be finite or NaN (not controlled), got {x}")
    return x


def _vec(name: str, v: Any) -> Vec3:
    try:
        items = tuple(v)
    except TypeError:
        raise SetpointError(f"{name}: expected 3 numbers, got {v!r}") from None
    if len(items) != 3:
        raise SetpointError(f"{name}: expected 3 numbers, got {len(items)}")
    return tuple(_number(f"{name}[{i}]", x) for i, x in enumerate(items))  # type: ignore[return-value]


def _controlled(v: Vec3) -> bool:
    return not all(math.isnan(c) for c in v)


@dataclass(frozen=True, slots=True)
class TrajectorySetpoint:
    """One setpoint in local NED (metres, m/s, m/s², radians, rad/s); NaN = not controlled.

    ``timestamp_s``: the producer's clock time the setpoint belongs to (for the supervisor, the
    reference's time), seconds; on the wire the sender stamps ``time_boot_ms`` with its own clock.
    """

    timestamp_s: float
    position_ned_m: Vec3 = NAN3
    velocity_ned_m_s: Vec3 = NAN3
    acceleration_ned_m_s2: Vec3 = NAN3
    yaw_rad: float = NAN
    yaw_rate_rad_s: float = NAN

    def __post_init__(self) -> None:
        t = _number("timestamp_s", self.timestamp_s)
        if math.isnan(t):
            raise SetpointError("timestamp_s: must be a finite number, got nan")
        object.__setattr__(self, "timestamp_s", t)
        object.__setattr__(self, "position_ned_m", _vec("position_ned_m", self.position_ned_m))
        object.__setattr__(self, "velocity_ned_m_s", _vec("velocity_ned_m_s", self.velocity_ned_m_s))
        object.__setattr__(self, "acceleration_ned_m_s2", _vec("acceleration_ned_m_s2", self.acceleration_ned_m_s2))
        object.__setattr__(self, "yaw_rad", _number("yaw_rad", self.yaw_rad))
        object.__setattr__(self, "yaw_rate_rad_s", _number("yaw_rate_rad_s", self.yaw_rate_rad_s))
        self.check()

    def check(self) -> None:
        """Raise ``SetpointError`` unless the setpoint is valid (construction calls it; a consumer may
        call it again on a value it did not build)."""
        for name in ("position_ned_m", "velocity_ned_m_s", "acceleration_ned_m_s2"):
            v = getattr(self, name)
            if not (isinstance(v, tuple) and len(v) == 3 and all(isinstance(c, float) and not math.isinf(c)
                                                                  for c in v)):
                raise SetpointError(f"{name}: expected 3 floats, finite or NaN, got {v!r}")
        for name in ("timestamp_s", "yaw_rad", "yaw_rate_rad_s"):
            v = getattr(self, name)
            if not isinstance(v, float) or math.isinf(v) or (name == "timestamp_s" and math.isnan(v)):
                raise SetpointError(f"{name}: expected a finite float{'' if name == 'timestamp_s' else ' or NaN'}, "
                                    f"got {v!r}")
        if not (self.controls_position or self.controls_velocity or self.controls_acceleration):
            raise SetpointError("the setpoint controls nothing: it needs a position, a velocity or an "
                                "acceleration on at least one axis (PX4 ignores one that has none)")

    @property
    def controls_position(self) -> bool:
        return _controlled(self.position_ned_m)

    @property
    def controls_velocity(self) -> bool:
        return _controlled(self.velocity_ned_m_s)

    @property
    def controls_acceleration(self) -> bool:
        return _controlled(self.acceleration_ned_m_s2)

    @property
    def controls_yaw(self) -> bool:
        return not math.isnan(self.yaw_rad)

    @property
    def controls_yaw_rate(self) -> bool:
        return not math.isnan(self.yaw_rate_rad_s)


def type_mask_of(position_ned_m: Vec3, velocity_ned_m_s: Vec3, acceleration_ned_m_s2: Vec3, yaw_rad: float,
                 yaw_rate_rad_s: float) -> int:
    """POSITION_TARGET_TYPEMASK with a bit set for every NaN value (no validation: for reports such as
    POSITION_TARGET_LOCAL_NED of whatever the vehicle tracks)."""
    mask = 0
    for vec, bits in ((position_ned_m, _POS_BITS), (velocity_ned_m_s, _VEL_BITS),
                      (acceleration_ned_m_s2, _ACC_BITS)):
        for c, bit in zip(vec, bits):
            if math.isnan(c):
                mask |= bit
    if math.isnan(yaw_rad):
        mask |= _YAW_BIT
    if math.isnan(yaw_rate_rad_s):
        mask |= _YAW_RATE_BIT
    return mask


def to_position_target(sp: TrajectorySetpoint) -> tuple[int, dict[str, float]]:
    """``(type_mask, fields)`` of SET_POSITION_TARGET_LOCAL_NED for a setpoint.

    ``fields`` holds ``coordinate_frame`` (MAV_FRAME_LOCAL_NED) and the eleven values of ``FIELDS``;
    every NaN becomes its ignore bit and a 0.0 in its field.
    """
    sp.check()
    mask = type_mask_of(sp.position_ned_m, sp.velocity_ned_m_s, sp.acceleration_ned_m_s2, sp.yaw_rad,
                        sp.yaw_rate_rad_s)
    vals = (*sp.position_ned_m, *sp.velocity_ned_m_s, *sp.acceleration_ned_m_s2, sp.yaw_rad, sp.yaw_rate_rad_s)
    fields: dict[str, float] = {"coordinate_frame": mavlink.MAV_FRAME_LOCAL_NED}
    for k, v in zip(FIELDS, vals):
        fields[k] = 0.0 if math.isnan(v) else float(v)
    return mask, fields


def encode_set_position_target(mav, sp: TrajectorySetpoint, *, time_boot_ms: int, target_system: int,
                               target_component: int):
    """The pymavlink SET_POSITION_TARGET_LOCAL_NED message for ``sp`` (``mav``: a ``MAVLink`` object)."""
    mask, f = to_position_target(sp)
    return mav.set_position_target_local_ned_encode(
        int(time_boot_ms) & 0xFFFFFFFF, target_system, target_component, f["coordinate_frame"], mask,
        *(f[k] for k in FIELDS))


def _get(src: Any, key: str) -> Any:
    if isinstance(src, Mapping):
        if key not in src:
            raise SetpointError(f"position target has no field {key!r}")
        return src[key]
    try:
        return getattr(src, key)
    except AttributeError:
        raise SetpointError(f"position target has no field {key!r}") from None


def from_position_target(msg: Any, *, timestamp_s: float | None = None) -> TrajectorySetpoint:
    """The setpoint a SET_POSITION_TARGET_LOCAL_NED (a pymavlink message, or a mapping with its field
    names: ``type_mask``, ``coordinate_frame``, ``x`` ... ``yaw_rate``) carries.

    ``timestamp_s``: the receiver's time of the setpoint; by default the message's ``time_boot_ms`` / 1000.
    ``SetpointError`` with the reason: a frame other than MAV_FRAME_LOCAL_NED, the force bit, an
    infinite value in a field that is not ignored, or nothing controlled.
    """
    try:
        mask = int(_get(msg, "type_mask"))
        frame = int(_get(msg, "coordinate_frame"))
    except (TypeError, ValueError):
        raise SetpointError("type_mask and coordinate_frame must be integers") from None
    if frame != mavlink.MAV_FRAME_LOCAL_NED:
        name = mavlink.enums["MAV_FRAME"].get(frame)
        raise SetpointError(f"offboard frame {frame} ({name.name if name else 'unknown'}) unsupported: "
                            "only MAV_FRAME_LOCAL_NED (1)")
    vals = [_get(msg, k) for k in FIELDS]
    bits = (*_POS_BITS, *_VEL_BITS, *_ACC_BITS, _YAW_BIT, _YAW_RATE_BIT)
    out = [NAN if mask & bit else v for v, bit in zip(vals, bits)]
    if mask & _FORCE_BIT and not all(mask & b for b in _ACC_BITS):
        raise SetpointError("force setpoints unsupported (type_mask bit FORCE_SET with an acceleration)")
    if timestamp_s is None:
        try:
            timestamp_s = int(_get(msg, "time_boot_ms")) / 1000.0
        except SetpointError:
            timestamp_s = 0.0
    kinds = ("position", "position", "position", "velocity", "velocity", "velocity", "acceleration",
             "acceleration", "acceleration", "yaw", "yaw rate")
    for kind, key, v in zip(kinds, FIELDS, out):      # name the wire field of an infinite value (kept short:
        if isinstance(v, (int, float)) and not isinstance(v, bool) and math.isinf(v):    # STATUSTEXT is 50)
            raise SetpointError(f"{kind} {key} is not finite" if kind not in ("yaw", "yaw rate")
                                else f"{key} is not finite")
    return TrajectorySetpoint(timestamp_s, tuple(out[0:3]), tuple(out[3:6]), tuple(out[6:9]),  # type: ignore[arg-type]
                              out[9], out[10])


__all__ = ["FIELDS", "NAN3", "SetpointError", "TrajectorySetpoint", "encode_set_position_target",
           "from_position_target", "to_position_target", "type_mask_of"]
