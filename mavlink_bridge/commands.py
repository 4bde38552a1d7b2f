"""Commands: COMMAND_LONG / COMMAND_INT with ACK, retries, timeouts, IN_PROGRESS; and ``Action``
(arm, disarm, takeoff, land, rtl, hold, set_mode, reposition) in PX4's terms.

Consumes: a ``MavConnection`` with a discovered autopilot.  Produces: ``CommandAck`` on ACCEPTED, or
raises ``CommandError`` (carrying the MAV_RESULT) / ``CommandTimeout``.  Semantics as MAVSDK's command
sender: one attempt waits ``timeout_s`` (0.5 s) for the ACK, then the same packet is re-sent with
``confirmation`` unchanged, 3 retries; an IN_PROGRESS ACK keeps the command alive (up to
``in_progress_timeout_s``) until a final ACK.  Only one command of a given id is in flight at a time.
PX4 mode changes: DO_SET_MODE with MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, main and sub mode (px4_custom_mode.h).
Takeoff altitude goes through ``MIS_TAKEOFF_ALT`` with a NaN NAV_TAKEOFF, as MAVSDK does.
Spec: https://mavlink.io/en/services/command.html
"""

from __future__ import annotations

import asyncio
import math
import time
from typing import TYPE_CHECKING

from mavlink_bridge.connection import MavConnection
from mavlink_bridge.errors import CommandError, CommandTimeout
from asv_common.mavlink import mavlink
from asv_common.px4 import ARM_DISARM_FORCE_MAGIC, set_mode_params
from mavlink_bridge.types import CommandAck

if TYPE_CHECKING:
    from mavlink_bridge.params import ParamClient

NAN = math.nan


class CommandSender:
    def __init__(self, conn: MavConnection, *, timeout_s: float = 0.5, retries: int = 3,
                 in_progress_timeout_s: float = 10.0):
        if timeout_s <= 0 or retries < 0 or in_progress_timeout_s <= 0:
            raise ValueError("command timeout_s and in_progress_timeout_s must be > 0, retries >= 0")
        self.conn = conn
        self.timeout_s = timeout_s
        self.retries = retries
        self.in_progress_timeout_s = in_progress_timeout_s
        self._locks: dict[int, asyncio.Lock] = {}
        self._pending: dict[int, asyncio.Queue] = {}
        conn.subscribe("COMMAND_ACK", self._on_ack)

    def _on_ack(self, m) -> None:
        c = self.conn
        if m.get_srcSystem() != c.target_system:
            return
        # target fields are extensions: 0 means "anyone"; otherwise the ACK must be for us
        if m.target_system not in (0, c.sysid) or m.target_component not in (0, c.compid):
            return
        q = self._pending.get(m.command)
        if q is not None:
            q.put_nowait(m)

    async def long(self, command: int, p1: float = 0, p2: float = 0, p3: float = 0, p4: float = 0,
                   p5: float = 0, p6: float = 0, p7: float = 0, *, timeout_s: float | None = None,
                   retries: int | None = None) -> CommandAck:
        """COMMAND_LONG with ACK; raises ``CommandError`` / ``CommandTimeout``."""
        c = self.conn
        params = [float(p) for p in (p1, p2, p3, p4, p5, p6, p7)]

        def encode(_attempt: int):
            return c.mav.command_long_encode(c.target_system, c.target_component, command, 0, *params)

        return await self._run(command, encode, timeout_s, retries)

    async def int_(self, command: int, frame: int, p1: float = 0, p2: float = 0, p3: float = 0, p4: float = 0,
                   x: int = 0, y: int = 0, z: float = 0, *, timeout_s: float | None = None,
                   retries: int | None = None) -> CommandAck:
        """COMMAND_INT (x, y as degE7 in global frames) with ACK."""
        c = self.conn

        def encode(_attempt: int):
            return c.mav.command_int_encode(c.target_system, c.target_component, frame, command, 0, 0,
                                            float(p1), float(p2), float(p3), float(p4), int(x), int(y), float(z))

        return await self._run(command, encode, timeout_s, retries)

    async def _run(self, command: int, encode, timeout_s: float | None, retries: int | None) -> CommandAck:
        timeout_s = self.timeout_s if timeout_s is None else timeout_s
        retries = self.retries if retries is None else retries
        lock = self._locks.setdefault(command, asyncio.Lock())
        async with lock:
            q: asyncio.Queue = asyncio.Queue()
            self._pending[command] = q
            t0 = time.monotonic()
            attempts = 0
            try:
                while attempts <= retries:
                    attempts += 1
                    self.conn.send(encode(attempts))
                    ack = await self._await_final(q, command, timeout_s)
                    if ack is None:
                        continue
                    if ack.result == mavlink.MAV_RESULT_ACCEPTED:
                        return CommandAck(command, ack.result, attempts, None, getattr(ack, "result_param2", 0))
                    raise CommandError(ack.result, command)
                raise CommandTimeout(command, attempts, time.monotonic() - t0)
            finally:
                self._pending.pop(command, None)

    async def _await_final(self, q: asyncio.Queue, command: int, timeout_s: float):
        """The final ACK of this attempt, None on timeout.  IN_PROGRESS extends the wait."""
        deadline = time.monotonic() + timeout_s
        in_progress = False
        while True:
            remaining = deadline - time.monotonic()
            if remaining <= 0:
                if in_progress:
                    raise CommandTimeout(command, 1, self.in_progress_timeout_s)
                return None
            try:
                ack = await asyncio.wait_for(q.get(), remaining)
            except asyncio.TimeoutError:
                continue
            if ack.result == mavlink.MAV_RESULT_IN_PROGRESS:
                if not in_progress:
                    in_progress = True
                    deadline = time.monotonic() + self.in_progress_timeout_s
                continue
            return ack


class Action:
    """Vehicle actions in PX4 terms.  Every call returns a ``CommandAck`` or raises."""

    def __init__(self, commands: CommandSender, params: "ParamClient | None" = None):
        self.commands = commands
        self.params = params

    async def arm(self, *, force: bool = False) -> CommandAck:
        return await self.commands.long(mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 1, ARM_DISARM_FORCE_MAGIC if force else 0)

    async def disarm(self, *, force: bool = False) -> CommandAck:
        return await self.commands.long(mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 0, ARM_DISARM_FORCE_MAGIC if force else 0)

    async def takeoff(self, alt_m: float | None = None) -> CommandAck:
        """Take off to ``alt_m`` above home (through MIS_TAKEOFF_ALT), or PX4's configured altitude."""
        if alt_m is not None:
            if not isinstance(alt_m, (int, float)) or not math.isfinite(alt_m) or not 0.5 <= alt_m <= 500:
                raise ValueError(f"takeoff altitude must be a finite number in 0.5..500 m, got {alt_m!r}")
            if self.params is None:
                raise ValueError("takeoff altitude needs the parameter client")
            await self.params.set("MIS_TAKEOFF_ALT", float(alt_m))
        return await self.commands.long(mavlink.MAV_CMD_NAV_TAKEOFF, NAN, 0, 0, NAN, NAN, NAN, NAN)

    async def land(self) -> CommandAck:
        return await self.commands.long(mavlink.MAV_CMD_NAV_LAND, 0, 0, 0, NAN, NAN, NAN, NAN)

    async def rtl(self) -> CommandAck:
        return await self.commands.long(mavlink.MAV_CMD_NAV_RETURN_TO_LAUNCH)

    async def hold(self) -> CommandAck:
        return await self.set_mode("AUTO.LOITER")

    async def set_mode(self, name: str) -> CommandAck:
        """Switch to a PX4 mode by name (``"OFFBOARD"``, ``"AUTO.LOITER"``, ...)."""
        return await self.commands.long(mavlink.MAV_CMD_DO_SET_MODE, *set_mode_params(name))

    async def reposition(self, lat_deg: float, lon_deg: float, alt_amsl_m: float, *, yaw_rad: float | None = None,
                         ground_speed_m_s: float | None = None) -> CommandAck:
        """DO_REPOSITION (COMMAND_INT, global frame): fly there and hold (PX4 switches to AUTO.LOITER)."""
        for n, v in (("lat_deg", lat_deg), ("lon_deg", lon_deg), ("alt_amsl_m", alt_amsl_m)):
            if not isinstance(v, (int, float)) or not math.isfinite(v):
                raise ValueError(f"reposition {n} must be a finite number, got {v!r}")
        if not (-90 <= lat_deg <= 90 and -180 <= lon_deg <= 180):
            raise ValueError(f"reposition position out of range: {lat_deg}, {lon_deg}")
        yaw = NAN if yaw_rad is None else math.degrees(float(yaw_rad))
        speed = -1.0 if ground_speed_m_s is None else float(ground_speed_m_s)
        return await self.commands.int_(mavlink.MAV_CMD_DO_REPOSITION, mavlink.MAV_FRAME_GLOBAL, speed,
                                        mavlink.MAV_DO_REPOSITION_FLAGS_CHANGE_MODE, 0, yaw,
                                        int(round(lat_deg * 1e7)), int(round(lon_deg * 1e7)), float(alt_amsl_m))


class CommandServer:
    """Answer commands addressed to us (our sysid and compid) as a well-behaved MAVLink component does:
    REQUEST_MESSAGE for HEARTBEAT is served, everything else is ACKed UNSUPPORTED - never ignored.
    (pymavlink's common dialect lacks PROTOCOL_VERSION, so a request for it is UNSUPPORTED too.)"""

    def __init__(self, conn: MavConnection):
        self.conn = conn
        self.answered = 0
        conn.subscribe("COMMAND_LONG", self._on_command)
        conn.subscribe("COMMAND_INT", self._on_command)

    def _on_command(self, m) -> None:
        c = self.conn
        if m.target_system != c.sysid or m.target_component != c.compid:
            return
        result = mavlink.MAV_RESULT_UNSUPPORTED
        if m.command == mavlink.MAV_CMD_REQUEST_MESSAGE and int(m.param1) == mavlink.MAVLINK_MSG_ID_HEARTBEAT:
            c._send_heartbeat()
            result = mavlink.MAV_RESULT_ACCEPTED
        c.send(c.mav.command_ack_encode(m.command, result, 0, 0, m.get_srcSystem(), m.get_srcComponent()))
        self.answered += 1
