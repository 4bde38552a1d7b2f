"""``asv log``: inspect MAVLink .tlog files.

    asv log info FILE [--json] [--top N]

Prints duration, packet count, bad packets, systems, autopilot, modes seen in order, armed time,
distance flown and per-message counts and rates (``tlog.summarize``).  Reads logs from any MAVLink
autopilot (common + ardupilotmega dialects); corrupt packets are counted, never fatal.
Exit 0 on success, 1 when the file holds no MAVLink packet (with ``--json`` too), 2 when it cannot be read
or on usage errors.
``asv log`` itself is ``asv.logs`` (which also reads MCAP and PX4 ULog files and hands .tlog files to ``_info``).
"""

from __future__ import annotations

import argparse
import json
import sys

from mavlink_bridge.tlog import summarize


def _info(path: str, as_json: bool, top: int) -> int:
    try:
        s = summarize(path)
    except FileNotFoundError:
        print(f"asv log info: {path}: no such file", file=sys.stderr)
        return 2
    except IsADirectoryError:
        print(f"asv log info: {path}: is a directory", file=sys.stderr)
        return 2
    except OSError as exc:
        print(f"asv log info: {path}: cannot read: {exc.strerror or exc}", file=sys.stderr)
        return 2
    if as_json:
        print(json.dumps(s.as_dict()))
        return 1 if s.records == 0 else 0       # an empty or foreign file is not a log, with --json too
    if s.records == 0:
        print(f"{path}: no MAVLink packets found ({s.size_bytes} bytes, {s.bad_packets} bad packets) - is it a .tlog?")
        return 1
    print(f"file         {path} ({s.size_bytes:,} bytes)")
    print(f"duration     {s.duration_s:.1f} s")
    print(f"packets      {s.records:,} good, {s.bad_packets:,} bad, {s.signed_packets:,} signed")
    print(f"autopilot    {s.autopilot or 'none seen'}")
    print("systems      " + ", ".join(f"{a}/{b}: {n:,}" for (a, b), n in sorted(s.systems.items())))
    print(f"modes        {' -> '.join(s.modes) if s.modes else '-'}")
    print(f"armed time   {s.armed_s:.1f} s")
    print(f"distance     {s.distance_m:.1f} m")
    print(f"messages     (top {top} of {len(s.counts)})")
    for name, n in s.counts.most_common(top):
        print(f"  {name:<28} {n:>8,}  {s.rate_hz(name):8.2f} Hz")
    return 0


def main(argv: list[str]) -> int:
    p = argparse.ArgumentParser(prog="asv log", description="inspect MAVLink .tlog files")
    sub = p.add_subparsers(dest="cmd", required=True)
    i = sub.add_parser("info", help="summarise a .tlog")
    i.add_argument("file")
    i.add_argument("--json", action="store_true", help="one JSON object")
    i.add_argument("--top", type=int, default=25, help="how many message types to list")
    args = p.parse_args(argv)
    return _info(args.file, args.json, args.top)
