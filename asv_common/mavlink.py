"""The MAVLink 2 common dialect, as every package of asv uses it: ``from asv_common.mavlink import mavlink``.

pymavlink chooses MAVLink 1 or 2 from the ``MAVLINK20`` environment variable when it is first
imported (../shared/FACTS.md), so this module sets it before importing anything of pymavlink.  Use the
dialect's names (``mavlink.MAV_CMD_NAV_TAKEOFF``, ``mavlink.MAV_RESULT_DENIED``,
``mavlink.MAV_MODE_FLAG_SAFETY_ARMED``, ``mavlink.MAVLINK_MSG_ID_HOME_POSITION`` ...) instead of
retyping their numbers.

The only value added here: pymavlink 2.4.50's common dialect lacks the PROTOCOL_VERSION message (id
300), which a client may request; ``MAVLINK_MSG_ID_PROTOCOL_VERSION`` names it so the answer
(unsupported) can say what was asked.
"""

from __future__ import annotations

import os

os.environ.setdefault("MAVLINK20", "1")

from pymavlink.dialects.v20 import common as mavlink  # noqa: E402

#: PROTOCOL_VERSION (MAVLink common, id 300): not in pymavlink 2.4.50's generated dialect.
MAVLINK_MSG_ID_PROTOCOL_VERSION = 300


def enum_name(enum: str, value: int, prefix: str = "") -> str:
    """The dialect's name of ``value`` in ``enum`` without ``prefix`` (``enum_name("MAV_RESULT", 2,
    "MAV_RESULT_") == "DENIED"``); ``prefix + str(value)`` when the dialect has no such entry."""
    entry = mavlink.enums.get(enum, {}).get(int(value))
    if entry is None:
        return f"{prefix}{int(value)}"
    return entry.name.removeprefix(prefix)


__all__ = ["MAVLINK_MSG_ID_PROTOCOL_VERSION", "enum_name", "mavlink"]
