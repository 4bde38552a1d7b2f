"""A minimal PX4-like MAVLink responder for tests and benchmarks of the bridge (a test double).

It is not a simulator: no dynamics.  It runs in its own thread with a plain UDP socket and a pymavlink
``MAVLink`` object, sends HEARTBEAT (PX4 autopilot, custom_mode), answers COMMAND_LONG/INT with a
configurable MAV_RESULT per command (or not at all, or IN_PROGRESS first), keeps parameters with PX4's
bytewise INT32 encoding, serves the mission protocol, answers TIMESYNC, and records every setpoint it
receives with its arrival time.  Optional MAVLink 2 signing with the same refusal rules as the bridge.
Used where ``asv sim`` cannot isolate the behaviour under test (NACKs, silence, garbage, signing).
"""

from __future__ import annotations

import socket
import threading
import time
from dataclasses import dataclass, field

from asv_common.mavlink import mavlink
from asv_common.px4 import custom_mode, custom_mode_of, decode_param_value, encode_param_value

ACCEPT, DENY, SILENT, IN_PROGRESS, TEMP_REJECT = "accept", "deny", "silent", "in_progress", "temp_reject"


@dataclass
class ResponderLog:
    commands: list = field(default_factory=list)        # (command, confirmation)
    setpoints: list = field(default_factory=list)       # (monotonic_s, msg)
    messages: dict = field(default_factory=dict)        # type -> count
    rejected: int = 0                                   # refused by signing


class Responder:
    """``Responder(bridge_port)``: sends to 127.0.0.1:bridge_port (as PX4 SITL's API link does)."""

    def __init__(self, bridge_port: int, *, sysid: int = 1, compid: int = 1, heartbeat_hz: float = 5.0,
                 signing_key: bytes | None = None, unsigned_ok: frozenset[int] = frozenset()):
        self.bridge_addr = ("127.0.0.1", bridge_port)
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.sock.bind(("127.0.0.1", 0))
        self.sock.settimeout(0.02)
        self.mav = mavlink.MAVLink(self, srcSystem=sysid, srcComponent=compid)
        self.mav.robust_parsing = True
        if signing_key is not None:
            self.mav.signing.secret_key = signing_key
            self.mav.signing.sign_outgoing = True
            self.mav.signing.link_id = 1
            self.mav.signing.timestamp = int((time.time() - 1420070400) * 100_000)

            def allow(_mav, msg_id: int) -> bool:
                if msg_id in unsigned_ok:
                    return True
                self.log.rejected += 1
                return False

            self.mav.signing.allow_unsigned_callback = allow
        self.heartbeat_hz = heartbeat_hz
        self.custom_mode = custom_mode("AUTO.LOITER")
        self.armed = False
        self.behaviour: dict[int, str] = {}         # MAV_CMD -> ACCEPT/DENY/SILENT/IN_PROGRESS
        self.params: dict[str, tuple[float, int]] = {
            "MIS_TAKEOFF_ALT": (2.5, mavlink.MAV_PARAM_TYPE_REAL32),
            "COM_OF_LOSS_T": (1.0, mavlink.MAV_PARAM_TYPE_REAL32),
            "NAV_DLL_ACT": (0, mavlink.MAV_PARAM_TYPE_INT32),
            "SYS_AUTOSTART": (4001, mavlink.MAV_PARAM_TYPE_INT32),
        }
        self.mission: list = []
        self._upload: list | None = None
        self.log = ResponderLog()
        self.send_heartbeats = True
        self.mute = False                           # stop sending anything (link-loss tests)
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, name="mav-responder", daemon=True)

    # pymavlink writes packed packets here
    def write(self, buf: bytes) -> None:
        if not self.mute:
            try:
                self.sock.sendto(bytes(buf), self.bridge_addr)
            except OSError:
                pass

    def send_bytes(self, data: bytes) -> None:
        """Raw bytes to the bridge (garbage tests)."""
        self.sock.sendto(data, self.bridge_addr)

    def start(self) -> "Responder":
        self._thread.start()
        return self

    def stop(self) -> None:
        self._stop.set()
        self._thread.join(timeout=5)
        self.sock.close()

    def __enter__(self) -> "Responder":
        return self.start()

    def __exit__(self, *exc) -> None:
        self.stop()

    # ------------------------------------------------------------------ loop

    def _run(self) -> None:
        next_hb = 0.0
        while not self._stop.is_set():
            now = time.monotonic()
            if self.send_heartbeats and now >= next_hb:
                base = mavlink.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED | (
                    mavlink.MAV_MODE_FLAG_SAFETY_ARMED if self.armed else 0)
                self.mav.send(self.mav.heartbeat_encode(mavlink.MAV_TYPE_QUADROTOR, mavlink.MAV_AUTOPILOT_PX4,
                                                        base, self.custom_mode, mavlink.MAV_STATE_STANDBY))
                next_hb = now + 1.0 / self.heartbeat_hz
            try:
                data, _ = self.sock.recvfrom(65536)
            except (socket.timeout, BlockingIOError):
                continue
            except OSError:
                return
            for m in self.mav.parse_buffer(data) or []:
                t = m.get_type()
                if t == "BAD_DATA":
                    continue
                self.log.messages[t] = self.log.messages.get(t, 0) + 1
                handler = getattr(self, "_on_" + t.lower(), None)
                if handler is not None:
                    handler(m)

    # ------------------------------------------------------------------ handlers

    def _ack(self, command: int, result: int, progress: int = 0) -> None:
        self.mav.send(self.mav.command_ack_encode(command, result, progress, 0, 0, 0))

    def _on_command_long(self, m) -> None:
        self._command(m.command, m.confirmation, [m.param1, m.param2, m.param3, m.param4, m.param5, m.param6, m.param7])

    def _on_command_int(self, m) -> None:
        self._command(m.command, 0, [m.param1, m.param2, m.param3, m.param4, m.x, m.y, m.z])

    def _command(self, command: int, confirmation: int, p: list) -> None:
        self.log.commands.append((command, confirmation))
        how = self.behaviour.get(command, ACCEPT)
        if how == SILENT:
            return
        if how == DENY:
            self._ack(command, mavlink.MAV_RESULT_DENIED)
            return
        if how == TEMP_REJECT:
            self._ack(command, mavlink.MAV_RESULT_TEMPORARILY_REJECTED)
            return
        if how == IN_PROGRESS:
            self._ack(command, mavlink.MAV_RESULT_IN_PROGRESS, 10)
            time.sleep(0.05)
            self._ack(command, mavlink.MAV_RESULT_IN_PROGRESS, 60)
            time.sleep(0.05)
        if command == mavlink.MAV_CMD_COMPONENT_ARM_DISARM:
            self.armed = p[0] == 1
        elif command == mavlink.MAV_CMD_DO_SET_MODE:
            self.custom_mode = custom_mode_of(int(p[1]), int(p[2]))
        elif command == mavlink.MAV_CMD_NAV_TAKEOFF:
            self.custom_mode = custom_mode("AUTO.TAKEOFF")
        elif command == mavlink.MAV_CMD_NAV_LAND:
            self.custom_mode = custom_mode("AUTO.LAND")
        elif command == mavlink.MAV_CMD_REQUEST_MESSAGE:
            pass
        self._ack(command, mavlink.MAV_RESULT_ACCEPTED)

    def _on_set_position_target_local_ned(self, m) -> None:
        self.log.setpoints.append((time.monotonic(), m))

    def _param_value(self, name: str, index: int) -> None:
        value, ptype = self.params[name]
        wire = encode_param_value(int(value) if ptype != mavlink.MAV_PARAM_TYPE_REAL32 else value, ptype)
        self.mav.send(self.mav.param_value_encode(name.encode(), wire, ptype, len(self.params), index))

    def _on_param_request_read(self, m) -> None:
        name = m.param_id.rstrip("\x00") if isinstance(m.param_id, str) else m.param_id.decode().rstrip("\x00")
        names = list(self.params)
        if m.param_index >= 0 and m.param_index < len(names):
            name = names[m.param_index]
        if name in self.params:
            self._param_value(name, names.index(name))

    def _on_param_request_list(self, m) -> None:
        for i, name in enumerate(self.params):
            self._param_value(name, i)

    def _on_param_set(self, m) -> None:
        name = m.param_id.rstrip("\x00") if isinstance(m.param_id, str) else m.param_id.decode().rstrip("\x00")
        if name not in self.params:
            return
        _, ptype = self.params[name]
        value = decode_param_value(m.param_value, ptype)
        self.params[name] = (value, ptype)
        self._param_value(name, list(self.params).index(name))

    def _on_timesync(self, m) -> None:
        if m.tc1 == 0:
            self.mav.send(self.mav.timesync_encode(int(time.monotonic() * 1e9), m.ts1))

    def _on_mission_count(self, m) -> None:
        self._upload = [None] * m.count
        if m.count == 0:
            self.mission = []
            self.mav.send(self.mav.mission_ack_encode(m.get_srcSystem(), m.get_srcComponent(),
                                                      mavlink.MAV_MISSION_ACCEPTED, 0))
            return
        self.mav.send(self.mav.mission_request_int_encode(m.get_srcSystem(), m.get_srcComponent(), 0, 0))

    def _on_mission_item_int(self, m) -> None:
        if self._upload is None and self.mission and m.seq == len(self.mission) - 1:
            # our final ACK was lost: the client re-sends its last item; acknowledge again
            self.mav.send(self.mav.mission_ack_encode(m.get_srcSystem(), m.get_srcComponent(),
                                                      mavlink.MAV_MISSION_ACCEPTED, 0))
            return
        if self._upload is None or not 0 <= m.seq < len(self._upload):
            return
        self._upload[m.seq] = m
        if m.seq + 1 < len(self._upload):
            self.mav.send(self.mav.mission_request_int_encode(m.get_srcSystem(), m.get_srcComponent(), m.seq + 1, 0))
        else:
            self.mission, self._upload = list(self._upload), None
            self.mav.send(self.mav.mission_ack_encode(m.get_srcSystem(), m.get_srcComponent(),
                                                      mavlink.MAV_MISSION_ACCEPTED, 0))

    def _on_mission_request_list(self, m) -> None:
        self.mav.send(self.mav.mission_count_encode(m.get_srcSystem(), m.get_srcComponent(), len(self.mission), 0))

    def _on_mission_request_int(self, m) -> None:
        if 0 <= m.seq < len(self.mission):
            it = self.mission[m.seq]
            self.mav.send(self.mav.mission_item_int_encode(
                m.get_srcSystem(), m.get_srcComponent(), it.seq, it.frame, it.command, it.current, it.autocontinue,
                it.param1, it.param2, it.param3, it.param4, it.x, it.y, it.z, 0))

    def _on_mission_clear_all(self, m) -> None:
        self.mission = []
        self.mav.send(self.mav.mission_ack_encode(m.get_srcSystem(), m.get_srcComponent(),
                                                  mavlink.MAV_MISSION_ACCEPTED, 0))
