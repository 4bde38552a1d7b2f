"""The MAVLink server of ``asv sim``: two UDP links speaking PX4 to any MAVLink client.

For: the runner (sim_autopilot/runner.py) calls ``receive(now_wall_s)`` to take in packets,
``service(now_wall_s)`` to send what is due, and ``control(t_s, state)`` once per control tick to get
the ``FlightCommand`` for the vehicle.  Consumes packets from the links, the vehicle state, the world,
parameters.  Produces: PX4-shaped telemetry, command ACKs, mission and parameter protocol messages,
STATUSTEXT, and the flight commands.

Links as PX4 SITL (../shared/FACTS.md, ../shared/DESIGN.md): MAVLink 2, sysid 1 compid 1; the API link
("onboard" rates) sends to 127.0.0.1:api_port and the GCS link ("normal" rates) to 127.0.0.1:gcs_port,
each from its own bound socket, and each answers whichever address last sent it a packet.  One
concern per module: PX4 modes (asv_common.px4), commander/navigator (mav_commander), commands (mav_commands),
offboard decoding (mav_offboard), missions (mav_mission), parameters (mav_params), telemetry streams
(mav_telemetry).  Everything that arrives is untrusted: packets that do not parse are counted and
dropped, unknown messages ignored, messages for another system ignored, handler errors logged (once
per kind) and never fatal, and nothing invalid reaches the vehicle.

Collisions: the vehicle's collision counter is announced by STATUSTEXT CRITICAL ("Collision with
<object>") and exposed as the read-only parameter ``ASV_COLLISIONS``; every touch of the body, at any speed,
by STATUSTEXT CRITICAL ("Touch #n: body touched <object> at v m/s") and ``ASV_TOUCHES`` (the probe tip's
contact, as in docking, is not a touch).  Signing (``--signing-key``):
MAVLink 2 signing on both links, everything sent is signed, unsigned or badly signed packets are
dropped except RADIO_STATUS, as PX4 does with a key set.
"""

from __future__ import annotations

import logging
import math
import socket
import struct
import time
from dataclasses import dataclass
from typing import Callable

from asv_common.mavlink import MAVLINK_MSG_ID_PROTOCOL_VERSION, mavlink
from asv_common.px4 import mode_from_custom
from asv_common.world import World
from sim_autopilot.mav_commander import GLOBAL_FRAMES, NAV_ITEMS, SKIPPED_DO_ITEMS, Commander
from sim_autopilot.mav_commands import CommandHandler, CommandRequest
from sim_autopilot.mav_mission import MissionProtocol
from sim_autopilot.mav_offboard import (SetpointRejected, decode_attitude_target, decode_position_target,
                                        setpoint_fence_check)
from sim_autopilot.mav_params import ParamProtocol
from sim_autopilot.mav_telemetry import (MESSAGE_IDS, NAMES_BY_ID, NORMAL_RATES_HZ, ON_REQUEST, ONBOARD_RATES_HZ,
                                         Snapshot, StreamSchedule, build)
from sim_autopilot.mav_types import ACCEPTED, MissionItem, Reply, StatusText
from sim_autopilot.params import ParamStore
from sim_autopilot.types import FlightCommand, VehicleState

SYSID = 1
COMPID = 1
UNSIGNED_OK = frozenset({mavlink.MAVLINK_MSG_ID_RADIO_STATUS})   # radios cannot sign
RANGE_PERIOD_S = 0.05      # forward range finder sample period (sim seconds), 20 Hz
# Commands are answered as PX4 answers them: not in the receive path, but by the part of the autopilot that
# owns them - the commander, in its next cycle (here: the next control tick), for everything that acts on the
# vehicle; the MAVLink module itself, in its next send pass, for message requests and intervals - and never
# sooner than COMMAND_MIN_LATENCY_S / SERVICE_MIN_LATENCY_S after the command arrived.  Measured on the PX4
# SITL: DO_SET_MODE / arm / take-off answered 4-18 ms after sending, REQUEST_MESSAGE ~2 ms.  An answer within
# microseconds is what lost ACKs: a client that had not read its socket for a while (a plain pymavlink script
# streaming setpoints, then DO_SET_MODE) has a receive buffer full of telemetry, and an ACK that arrives before
# it has begun reading again is dropped by its kernel (issue 11; tests/test_sim_ack.py).
COMMAND_MIN_LATENCY_S = 0.005
SERVICE_MIN_LATENCY_S = 0.002
#: Commands the MAVLink module answers itself (PX4: mavlink_receiver / MavlinkStream), not the commander
SERVICE_COMMANDS = frozenset({mavlink.MAV_CMD_REQUEST_MESSAGE, mavlink.MAV_CMD_SET_MESSAGE_INTERVAL,
                              mavlink.MAV_CMD_GET_MESSAGE_INTERVAL, mavlink.MAV_CMD_REQUEST_AUTOPILOT_CAPABILITIES,
                              mavlink.MAV_CMD_REQUEST_PROTOCOL_VERSION, mavlink.MAV_CMD_GET_HOME_POSITION})


@dataclass(slots=True)
class LinkStats:
    rx_packets: int = 0
    rx_messages: int = 0
    rx_bad: int = 0
    tx_messages: int = 0
    tx_errors: int = 0


class Link:
    """One UDP MAVLink endpoint: its socket, encoder/parser, remote address, streams."""

    def __init__(self, name: str, remote_port: int, rates_hz: dict[str, float], now_s: float, *,
                 bind_host: str = "0.0.0.0", bind_port: int = 0, remote_host: str = "127.0.0.1",
                 signing_key: bytes | None = None, link_id: int = 0, wall_time_s: float | None = None,
                 speed: float = 1.0):
        """``signing_key``: MAVLink 2 signing (32 bytes): outgoing signed, incoming unsigned or badly
        signed packets dropped except RADIO_STATUS (PX4's rule); None: no signing."""
        self.name = name
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.sock.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, 1 << 20)
        self.sock.bind((bind_host, bind_port))
        self.sock.setblocking(False)
        self.remote = (remote_host, int(remote_port))
        self.mav = mavlink.MAVLink(None, srcSystem=SYSID, srcComponent=COMPID)
        self.mav.robust_parsing = True
        if signing_key is not None:
            if len(signing_key) != 32:
                raise ValueError("signing key must be 32 bytes")
            sg = self.mav.signing
            sg.secret_key = bytes(signing_key)
            sg.sign_outgoing = True
            sg.link_id = link_id
            sg.allow_unsigned_callback = lambda _mav, msg_id: msg_id in UNSIGNED_OK
            wall = time.time() if wall_time_s is None else wall_time_s
            sg.timestamp = int(max(wall - 1420070400, 0) * 100000)      # 10 us units since 2015-01-01
        self.streams = StreamSchedule(rates_hz, now_s, speed=speed)
        self.stats = LinkStats()
        self.next_heartbeat_s = now_s
        self._text_id = 0

    @property
    def local_port(self) -> int:
        return self.sock.getsockname()[1]

    def send(self, msg) -> None:
        try:
            buf = msg.pack(self.mav)
            self.mav.seq = (self.mav.seq + 1) % 256
            self.sock.sendto(buf, self.remote)
            self.stats.tx_messages += 1
        except (OSError, ValueError, TypeError, OverflowError, mavlink.MAVError, struct.error):
            self.stats.tx_errors += 1

    def reset_parser(self) -> None:
        m = self.mav
        m.buf = bytearray()
        m.buf_index = 0
        m.expected_length = mavlink.HEADER_LEN_V1 + 2
        m.have_prefix_error = False

    def send_text(self, severity: int, text: str) -> None:
        """STATUSTEXT; longer than 50 bytes: chunks sharing an id, as MAVLink 2 defines (PX4 does so)."""
        data = text.encode("utf-8", errors="replace")[:50 * 8]
        if len(data) <= 50:
            self.send(self.mav.statustext_encode(severity, data))
            return
        self._text_id = self._text_id % 65535 + 1
        chunks = [data[i:i + 50] for i in range(0, len(data), 50)]
        for n, chunk in enumerate(chunks):
            self.send(self.mav.statustext_encode(severity, chunk, self._text_id, n))
        if len(chunks[-1]) == 50:
            self.send(self.mav.statustext_encode(severity, b"\x00", self._text_id, len(chunks)))

    def close(self) -> None:
        self.sock.close()


@dataclass(slots=True)
class PendingCommand:
    """A command received and not yet answered (``MavlinkServer.process_commands``)."""

    link: "Link"
    request: CommandRequest | None     # None: a SET_MODE message (answered as DO_SET_MODE, as PX4 does)
    peer: tuple[int, int]
    received_wall_s: float
    mode_name: str | None = None


@dataclass(slots=True)
class ServerHooks:
    """How a parameter change reaches the vehicle, and the forward range sensor."""

    on_param_set: Callable[[str, float], str | None] = lambda n, v: None
    range_m: Callable[[VehicleState], float | None] = lambda s: None


class MavlinkServer:
    def __init__(self, world: World, params: ParamStore, commander: Commander, links: list[Link], *,
                 hooks: ServerHooks | None = None, log: logging.Logger | None = None):
        self.world = world
        self.params = params
        self.commander = commander
        self.links = links
        self.hooks = hooks or ServerHooks()
        self.log = log or logging.getLogger("asv.sim")
        self.state: VehicleState | None = None
        self.sim_time_s = 0.0
        self._logged_errors: set[str] = set()
        self._collisions_seen = 0
        self._touches_seen = 0
        # scripted objects (asv_common/world.py) whose appearance or first move is still to be logged
        self._script_news = sorted((t, o.name, what) for o in world.objects if o.scripted
                                   for t, what in ((o.appears_at_s, "appears"),
                                                   (o.path[0][0] if o.path else -1.0, "starts moving")) if t > 0)
        self._range_cache: tuple[float, float | None] = (-1e9, None)
        self.commands = CommandHandler(commander, request_message=self._request_message,
                                       set_message_interval=self._set_message_interval,
                                       get_message_interval=self._get_message_interval)
        self.params_proto = ParamProtocol(params, on_set=self.hooks.on_param_set)
        self.mission = MissionProtocol(validate=self._validate_item, commit=commander.set_mission,
                                       items=lambda: commander.mission,
                                       say=lambda t: commander.texts.append(
                                           StatusText(mavlink.MAV_SEVERITY_WARNING, t)))
        self._current_link: Link | None = None
        self._after_ack: list = []
        self.rx_counts: dict[str, int] = {}
        self._next_debug_s = 0.0
        self._now_wall_s = 0.0
        self._warn_times: dict[str, float] = {}
        self._last_reached_sent: list[int] = []
        self._pending: list[PendingCommand] = []
        self.commands_answered = 0

    # ---- links ------------------------------------------------------------------------------------------
    def fileno_list(self) -> list[int]:
        return [lk.sock.fileno() for lk in self.links]

    def close(self) -> None:
        for lk in self.links:
            lk.close()

    def receive(self, now_wall_s: float, max_packets: int = 200) -> int:
        """Read and handle every waiting packet on every link (up to ``max_packets`` per link)."""
        n = 0
        for lk in self.links:
            for _ in range(max_packets):
                try:
                    data, addr = lk.sock.recvfrom(65535)
                except (BlockingIOError, InterruptedError):
                    break
                except OSError:
                    break
                n += 1
                lk.stats.rx_packets += 1
                # a UDP datagram holds whole messages: parse each on its own, so a fragment left by one
                # sender can never join another's bytes (nor a message be credited to the wrong address)
                lk.reset_parser()
                try:
                    msgs = lk.mav.parse_buffer(data) or []
                except Exception:   # noqa: BLE001 - a packet that breaks the parser is garbage; drop it
                    lk.stats.rx_bad += 1
                    continue
                for m in msgs:
                    mt = m.get_type()
                    # BAD_DATA: failed parsing; UNKNOWN_<id>: an id outside the dialect, whose checksum
                    # pymavlink cannot check (random bytes produce these): neither is a message
                    if mt == "BAD_DATA" or mt.startswith("UNKNOWN"):
                        lk.stats.rx_bad += 1
                        continue
                    lk.stats.rx_messages += 1
                    lk.remote = addr          # answer whoever last sent a valid (and, if signing, signed) message
                    self._handle_safely(lk, m, now_wall_s)
        return n

    def _handle_safely(self, lk: Link, m, now_wall_s: float) -> None:
        try:
            self._handle(lk, m, now_wall_s)
        except Exception as exc:   # noqa: BLE001 - never let one message stop the vehicle
            kind = f"{m.get_type()}:{type(exc).__name__}"
            if kind not in self._logged_errors:
                self._logged_errors.add(kind)
                self.log.warning("error handling %s from %s: %r", m.get_type(), lk.remote, exc)

    # ---- dispatch -----------------------------------------------------------------------------------------
    def _for_us(self, m, comp: bool = True) -> bool:
        ts = getattr(m, "target_system", 0)
        if ts not in (0, SYSID):
            return False
        if comp:
            tc = getattr(m, "target_component", 0)
            if tc not in (0, COMPID):
                return False
        return True

    def _handle(self, lk: Link, m, now_wall_s: float) -> None:
        t = m.get_type()
        self.rx_counts[t] = self.rx_counts.get(t, 0) + 1
        if t == "HEARTBEAT":
            return
        self._current_link = lk
        peer = (m.get_srcSystem(), m.get_srcComponent())
        if t in ("COMMAND_LONG", "COMMAND_INT"):
            if not self._for_us(m):
                return
            if t == "COMMAND_LONG":
                req = CommandRequest(int(m.command), (m.param1, m.param2, m.param3, m.param4, m.param5, m.param6,
                                                      m.param7), peer, False, confirmation=m.confirmation)
            else:
                req = CommandRequest(int(m.command), (m.param1, m.param2, m.param3, m.param4, float(m.x), float(m.y),
                                                      m.z), peer, True, frame=int(m.frame), x=int(m.x), y=int(m.y))
            self._pending.append(PendingCommand(lk, req, peer, now_wall_s))
            return
        if t == "SET_POSITION_TARGET_LOCAL_NED":
            if not self._for_us(m):
                return
            st = self.state
            if st is None:
                return
            try:
                sp = decode_position_target(type_mask=m.type_mask, frame=m.coordinate_frame, x=m.x, y=m.y, z=m.z,
                                            vx=m.vx, vy=m.vy, vz=m.vz, afx=m.afx, afy=m.afy, afz=m.afz, yaw=m.yaw,
                                            yaw_rate=m.yaw_rate, pos_ned_m=st.pos_ned_m, yaw_rad=st.yaw_rad,
                                            now_s=self.sim_time_s)
                why = setpoint_fence_check(sp, self.commander.fence_violation)
                if why:
                    raise SetpointRejected(f"geofence: {why}")
            except SetpointRejected as exc:
                self._warn_rate_limited(lk, f"Setpoint ignored: {exc}", now_wall_s)
                return
            self.commander.offboard_setpoint(sp)
            return
        if t == "SET_ATTITUDE_TARGET":
            if not self._for_us(m):
                return
            try:
                sp = decode_attitude_target(type_mask=m.type_mask, q=m.q, body_roll_rate=m.body_roll_rate,
                                            body_pitch_rate=m.body_pitch_rate, body_yaw_rate=m.body_yaw_rate,
                                            thrust=m.thrust, now_s=self.sim_time_s)
            except SetpointRejected as exc:
                self._warn_rate_limited(lk, f"Setpoint ignored: {exc}", now_wall_s)
                return
            self.commander.offboard_setpoint(sp)
            return
        if t == "SET_MODE":
            if m.target_system not in (0, SYSID):
                return
            # PX4 turns SET_MODE into DO_SET_MODE for its commander and answers with DO_SET_MODE's ACK
            self._pending.append(PendingCommand(lk, None, peer, now_wall_s, mode_from_custom(m.custom_mode) or ""))
            return
        if t == "MANUAL_CONTROL":
            if m.target in (0, SYSID) and self.params.get_int("COM_RC_IN_MODE") != 4:
                vals = (m.x, m.y, m.z, m.r)
                if all(-1000 <= v <= 1000 for v in vals):
                    self.commander.manual_input(m.x / 1000.0, m.y / 1000.0, m.z / 1000.0, m.r / 1000.0)
            return
        if t == "PARAM_REQUEST_LIST":
            if self._for_us(m):
                self.params_proto.on_request_list(lk)
            return
        if t == "PARAM_REQUEST_READ":
            if self._for_us(m):
                self._send_outs(lk, self.params_proto.on_request_read(_param_id(m.param_id), int(m.param_index)))
            return
        if t == "PARAM_SET":
            if self._for_us(m):
                outs, warn = self.params_proto.on_set_request(_param_id(m.param_id), m.param_value, int(m.param_type))
                self._send_outs(lk, outs)
                if warn is not None:
                    lk.send_text(warn.severity, warn.text)
                else:       # a change is announced on the other links too, as PX4 does
                    for other in self.links:
                        if other is not lk:
                            self._send_outs(other, outs)
            return
        if t == "TIMESYNC":
            if m.tc1 == 0:
                lk.send(lk.mav.timesync_encode(int(self.sim_time_s * 1e9), m.ts1))
            return
        if t.startswith("MISSION_"):
            self._handle_mission(lk, m, t, peer, now_wall_s)
            return
        # anything else (RC_CHANNELS_OVERRIDE, MANUAL_CONTROL, PING, vendor messages …) is ignored

    # ---- commands: answered by their owner in its own cycle (see COMMAND_MIN_LATENCY_S) ----------------------
    def pending_commands(self) -> int:
        return len(self._pending)

    def process_commands(self, now_wall_s: float | None = None, *, service_only: bool = False) -> int:
        """Act on and answer the commands received at least their minimum latency before ``now_wall_s`` (all of
        them when None), in order of arrival; ``service_only``: only those the MAVLink module answers itself.
        Every command gets exactly one COMMAND_ACK, whatever happens while acting on it."""
        if not self._pending:
            return 0
        keep: list[PendingCommand] = []
        done = 0
        for pc in self._pending:
            service = pc.request is not None and pc.request.command in SERVICE_COMMANDS
            floor = SERVICE_MIN_LATENCY_S if service else COMMAND_MIN_LATENCY_S
            due = now_wall_s is None or now_wall_s - pc.received_wall_s >= floor
            if not due or (service_only and not service):
                keep.append(pc)
                continue
            self._answer(pc, now_wall_s if now_wall_s is not None else pc.received_wall_s)
            done += 1
        self._pending = keep
        return done

    def _answer(self, pc: PendingCommand, now_wall_s: float) -> None:
        lk, req, peer = pc.link, pc.request, pc.peer
        command = req.command if req is not None else mavlink.MAV_CMD_DO_SET_MODE
        self._current_link = lk
        self._now_wall_s = now_wall_s
        self._after_ack = []
        try:
            if req is None:
                reply = self.commander.request_mode(pc.mode_name) if pc.mode_name else \
                    Reply(mavlink.MAV_RESULT_UNSUPPORTED, "not a PX4 mode")
            else:
                reply = self.commands.handle(req, pc.received_wall_s)
        except Exception as exc:   # noqa: BLE001 - a bug while acting on it: the command still gets its ACK
            kind = f"command {command}:{type(exc).__name__}"
            if kind not in self._logged_errors:
                self._logged_errors.add(kind)
                self.log.exception("error acting on command %d from %s", command, peer)
            reply = Reply(mavlink.MAV_RESULT_FAILED, f"internal error: {exc!r}"[:80])
            self._after_ack = []
        lk.send(lk.mav.command_ack_encode(command, reply.result, 0, 0, peer[0], peer[1]))
        self.commands_answered += 1
        after, self._after_ack = self._after_ack, []
        for msg in after:          # replies that follow their ACK (MESSAGE_INTERVAL, requested messages)
            lk.send(msg)
        if reply.text and not reply.ok:
            self.log.info("command %d from %s: result %d: %s", command, peer, reply.result, reply.text)

    def _handle_mission(self, lk: Link, m, t: str, peer, now_wall_s: float) -> None:
        if not self._for_us(m):
            return
        mt = int(getattr(m, "mission_type", mavlink.MAV_MISSION_TYPE_MISSION))
        outs = []
        if t == "MISSION_COUNT":
            outs = self.mission.on_count((lk, peer), int(m.count), mt, now_wall_s)
        elif t in ("MISSION_ITEM_INT", "MISSION_ITEM"):
            if t == "MISSION_ITEM_INT":
                x, y = int(m.x), int(m.y)
            else:
                glob = m.frame in GLOBAL_FRAMES
                fx, fy = float(m.x), float(m.y)
                if not (math.isfinite(fx) and math.isfinite(fy)):
                    fx = fy = float("nan")
                scale = 1e7 if glob else 1e4
                x = int(round(fx * scale)) if math.isfinite(fx) and abs(fx * scale) < 2**31 else 2**31 - 1
                y = int(round(fy * scale)) if math.isfinite(fy) and abs(fy * scale) < 2**31 else 2**31 - 1
            item = MissionItem(int(m.seq), int(m.frame), int(m.command), int(m.current), int(m.autocontinue),
                               float(m.param1), float(m.param2), float(m.param3), float(m.param4), x, y,
                               float(m.z), mt)
            outs = self.mission.on_item((lk, peer), item, now_wall_s, is_int=(t == "MISSION_ITEM_INT"))
        elif t == "MISSION_REQUEST_LIST":
            outs = self.mission.on_request_list((lk, peer), mt)
        elif t in ("MISSION_REQUEST_INT", "MISSION_REQUEST"):
            outs = self.mission.on_request((lk, peer), int(m.seq), mt, want_int=(t == "MISSION_REQUEST_INT"))
        elif t == "MISSION_CLEAR_ALL":
            outs = self.mission.on_clear_all((lk, peer), mt)
        elif t == "MISSION_SET_CURRENT":
            if not self.commander.set_mission_current(int(m.seq)):
                lk.send_text(mavlink.MAV_SEVERITY_WARNING, f"No mission item {int(m.seq)}")
            self._send_mission_current(lk)
            return
        elif t == "MISSION_ACK":
            return
        elif t in ("MISSION_WRITE_PARTIAL_LIST", "MISSION_REQUEST_PARTIAL_LIST"):
            lk.send(lk.mav.mission_ack_encode(peer[0], peer[1], mavlink.MAV_MISSION_UNSUPPORTED, mt))
            return
        else:               # MISSION_CURRENT, MISSION_ITEM_REACHED … from a peer: not requests
            return
        for o in outs:
            link, (ps, pc) = o.peer
            enc = getattr(link.mav, o.name + "_encode")
            link.send(enc(ps, pc, **o.fields))

    def _send_outs(self, lk: Link, outs) -> None:
        for name, fields in outs:
            lk.send(getattr(lk.mav, name + "_encode")(**fields))

    def _warn_rate_limited(self, lk: Link, text: str, now_wall_s: float) -> None:
        key = f"{lk.name}:{text}"
        last = self._warn_times
        if now_wall_s - last.get(key, -10.0) >= 1.0:
            last[key] = now_wall_s
            self.log.info("%s link: %s", lk.name, text)
            lk.send_text(mavlink.MAV_SEVERITY_WARNING, text)

    # ---- command hooks (per link) ----------------------------------------------------------------------------
    def _request_message(self, msg_id: int, req: CommandRequest) -> Reply:
        lk = self._current_link
        if msg_id == MAVLINK_MSG_ID_PROTOCOL_VERSION:
            return Reply(mavlink.MAV_RESULT_UNSUPPORTED, "PROTOCOL_VERSION is not in this dialect")
        name = NAMES_BY_ID.get(msg_id)
        snap = self.snapshot()
        if name is None or lk is None or snap is None:      # PX4 answers DENIED (measured on the SITL)
            return Reply(mavlink.MAV_RESULT_DENIED, f"message {msg_id} cannot be requested")
        msg = build(name, snap, lk.mav)
        if msg is None:
            return Reply(mavlink.MAV_RESULT_UNSUPPORTED, f"message {msg_id} cannot be requested")
        self._after_ack.append(msg)
        return ACCEPTED

    def _set_message_interval(self, msg_id: int, interval_us: float, req: CommandRequest) -> Reply:
        lk = self._current_link
        name = NAMES_BY_ID.get(msg_id)
        if name is None or name in ON_REQUEST or lk is None:
            return Reply(mavlink.MAV_RESULT_UNSUPPORTED, f"message {msg_id} is not a stream here")
        if interval_us > 0 and interval_us < 1000:
            return Reply(2, "interval below 1 ms")
        lk.streams.set_interval(name, interval_us, self._now_wall_s)
        return ACCEPTED

    def _get_message_interval(self, msg_id: int, req: CommandRequest) -> Reply:
        lk = self._current_link
        if lk is None:
            return Reply(mavlink.MAV_RESULT_UNSUPPORTED)
        name = NAMES_BY_ID.get(msg_id)
        iv = lk.streams.interval_us(name) if name else 0
        self._after_ack.append(lk.mav.message_interval_encode(msg_id, iv if name else 0))
        return ACCEPTED

    # ---- mission item validation -----------------------------------------------------------------------------
    def _validate_item(self, it: MissionItem) -> tuple[int, str]:
        if it.command in NAV_ITEMS:
            if it.command != mavlink.MAV_CMD_NAV_RETURN_TO_LAUNCH and \
                    it.frame not in GLOBAL_FRAMES + (mavlink.MAV_FRAME_LOCAL_NED,):
                return mavlink.MAV_MISSION_UNSUPPORTED_FRAME, f"frame {it.frame} unsupported"
            for i, v in enumerate((it.param1, it.param2, it.param3)):
                if math.isinf(v):
                    return mavlink.MAV_MISSION_INVALID_PARAM1 + i, f"param{i + 1} is not finite"
            if it.command in (mavlink.MAV_CMD_NAV_WAYPOINT, mavlink.MAV_CMD_NAV_LOITER_TIME) and \
                    (math.isnan(it.param1) or it.param1 < 0):
                if it.command == mavlink.MAV_CMD_NAV_LOITER_TIME or not math.isnan(it.param1):
                    return mavlink.MAV_MISSION_INVALID_PARAM1, "hold time must be >= 0"
            if math.isinf(it.param4):
                return mavlink.MAV_MISSION_INVALID_PARAM1 + 3, "param4 (yaw) is not finite"
            if it.command == mavlink.MAV_CMD_NAV_RETURN_TO_LAUNCH:
                return mavlink.MAV_MISSION_ACCEPTED, ""
            if it.frame in GLOBAL_FRAMES:
                if abs(it.x) > 900000000:
                    return mavlink.MAV_MISSION_INVALID_PARAM1 + 4, "latitude out of range"
                if abs(it.y) > 1800000000:
                    return mavlink.MAV_MISSION_INVALID_PARAM1 + 5, "longitude out of range"
            if not math.isfinite(it.z):
                return mavlink.MAV_MISSION_INVALID_PARAM1 + 6, "altitude is not finite"
            target = self.commander._item_target(it)
            check = target
            if it.command in (mavlink.MAV_CMD_NAV_LAND,):
                check = (target[0], target[1], float("nan"))
            if it.command == mavlink.MAV_CMD_NAV_TAKEOFF:
                check = (float("nan"), float("nan"), target[2])
                if target[2] >= self.commander.home_ned_m[2] - 0.3:
                    return mavlink.MAV_MISSION_INVALID_PARAM1 + 6, "takeoff altitude must be above home"
            why = self.commander.fence_violation(check)
            if why:
                return mavlink.MAV_MISSION_DENIED, f"outside geofence: {why}"
            return mavlink.MAV_MISSION_ACCEPTED, ""
        if it.command == mavlink.MAV_CMD_NAV_DELAY:
            if not math.isfinite(it.param1) or it.param1 < 0:
                return mavlink.MAV_MISSION_INVALID_PARAM1, "delay must be a time in seconds (>= 0)"
            return mavlink.MAV_MISSION_ACCEPTED, ""
        if it.command in SKIPPED_DO_ITEMS:
            if it.command == mavlink.MAV_CMD_DO_CHANGE_SPEED and not (math.isfinite(it.param2)):
                return mavlink.MAV_MISSION_INVALID_PARAM1 + 1, "speed is not finite"
            return mavlink.MAV_MISSION_ACCEPTED, ""
        return mavlink.MAV_MISSION_UNSUPPORTED, f"command {it.command} unsupported"

    # ---- control tick ---------------------------------------------------------------------------------------
    def control(self, t_s: float, state: VehicleState, now_wall_s: float | None = None) -> FlightCommand:
        """The commander's cycle: act on the commands that arrived (``process_commands``), then the tick."""
        self.sim_time_s = t_s
        self.state = state
        self.process_commands(now_wall_s)
        if state.collisions > self._collisions_seen:
            self._collisions_seen = state.collisions
            self.params.set_internal("ASV_COLLISIONS", state.collisions)
            what = self._nearest_name(state)
            self.commander.texts.append(StatusText(mavlink.MAV_SEVERITY_CRITICAL, f"Collision with {what}"))
            self.log.warning("collision #%d with %s at %s", state.collisions, what,
                             tuple(round(c, 2) for c in state.pos_ned_m))
        while self._script_news and state.script_time_s >= self._script_news[0][0]:
            t, name, what = self._script_news.pop(0)
            self.log.info("scripted object %s %s (script time %.1f s, vehicle time %.1f s)", name, what, t,
                          state.time_s)
        if state.touches > self._touches_seen:
            self._touches_seen = state.touches
            self.params.set_internal("ASV_TOUCHES", state.touches)
            what = self._nearest_name(state)
            speed = math.sqrt(sum(v * v for v in state.vel_ned_m_s))
            self.commander.texts.append(StatusText(mavlink.MAV_SEVERITY_CRITICAL,
                                                   f"Touch #{state.touches}: body touched {what} at {speed:.2f} m/s"))
            self.log.warning("touch #%d: body touched %s at %s, %.2f m/s", state.touches, what,
                             tuple(round(c, 2) for c in state.pos_ned_m), speed)
        return self.commander.update(t_s, state)

    def _nearest_name(self, state: VehicleState) -> str:
        """What the vehicle touched: the nearest object (scripted ones where they are now), or the ground."""
        obj, _ = self.world.at(state.script_time_s).nearest_object(state.pos_ned_m)
        return obj.name if obj is not None else "ground"

    def observe(self, t_s: float, state: VehicleState) -> None:
        """Record the latest state between control ticks (telemetry is filled from it)."""
        self.sim_time_s = t_s
        self.state = state

    # ---- sending --------------------------------------------------------------------------------------------
    def _system_status(self) -> int:
        """MAV_STATE: CRITICAL while a failsafe holds (offboard loss, critical battery), else PX4's
        STANDBY (disarmed) / ACTIVE (armed)."""
        c = self.commander
        if c.armed and c.failsafe_active:
            return mavlink.MAV_STATE_CRITICAL
        return mavlink.MAV_STATE_ACTIVE if c.armed else mavlink.MAV_STATE_STANDBY

    def snapshot(self) -> Snapshot | None:
        st = self.state
        if st is None:
            return None
        c = self.commander
        # the range finder is sampled at most every RANGE_PERIOD_S of sim time (ray casts are not free)
        if st.time_s - self._range_cache[0] >= RANGE_PERIOD_S or st.time_s < self._range_cache[0]:
            try:
                r = self.hooks.range_m(st)
            except Exception:   # noqa: BLE001 - a sensor failure reads as "no echo"
                r = None
            self._range_cache = (st.time_s, r)
        return Snapshot(state=st, mode=c.mode, armed=c.armed, landed_state=c.landed_state(),
                        system_status=self._system_status(), home_ned_m=c.home_ned_m, world=self.world,
                        params=self.params, command=c.last_command, range_m=self._range_cache[1],
                        mission_seq=c.mission_current, mission_total=len(c.mission),
                        mission_state=c.mission_state(), boot_time_s=self.sim_time_s,
                        position_valid=c.position_valid)

    def _send_mission_current(self, lk: Link) -> None:
        s = self.snapshot()
        if s is not None:
            lk.send(build("MISSION_CURRENT", s, lk.mav))

    def service(self, now_wall_s: float) -> None:
        """Send what is due: heartbeats (and at once on a mode change), texts, events, streams, replies."""
        c = self.commander
        s = self.snapshot()
        if s is None:
            return
        self.process_commands(now_wall_s, service_only=True)
        if self.log.isEnabledFor(logging.DEBUG) and now_wall_s >= self._next_debug_s:
            self._next_debug_s = now_wall_s + 1.0
            self.log.debug("sim %.2f s, rx %s, links %s", self.sim_time_s, self.rx_counts,
                           [(lk.name, lk.remote, lk.stats) for lk in self.links])
        texts, c.texts = c.texts, []
        reached, c.reached = c.reached, []
        mode_changed, c.mode_changed = c.mode_changed, False
        mission_changed, c.mission_changed = c.mission_changed, False
        for tx in texts:
            self.log.info("STATUSTEXT %d: %s", tx.severity, tx.text)
        if mode_changed:
            self.log.info("mode %s, %s", c.mode, "armed" if c.armed else "disarmed")
        for lk in self.links:
            for tx in texts:
                lk.send_text(tx.severity, tx.text)
            if mode_changed or now_wall_s >= lk.next_heartbeat_s:
                lk.send(build("HEARTBEAT", s, lk.mav))
                lk.next_heartbeat_s = now_wall_s + 1.0
                if mode_changed and "EXTENDED_SYS_STATE" not in c.fault_effects.stale_streams:
                    lk.send(build("EXTENDED_SYS_STATE", s, lk.mav))
            for seq in reached:
                lk.send(lk.mav.mission_item_reached_encode(seq))
            if mission_changed:
                lk.send(build("MISSION_CURRENT", s, lk.mav))
            stale = c.fault_effects.stale_streams
            for name in lk.streams.due(now_wall_s):
                if name in stale:       # a telemetry_stale fault (sim_autopilot/faults.py)
                    continue
                msg = build(name, s, lk.mav)
                if msg is not None:
                    lk.send(msg)
                    lk.streams.count(name)
            for name, fields in self.params_proto.drain(lk):
                lk.send(getattr(lk.mav, name + "_encode")(**fields))
        for o in self.mission.poll(now_wall_s):
            link, (ps, pc) = o.peer
            link.send(getattr(link.mav, o.name + "_encode")(ps, pc, **o.fields))

    def next_wake_s(self) -> float:
        """Wall time of the next due stream or heartbeat on any link."""
        t = math.inf
        for lk in self.links:
            t = min(t, lk.streams.next_time_s(), lk.next_heartbeat_s)
        for pc in self._pending:       # message requests are answered in a send pass: wake for them
            if pc.request is not None and pc.request.command in SERVICE_COMMANDS:
                t = min(t, pc.received_wall_s + SERVICE_MIN_LATENCY_S)
        return t


def _param_id(raw) -> str:
    if isinstance(raw, bytes):
        raw = raw.decode("ascii", errors="replace")
    return str(raw).split("\x00", 1)[0].strip()


__all__ = ["Link", "MavlinkServer", "ServerHooks", "MESSAGE_IDS", "ONBOARD_RATES_HZ", "NORMAL_RATES_HZ"]
