"""``System``: one vehicle seen through MAVLink - the bridge's entry point.

``system = await System.connect("udpin://:14540", clock=..., signing=..., tlog=...)`` opens the link,
waits for the autopilot's heartbeat (compid 1), and wires the plugins: ``.state`` (telemetry),
``.action`` (commands), ``.offboard`` (setpoint streamer with dead-man), ``.params``, ``.mission``,
``.timesync``.  ``add_forward("udpout://127.0.0.1:14550")`` forwards autopilot traffic to a ground
station link and routes its traffic back (several links at once).  ``await close()`` stops it all.
Like MAVSDK's ``System``; the plugins are one module each (telemetry, commands, offboard, params,
missions, timesync).
"""

from __future__ import annotations

import asyncio
from typing import Callable

from mavlink_bridge.commands import Action, CommandSender, CommandServer
from mavlink_bridge.connection import BridgeClock, MavConnection, MonotonicClock, forward
from mavlink_bridge.errors import ConnectTimeout
from mavlink_bridge.links import Link, make_link, parse_peer
from mavlink_bridge.missions import MissionClient
from mavlink_bridge.offboard import SetpointStreamer
from mavlink_bridge.params import ParamClient
from mavlink_bridge.signing import Signing
from mavlink_bridge.telemetry import Telemetry
from mavlink_bridge.timesync import TimeSync
from mavlink_bridge.tlog import TlogWriter
from mavlink_bridge.types import BridgeEvent, LinkHealth, VehicleStateView


class System:
    def __init__(self, conn: MavConnection, *, setpoint_rate_hz: float = 50.0, deadman_s: float = 0.5,
                 command_timeout_s: float = 0.5, command_retries: int = 3, setpoint_threaded: bool = False,
                 deadman_min_wall_s: float = 0.25):
        self.conn = conn
        self.clock = conn.clock
        self.telemetry = Telemetry(conn)
        self.params = ParamClient(conn)
        self.commands = CommandSender(conn, timeout_s=command_timeout_s, retries=command_retries)
        self.action = Action(self.commands, self.params)
        self.command_server = CommandServer(conn)
        self.offboard = SetpointStreamer(conn, clock=conn.clock, rate_hz=setpoint_rate_hz, deadman_s=deadman_s,
                                         set_mode=self.action.set_mode, threaded=setpoint_threaded,
                                         deadman_min_wall_s=deadman_min_wall_s)
        self.mission = MissionClient(conn)
        self.timesync = TimeSync(conn)
        self.telemetry.autopilot_offset_s = self.autopilot_offset_s
        self._forwards: list[tuple[MavConnection, list[Callable[[], None]]]] = []
        self._closed = False

    @classmethod
    async def connect(cls, url: str | Link, *, sysid: int = 245, compid: int = 191, signing: Signing | None = None,
                      tlog: TlogWriter | str | None = None, clock: BridgeClock | None = None,
                      timeout_s: float = 10.0, link_timeout_s: float = 3.0, setpoint_rate_hz: float = 50.0,
                      deadman_s: float = 0.5, command_timeout_s: float = 0.5, command_retries: int = 3,
                      setpoint_threaded: bool = False, deadman_min_wall_s: float = 0.25,
                      on_event: Callable[[BridgeEvent], None] | None = None,
                      allowed_peers: tuple[str, ...] = (), expect_sysid: int = 0,
                      allowed_sysids: tuple[int, ...] = ()) -> "System":
        """Open ``url``, wait up to ``timeout_s`` for an autopilot; ``ConnectTimeout`` if none appears.

        ``sysid`` 245 is a companion's usual id beside PX4's 1; ``compid`` 191 MAV_COMP_ID_ONBOARD_COMPUTER.
        The link locks onto the autopilot that answered (``expect_sysid``: only that system id may be it);
        ``allowed_peers`` ("HOST:PORT") may also talk on a udpin link, ``allowed_sysids`` through it.
        """
        link = make_link(url, allowed_peers=tuple(parse_peer(p) for p in allowed_peers)) \
            if isinstance(url, str) else url
        if isinstance(tlog, str):
            tlog = TlogWriter(tlog)
        conn = MavConnection(link, sysid=sysid, compid=compid, signing=signing, tlog=tlog,
                             clock=clock or MonotonicClock(), link_timeout_s=link_timeout_s, on_event=on_event,
                             expect_sysid=expect_sysid, allowed_sysids=allowed_sysids)
        system = cls(conn, setpoint_rate_hz=setpoint_rate_hz, deadman_s=deadman_s,
                     command_timeout_s=command_timeout_s, command_retries=command_retries,
                     setpoint_threaded=setpoint_threaded, deadman_min_wall_s=deadman_min_wall_s)
        await conn.open()
        try:
            await conn.wait_autopilot(timeout_s)
        except asyncio.TimeoutError:
            await system.close()
            raise ConnectTimeout(f"{link.url}: no autopilot heartbeat within {timeout_s:g} s") from None
        system.telemetry.start()
        system.timesync.start()
        return system

    # ------------------------------------------------------------------ state

    @property
    def state(self) -> VehicleStateView:
        return self.telemetry.state

    async def wait_for(self, pred: Callable[[VehicleStateView], bool], timeout_s: float) -> VehicleStateView:
        """The first state satisfying ``pred``; ``asyncio.TimeoutError`` after ``timeout_s`` (wall seconds)."""
        return await self.telemetry.wait_for(pred, timeout_s)

    def on_event(self, handler: Callable[[BridgeEvent], None]) -> None:
        self.conn.on_event(handler)

    def autopilot_offset_s(self) -> float | None:
        """The autopilot's clock minus ours, seconds (TIMESYNC); None before the first exchange."""
        off = self.timesync.offset_ns
        return None if off is None else off * 1e-9

    def autopilot_time_s(self) -> float | None:
        """The autopilot's clock now (its time since boot, as TIMESYNC and ``time_boot_ms`` count it)."""
        off = self.autopilot_offset_s()
        return None if off is None else self.clock.now_s() + off

    @property
    def link_health(self) -> LinkHealth:
        c = self.conn
        return LinkHealth(ok=c.link_ok, last_heartbeat_time_s=c.last_heartbeat_s, received=c.received,
                          sent=c.sent, bad_packets=c.bad_packets,
                          rejected_signature=c.signing.refused if c.signing else 0, losses=c.losses,
                          loss_fraction=c.loss_fraction, foreign_packets=c.foreign_packets)

    # ------------------------------------------------------------------ other links

    async def add_forward(self, url: str | Link) -> MavConnection:
        """Forward everything from the autopilot to ``url`` (a GCS) and route its packets back."""
        link = make_link(url) if isinstance(url, str) else url
        gcs = MavConnection(link, sysid=self.conn.sysid, compid=self.conn.compid, clock=self.conn.clock,
                            send_heartbeats=False)
        await gcs.open()
        undo = [forward(self.conn, gcs), forward(gcs, self.conn)]
        self._forwards.append((gcs, undo))
        return gcs

    async def close(self) -> None:
        if self._closed:
            return
        self._closed = True
        await self.offboard.shutdown()
        await self.telemetry.stop()
        await self.timesync.stop()
        for gcs, undo in self._forwards:
            for u in undo:
                u()
            await gcs.close()
        await self.conn.close()
        if self.conn.tlog is not None:
            self.conn.tlog.close()
