"""mavlink_bridge: an asyncio MAVLink client for PX4 (real, SITL or ``asv sim``), on pymavlink.

One module per concern, like MAVSDK's plugins: ``links`` (URLs), ``connection`` (framing, signing,
.tlog, heartbeats, link loss), ``telemetry``, ``commands`` (Action), ``offboard`` (setpoint streamer
with dead-man), ``params``, ``missions``, ``timesync``, ``signing``, ``tlog``.  Entry point: ``System``.
"""

from mavlink_bridge.errors import (BridgeError, CommandError, CommandTimeout, ConnectTimeout, LinkError,
                                   LinkUrlError, MissionError, OffboardError, ParamError, SigningError)
from mavlink_bridge.system import System
from asv_common.setpoint import TrajectorySetpoint
from mavlink_bridge.types import LandedState, MissionItem, VehicleStateView

__all__ = ["System", "TrajectorySetpoint", "VehicleStateView", "LandedState", "MissionItem", "BridgeError",
           "CommandError", "CommandTimeout", "ConnectTimeout", "LinkError", "LinkUrlError", "MissionError",
           "OffboardError", "ParamError", "SigningError"]
