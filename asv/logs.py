"""``asv log``: flight logs of every kind this project meets — MAVLink .tlog, MCAP, PX4 ULog.

    asv log info FILE [--json] [--top N]          what is in it (the format is recognised by its first bytes)
    asv log convert FILE OUT.mcap [--force]       a .tlog or a .ulg as MCAP, openable in Foxglove

``info``: a .tlog as before (``mavlink_bridge.tlog_cli``: duration, packets, modes, armed time, distance, message
rates); an MCAP (``mcap`` package, MIT): channels with their schema, encoding and message count, the time span,
metadata records — from the file's summary section, or, for a recording that was never closed (a killed
companion), by streaming its records chunk by chunk; a PX4 ULog (``pyulog``, BSD-3): the system and software it
names, parameters, topics with their message counts and rates, logged text messages and dropouts, the time span
— the definitions through pyulog, the data section streamed here a megabyte at a time.  No format reads the
whole file into memory for ``info``.

``convert``: every MAVLink message type of a .tlog becomes a JSON channel ``/mavlink/<NAME>`` (a JSON schema from
pymavlink's field list; log time = the .tlog's timestamp); every ULog topic a JSON channel ``/px4/<topic>``
(``/px4/<topic>/<instance>`` for a second instance; log time = the ULog timestamp, microseconds since the
autopilot's boot).  Both also get the well-known channels the companion's own recording has (``/tf``,
``/vehicle/pose`` from the local position and attitude, ``/log`` from STATUSTEXT / logged messages), so the 3D
and Log panels of ``configs/foxglove/layout.json`` show a converted log too.  A ULog is parsed by pyulog, which
holds its data in memory: files larger than ``--max-mb`` (512 by default) are refused rather than read.

Exit codes: 0 done; 1 a readable file that holds nothing (a .tlog without MAVLink packets); 2 bad arguments,
or a file that is missing, unreadable, of an unknown format, corrupt, or an output that exists (without --force).
"""

from __future__ import annotations

import argparse
import json
import math
import struct
import sys
from collections import Counter
from dataclasses import dataclass, field
from datetime import datetime, timezone
from pathlib import Path

MCAP_MAGIC = b"\x89MCAP0\r\n"
ULOG_MAGIC = b"ULog\x01\x12\x35"
DATAFLASH_HEAD = b"\xa3\x95\x80\x80"          # ArduPilot's DataFlash: the FMT record of FMT


class LogFileError(Exception):
    """A file that cannot be read as the log it claims to be; the message says which file and why."""


def sniff(path: str | Path) -> str:
    """``"mcap"``, ``"ulog"`` or ``"tlog"`` (anything else: the .tlog reader decides) from the first bytes."""
    p = Path(path)
    try:
        if p.exists() and not p.is_dir() and not p.is_file():
            raise LogFileError(f"{p}: not a regular file (a device or a pipe is never read)")
        with open(p, "rb") as f:
            head = f.read(16)
    except FileNotFoundError:
        raise LogFileError(f"{p}: no such file") from None
    except IsADirectoryError:
        raise LogFileError(f"{p}: is a directory") from None
    except OSError as exc:
        raise LogFileError(f"{p}: cannot read: {exc.strerror or exc}") from None
    if head.startswith(MCAP_MAGIC):
        return "mcap"
    if head.startswith(ULOG_MAGIC):
        return "ulog"
    if head.startswith(DATAFLASH_HEAD):
        raise LogFileError(f"{p}: an ArduPilot DataFlash log (.BIN), which asv log does not read "
                           "(pymavlink's mavlogdump.py does)")
    return "tlog"


def _iso(t_ns: int | None) -> str:
    if t_ns is None:
        return "-"
    try:
        return datetime.fromtimestamp(t_ns / 1e9, tz=timezone.utc).strftime("%Y-%m-%d %H:%M:%S.%f")[:-3] + " UTC"
    except (OverflowError, OSError, ValueError):
        return f"{t_ns} ns"


# ---------------------------------------------------------------------------------------------- MCAP


@dataclass
class McapInfo:
    path: str
    size_bytes: int
    profile: str = ""
    library: str = ""
    start_ns: int | None = None
    end_ns: int | None = None
    messages: int = 0
    channels: dict = field(default_factory=dict)       # topic -> {"schema", "encoding", "count"}
    metadata: list = field(default_factory=list)       # names of metadata records
    attachments: int = 0
    truncated: str = ""                                # why the file ends early ("" when it is complete)
    from_summary: bool = True

    @property
    def duration_s(self) -> float:
        return 0.0 if self.start_ns is None or self.end_ns is None else (self.end_ns - self.start_ns) / 1e9

    def as_dict(self) -> dict:
        return {"format": "mcap", "path": self.path, "size_bytes": self.size_bytes, "profile": self.profile,
                "library": self.library, "messages": self.messages, "start_ns": self.start_ns,
                "end_ns": self.end_ns, "duration_s": round(self.duration_s, 3), "channels": self.channels,
                "metadata": self.metadata, "attachments": self.attachments, "truncated": self.truncated,
                "from_summary": self.from_summary}


def mcap_info(path: str | Path) -> McapInfo:
    """Channels, counts and time span of an MCAP; ``LogFileError`` when it is not one."""
    from mcap.exceptions import McapError
    from mcap.reader import make_reader
    p = Path(path)
    info = McapInfo(str(p), p.stat().st_size)
    try:
        with open(p, "rb") as f:
            reader = make_reader(f)
            header = reader.get_header()
            info.profile, info.library = header.profile, header.library
            summary = reader.get_summary()
            if summary is not None and summary.statistics is not None:
                st = summary.statistics
                info.messages = st.message_count
                info.start_ns = st.message_start_time if st.message_count else None
                info.end_ns = st.message_end_time if st.message_count else None
                info.attachments = st.attachment_count
                for cid, ch in sorted(summary.channels.items()):
                    sc = summary.schemas.get(ch.schema_id)
                    info.channels[ch.topic] = {"schema": sc.name if sc else "", "encoding": ch.message_encoding,
                                               "count": int(st.channel_message_counts.get(cid, 0))}
                info.metadata = [m.name for m in reader.iter_metadata()]
                return info
    except (McapError, struct.error, ValueError, EOFError) as exc:
        if isinstance(exc, McapError) and "magic" in str(exc).lower():
            raise LogFileError(f"{p}: not an MCAP file ({exc})") from None
    return _mcap_stream(p, info)


def _mcap_stream(p: Path, info: McapInfo) -> McapInfo:
    """No usable summary (a recording never closed): read the records in order, a chunk at a time."""
    from mcap.exceptions import McapError
    from mcap.records import Channel, Header, Message, Metadata, Schema, Attachment
    from mcap.stream_reader import StreamReader
    info.from_summary = False
    schemas: dict[int, str] = {}
    chans: dict[int, tuple[str, str, str]] = {}
    counts: Counter = Counter()
    try:
        with open(p, "rb") as f:
            for rec in StreamReader(f, record_size_limit=1 << 30).records:
                if isinstance(rec, Header):
                    info.profile, info.library = rec.profile, rec.library
                elif isinstance(rec, Schema):
                    schemas[rec.id] = rec.name
                elif isinstance(rec, Channel):
                    chans[rec.id] = (rec.topic, schemas.get(rec.schema_id, ""), rec.message_encoding)
                elif isinstance(rec, Message):
                    counts[rec.channel_id] += 1
                    info.messages += 1
                    t = rec.log_time
                    info.start_ns = t if info.start_ns is None else min(info.start_ns, t)
                    info.end_ns = t if info.end_ns is None else max(info.end_ns, t)
                elif isinstance(rec, Metadata):
                    info.metadata.append(rec.name)
                elif isinstance(rec, Attachment):
                    info.attachments += 1
    except (McapError, struct.error, ValueError, EOFError) as exc:
        if not chans and not info.messages:
            raise LogFileError(f"{p}: not a readable MCAP file ({type(exc).__name__}: {str(exc)[:120]})") from None
        info.truncated = f"the file ends inside a record ({type(exc).__name__}): a recording that was not closed"
    for cid, (topic, schema, enc) in sorted(chans.items()):
        info.channels[topic] = {"schema": schema, "encoding": enc, "count": int(counts.get(cid, 0))}
    return info


def _print_mcap(i: McapInfo, top: int) -> None:
    print(f"file         {i.path} ({i.size_bytes:,} bytes), MCAP{f' profile {i.profile!r}' if i.profile else ''}"
          f"{f', written by {i.library}' if i.library else ''}")
    if i.truncated:
        print(f"truncated    {i.truncated}; counts are of what could be read")
    print(f"time span    {_iso(i.start_ns)} .. {_iso(i.end_ns)} ({i.duration_s:.1f} s)")
    print(f"messages     {i.messages:,} on {len(i.channels)} channels"
          + (f", metadata: {', '.join(i.metadata)}" if i.metadata else ""))
    rows = sorted(i.channels.items(), key=lambda kv: -kv[1]["count"])
    print(f"channels     (top {min(top, len(rows))} of {len(rows)})")
    width = max([len(t) for t, _ in rows[:top]] + [10])
    sw = max([len(c["schema"] or "(no schema)") for _, c in rows[:top]] + [10])
    for topic, c in rows[:top]:
        rate = c["count"] / i.duration_s if i.duration_s > 0 else 0.0
        print(f"  {topic:<{width}} {c['schema'] or '(no schema)':<{sw}} {c['encoding']:<9} {c['count']:>8,}  "
              f"{rate:8.2f} Hz")


# ---------------------------------------------------------------------------------------------- ULog


@dataclass
class UlogInfo:
    path: str
    size_bytes: int
    version: int = 0
    system: dict = field(default_factory=dict)         # the info messages (sys_name, ver_hw, ver_sw, ...)
    parameters: int = 0
    start_us: int | None = None
    end_us: int | None = None
    topics: dict = field(default_factory=dict)         # "name" or "name/instance" -> messages
    logged_messages: int = 0
    dropouts: int = 0
    dropout_ms: int = 0
    truncated: str = ""

    @property
    def duration_s(self) -> float:
        return 0.0 if self.start_us is None or self.end_us is None else (self.end_us - self.start_us) / 1e6

    def as_dict(self) -> dict:
        return {"format": "ulog", "path": self.path, "size_bytes": self.size_bytes, "version": self.version,
                "system": self.system, "parameters": self.parameters, "start_us": self.start_us,
                "end_us": self.end_us, "duration_s": round(self.duration_s, 3),
                "messages": sum(self.topics.values()), "topics": self.topics,
                "logged_messages": self.logged_messages, "dropouts": self.dropouts, "dropout_ms": self.dropout_ms,
                "truncated": self.truncated}


def _ulog_records(f, start: int = 16, block: int = 1 << 20):
    """(type, payload) of each ULog message after the 16-byte header, reading ``block`` bytes at a time.
    A final partial message ends the iteration with ``EOFError``."""
    f.seek(start)
    buf = b""
    while True:
        while len(buf) >= 3:
            size, typ = struct.unpack_from("<HB", buf, 0)
            if len(buf) < 3 + size:
                break
            yield typ, buf[3:3 + size]
            buf = buf[3 + size:]
        more = f.read(block)
        if not more:
            if buf:
                raise EOFError(f"{len(buf)} bytes of a partial message at the end")
            return
        buf = buf + more


def ulog_info(path: str | Path) -> UlogInfo:
    """What a PX4 ULog holds; ``LogFileError`` when it is not one."""
    p = Path(path)
    info = UlogInfo(str(p), p.stat().st_size)
    with open(p, "rb") as f:
        head = f.read(16)
        if len(head) < 16 or not head.startswith(ULOG_MAGIC):
            raise LogFileError(f"{p}: not a ULog file (bad magic)")
        info.version = head[7]
        info.start_us = struct.unpack_from("<Q", head, 8)[0]       # the log's start (pyulog's start_timestamp)
    try:
        from pyulog import ULog
        u = ULog(str(p), parse_header_only=True)
    except Exception as exc:        # pyulog raises plain Exceptions of many kinds on corrupt definitions
        raise LogFileError(f"{p}: corrupt ULog definitions ({type(exc).__name__}: {str(exc)[:120]})") from None
    if not u.message_formats:
        raise LogFileError(f"{p}: no topic definitions: a corrupt or empty ULog")
    info.system = {k: v for k, v in u.msg_info_dict.items() if isinstance(v, (str, int, float))}
    info.parameters = len(u.initial_parameters)
    ids: dict[int, str] = {}
    counts: Counter = Counter()
    instances: dict[str, set] = {}
    with open(p, "rb") as f:
        try:
            for typ, body in _ulog_records(f):
                if typ == ord("A") and len(body) >= 3:
                    multi, mid = body[0], struct.unpack_from("<H", body, 1)[0]
                    name = body[3:].decode("utf-8", "replace")
                    ids[mid] = f"{name}/{multi}"
                    instances.setdefault(name, set()).add(multi)
                elif typ == ord("D") and len(body) >= 10:
                    mid, ts = struct.unpack_from("<HQ", body, 0)
                    counts[mid] += 1
                    info.end_us = ts if info.end_us is None else max(info.end_us, ts)
                elif typ in (ord("L"), ord("C")):
                    info.logged_messages += 1
                elif typ == ord("O") and len(body) >= 2:
                    info.dropouts += 1
                    info.dropout_ms += struct.unpack_from("<H", body, 0)[0]
        except EOFError as exc:
            info.truncated = f"the file ends inside a message ({exc})"
    for mid, n in counts.items():
        key = ids.get(mid, f"msg_id {mid}/0")
        name, _, multi = key.rpartition("/")
        info.topics[name if len(instances.get(name, ())) <= 1 and multi == "0" else key] = n
    return info


def _print_ulog(i: UlogInfo, top: int) -> None:
    s = i.system
    print(f"file         {i.path} ({i.size_bytes:,} bytes), PX4 ULog version {i.version}")
    if i.truncated:
        print(f"truncated    {i.truncated}")
    print(f"system       {s.get('sys_name', '?')} on {s.get('ver_hw', '?')}, software {s.get('ver_sw_branch', '')} "
          f"{str(s.get('ver_sw', ''))[:12]}".rstrip())
    print(f"duration     {i.duration_s:.1f} s (autopilot time {((i.start_us or 0) / 1e6):.1f} .. "
          f"{((i.end_us or 0) / 1e6):.1f} s since boot)")
    print(f"messages     {sum(i.topics.values()):,} on {len(i.topics)} topics; {i.parameters} parameters; "
          f"{i.logged_messages} logged text messages; {i.dropouts} dropouts ({i.dropout_ms} ms)")
    rows = sorted(i.topics.items(), key=lambda kv: -kv[1])
    print(f"topics       (top {min(top, len(rows))} of {len(rows)})")
    for name, n in rows[:top]:
        rate = n / i.duration_s if i.duration_s > 0 else 0.0
        print(f"  {name:<34} {n:>8,}  {rate:8.2f} Hz")


# ---------------------------------------------------------------------------------------------- convert


class _Writer:
    """An MCAP writer (foxglove-sdk's, as the companion's recording) with JSON channels made on first use."""

    def __init__(self, out: Path, force: bool, source: str):
        import foxglove
        self.fox = foxglove
        self.ctx = foxglove.Context()
        if out.exists() and not force:
            raise LogFileError(f"{out}: exists (use --force to replace it)")
        try:
            self.mcap = foxglove.open_mcap(out, allow_overwrite=force, context=self.ctx)
        except Exception as exc:       # the SDK's own error type: say which file
            raise LogFileError(f"{out}: cannot write: {exc}") from None
        self.mcap.write_metadata("asv", {"converted_from": source})
        from foxglove import channels as fc
        self.tf = fc.FrameTransformsChannel("/tf", context=self.ctx)
        self.pose = fc.PoseInFrameChannel("/vehicle/pose", context=self.ctx)
        self.log = fc.LogChannel("/log", context=self.ctx)
        self.json: dict[str, object] = {}
        self.counts: Counter = Counter()
        self._world_done = False

    def json_channel(self, topic: str, schema: dict):
        ch = self.json.get(topic)
        if ch is None:
            ch = self.fox.Channel(topic, schema=self.fox.Schema(name=schema.get("title", topic), encoding="jsonschema",
                                                               data=json.dumps(schema).encode()),
                                  message_encoding="json", context=self.ctx)
            self.json[topic] = ch
        return ch

    def put_json(self, topic: str, schema: dict, obj: dict, t_ns: int) -> None:
        self.json_channel(topic, schema).log(json.dumps(obj, default=_plain, separators=(",", ":")).encode(),
                                             log_time=t_ns)
        self.counts[topic] += 1

    def put_pose(self, t_ns: int, pos_ned_m, q_wxyz) -> None:
        from companion import viz
        items = [viz.body_transform(t_ns, pos_ned_m, q_wxyz)]
        if not self._world_done:
            items.insert(0, viz.world_transform(t_ns))
            self._world_done = True
        self.tf.log(viz.transforms(items), log_time=t_ns)
        self.pose.log(viz.vehicle_pose(t_ns, pos_ned_m, q_wxyz), log_time=t_ns)
        self.counts["/tf"] += 1
        self.counts["/vehicle/pose"] += 1

    def put_log(self, t_ns: int, level: str, text: str, name: str) -> None:
        from foxglove.messages import Log, LogLevel
        from companion.viz import timestamp
        lv = {"error": LogLevel.Error, "warning": LogLevel.Warning, "debug": LogLevel.Debug}.get(level, LogLevel.Info)
        self.log.log(Log(timestamp=timestamp(t_ns), level=lv, message=text, name=name), log_time=t_ns)
        self.counts["/log"] += 1

    def close(self) -> None:
        self.mcap.close()


def _plain(o):
    if isinstance(o, (bytes, bytearray)):
        return o.decode("latin-1")
    if hasattr(o, "tolist"):
        return o.tolist()
    return str(o)


def _finite(v):
    if isinstance(v, float) and not math.isfinite(v):
        return None
    if isinstance(v, list):
        return [_finite(x) for x in v]
    return v


_MAV_JSON_TYPES = {"char": {"type": "string"}}


def _mavlink_schema(msg) -> dict:
    props = {}
    for name, ftype, alen in zip(msg.fieldnames, msg.fieldtypes, msg.array_lengths or [0] * len(msg.fieldnames)):
        base = _MAV_JSON_TYPES.get(ftype, {"type": ["number", "null"]})
        props[name] = base if (alen == 0 or ftype == "char") else {"type": "array", "items": base}
    return {"title": f"mavlink.{msg.get_type()}", "type": "object", "properties": props}


def convert_tlog(src: Path, out: Path, *, force: bool = False) -> dict:
    from asv_common.mathx import quat_from_euler
    from mavlink_bridge.tlog import ReadStats, read_tlog
    w = _Writer(out, force, f"{src.name} (MAVLink .tlog)")
    stats = ReadStats()
    schemas: dict[str, dict] = {}
    ap = None
    last_pos = None
    try:
        for rec in read_tlog(src, stats):
            m, t_ns = rec.msg, rec.timestamp_us * 1000
            name = m.get_type()
            if name not in schemas:
                schemas[name] = _mavlink_schema(m)
            d = {k: _finite(getattr(m, k)) for k in m.fieldnames}
            d["_sysid"], d["_compid"] = m.get_srcSystem(), m.get_srcComponent()
            w.put_json(f"/mavlink/{name}", schemas[name], d, t_ns)
            src_id = (m.get_srcSystem(), m.get_srcComponent())
            if name == "HEARTBEAT" and ap is None and m.autopilot != 8 and m.type != 6:   # not INVALID, not a GCS
                ap = src_id
            if ap is not None and src_id != ap:
                continue
            if name == "LOCAL_POSITION_NED":
                last_pos = (m.x, m.y, m.z)
            elif name == "ATTITUDE" and last_pos is not None:
                w.put_pose(t_ns, last_pos, quat_from_euler(m.roll, m.pitch, m.yaw))
            elif name == "ATTITUDE_QUATERNION" and last_pos is not None:
                w.put_pose(t_ns, last_pos, (m.q1, m.q2, m.q3, m.q4))
            elif name == "STATUSTEXT":
                level = "error" if m.severity <= 3 else "warning" if m.severity == 4 else "info"
                w.put_log(t_ns, level, str(m.text).rstrip("\x00"), "autopilot")
    finally:
        w.close()
    if stats.records == 0:
        raise LogFileError(f"{src}: no MAVLink packets found ({stats.bad_packets} bad packets) - is it a .tlog?")
    return {"channels": dict(sorted(w.counts.items())), "bad_packets": stats.bad_packets}


def convert_ulog(src: Path, out: Path, *, force: bool = False, max_mb: float = 512.0) -> dict:
    size = src.stat().st_size
    if size > max_mb * (1 << 20):
        raise LogFileError(f"{src}: {size / (1 << 20):.0f} MiB is more than --max-mb {max_mb:g} (pyulog holds a "
                           "ULog's data in memory to convert it)")
    try:
        from pyulog import ULog
        u = ULog(str(src))
    except Exception as exc:        # pyulog raises plain Exceptions on corrupt files
        raise LogFileError(f"{src}: not a readable ULog ({type(exc).__name__}: {str(exc)[:120]})") from None
    w = _Writer(out, force, f"{src.name} (PX4 ULog)")
    try:
        multi = Counter(d.name for d in u.data_list)
        rows: list[tuple[int, int, str, dict, list]] = []
        for k, d in enumerate(u.data_list):
            topic = f"/px4/{d.name}" + (f"/{d.multi_id}" if multi[d.name] > 1 else "")
            names = list(d.data.keys())
            schema = {"title": f"px4.{d.name}", "type": "object",
                      "properties": {n: {"type": ["number", "null"]} for n in names}}
            w.json_channel(topic, schema)
            cols = [d.data[n] for n in names]
            ts = d.data["timestamp"]
            for r in range(len(ts)):
                rows.append((int(ts[r]), k, topic, schema, [c[r] for c in cols]))
        rows.sort(key=lambda x: (x[0], x[1]))
        names_of = {k: list(d.data.keys()) for k, d in enumerate(u.data_list)}
        att = pos = None
        for t_us, k, topic, schema, vals in rows:
            t_ns = t_us * 1000
            obj = {n: _finite(v.item() if hasattr(v, "item") else v) for n, v in zip(names_of[k], vals)}
            w.put_json(topic, schema, obj, t_ns)
            name = u.data_list[k].name
            if name == "vehicle_attitude" and all(f"q[{i}]" in obj for i in range(4)):
                att = tuple(obj[f"q[{i}]"] for i in range(4))
            elif name == "vehicle_local_position" and all(c in obj for c in "xyz"):
                pos = (obj["x"], obj["y"], obj["z"])
                if att is not None and all(v is not None for v in pos + att):
                    w.put_pose(t_ns, pos, att)
        for lm in u.logged_messages:
            level = {0: "error", 1: "error", 2: "error", 3: "error", 4: "warning"}.get(lm.log_level, "info")
            w.put_log(lm.timestamp * 1000, level, lm.message, "px4")
    finally:
        w.close()
    return {"channels": dict(sorted(w.counts.items())), "topics": len(u.data_list)}


# ---------------------------------------------------------------------------------------------- CLI


def _info(path: str, as_json: bool, top: int) -> int:
    kind = sniff(path)
    if kind == "tlog":
        from mavlink_bridge.tlog_cli import _info as tlog_info
        return tlog_info(path, as_json, top)
    i = mcap_info(path) if kind == "mcap" else ulog_info(path)
    if as_json:
        print(json.dumps(i.as_dict()))
    elif kind == "mcap":
        _print_mcap(i, top)
    else:
        _print_ulog(i, top)
    return 0


def _convert(src: str, out: str, force: bool, max_mb: float) -> int:
    kind = sniff(src)
    o = Path(out)
    if o.suffix.lower() != ".mcap":
        raise LogFileError(f"{out}: the output must be an .mcap file")
    if kind == "mcap":
        raise LogFileError(f"{src}: is already MCAP")
    if o.resolve() == Path(src).resolve():
        raise LogFileError(f"{out}: is the input file")
    res = convert_ulog(Path(src), o, force=force, max_mb=max_mb) if kind == "ulog" else \
        convert_tlog(Path(src), o, force=force)
    n = sum(res["channels"].values())
    print(f"{out}: {n:,} messages on {len(res['channels'])} channels from {src} ({kind})")
    return 0


def main(argv: list[str]) -> int:
    p = argparse.ArgumentParser(prog="asv log", description="flight logs: MAVLink .tlog, MCAP, PX4 ULog")
    sub = p.add_subparsers(dest="cmd", required=True)
    i = sub.add_parser("info", help="what a .tlog, .mcap or .ulg holds")
    i.add_argument("file")
    i.add_argument("--json", action="store_true", help="one JSON object")
    i.add_argument("--top", type=int, default=25, help="how many message types / channels / topics to list")
    c = sub.add_parser("convert", help="a .tlog or .ulg as MCAP (openable in Foxglove)")
    c.add_argument("file")
    c.add_argument("out", help="the MCAP file to write (OUT.mcap)")
    c.add_argument("--force", action="store_true", help="replace OUT if it exists")
    c.add_argument("--max-mb", type=float, default=512.0, help="largest ULog to convert (pyulog reads it whole)")
    args = p.parse_args(argv)
    try:
        if args.cmd == "info":
            if args.top < 1:
                raise LogFileError(f"--top must be at least 1, got {args.top}")
            return _info(args.file, args.json, args.top)
        return _convert(args.file, args.out, args.force, args.max_mb)
    except LogFileError as exc:
        print(f"asv log {args.cmd}: {exc}", file=sys.stderr)
        return 2
    except OSError as exc:
        print(f"asv log {args.cmd}: {getattr(exc, 'filename', '') or ''}: {exc.strerror or exc}", file=sys.stderr)
        return 2


__all__ = ["LogFileError", "McapInfo", "UlogInfo", "convert_tlog", "convert_ulog", "main", "mcap_info", "sniff",
           "ulog_info"]

if __name__ == "__main__":
    raise SystemExit(main(sys.argv[1:]))
