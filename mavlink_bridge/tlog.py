"""Flight logs in the .tlog format: every MAVLink packet of a link, both directions, timestamped.

A .tlog is a sequence of records: an 8-byte big-endian unsigned integer (unix time in microseconds)
followed by one raw MAVLink packet (v1 or v2, signature included).  This is what QGroundControl and
MAVProxy write and what pymavlink's ``mavutil.mavlink_connection(path)`` reads.  pymavlink's own
``setup_logfile()`` records nothing on UDP links, so the bridge's connection writes records itself from
its send and receive paths (``TlogWriter``).

Consumes: packets (bytes) and a time function.  Produces: .tlog files; ``read_tlog(path)`` iterates
(timestamp_us, message) records robustly (corrupt packets counted, never raised) and
``summarize(path)`` gives the figures ``asv log info`` prints.
"""

from __future__ import annotations

import math
import mmap
import os
import struct
import time
from collections import Counter
from dataclasses import dataclass, field
from pathlib import Path
from typing import Callable, Iterator

os.environ.setdefault("MAVLINK20", "1")
from pymavlink.dialects.v20 import ardupilotmega as mavlink_apm  # noqa: E402  (superset of common)

from asv_common.px4 import mode_name  # noqa: E402

_TS = struct.Struct(">Q")


class TlogWriter:
    """Append records to a .tlog.  ``write(packet)`` stamps with ``time_fn()`` (unix seconds)."""

    def __init__(self, path: str | Path, *, time_fn: Callable[[], float] = time.time, flush_every: int = 200):
        self.path = Path(path)
        self.path.parent.mkdir(parents=True, exist_ok=True)
        self._f = open(self.path, "ab", buffering=64 * 1024)
        self._time_fn = time_fn
        self._flush_every = flush_every
        self.records = 0

    def write(self, packet: bytes, timestamp_us: int | None = None) -> None:
        if self._f is None:
            return
        if timestamp_us is None:
            timestamp_us = int(self._time_fn() * 1e6)
        self._f.write(_TS.pack(timestamp_us) + bytes(packet))
        self.records += 1
        if self.records % self._flush_every == 0:
            self._f.flush()

    def flush(self) -> None:
        if self._f is not None:
            self._f.flush()

    def close(self) -> None:
        if self._f is not None:
            self._f.close()
            self._f = None


@dataclass(frozen=True, slots=True)
class TlogRecord:
    timestamp_us: int
    msg: object            # a pymavlink MAVLink_message


@dataclass
class ReadStats:
    records: int = 0
    bad_packets: int = 0
    bad_bytes: int = 0
    bad_timestamps: int = 0      # record starts whose timestamp was implausible (before resync)


def _plausible_ts(ts: int) -> bool:
    # 2000-01-01 .. 2100-01-01 in µs
    return 946684800_000_000 <= ts <= 4102444800_000_000


def read_tlog(path: str | Path, stats: ReadStats | None = None) -> Iterator[TlogRecord]:
    """Iterate the good messages of a .tlog (any dialect pymavlink's ardupilotmega/common knows).

    Resynchronises after corrupt data: when a record does not parse, it scans forward to the next
    place where a plausible timestamp is followed by a MAVLink start byte.
    """
    stats = stats if stats is not None else ReadStats()
    with open(path, "rb") as f:                 # mapped, not read: a large log is never all in memory
        if os.fstat(f.fileno()).st_size == 0:
            return
        data = mmap.mmap(f.fileno(), 0, access=mmap.ACCESS_READ)
    try:
        yield from _records(data, stats)
    finally:
        data.close()


def _records(data, stats: ReadStats) -> Iterator[TlogRecord]:
    mav = mavlink_apm.MAVLink(None)
    mav.robust_parsing = True
    n = len(data)
    i = 0
    while i + 8 < n:
        ts = _TS.unpack_from(data, i)[0]
        start = i + 8
        magic = data[start]
        if _plausible_ts(ts) and magic in (0xFD, 0xFE):
            if magic == 0xFD:
                if start + 10 > n:
                    break
                plen = data[start + 1]
                signed = data[start + 2] & 0x01
                total = 12 + plen + (13 if signed else 0)
            else:
                if start + 6 > n:
                    break
                total = 8 + data[start + 1]
            pkt = data[start:start + total]
            if len(pkt) < total:
                stats.bad_packets += 1
                break
            mav.buf = bytearray()
            mav.buf_index = 0
            mav.expected_length = 8
            msgs = mav.parse_buffer(pkt) or []
            good = [m for m in msgs if m.get_type() != "BAD_DATA"]
            if good and len(good) == len(msgs):
                for m in good:
                    stats.records += 1
                    yield TlogRecord(ts, m)
                i = start + total
                continue
            stats.bad_packets += 1
        elif not _plausible_ts(ts):
            stats.bad_timestamps += 1
        # resync: find the next position with a plausible timestamp and a start byte
        j = i + 1
        while j + 8 < n:
            if data[j + 8] in (0xFD, 0xFE) and _plausible_ts(_TS.unpack_from(data, j)[0]):
                break
            j += 1
        stats.bad_bytes += j - i
        if not (_plausible_ts(ts) and magic in (0xFD, 0xFE)):
            stats.bad_packets += 1
        i = j


@dataclass
class TlogSummary:
    path: str
    size_bytes: int
    records: int
    bad_packets: int
    first_us: int | None
    last_us: int | None
    counts: Counter = field(default_factory=Counter)
    systems: Counter = field(default_factory=Counter)       # (sysid, compid) -> packets
    modes: list = field(default_factory=list)              # distinct modes in order seen
    armed_s: float = 0.0
    distance_m: float = 0.0
    autopilot: str = ""
    signed_packets: int = 0

    @property
    def duration_s(self) -> float:
        if self.first_us is None or self.last_us is None:
            return 0.0
        return (self.last_us - self.first_us) / 1e6

    def rate_hz(self, name: str) -> float:
        d = self.duration_s
        return self.counts[name] / d if d > 0 else 0.0

    def as_dict(self) -> dict:
        return {
            "path": self.path, "size_bytes": self.size_bytes, "records": self.records,
            "bad_packets": self.bad_packets, "duration_s": round(self.duration_s, 3),
            "autopilot": self.autopilot, "modes": self.modes, "armed_s": round(self.armed_s, 3),
            "distance_m": round(self.distance_m, 3), "signed_packets": self.signed_packets,
            "systems": {f"{s}/{c}": n for (s, c), n in sorted(self.systems.items())},
            "messages": {k: {"count": v, "rate_hz": round(self.rate_hz(k), 3)}
                         for k, v in sorted(self.counts.items(), key=lambda kv: -kv[1])},
        }


def _mode_name(hb) -> str:
    if hb.autopilot == mavlink_apm.MAV_AUTOPILOT_PX4:
        return mode_name(hb.custom_mode)
    if hb.autopilot == mavlink_apm.MAV_AUTOPILOT_ARDUPILOTMEGA:
        table = {mavlink_apm.MAV_TYPE_FIXED_WING: "PLANE_MODE", mavlink_apm.MAV_TYPE_GROUND_ROVER: "ROVER_MODE",
                 mavlink_apm.MAV_TYPE_SUBMARINE: "SUB_MODE"}.get(hb.type, "COPTER_MODE")
        entry = mavlink_apm.enums.get(table, {}).get(hb.custom_mode)
        if entry is not None:
            return entry.name.split("_MODE_", 1)[-1]
    return f"custom_mode {hb.custom_mode}"


def summarize(path: str | Path) -> TlogSummary:
    """Figures of a .tlog: duration, per-message counts and rates, modes, armed time, bad packets, distance.

    Mode and armed state come from the autopilot's HEARTBEATs (the first system sending a HEARTBEAT
    with an autopilot type other than INVALID); distance flown integrates LOCAL_POSITION_NED, or
    GLOBAL_POSITION_INT when there is no local position.
    """
    p = Path(path)
    stats = ReadStats()
    s = TlogSummary(path=str(p), size_bytes=p.stat().st_size, records=0, bad_packets=0, first_us=None, last_us=None)
    ap: tuple[int, int] | None = None
    armed_since: int | None = None
    last_local = None
    last_global = None
    dist_local = 0.0
    dist_global = 0.0
    last_ts = None
    for rec in read_tlog(p, stats):
        m, ts = rec.msg, rec.timestamp_us
        if s.first_us is None:
            s.first_us = ts
        s.last_us = ts if s.last_us is None else max(s.last_us, ts)
        last_ts = s.last_us
        t = m.get_type()
        s.counts[t] += 1
        src = (m.get_srcSystem(), m.get_srcComponent())
        s.systems[src] += 1
        if getattr(m, "_signed", False):
            s.signed_packets += 1
        if t == "HEARTBEAT":
            if ap is None and m.autopilot != mavlink_apm.MAV_AUTOPILOT_INVALID and m.type != mavlink_apm.MAV_TYPE_GCS:
                ap = src
                names = {mavlink_apm.MAV_AUTOPILOT_PX4: "PX4", mavlink_apm.MAV_AUTOPILOT_ARDUPILOTMEGA: "ArduPilot"}
                s.autopilot = names.get(m.autopilot, f"autopilot {m.autopilot}")
            if src == ap:
                mode = _mode_name(m)
                if not s.modes or s.modes[-1] != mode:
                    s.modes.append(mode)
                armed = bool(m.base_mode & mavlink_apm.MAV_MODE_FLAG_SAFETY_ARMED)
                if armed and armed_since is None:
                    armed_since = ts
                elif not armed and armed_since is not None:
                    s.armed_s += (ts - armed_since) / 1e6
                    armed_since = None
        elif t == "LOCAL_POSITION_NED" and (ap is None or src == ap):
            cur = (m.x, m.y, m.z)
            if all(math.isfinite(v) for v in cur):
                if last_local is not None:
                    step = math.dist(cur, last_local)
                    if step < 50.0:        # a jump (reset of the estimator) is not flown distance
                        dist_local += step
                last_local = cur
        elif t == "GLOBAL_POSITION_INT" and (ap is None or src == ap):
            if m.lat != 0 or m.lon != 0:
                lat, lon, alt = m.lat * 1e-7, m.lon * 1e-7, m.alt * 1e-3
                if last_global is not None:
                    dn = math.radians(lat - last_global[0]) * 6378137.0
                    de = math.radians(lon - last_global[1]) * 6378137.0 * math.cos(math.radians(lat))
                    step = math.sqrt(dn * dn + de * de + (alt - last_global[2]) ** 2)
                    if step < 100.0:
                        dist_global += step
                last_global = (lat, lon, alt)
    if armed_since is not None and last_ts is not None:
        s.armed_s += (last_ts - armed_since) / 1e6
    s.records = stats.records
    s.bad_packets = stats.bad_packets
    s.distance_m = dist_local if last_local is not None else dist_global
    return s
