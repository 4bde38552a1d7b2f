"""PX4 on the wire: flight modes (custom_mode, DO_SET_MODE, HEARTBEAT base_mode) and parameter values.

For: the simulated autopilot (which answers as PX4 does) and the companion's MAVLink bridge (which
reads and commands PX4).  Pure functions and tables; no I/O.

Modes: PX4 ``px4_custom_mode.h``: custom_mode = main_mode << 16 | sub_mode << 24, and for
DO_SET_MODE param1 = MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, param2 = main mode, param3 = sub mode.  The
HEARTBEAT base_mode flags are PX4's ``get_mavlink_mode_state`` for a multicopter; the flag values are
pymavlink's ``MAV_MODE_FLAG_*``.  Values checked against PX4 SITL (../shared/FACTS.md).

Parameters: PX4 carries integer parameters bytewise in PARAM_VALUE's / PARAM_SET's float field
(MAV_PROTOCOL_CAPABILITY_PARAM_ENCODE_BYTEWISE, https://mavlink.io/en/services/parameter.html): the
integer's little-endian bytes are the first bytes of the float's four, as the C union
``mavlink_param_union_t`` lays them out.  REAL32 parameters are plain floats.  ``_HASH_CHECK`` (read by
name) answers a UINT32 hash of the whole parameter set in the same bytewise way.  (A Python float cannot
carry every 32-bit pattern: the few integers whose bytes form a signalling NaN come back quieted, as
with any client that handles the value as a float.)
"""

from __future__ import annotations

import functools
import math
import struct
from dataclasses import dataclass

from asv_common.mavlink import mavlink

# ------------------------------------------------------------------------------------------------ modes

#: PX4 mode name -> (main_mode, sub_mode)
PX4_MODES: dict[str, tuple[int, int]] = {
    "MANUAL": (1, 0),
    "ALTCTL": (2, 0),
    "POSCTL": (3, 0),
    "AUTO.READY": (4, 1),
    "AUTO.TAKEOFF": (4, 2),
    "AUTO.LOITER": (4, 3),
    "AUTO.MISSION": (4, 4),
    "AUTO.RTL": (4, 5),
    "AUTO.LAND": (4, 6),
    "AUTO.FOLLOW_TARGET": (4, 8),
    "AUTO.PRECLAND": (4, 9),
    "ACRO": (5, 0),
    "OFFBOARD": (6, 0),
    "STABILIZED": (7, 0),
}
#: PX4 main modes that have no sub mode (a sub mode given with them is ignored by PX4)
_MAIN_ONLY = {1: "MANUAL", 2: "ALTCTL", 3: "POSCTL", 5: "ACRO", 6: "OFFBOARD", 7: "STABILIZED", 8: "RATTITUDE"}
_AUTO_MAIN = 4
_BY_MAIN_SUB = {v: k for k, v in PX4_MODES.items()}

_MANUAL_FLAGS = mavlink.MAV_MODE_FLAG_MANUAL_INPUT_ENABLED | mavlink.MAV_MODE_FLAG_STABILIZE_ENABLED
_AUTO_FLAGS = (mavlink.MAV_MODE_FLAG_AUTO_ENABLED | mavlink.MAV_MODE_FLAG_STABILIZE_ENABLED
               | mavlink.MAV_MODE_FLAG_GUIDED_ENABLED)


def custom_mode_of(main: int, sub: int) -> int:
    """custom_mode of a (main_mode, sub_mode) pair: main << 16 | sub << 24."""
    return ((int(main) & 0xFF) << 16) | ((int(sub) & 0xFF) << 24)


def custom_mode(name: str) -> int:
    """HEARTBEAT / SET_MODE custom_mode of a PX4 mode (``"OFFBOARD"`` -> 6 << 16).

    ``ValueError`` naming the known modes for an unknown name."""
    try:
        main, sub = PX4_MODES[name]
    except KeyError:
        raise ValueError(f"unknown PX4 mode {name!r} (known: {', '.join(PX4_MODES)})") from None
    return custom_mode_of(main, sub)


def main_sub(custom: int) -> tuple[int, int]:
    """(main_mode, sub_mode) of a custom_mode value."""
    return (int(custom) >> 16) & 0xFF, (int(custom) >> 24) & 0xFF


def mode_from_custom(custom: int) -> str | None:
    """Mode name of a custom_mode value, or None if it is not exactly a PX4 mode."""
    return _BY_MAIN_SUB.get(main_sub(custom))


def mode_name(custom: int) -> str:
    """A name for any HEARTBEAT custom_mode: the PX4 mode, the main mode where PX4 ignores the sub
    mode, else ``"UNKNOWN(main/sub)"``."""
    name = mode_from_custom(custom)
    if name is not None:
        return name
    main, sub = main_sub(custom)
    if main in _MAIN_ONLY:
        return _MAIN_ONLY[main]
    return f"UNKNOWN({main}/{sub})"


def set_mode_params(name: str) -> tuple[float, float, float]:
    """DO_SET_MODE params 1..3 for a PX4 mode: (base mode flag, main mode, sub mode)."""
    custom_mode(name)          # ValueError on an unknown name
    main, sub = PX4_MODES[name]
    return float(mavlink.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED), float(main), float(sub)


def mode_from_main_sub(main: float, sub: float) -> str | None:
    """Mode from DO_SET_MODE params 2 and 3 (floats on the wire); None if not a PX4 mode."""
    try:
        m, s = int(main), int(sub)
    except (TypeError, ValueError, OverflowError):
        return None
    if m != main or s != sub:
        return None
    if m == _AUTO_MAIN and s == 0:   # "AUTO" without a sub mode is no mode
        return None
    if m != _AUTO_MAIN and s != 0:
        s = 0                        # PX4 ignores the sub mode outside AUTO
    return _BY_MAIN_SUB.get((m, s))


def base_mode(name: str, armed: bool) -> int:
    """HEARTBEAT base_mode as PX4 sets it for a multicopter in mode ``name``."""
    flags = mavlink.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED
    if armed:
        flags |= mavlink.MAV_MODE_FLAG_SAFETY_ARMED
    if name in ("MANUAL", "ALTCTL", "ACRO", "STABILIZED"):
        flags |= _MANUAL_FLAGS
    elif name == "POSCTL":
        flags |= _MANUAL_FLAGS | mavlink.MAV_MODE_FLAG_GUIDED_ENABLED
    else:  # AUTO.* and OFFBOARD
        flags |= _AUTO_FLAGS
    return flags


#: COMPONENT_ARM_DISARM param2 that forces arming / disarming past the checks (PX4; not in the dialect)
ARM_DISARM_FORCE_MAGIC = 21196


def is_armed(base_mode_flags: int) -> bool:
    return bool(int(base_mode_flags) & mavlink.MAV_MODE_FLAG_SAFETY_ARMED)


# ------------------------------------------------------------------------------------------------ params

#: Integer MAV_PARAM_TYPEs -> (struct format, byte count); all carried bytewise in the float
_INT_FORMATS: dict[int, tuple[str, int]] = {
    mavlink.MAV_PARAM_TYPE_UINT8: ("<B", 1),
    mavlink.MAV_PARAM_TYPE_INT8: ("<b", 1),
    mavlink.MAV_PARAM_TYPE_UINT16: ("<H", 2),
    mavlink.MAV_PARAM_TYPE_INT16: ("<h", 2),
    mavlink.MAV_PARAM_TYPE_UINT32: ("<I", 4),
    mavlink.MAV_PARAM_TYPE_INT32: ("<i", 4),
}
INT_PARAM_TYPES = frozenset(_INT_FORMATS)
#: The parameter name whose value is the hash of the whole set (PX4)
HASH_CHECK_PARAM = "_HASH_CHECK"
#: PARAM_VALUE.param_index of the ``_HASH_CHECK`` answer
HASH_CHECK_INDEX = 65535


class ParamCodecError(ValueError):
    """A value that cannot be carried as the given MAV_PARAM_TYPE (not an integer, out of range)."""


def is_int_type(param_type: int) -> bool:
    return int(param_type) in _INT_FORMATS


def encode_param_value(value: int | float, param_type: int) -> float:
    """The float that carries ``value`` in PARAM_SET / PARAM_VALUE for ``param_type`` (bytewise for
    integer types, as PX4).  ``ParamCodecError`` for a non-integer or out-of-range integer value."""
    fmt = _INT_FORMATS.get(int(param_type))
    if fmt is None:
        return float(value)
    if isinstance(value, float) and not (math.isfinite(value) and value.is_integer()):
        raise ParamCodecError(f"an integer parameter cannot take {value!r}")
    iv = int(value)
    code, size = fmt
    try:
        raw = struct.pack(code, iv)
    except struct.error:
        bits = size * 8
        lo, hi = (0, 2 ** bits - 1) if code.isupper() else (-(2 ** (bits - 1)), 2 ** (bits - 1) - 1)
        raise ParamCodecError(f"integer parameter value {iv} outside [{lo}, {hi}] of its type") from None
    return struct.unpack("<f", raw + b"\x00" * (4 - size))[0]


def decode_param_value(value: float, param_type: int) -> int | float:
    """The value a PARAM_VALUE / PARAM_SET float carries for ``param_type`` (int for integer types)."""
    fmt = _INT_FORMATS.get(int(param_type))
    if fmt is None:
        return float(value)
    code, size = fmt
    return struct.unpack(code, struct.pack("<f", value)[:size])[0]


def encode_hash_check(hash_value: int) -> float:
    """The ``_HASH_CHECK`` PARAM_VALUE float: the UINT32 hash, bytewise."""
    return encode_param_value(int(hash_value) & 0xFFFFFFFF, mavlink.MAV_PARAM_TYPE_UINT32)


def decode_hash_check(value: float) -> int:
    return int(decode_param_value(value, mavlink.MAV_PARAM_TYPE_UINT32))


# ---------------------------------------------------------------------------------------------- parameters

#: Parameters PX4 rewrites by itself (and keeps) when a companion lowers MPC_XY_VEL_MAX / MPC_Z_VEL_MAX_*
#: (measured on PX4 SITL, docs/px4.md): a companion that changes those must restore these too.
SELF_REWRITTEN_PARAMS = ("MPC_XY_CRUISE", "MPC_VEL_MANUAL", "MPC_Z_V_AUTO_UP", "MPC_Z_V_AUTO_DN")


@dataclass(frozen=True, slots=True)
class Px4Param:
    """One parameter as a factory-fresh PX4 SITL (SIH quadrotor) boots it: value, type ("INT32" / "REAL32"),
    PX4's own min/max (None = PX4 gives none), unit and PX4's one-line description."""

    name: str
    value: float
    type: str
    min: float | None = None
    max: float | None = None
    unit: str = ""
    doc: str = ""


def px4_param_table(path=None) -> dict[str, Px4Param]:
    """PX4's parameters that matter to a companion (``configs/px4_defaults.yaml``, read from the SITL and its
    metadata by ``python -m asv.launchers.px4_defaults``), by name.  The one table of PX4's defaults: the
    simulated autopilot boots with these values, the Control Manager keeps within these ranges."""
    if path is None:
        return dict(_default_table())
    return _load_table(path)


@functools.lru_cache(maxsize=1)
def _default_table() -> tuple[tuple[str, Px4Param], ...]:
    from asv_common.resources import config_path
    return tuple(_load_table(config_path("px4_defaults.yaml")).items())


def _load_table(path) -> dict[str, Px4Param]:
    from asv_common.yamlio import load_yaml
    data = load_yaml(path) or {}
    out: dict[str, Px4Param] = {}
    for name, meta in (data.get("params") or {}).items():
        if not isinstance(meta, dict) or not isinstance(meta.get("value"), (int, float)):
            continue
        lo, hi = meta.get("min"), meta.get("max")
        out[str(name)] = Px4Param(str(name), float(meta["value"]), "INT32" if meta.get("type") == "INT32" else "REAL32",
                                  float(lo) if isinstance(lo, (int, float)) else None,
                                  float(hi) if isinstance(hi, (int, float)) else None,
                                  str(meta.get("unit", "")), str(meta.get("doc", "")))
    return out


def param_ranges(path=None) -> dict[str, tuple[float | None, float | None]]:
    """PX4's (min, max) per parameter from its own metadata (``configs/px4_defaults.yaml``; None = no bound).
    PX4 does not check bounds on PARAM_SET, so a companion keeps them."""
    return {name: (p.min, p.max) for name, p in px4_param_table(path).items()}


def clamp_param(name: str, value: float, ranges: dict) -> tuple[float, bool]:
    """``value`` inside PX4's range for ``name``; and whether it had to be moved."""
    lo, hi = ranges.get(name, (None, None))
    v = float(value)
    if lo is not None and v < lo:
        return float(lo), True
    if hi is not None and v > hi:
        return float(hi), True
    return v, False


__all__ = ["ARM_DISARM_FORCE_MAGIC", "HASH_CHECK_INDEX", "HASH_CHECK_PARAM", "INT_PARAM_TYPES", "PX4_MODES",
           "ParamCodecError", "base_mode", "custom_mode", "custom_mode_of", "decode_hash_check", "decode_param_value",
           "encode_hash_check", "encode_param_value", "is_armed", "is_int_type", "main_sub", "mode_from_custom",
           "mode_from_main_sub", "mode_name", "set_mode_params", "SELF_REWRITTEN_PARAMS", "param_ranges",
           "Px4Param", "px4_param_table",
           "clamp_param"]
