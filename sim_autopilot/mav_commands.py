"""COMMAND_LONG / COMMAND_INT handling of ``asv sim``: validation, dispatch to the commander, dedup.

For: the MAVLink server passes each command here and sends back a COMMAND_ACK with the ``Reply``.
Consumes a ``CommandRequest`` (the command's id, its seven params, COMMAND_INT's frame and integer
x/y, the sender), the commander and server hooks (REQUEST_MESSAGE, SET_MESSAGE_INTERVAL).
Produces ``Reply`` (MAV_RESULT + reason).

Spec: https://mavlink.io/en/services/command.html and PX4's commander.  Results: ACCEPTED,
TEMPORARILY_REJECTED (not now: pre-arm failed, no offboard stream), DENIED (bad or out-of-range
params, NaN where a number is needed), UNSUPPORTED (anything not implemented, never ignored).
Duplicates: MAVSDK and others retry without bumping ``confirmation`` (../shared/FACTS.md); a command
equal to one accepted from the same sender within ``dedup_window_s`` (and before that sender sent any
other command) is answered ACCEPTED again and not acted on again.  Refused commands are evaluated
afresh on retry: they did nothing the first time.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Callable

from asv_common.mavlink import mavlink
from asv_common.px4 import ARM_DISARM_FORCE_MAGIC, mode_from_main_sub
from asv_common.world import geodetic_to_ned
from sim_autopilot.mav_commander import GLOBAL_FRAMES, RELATIVE_FRAMES, Commander
from sim_autopilot.mav_types import ACCEPTED, Reply

@dataclass(frozen=True, slots=True)
class CommandRequest:
    command: int
    params: tuple[float, float, float, float, float, float, float]
    source: tuple[int, int]           # sender sysid, compid
    is_int: bool = False
    frame: int = mavlink.MAV_FRAME_GLOBAL         # COMMAND_INT only
    x: int = 0                        # COMMAND_INT: lat degE7
    y: int = 0                        # COMMAND_INT: lon degE7
    confirmation: int = 0


class CommandDeduper:
    """Remember recent (sender, command, params) → Reply for ``window_s`` (wall seconds)."""

    def __init__(self, window_s: float = 1.0):
        self.window_s = window_s
        self._seen: dict[tuple, tuple[float, Reply]] = {}

    @staticmethod
    def key(req: CommandRequest) -> tuple:
        ps = tuple("nan" if isinstance(p, float) and math.isnan(p) else p for p in req.params)
        return (req.source, req.command, ps, req.is_int, req.frame, req.x, req.y)

    def lookup(self, req: CommandRequest, now_s: float) -> Reply | None:
        for k in [k for k, (t, _r) in self._seen.items() if now_s - t > self.window_s]:
            del self._seen[k]
        hit = self._seen.get(self.key(req))
        return hit[1] if hit is not None else None

    def store(self, req: CommandRequest, reply: Reply, now_s: float) -> None:
        """Remember an accepted command; a new command from the same sender ends the older ones'
        retry windows (a sender retries a command only until it moves on to the next one)."""
        for k in [k for k in self._seen if k[0] == req.source]:
            del self._seen[k]
        if reply.ok:
            self._seen[self.key(req)] = (now_s, reply)


def _is_num(v: float) -> bool:
    return isinstance(v, (int, float)) and math.isfinite(v)


class CommandHandler:
    """Dispatch commands.  ``request_message(msg_id, req) -> Reply`` and
    ``set_message_interval(msg_id, interval_us, req) -> Reply`` / ``get_message_interval(msg_id, req)``
    are the server's (they concern one link)."""

    def __init__(self, commander: Commander, *, request_message: Callable[[int, CommandRequest], Reply],
                 set_message_interval: Callable[[int, float, CommandRequest], Reply],
                 get_message_interval: Callable[[int, CommandRequest], Reply],
                 dedup_window_s: float = 1.0):
        self.c = commander
        self.request_message = request_message
        self.set_message_interval = set_message_interval
        self.get_message_interval = get_message_interval
        self.dedup = CommandDeduper(dedup_window_s)
        self.acted = 0
        self.duplicates = 0

    def handle(self, req: CommandRequest, now_wall_s: float) -> Reply:
        prev = self.dedup.lookup(req, now_wall_s)
        if prev is not None:
            self.duplicates += 1
            return prev
        try:
            reply = self._dispatch(req)
        except (ValueError, OverflowError, TypeError) as exc:   # a param the checks below missed
            reply = Reply(mavlink.MAV_RESULT_DENIED, f"bad parameter: {exc}")
        self.acted += 1
        # one-shot message requests are cheap and idempotent: answer every request, do not dedupe
        if req.command not in (mavlink.MAV_CMD_REQUEST_MESSAGE, mavlink.MAV_CMD_REQUEST_AUTOPILOT_CAPABILITIES,
                               mavlink.MAV_CMD_GET_MESSAGE_INTERVAL):
            self.dedup.store(req, reply, now_wall_s)
        return reply

    # ---- the commands -------------------------------------------------------------------------------
    def _target_ned(self, req: CommandRequest) -> tuple[float, float, float] | Reply:
        """Target position of a NAV/DO command in local NED (NaN = keep current)."""
        p = req.params
        world = self.c.world
        if req.is_int:
            frame = req.frame
            if frame not in GLOBAL_FRAMES:
                return Reply(mavlink.MAV_RESULT_UNSUPPORTED, f"frame {frame} unsupported")
            has_ll = not (req.x == 0 and req.y == 0) and req.x != 0x7FFFFFFF
            lat, lon = (req.x * 1e-7, req.y * 1e-7) if has_ll else (math.nan, math.nan)
            alt = p[6]
            relative = frame in RELATIVE_FRAMES
        else:
            lat, lon, alt = p[4], p[5], p[6]
            relative = False
            if lat == 0 and lon == 0:
                lat = lon = math.nan
        if math.isinf(lat) or math.isinf(lon) or math.isinf(alt):
            return Reply(mavlink.MAV_RESULT_DENIED, "position is not finite")
        if not math.isnan(lat) and not (-90 <= lat <= 90):
            return Reply(mavlink.MAV_RESULT_DENIED, f"latitude {lat} out of range")
        if not math.isnan(lon) and not (-180 <= lon <= 180):
            return Reply(mavlink.MAV_RESULT_DENIED, f"longitude {lon} out of range")
        n = e = math.nan
        if not math.isnan(lat) and not math.isnan(lon):
            n, e, _ = geodetic_to_ned(world.origin, lat, lon, world.origin.alt_m)
        d = math.nan
        if not math.isnan(alt):
            d = self.c.home_ned_m[2] - alt if relative else world.origin.alt_m - alt
        return (n, e, d)

    def _dispatch(self, req: CommandRequest) -> Reply:
        cmd, p = req.command, req.params
        c = self.c
        if cmd == mavlink.MAV_CMD_COMPONENT_ARM_DISARM:
            if not _is_num(p[0]) or p[0] not in (0.0, 1.0):
                return Reply(mavlink.MAV_RESULT_DENIED, f"arm param1 must be 0 or 1, got {p[0]!r}")
            force = _is_num(p[1]) and int(p[1]) == ARM_DISARM_FORCE_MAGIC
            return c.arm(force) if p[0] == 1.0 else c.disarm(force)
        if cmd == mavlink.MAV_CMD_DO_SET_MODE:
            if not _is_num(p[0]) or not int(p[0]) & mavlink.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED:
                return Reply(mavlink.MAV_RESULT_UNSUPPORTED, "only custom (PX4) modes are supported")
            if not (_is_num(p[1]) and _is_num(p[2] if not math.isnan(p[2]) else 0.0)):
                return Reply(mavlink.MAV_RESULT_DENIED, "mode params are not numbers")
            name = mode_from_main_sub(p[1], 0.0 if math.isnan(p[2]) else p[2])
            if name is None:
                return Reply(mavlink.MAV_RESULT_DENIED, f"no PX4 mode {p[1]!r}/{p[2]!r}")
            return c.request_mode(name)
        if cmd == mavlink.MAV_CMD_NAV_TAKEOFF:
            if req.is_int:
                alt = p[6]
                rel = req.frame in RELATIVE_FRAMES
            else:
                alt, rel = p[6], False
            if math.isnan(alt):
                return c.takeoff(None)
            if not math.isfinite(alt):
                return Reply(mavlink.MAV_RESULT_DENIED, "takeoff altitude is not finite")
            alt_rel = alt if rel else alt - (c.world.origin.alt_m - c.home_ned_m[2])
            return c.takeoff(alt_rel)
        if cmd == mavlink.MAV_CMD_NAV_LAND:
            t = self._target_ned(req)
            if isinstance(t, Reply):
                return t
            return c.land()
        if cmd == mavlink.MAV_CMD_NAV_RETURN_TO_LAUNCH:
            return c.rtl()
        if cmd == mavlink.MAV_CMD_DO_REPOSITION:
            t = self._target_ned(req)
            if isinstance(t, Reply):
                return t
            speed = p[0] if _is_num(p[0]) and p[0] > 0 else None
            yaw = math.radians(p[3]) if _is_num(p[3]) else None
            if math.isinf(p[0]) or math.isinf(p[3]):
                return Reply(mavlink.MAV_RESULT_DENIED, "speed or yaw is not finite")
            return c.reposition(t, yaw, speed)
        if cmd == mavlink.MAV_CMD_DO_CHANGE_SPEED:
            if not _is_num(p[0]) or not _is_num(p[1]):
                return Reply(mavlink.MAV_RESULT_DENIED, "speed params are not numbers")
            return c.change_speed(int(p[0]), float(p[1]))
        if cmd == mavlink.MAV_CMD_DO_SET_HOME:
            if _is_num(p[0]) and p[0] == 1:
                return c.set_home(None)
            t = self._target_ned(req)
            if isinstance(t, Reply):
                return t
            if any(math.isnan(v) for v in t):
                return Reply(mavlink.MAV_RESULT_DENIED, "home needs latitude, longitude and altitude")
            return c.set_home(t)
        if cmd == mavlink.MAV_CMD_GET_HOME_POSITION:
            return self.request_message(mavlink.MAVLINK_MSG_ID_HOME_POSITION, req)
        if cmd == mavlink.MAV_CMD_MISSION_START:
            if not c.mission_valid():      # PX4 answers DENIED (measured on the SITL)
                return Reply(mavlink.MAV_RESULT_DENIED, "no valid mission")
            if _is_num(p[0]) and p[0] > 0:
                if not c.set_mission_current(int(p[0])):
                    return Reply(mavlink.MAV_RESULT_DENIED, f"no mission item {int(p[0])}")
            return c.request_mode("AUTO.MISSION")
        if cmd == mavlink.MAV_CMD_DO_SET_MISSION_CURRENT:
            if not _is_num(p[0]) or p[0] < 0 or p[0] != int(p[0]):
                return Reply(mavlink.MAV_RESULT_DENIED, f"bad mission item {p[0]!r}")
            return ACCEPTED if c.set_mission_current(int(p[0])) else Reply(mavlink.MAV_RESULT_DENIED, "no such item")
        if cmd == mavlink.MAV_CMD_SET_MESSAGE_INTERVAL:
            if not _is_num(p[0]) or not _is_num(p[1]) or p[0] < 0 or p[0] != int(p[0]) or (p[1] < 0 and p[1] != -1):
                return Reply(mavlink.MAV_RESULT_DENIED, f"bad message interval request {p[0]!r} {p[1]!r}")
            return self.set_message_interval(int(p[0]), float(p[1]), req)
        if cmd == mavlink.MAV_CMD_GET_MESSAGE_INTERVAL:
            if not _is_num(p[0]) or p[0] < 0:
                return Reply(mavlink.MAV_RESULT_DENIED, "bad message id")
            return self.get_message_interval(int(p[0]), req)
        if cmd == mavlink.MAV_CMD_REQUEST_MESSAGE:
            if not _is_num(p[0]) or p[0] < 0 or p[0] != int(p[0]):
                return Reply(mavlink.MAV_RESULT_DENIED, f"bad message id {p[0]!r}")
            return self.request_message(int(p[0]), req)
        if cmd == mavlink.MAV_CMD_REQUEST_AUTOPILOT_CAPABILITIES:
            return self.request_message(mavlink.MAVLINK_MSG_ID_AUTOPILOT_VERSION, req)
        if cmd == mavlink.MAV_CMD_INJECT_FAILURE:
            return c.inject_failure(p)
        if cmd == mavlink.MAV_CMD_REQUEST_PROTOCOL_VERSION:
            return Reply(mavlink.MAV_RESULT_UNSUPPORTED, "PROTOCOL_VERSION is not in this dialect")
        return Reply(mavlink.MAV_RESULT_UNSUPPORTED, f"command {cmd} unsupported")
