"""``asv bench fuzz``: a seeded stream of hostile MAVLink packets at a live ``asv sim``'s API port.

What it measures: that the simulated autopilot survives what the network may send it and does nothing
it was not asked to: packets sent, whether the sim process is still alive (crashes), the anomalies the
sim counted (its ``rx_bad``: datagrams that held no valid message), unintended arming (heartbeats with
the armed bit, 0 expected) and motion (how far the vehicle's position moved, 0 expected), packets/s.

The packets (``FuzzPackets``, seeded; also used by the property tests in tests/test_fuzz.py):

- ``random``: random bytes; ``header``: a MAVLink 2 start byte and header followed by random bytes;
- ``fields``: a valid packet (correct CRC) of a message the autopilot handles, every field random;
- ``extreme``: the same with extreme values (NaN, +-inf, +-3.4e38, the integer limits, empty/odd strings);
- ``wrong_ids``: valid commands (arming ones included) addressed to another system or component;
- ``bitflip``: a valid packet with one byte changed; ``truncated``: a valid packet cut short;
- ``replay``: an earlier valid packet sent again.

``--flying`` takes off first (arm, NAV_TAKEOFF over the GCS link) and sends only the kinds that are
not valid requests to this vehicle (random, header, wrong_ids, bitflip, truncated, replay): the
vehicle must stay armed and at its hover point (``unintended_disarm``, ``unintended_motion``).

A valid COMMAND_LONG/COMMAND_INT that would arm this vehicle (ARM_DISARM with param1 = 1 to system
0 or 1) is never generated: arming on request is not unintended.  The monitor watches the sim's GCS
link (HEARTBEAT base_mode, LOCAL_POSITION_NED).  Context: seed, packets by kind.

``--target companion`` aims the same stream, from a stranger's socket, at a live companion's udpin
autopilot port while it is connected to the sim: companion alive, anomalies it counted (its
``foreign_packet`` events), datagrams it answered the stranger with (0 expected), link losses.
"""

from __future__ import annotations

import math
import os
import random
import re
import socket
import struct
import tempfile
import threading
import time
from pathlib import Path

from asv.bench.report import Figure
from asv_common.px4 import mode_from_custom

os.environ.setdefault("MAVLINK20", "1")
from pymavlink.dialects.v20 import common as mavlink  # noqa: E402

#: messages an autopilot handles from the network (the sim's mavlink_server and PX4's)
TARGET_MESSAGES = (
    "COMMAND_LONG", "COMMAND_INT", "SET_MODE", "SET_POSITION_TARGET_LOCAL_NED", "SET_POSITION_TARGET_GLOBAL_INT",
    "SET_ATTITUDE_TARGET", "PARAM_SET", "PARAM_REQUEST_READ", "PARAM_REQUEST_LIST", "MISSION_COUNT",
    "MISSION_ITEM_INT", "MISSION_ITEM", "MISSION_REQUEST_LIST", "MISSION_REQUEST_INT", "MISSION_REQUEST",
    "MISSION_CLEAR_ALL", "MISSION_SET_CURRENT", "MISSION_ACK", "TIMESYNC", "HEARTBEAT", "MANUAL_CONTROL",
    "SYSTEM_TIME", "REQUEST_DATA_STREAM", "COMMAND_ACK", "STATUSTEXT", "PING", "LOCAL_POSITION_NED",
    "ATTITUDE", "RADIO_STATUS", "SET_GPS_GLOBAL_ORIGIN", "PARAM_VALUE",
)
KINDS = ("random", "header", "fields", "extreme", "wrong_ids", "bitflip", "truncated", "replay")
#: with a flying vehicle: none of these is a valid request to it (a single bit flip never passes the CRC)
FLYING_KINDS = ("random", "header", "wrong_ids", "bitflip", "truncated", "replay")

_INT_RANGES = {"uint8_t": (0, 255), "int8_t": (-128, 127), "uint16_t": (0, 65535), "int16_t": (-32768, 32767),
               "uint32_t": (0, 2**32 - 1), "int32_t": (-2**31, 2**31 - 1), "uint64_t": (0, 2**64 - 1),
               "int64_t": (-2**63, 2**63 - 1), "uint8_t_mavlink_version": (0, 255)}
_EXTREME_FLOATS = (math.nan, math.inf, -math.inf, 3.4e38, -3.4e38, 1e-45, -0.0, 0.0, 1e30)
_ARM = mavlink.MAV_CMD_COMPONENT_ARM_DISARM


def _class(name: str):
    return mavlink.mavlink_map[getattr(mavlink, f"MAVLINK_MSG_ID_{name}")]


def would_arm(msg, our_sysid: int = 1, our_compid: int = 1) -> bool:
    """A command this vehicle would take as a request to arm (never generated)."""
    if msg.get_type() not in ("COMMAND_LONG", "COMMAND_INT") or msg.command != _ARM:
        return False
    ts, tc = msg.target_system, msg.target_component
    return ts in (0, our_sysid) and tc in (0, our_compid) and msg.param1 == 1.0


class FuzzPackets:
    """``FuzzPackets(seed).next() -> (kind, bytes)``: a reproducible stream of hostile packets."""

    def __init__(self, seed: int = 1, *, kinds: tuple[str, ...] = KINDS, target_sysid: int = 1):
        self.rng = random.Random(seed)
        self.kinds = kinds
        self.target_sysid = target_sysid
        self._valid: list[bytes] = []
        self._mavs = {}
        self.counts = {k: 0 for k in KINDS}
        self.answers = 0          # datagrams the target sent back (the bench counts them)

    def _mav(self, sysid: int, compid: int):
        key = (sysid, compid)
        m = self._mavs.get(key)
        if m is None:
            if len(self._mavs) > 64:
                self._mavs.clear()
            m = self._mavs[key] = mavlink.MAVLink(None, srcSystem=sysid, srcComponent=compid)
        m.seq = self.rng.randrange(256)
        return m

    def _value(self, ftype: str, length: int, extreme: bool, name: str):
        r = self.rng
        if ftype == "char":
            n = length or 1
            if extreme:
                return r.choice([b"", b"\x00" * n, b"\xff" * n, bytes(r.randrange(256) for _ in range(n))])
            return bytes(r.choice(b"ABCDEFGHIJKLMNOPQRSTUVWXYZ_0123456789") for _ in range(r.randrange(n + 1)))
        if length:
            return [self._value(ftype, 0, extreme, name) for _ in range(length)]
        if ftype in ("float", "double"):
            if extreme or r.random() < 0.1:
                return r.choice(_EXTREME_FLOATS)
            return r.choice([r.uniform(-10, 10), r.uniform(-1e6, 1e6), float(r.randrange(-5, 500))])
        lo, hi = _INT_RANGES.get(ftype, (0, 255))
        if extreme:
            return r.choice([lo, hi, 0, 1])
        if name in ("command",) and r.random() < 0.7:       # commands the autopilot knows, mostly
            return r.choice([400, 176, 22, 21, 20, 192, 178, 179, 300, 224, 511, 512, 520, 410, 519, 246, 183])
        if name in ("target_system",) and r.random() < 0.7:
            return r.choice([0, self.target_sysid])
        if name in ("target_component",) and r.random() < 0.7:
            return r.choice([0, 1])
        return r.randint(lo, hi) if r.random() < 0.5 else r.randint(lo, min(hi, lo + 300))

    def message(self, extreme: bool = False, wrong_ids: bool = False):
        r = self.rng
        if wrong_ids:
            name = r.choice(("COMMAND_LONG", "COMMAND_INT", "SET_MODE", "SET_POSITION_TARGET_LOCAL_NED",
                             "PARAM_SET", "MISSION_COUNT", "MISSION_CLEAR_ALL"))
        else:
            name = r.choice(TARGET_MESSAGES)
        cls = _class(name)
        lengths = dict(zip(cls.ordered_fieldnames, cls.array_lengths))
        vals = [self._value(t, lengths.get(f, 0), extreme, f) for f, t in zip(cls.fieldnames, cls.fieldtypes)]
        msg = cls(*vals)
        if wrong_ids:
            # another system; or (when the message names a component) ours with another component
            if hasattr(msg, "target_component") and r.random() < 0.3:
                msg.target_system = r.choice([0, self.target_sysid])
                msg.target_component = r.choice([2, 100, 190, 255])
            else:
                msg.target_system = r.choice([2, 3, 77, 200, 255])
            if name.startswith("COMMAND") and r.random() < 0.5:
                msg.command, msg.param1 = _ARM, 1.0            # an arm command for somebody else
        if would_arm(msg, self.target_sysid):
            msg.param1 = 0.0
        return msg

    def _pack(self, msg) -> bytes:
        r = self.rng
        sysid = r.choice([255, 245, 1, 77, r.randrange(1, 256)])
        try:
            return bytes(msg.pack(self._mav(sysid, r.randrange(256))))
        except (struct.error, OverflowError, TypeError, ValueError):
            return b""

    def next(self) -> tuple[str, bytes]:
        r = self.rng
        kind = r.choice(self.kinds)
        if kind in ("bitflip", "truncated", "replay") and not self._valid:
            kind = "fields" if "fields" in self.kinds else "wrong_ids"
        if kind == "random":
            data = bytes(r.randrange(256) for _ in range(r.randrange(0, 300)))
        elif kind == "header":
            n = r.randrange(0, 280)
            data = bytes([0xFD, r.randrange(256), r.choice([0, 1]), 0, r.randrange(256), r.randrange(256),
                          r.randrange(256)]) + bytes(r.randrange(256) for _ in range(n))
        elif kind in ("fields", "extreme", "wrong_ids"):
            data = self._pack(self.message(extreme=kind == "extreme", wrong_ids=kind == "wrong_ids"))
            if data:
                if len(self._valid) < 256:
                    self._valid.append(data)
                else:
                    self._valid[r.randrange(256)] = data
        elif kind == "bitflip":
            b = bytearray(r.choice(self._valid))
            i = r.randrange(len(b))
            b[i] ^= 1 << r.randrange(8)
            data = bytes(b)
        elif kind == "truncated":
            v = r.choice(self._valid)
            data = v[: r.randrange(len(v))]
        else:
            data = r.choice(self._valid)
        self.counts[kind] += 1
        return kind, data


# ---------------------------------------------------------------------------------------------- the bench


def add_arguments(parser) -> None:
    parser.add_argument("--packets", type=int, default=20000, help="packets to send (default 20000)")
    parser.add_argument("--seed", type=int, default=1, help="seed of the packet stream")
    parser.add_argument("--rate", type=float, default=4000.0, help="packets per wall second to aim for")
    parser.add_argument("--target", choices=("sim", "companion"), default="sim",
                        help="the sim's API port, or a live companion's autopilot (udpin) port flying the sim")
    parser.add_argument("--flying", action="store_true", help="take off first (hover) and measure that the "
                        "vehicle stays armed and where it was (kinds that are not valid requests to it)")


class _Monitor:
    """Watches the sim's GCS link: armed flag, mode and local position, from ``mark()`` on."""

    def __init__(self, port: int):
        from pymavlink import mavutil
        self.conn = mavutil.mavlink_connection(f"udpin:127.0.0.1:{port}", source_system=250, dialect="common")
        self.armed_heartbeats = 0
        self.disarmed_heartbeats = 0
        self.heartbeats = 0
        self.first = None
        self.last_pos = None
        self.modes: set[str] = set()
        self.max_move_m = 0.0
        self._stop = threading.Event()
        self._t = threading.Thread(target=self._run, daemon=True)

    def start(self) -> "_Monitor":
        self._t.start()
        return self

    def mark(self) -> None:
        """Count from now, and measure motion from the current position."""
        self.first = self.last_pos
        self.max_move_m = 0.0
        self.armed_heartbeats = self.disarmed_heartbeats = self.heartbeats = 0
        self.modes = set()

    def _run(self) -> None:
        while not self._stop.is_set():
            m = self.conn.recv_match(type=["HEARTBEAT", "LOCAL_POSITION_NED"], blocking=True, timeout=0.2)
            if m is None or m.get_srcSystem() != 1:
                continue
            if m.get_type() == "HEARTBEAT":
                if m.get_srcComponent() != 1:
                    continue
                self.heartbeats += 1
                self.modes.add(str(mode_from_custom(m.custom_mode)))
                if m.base_mode & mavlink.MAV_MODE_FLAG_SAFETY_ARMED:
                    self.armed_heartbeats += 1
                else:
                    self.disarmed_heartbeats += 1
            else:
                p = (m.x, m.y, m.z)
                self.last_pos = p
                if self.first is None:
                    self.first = p
                self.max_move_m = max(self.max_move_m, math.dist(p, self.first))

    def take_off(self, timeout_s: float = 40.0) -> None:
        """Arm and take off (MIS_TAKEOFF_ALT) through the GCS link; return once hovering."""
        nan = math.nan
        end = time.monotonic() + timeout_s
        self.conn.mav.command_long_send(1, 1, mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 0, 1, 0, 0, 0, 0, 0, 0)
        time.sleep(0.5)
        self.conn.mav.command_long_send(1, 1, mavlink.MAV_CMD_NAV_TAKEOFF, 0, nan, nan, nan, nan, nan, nan, nan)
        while time.monotonic() < end:
            time.sleep(0.2)
            if self.last_pos is not None and self.last_pos[2] < -1.5 and "AUTO.LOITER" in self.modes:
                time.sleep(2.0)        # settle
                return
            if "AUTO.LOITER" in self.modes:
                self.modes.discard("AUTO.LOITER")
        raise SystemExit("asv bench fuzz --flying: the sim did not take off")

    def stop(self) -> None:
        self._stop.set()
        self._t.join(2)
        self.conn.close()


def _send_stream(gen: FuzzPackets, target, packets: int, rate: float) -> tuple[int, float]:
    sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    sock.bind(("127.0.0.1", 0))
    sock.setblocking(False)
    sent = 0
    t0 = time.monotonic()
    try:
        for i in range(packets):
            _kind, data = gen.next()
            try:
                sock.sendto(data, target)
                sent += 1
            except OSError:
                pass
            if i % 100 == 99:          # pace: the receiver reads a bounded batch per tick
                ahead = (i + 1) / rate - (time.monotonic() - t0)
                if ahead > 0:
                    time.sleep(ahead)
                try:                   # drop whatever came back (it must be nothing from a companion)
                    while True:
                        sock.recvfrom(65536)
                        gen.answers += 1
                except (BlockingIOError, InterruptedError, OSError):
                    pass
    finally:
        sock.close()
    return sent, time.monotonic() - t0


def run(args) -> list[Figure]:
    from asv.launchers.sim import start_sim

    if args.packets < 1 or args.rate <= 0:
        raise SystemExit("asv bench fuzz: --packets must be >= 1 and --rate > 0")
    flying = bool(getattr(args, "flying", False))
    # flying: only packets that are not valid requests to this vehicle (a valid LAND or mode change
    # to it would move it on purpose); disarmed: everything but a valid arm command
    gen = FuzzPackets(args.seed, kinds=FLYING_KINDS if flying else KINDS)
    comp_alive, comp_events = None, []
    with tempfile.TemporaryDirectory(prefix="asv-fuzz-") as tmp:
        sim = start_sim(Path(tmp), speed=1.0, extra_args=("--vehicle", "kinematic"), check_exit=False)
        mon = None
        try:
            mon = _Monitor(sim.gcs_port).start()
            t_end = time.monotonic() + 20
            while mon.first is None and time.monotonic() < t_end:
                time.sleep(0.05)
            if flying:
                mon.take_off()
            mon.mark()
            if args.target == "sim":
                sent, wall = _send_stream(gen, ("127.0.0.1", sim.api_local_port), args.packets, args.rate)
                time.sleep(1.5)                # the last packets are handled; motion would show
            else:
                from asv.launchers.companion import start_companion
                with start_companion(Path(tmp), autopilot_url=f"udpin://127.0.0.1:{sim.api_port}",
                                     extra=("--set", "mapping.enabled=false")) as cp:
                    # a stranger on the companion's autopilot port, as anyone on the network could be
                    sent, wall = _send_stream(gen, ("127.0.0.1", sim.api_port), args.packets, args.rate)
                    time.sleep(1.5)
                    comp_alive = cp.proc.poll() is None
                    events_path = cp.run_dir / "events.jsonl"
                    if events_path.is_file():
                        import json
                        comp_events = [json.loads(line) for line in events_path.read_text().splitlines()
                                       if line.strip()]
            alive = sim.alive()
        finally:
            if mon is not None:
                mon.stop()
            sim.stop()
        text = sim.stderr_text()
    api = re.search(r"link api: rx_packets=(\d+) rx_messages=(\d+) rx_bad=(\d+)", text)
    rx_packets, rx_messages, rx_bad = (int(x) for x in api.groups()) if api else (-1, -1, -1)
    handler_errors = re.findall(r"error handling (\S+) from", text)
    ctx = {"seed": args.seed, "target": args.target, "by_kind": dict(gen.counts)}
    figs = [
        Figure("packets_sent", sent, "packets", ctx),
        Figure("packets_per_s", sent / wall if wall > 0 else math.nan, "packets/s", {"seed": args.seed}),
        Figure("sim_crashes", 0 if alive else 1, "count", {"sim_alive_after": alive}),
    ]
    if args.target == "sim":
        figs += [
            Figure("sim_received", rx_packets, "datagrams", {"note": "the rest overflowed the socket buffer"}),
            Figure("anomalies_counted", rx_bad, "packets", {"what": "sim rx_bad: no valid message in it",
                                                            "valid_messages": rx_messages}),
            Figure("handler_errors", len(handler_errors), "kinds",
                   {"what": "exceptions the sim's handlers caught (logged once per message type and error)",
                    "types": ",".join(sorted(set(handler_errors)))[:200]}),
        ]
    else:
        foreign = [e for e in comp_events if e.get("kind") == "foreign_packet"]
        figs += [
            Figure("companion_crashes", 0 if comp_alive else 1, "count", {"companion_alive_after": comp_alive}),
            Figure("anomalies_counted", max((e.get("count", 0) for e in foreign), default=0), "packets",
                   {"what": "companion foreign_packet events' count (reported at 1, 10, 100, 1000, every 10000)"}),
            Figure("answers_to_stranger", gen.answers, "datagrams", {}),
            Figure("link_lost", sum(e.get("kind") == "link_lost" for e in comp_events), "events", {}),
        ]
    watched = {"heartbeats_seen": mon.heartbeats if mon else 0, "modes": ",".join(sorted(mon.modes)) if mon else ""}
    figs += [
        Figure("unintended_disarm" if flying else "unintended_arm",
               (mon.disarmed_heartbeats if flying else mon.armed_heartbeats) if mon else -1, "heartbeats", watched),
        Figure("unintended_motion", mon.max_move_m if mon else math.nan, "m",
               {"from": "the hover point" if flying else "the start"}),
    ]
    return figs
