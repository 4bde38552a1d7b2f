""".tlog recording, reading and ``asv log info``: real logs nobody here recorded (../shared/data/logs),
corrupt input, and a round trip of a bridge session read back with pymavlink itself."""

from __future__ import annotations

import asyncio
import collections
import os
import subprocess
import sys

import pytest

from mavlink_bridge.tlog import ReadStats, read_tlog, summarize
from tests.conftest import ROOT, free_udp_port


def _pymavlink_counts(path) -> collections.Counter:
    from pymavlink import mavutil
    m = mavutil.mavlink_connection(str(path), dialect="ardupilotmega")
    c = collections.Counter()
    while (msg := m.recv_msg()) is not None:
        c[msg.get_type()] += 1
    return c


def test_shared_logs_summarised_like_pymavlink_reads_them(shared_data):
    logs = sorted((shared_data / "logs").glob("*.tlog"))
    if not logs:
        pytest.fail(f"no .tlog files in {shared_data / 'logs'}")
    for path in logs:
        s = summarize(path)
        assert s.duration_s > 0 and s.modes and s.autopilot and s.records > 1000, path.name
        if "dronekit" in path.name:                    # the hard one (corrupt packets): same as pymavlink
            ref = _pymavlink_counts(path)
            good = sum(v for k, v in ref.items() if k != "BAD_DATA")
            assert s.records == good                   # every good packet pymavlink finds, we find
            assert s.counts == collections.Counter({k: v for k, v in ref.items() if k != "BAD_DATA"})
    dk = summarize(shared_data / "logs" / "dronekit_flight_replay_flight.tlog")
    assert 1200 <= dk.bad_packets <= 1400               # the log full of corrupt packets
    assert dk.modes[:3] == ["STABILIZE", "LOITER", "AUTO"] and "RTL" in dk.modes
    assert dk.armed_s > 60 and dk.distance_m > 100


def test_asv_log_info_on_the_corrupt_log_and_on_bad_paths(shared_data, tmp_path):
    path = shared_data / "logs" / "dronekit_flight_replay_flight.tlog"
    if not path.exists():
        pytest.fail(f"missing shared log {path}")
    r = subprocess.run([sys.executable, "-m", "asv", "log", "info", str(path)], cwd=ROOT, capture_output=True,
                       text=True, timeout=120)
    assert r.returncode == 0, r.stderr
    assert "bad" in r.stdout and "HEARTBEAT" in r.stdout and "STABILIZE -> LOITER" in r.stdout
    r = subprocess.run([sys.executable, "-m", "asv", "log", "info", str(tmp_path / "none.tlog")], cwd=ROOT,
                       capture_output=True, text=True, timeout=60)
    assert r.returncode == 1 and "no such file" in r.stderr
    junk = tmp_path / "junk.tlog"
    junk.write_bytes(os.urandom(5000))
    r = subprocess.run([sys.executable, "-m", "asv", "log", "info", str(junk)], cwd=ROOT, capture_output=True,
                       text=True, timeout=60)
    assert r.returncode == 1 and "no MAVLink packets" in r.stdout


def test_truncated_and_spliced_logs_do_not_crash(shared_data, tmp_path):
    src = (shared_data / "logs" / "ardusub_log_tools_small.tlog").read_bytes()
    broken = tmp_path / "broken.tlog"
    broken.write_bytes(src[:50_000] + os.urandom(3000) + src[50_003:100_000] + src[200_000:200_017])
    stats = ReadStats()
    n = sum(1 for _ in read_tlog(broken, stats))
    assert n > 1000 and stats.bad_packets >= 1


def test_bridge_session_round_trip_every_message_present(tmp_path):
    """Record a session through the bridge, read it back with pymavlink's own tlog reader."""
    from mavlink_bridge import System, TrajectorySetpoint
    from mavlink_bridge.responder import Responder
    from pymavlink import mavutil

    port = free_udp_port()
    path = tmp_path / "session.tlog"

    async def main():
        with Responder(port) as r:
            sysm = await System.connect(f"udpin://127.0.0.1:{port}", tlog=str(path), timeout_s=5)
            await sysm.action.arm()
            await sysm.params.get("SYS_AUTOSTART")
            sysm.offboard.feed(TrajectorySetpoint(0.0, position_ned_m=(0, 0, -2)))
            await sysm.offboard.start(set_mode=False)
            for _ in range(10):
                sysm.offboard.feed(TrajectorySetpoint(0.0, position_ned_m=(0, 0, -2)))
                await asyncio.sleep(0.02)
            await sysm.close()
            return sysm.conn.sent, sysm.conn.received, dict(r.log.messages)

    sent, received, responder_seen = asyncio.run(main())
    m = mavutil.mavlink_connection(str(path))
    got = collections.Counter()
    stamps = []
    while (msg := m.recv_msg()) is not None:
        got[msg.get_type()] += 1
        stamps.append(msg._timestamp)
    assert got["BAD_DATA"] == 0
    assert sum(got.values()) == sent + received          # every packet, both directions
    for t in ("SET_POSITION_TARGET_LOCAL_NED", "COMMAND_LONG", "PARAM_REQUEST_READ", "HEARTBEAT"):
        assert got[t] >= responder_seen.get(t, 0) > 0    # what the vehicle received, we logged as sent
    assert {"COMMAND_ACK", "PARAM_VALUE"} <= set(got)
    assert stamps == sorted(stamps) and stamps[-1] - stamps[0] < 60
