"""Typed errors of the MAVLink bridge.

Every failure a caller can act on has its own type, so the executive can tell a timeout (link or
vehicle silent) from a refusal (the vehicle answered with a MAV_RESULT other than ACCEPTED) from a
bad argument (nothing was sent).  MAVSDK's ``Action.Result`` / ``CommandResult`` play the same role.
"""

from __future__ import annotations


class BridgeError(Exception):
    """Base class of every error raised by ``mavlink_bridge``."""


class LinkUrlError(BridgeError, ValueError):
    """A link URL could not be parsed (``udpin://:14540``, ``udpout://host:port``, ``tcpout://host:port``,
    ``serial:///dev/ttyACM0:921600``)."""


class LinkError(BridgeError):
    """A link could not be opened or failed."""


class ConnectTimeout(BridgeError):
    """No autopilot heartbeat arrived within the connect timeout."""


class CommandError(BridgeError):
    """The vehicle answered a command with a MAV_RESULT other than ACCEPTED.

    ``result`` is the MAV_RESULT value (int), ``result_name`` its name (e.g. ``"DENIED"``),
    ``command`` the MAV_CMD id and ``command_name`` its name.
    """

    def __init__(self, result: int, command: int, message: str = ""):
        from mavlink_bridge.types import command_name, result_name  # local: avoid import cycle

        self.result = int(result)
        self.command = int(command)
        self.result_name = result_name(self.result)
        self.command_name = command_name(self.command)
        text = f"{self.command_name} refused: {self.result_name}"
        super().__init__(f"{text} ({message})" if message else text)


class CommandTimeout(BridgeError, TimeoutError):
    """No COMMAND_ACK (after all retries), or an IN_PROGRESS command never finished."""

    def __init__(self, command: int, attempts: int, waited_s: float):
        from mavlink_bridge.types import command_name

        self.command = int(command)
        self.command_name = command_name(self.command)
        self.attempts = attempts
        self.waited_s = waited_s
        super().__init__(f"{self.command_name}: no answer after {attempts} attempt(s), {waited_s:.2f} s")


class ParamError(BridgeError):
    """A parameter could not be read or written (unknown name, no answer, value not taken)."""


class MissionError(BridgeError):
    """A mission transfer failed; ``mission_result`` is the MAV_MISSION_RESULT when the vehicle sent one."""

    def __init__(self, message: str, mission_result: int | None = None):
        self.mission_result = mission_result
        super().__init__(message)


class OffboardError(BridgeError):
    """The setpoint streamer cannot do what was asked (e.g. start without a fresh setpoint)."""


class SigningError(BridgeError, ValueError):
    """A signing key or the signing timestamp file is unusable."""
