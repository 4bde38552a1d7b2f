"""PX4 flight modes as they appear on the wire: custom_mode encoding and HEARTBEAT base_mode flags.

For: the commander (mode names) and the MAVLink server (HEARTBEAT, DO_SET_MODE, SET_MODE).
Spec: PX4 ``px4_custom_mode.h`` (custom_mode = main_mode << 16 | sub_mode << 24) and PX4's
``get_mavlink_mode_state`` base_mode flags for a multicopter; values checked against PX4 SITL
(../shared/FACTS.md).
"""

from __future__ import annotations

MAV_MODE_FLAG_CUSTOM_MODE_ENABLED = 1
MAV_MODE_FLAG_TEST_ENABLED = 2
MAV_MODE_FLAG_AUTO_ENABLED = 4
MAV_MODE_FLAG_GUIDED_ENABLED = 8
MAV_MODE_FLAG_STABILIZE_ENABLED = 16
MAV_MODE_FLAG_HIL_ENABLED = 32
MAV_MODE_FLAG_MANUAL_INPUT_ENABLED = 64
MAV_MODE_FLAG_SAFETY_ARMED = 128

# name -> (main_mode, sub_mode)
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

# The modes this vehicle flies (others are answered UNSUPPORTED).
SUPPORTED_MODES = ("MANUAL", "ALTCTL", "POSCTL", "OFFBOARD", "AUTO.TAKEOFF", "AUTO.LOITER", "AUTO.MISSION",
                   "AUTO.RTL", "AUTO.LAND")

_BY_MAIN_SUB = {v: k for k, v in PX4_MODES.items()}

_MANUAL_FLAGS = MAV_MODE_FLAG_MANUAL_INPUT_ENABLED | MAV_MODE_FLAG_STABILIZE_ENABLED
_AUTO_FLAGS = MAV_MODE_FLAG_AUTO_ENABLED | MAV_MODE_FLAG_STABILIZE_ENABLED | MAV_MODE_FLAG_GUIDED_ENABLED


def custom_mode(name: str) -> int:
    main, sub = PX4_MODES[name]
    return (main << 16) | (sub << 24)


def mode_from_custom(custom: int) -> str | None:
    """Mode name from a HEARTBEAT/SET_MODE custom_mode value, or None if it is not a PX4 mode."""
    main = (int(custom) >> 16) & 0xFF
    sub = (int(custom) >> 24) & 0xFF
    return _BY_MAIN_SUB.get((main, sub))


def mode_from_main_sub(main: float, sub: float) -> str | None:
    """Mode from DO_SET_MODE params 2 and 3 (floats on the wire); None if not a PX4 mode."""
    try:
        m, s = int(main), int(sub)
    except (TypeError, ValueError, OverflowError):
        return None
    if m != main or s != sub:
        return None
    if m == 4 and s == 0:   # "AUTO" without a sub mode is no mode
        return None
    if m != 4 and s != 0:
        # PX4 ignores the sub mode outside AUTO
        s = 0
    return _BY_MAIN_SUB.get((m, s))


def base_mode(name: str, armed: bool) -> int:
    """HEARTBEAT base_mode as PX4 sets it for a multicopter."""
    flags = MAV_MODE_FLAG_CUSTOM_MODE_ENABLED
    if armed:
        flags |= MAV_MODE_FLAG_SAFETY_ARMED
    if name in ("MANUAL", "ALTCTL", "ACRO", "STABILIZED"):
        flags |= _MANUAL_FLAGS
    elif name == "POSCTL":
        flags |= _MANUAL_FLAGS | MAV_MODE_FLAG_GUIDED_ENABLED
    else:  # AUTO.* and OFFBOARD
        flags |= _AUTO_FLAGS
    return flags
