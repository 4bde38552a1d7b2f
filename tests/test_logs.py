"""``asv log`` on logs nobody here recorded (../shared/data/logs): a PX4 ULog read back with the counts pyulog
finds, .tlog and .ulg converted to MCAP that reads back with every message, MCAP recordings that were never
closed, and bad files refused with a clear error and exit code 2."""

from __future__ import annotations

import json
import os
import subprocess
import sys

import pytest

from tests.conftest import ROOT


def _asv(*args, timeout=180):
    return subprocess.run([sys.executable, "-m", "asv", "log", *map(str, args)], cwd=ROOT, capture_output=True,
                          text=True, timeout=timeout)


def _log(shared_data, name):
    p = shared_data / "logs" / name
    if not p.exists():
        pytest.fail(f"missing shared log {p}")
    return p


def _mcap_counts(path):
    from mcap.reader import make_reader
    with open(path, "rb") as f:
        s = make_reader(f).get_summary()
    return {ch.topic: s.statistics.channel_message_counts.get(cid, 0) for cid, ch in s.channels.items()}


def test_a_px4_ulog_is_read_with_the_topics_and_counts_pyulog_finds(shared_data):
    from pyulog import ULog
    path = _log(shared_data, "pyulog_sample_log_small.ulg")
    r = _asv("info", path, "--json")
    assert r.returncode == 0, r.stderr
    info = json.loads(r.stdout)
    u = ULog(str(path))
    multi = {d.name for d in u.data_list if sum(1 for e in u.data_list if e.name == d.name) > 1}
    want = {(f"{d.name}/{d.multi_id}" if d.name in multi else d.name): len(d.data["timestamp"]) for d in u.data_list}
    assert info["topics"] == want
    assert info["system"]["sys_name"] == "PX4" and info["parameters"] == len(u.initial_parameters)
    assert info["logged_messages"] == len(u.logged_messages) and info["dropouts"] == len(u.dropouts)
    assert info["duration_s"] == pytest.approx((u.last_timestamp - u.start_timestamp) / 1e6, abs=2.0)
    text = _asv("info", path).stdout
    assert "PX4 ULog" in text and "vehicle_attitude" in text and "no MAVLink packets" not in text


def test_ulog_and_tlog_convert_to_mcap_with_every_message(shared_data, tmp_path):
    from pyulog import ULog
    from mavlink_bridge.tlog import summarize
    ulg = _log(shared_data, "pyulog_sample_log_small.ulg")
    out = tmp_path / "px4.mcap"
    r = _asv("convert", ulg, out)
    assert r.returncode == 0, r.stderr
    counts = _mcap_counts(out)
    u = ULog(str(ulg))
    for d in u.data_list:
        multi = sum(1 for e in u.data_list if e.name == d.name) > 1
        assert counts[f"/px4/{d.name}" + (f"/{d.multi_id}" if multi else "")] == len(d.data["timestamp"])
    assert counts["/log"] == len(u.logged_messages)
    assert counts["/vehicle/pose"] > 100 and counts["/tf"] == counts["/vehicle/pose"]
    tlog = _log(shared_data, "ardusub_log_tools_small.tlog")
    out2 = tmp_path / "sub.mcap"
    assert _asv("convert", tlog, out2).returncode == 0
    counts = _mcap_counts(out2)
    s = summarize(tlog)
    assert {k[len("/mavlink/"):]: v for k, v in counts.items() if k.startswith("/mavlink/")} == dict(s.counts)
    info = json.loads(_asv("info", out2, "--json").stdout)
    assert info["messages"] == sum(counts.values()) and info["duration_s"] == pytest.approx(s.duration_s, abs=0.01)
    # an output that exists is not replaced without --force
    r = _asv("convert", tlog, out2)
    assert r.returncode == 2 and "exists" in r.stderr


def test_an_mcap_recording_that_was_never_closed_is_read_as_far_as_it_goes(shared_data, tmp_path):
    tlog = _log(shared_data, "ardusub_log_tools_small.tlog")
    full = tmp_path / "full.mcap"
    assert _asv("convert", tlog, full).returncode == 0
    data = full.read_bytes()
    cut = tmp_path / "cut.mcap"
    cut.write_bytes(data[: len(data) * 2 // 3])          # no summary, the last chunk cut in the middle
    r = _asv("info", cut, "--json")
    assert r.returncode == 0, r.stderr
    info = json.loads(r.stdout)
    assert info["truncated"] and not info["from_summary"]
    assert 0 < info["messages"] < sum(_mcap_counts(full).values())
    assert "/mavlink/ATTITUDE" in info["channels"]


def test_bad_files_get_a_clear_error_and_exit_2(shared_data, tmp_path):
    junk = tmp_path / "junk.mcap"
    junk.write_bytes(b"\x89MCAP0\r\n" + os.urandom(3000))
    r = _asv("info", junk)
    assert r.returncode == 2 and "MCAP" in r.stderr and "Traceback" not in r.stderr
    ulg = tmp_path / "bad.ulg"
    ulg.write_bytes(b"ULog\x01\x12\x35\x01" + os.urandom(2000))
    r = _asv("info", ulg)
    assert r.returncode == 2 and "ULog" in r.stderr and "Traceback" not in r.stderr
    r = _asv("info", _log(shared_data, "pymavlink_test.BIN"))
    assert r.returncode == 2 and "DataFlash" in r.stderr
    r = _asv("info", tmp_path / "none.ulg")
    assert r.returncode == 2 and "no such file" in r.stderr
    r = _asv("convert", _log(shared_data, "pyulog_sample_log_small.ulg"), tmp_path / "x.txt")
    assert r.returncode == 2 and ".mcap" in r.stderr
    r = _asv("convert", _log(shared_data, "pyulog_sample_log_small.ulg"), tmp_path / "y.mcap", "--max-mb", "0.1")
    assert r.returncode == 2 and "--max-mb" in r.stderr and not (tmp_path / "y.mcap").exists()
