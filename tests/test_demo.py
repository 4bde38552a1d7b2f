"""``asv demo`` as a user runs it (README's first command, at the README's speed): the default inspection
mission in the plant world with the camera and the mapper; exit code 0 and a report folder whose files
exist and hold real figures."""

from __future__ import annotations

import json
import os
import subprocess
import sys

import numpy as np
import pytest

from tests.conftest import ROOT


@pytest.mark.scenario
@pytest.mark.timeout(420)
def test_asv_demo_flies_the_default_mission_and_writes_the_report(tmp_path):
    out = tmp_path / "demo"
    env = dict(os.environ, MAVLINK20="1", PYTHONUNBUFFERED="1")
    r = subprocess.run([sys.executable, "-m", "asv", "demo", "--speed", "4", "--out", str(out)], cwd=ROOT,
                       env=env, capture_output=True, text=True, timeout=400)
    assert r.returncode == 0, r.stdout[-4000:] + r.stderr[-4000:]
    assert "mission_succeeded" in r.stdout and "task_done" in r.stdout      # progress shown in the terminal
    for name in ("mavlink.tlog", "events.jsonl", "executive_events.jsonl", "executive_intentions.jsonl",
                 "executive_checkpoint.json", "map.ply", "track.csv", "summary.json", "summary.md",
                 "top_view.png", "side_view.png"):
        assert (out / name).is_file() and (out / name).stat().st_size > 0, name
    s = json.loads((out / "summary.json").read_text())
    assert s["succeeded"] and s["status"] == "succeeded"
    assert s["tasks_done"] == s["tasks_total"] == 7
    assert [t["status"] for t in s["tasks"]] == ["done"] * 7
    assert 100.0 < s["distance_flown_m"] < 400.0          # out to the wall, along it, round the tank, back
    assert s["mission_time_s"] > 200.0 and 5.0 < s["max_height_m"] < 7.5
    assert 0.5 < s["min_clearance_m"] < 3.0                # close to the plant, never in it
    assert s["map_frames_integrated"] and s["map_frames_integrated"] > 10
    track = np.loadtxt(out / "track.csv", delimiter=",", skiprows=1)
    assert abs(track[-1, 1]) < 1.0 and abs(track[-1, 2]) < 1.0 and track[-1, 3] > -0.3   # landed at home
    assert track[:, 1].max() > 16.0                        # reached the wall's stand-off
    # the .tlog is a real MAVLink log
    os.environ["MAVLINK20"] = "1"
    from pymavlink import mavutil
    mlog = mavutil.mavlink_connection(str(out / "mavlink.tlog"))
    types = set()
    for _ in range(5000):
        m = mlog.recv_match()
        if m is None:
            break
        types.add(m.get_type())
    assert {"HEARTBEAT", "LOCAL_POSITION_NED", "SET_POSITION_TARGET_LOCAL_NED"} <= types
    # the final map holds the wall that was scanned
    head = (out / "map.ply").read_bytes()[:400].decode(errors="replace")
    assert head.startswith("ply") and "element vertex" in head
    n_vertices = int(head.split("element vertex")[1].split()[0])
    assert n_vertices > 1000
    md = (out / "summary.md").read_text()
    assert "**Result: succeeded**" in md and "top_view.png" in md
    # the inspection report: the new plots, the coverage table (the scanned face of wall_a seen at 10 mm/px)
    for p in ("timeline.png", "tracking.png", "coverage.png"):
        assert (out / p).stat().st_size > 5000, p
    html = (out / "report.html").read_text()
    for p in ("top_view.png", "side_view.png", "timeline.png", "tracking.png", "coverage.png"):
        assert f"<img src='{p}'" in html, p
    assert "Inspection coverage" in html and "Tracking per segment" in html and html.count("<table") >= 4
    assert "## Inspection coverage" in md and "## Tracking per segment" in md
    wall = next(c for c in s["coverage"] if c["surface"] == "wall_a")
    assert next(f for f in wall["faces"] if f["face"] == "side facing south")["covered_pct"] > 60.0
    # the run's MCAP reads back with every channel the companion logged and counts that match the run
    from mcap.reader import make_reader
    viz = json.loads((out / "viz.json").read_text())
    with open(out / viz["mcap"], "rb") as f:
        summ = make_reader(f).get_summary()
    counts = {ch.topic: summ.statistics.channel_message_counts.get(cid, 0) for cid, ch in summ.channels.items()}
    assert counts == viz["counts"] and counts["/map/occupied"] > 10 and counts["/camera/left/compressed"] > 10
    assert counts["/planner/path"] == len(json.loads((out / "planned_paths.json").read_text()))
    assert counts["/executive/events"] == len((out / "executive_events.jsonl").read_text().splitlines())


def test_asv_demo_refuses_a_bad_mission_before_starting_anything(tmp_path):
    bad = tmp_path / "bad.yaml"
    bad.write_text("name: bad\nworld: %s\ntasks:\n  - {task: Inspect, object: boiler, viewpoints: [[1, 1, -2]]}\n"
                   % (ROOT / "configs" / "worlds" / "plant.yaml"))
    r = subprocess.run([sys.executable, "-m", "asv", "demo", "--mission", str(bad), "--out", str(tmp_path / "o")],
                       cwd=ROOT, capture_output=True, text=True, timeout=60)
    assert r.returncode == 2
    assert "bad.yaml:4: tasks[0].object: unknown object 'boiler'" in r.stderr
    assert not (tmp_path / "o").exists()                    # nothing started, nothing written
