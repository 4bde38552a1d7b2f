"""The Foxglove view of a real companion: ``asv sim`` (camera on) and ``asv companion`` with the live server on,
a Foxglove WebSocket protocol client (asv/foxglove_client.py) subscribed to the pose, map and path channels while
an operator flies a goto; every message decodes with the schema the server advertised.  After the companion
stops, its run.mcap reads back (``mcap`` package) with every channel and message counts that match the run's own
files (events.jsonl, planned_paths.json, planner_calls.json, executive events) and the component's tally."""

from __future__ import annotations

import json
import time

import numpy as np
import pytest

from asv.foxglove_client import FoxgloveClient
from asv.launchers.companion import start_companion
from asv.launchers.ports import free_tcp_port
from asv.launchers.sim import start_sim
from companion.op_client import OpClient

TOPICS = ["/vehicle/pose", "/tf", "/map/occupied", "/planner/path", "/vehicle/track", "/camera/left/compressed"]


@pytest.mark.timeout(300)
def test_a_foxglove_client_watches_a_flight_and_the_run_mcap_matches_the_run(tmp_path):
    port = free_tcp_port()
    got: dict[str, list] = {t: [] for t in TOPICS}
    with start_sim(tmp_path, speed=2.0, camera=True,
                   extra_args=("--vehicle", "kinematic", "--camera-rate", "4")) as sim:
        with start_companion(tmp_path, autopilot_url=sim.api_url, speed=2.0,
                             extra=("--zenoh-connect", sim.zenoh_endpoint, "--set", "foxglove.enabled=true",
                                    "--set", f"foxglove.port={port}")) as cp:
            with FoxgloveClient(f"ws://127.0.0.1:{port}") as fc:
                fc.wait_for_topics(["/tf"])
                assert fc.server_info["name"] == "asv asv1" and "time" in fc.server_info["capabilities"]
                assert not {"clientPublish", "services", "parameters"} & set(fc.server_info["capabilities"])
                fc.subscribe(TOPICS)
                op = OpClient.open((cp.zenoh_endpoint,), cp.vehicle_id, timeout_s=60.0, settle_s=0.5)
                try:
                    assert op.call("takeoff", {"alt_m": 3})["accepted"]
                    t_up = time.monotonic() + 60          # the answer may come while it still climbs
                    while op.status()["pose"]["down_m"] > -2.7 and time.monotonic() < t_up:
                        time.sleep(0.2)
                    r = op.call("goto", {"north_m": 9.0, "east_m": -3.0, "down_m": -3.0})
                    assert r["accepted"], r
                    t_end = time.monotonic() + 90
                    for topic, t_ns, payload in fc.messages(90):
                        got[topic].append((t_ns, fc.decode(topic, payload)))
                        p = [m for _, m in got["/vehicle/pose"]]
                        if p and abs(p[-1].pose.position.x - 9.0) < 0.3 and got["/planner/path"] \
                                and len(got["/map/occupied"]) >= 2 and got["/camera/left/compressed"]:
                            break
                        if time.monotonic() > t_end:
                            break
                    status = op.status()["pose"]
                finally:
                    op.close()
            run_dir = cp.run_dir
    # the pose: PoseInFrame in local_ned, where the companion's own status says the vehicle is
    poses = [m for _, m in got["/vehicle/pose"]]
    assert len(poses) > 20 and all(m.frame_id == "local_ned" for m in poses)
    last = poses[-1].pose.position
    assert abs(last.x - status["north_m"]) < 0.5 and abs(last.y - status["east_m"]) < 0.5
    q = poses[-1].pose.orientation
    assert abs(q.w ** 2 + q.x ** 2 + q.y ** 2 + q.z ** 2 - 1.0) < 1e-6
    # the frame tree reaches the ENU display frame
    pairs = {(t.parent_frame_id, t.child_frame_id) for _, m in got["/tf"] for t in m.transforms}
    assert {("local_ned", "body_frd")} <= pairs
    # the map: SceneUpdates of blocks of cubes; the first (a viewer subscribed) is the whole prior map
    scenes = [m for _, m in got["/map/occupied"]]
    first = scenes[0]
    assert len(first.entities) > 10 and all(e.id.startswith("map/") for e in first.entities)
    cubes = np.array([[c.pose.position.x, c.pose.position.y, c.pose.position.z]
                      for e in first.entities for c in e.cubes])
    assert len(cubes) > 1000
    near_wall = cubes[(np.abs(cubes[:, 0] - 19.85) < 0.2) & (np.abs(cubes[:, 1]) < 7.5)]
    assert len(near_wall) > 100                         # wall_a's near face is there, where the world has it
    # the path: the planned path ends at the operator's goal
    path = got["/planner/path"][0][1].entities[0]
    end = path.lines[0].points[-1]
    assert path.id == "planned" and abs(end.x - 9.0) < 0.05 and abs(end.y + 3.0) < 0.05 and abs(end.z + 3.0) < 0.05
    assert got["/vehicle/track"] and got["/vehicle/track"][-1][1].entities[0].id.startswith("track/")
    img = got["/camera/left/compressed"][0][1]
    assert img.format == "jpeg" and img.data[:2] == b"\xff\xd8"
    # ---- the recording
    from mcap.reader import make_reader
    viz = json.loads((run_dir / "viz.json").read_text())
    with open(run_dir / viz["mcap"], "rb") as f:
        summary = make_reader(f).get_summary()
    st = summary.statistics
    counts = {ch.topic: st.channel_message_counts.get(cid, 0) for cid, ch in summary.channels.items()}
    schemas = {ch.topic: summary.schemas[ch.schema_id].name for ch in summary.channels.values()}
    assert counts == viz["counts"]                      # every channel, every message the component logged
    assert schemas["/vehicle/pose"] == "foxglove.PoseInFrame" and schemas["/map/occupied"] == "foxglove.SceneUpdate"
    assert counts["/planner/path"] == len(json.loads((run_dir / "planned_paths.json").read_text())) >= 1
    assert counts["/planner/calls"] == len(json.loads((run_dir / "planner_calls.json").read_text())) >= 1
    events = [json.loads(x) for x in (run_dir / "events.jsonl").read_text().splitlines()]
    n = counts["/events"]
    assert 10 < n <= len(events)
    # the recording holds the run's events in order, up to where it closed during the shutdown: only events of
    # the shutdown (after "stopping": components stopping after the recorder, the final "stopped") are not in it
    with open(run_dir / viz["mcap"], "rb") as f:
        rec_kinds = [json.loads(m.data)["kind"] for _, ch, m in make_reader(f).iter_messages(topics=["/events"])]
    assert rec_kinds == [e["kind"] for e in events[:n]]
    assert "stopping" in rec_kinds and events[-1]["kind"] == "stopped"
    assert counts["/vehicle/pose"] >= len(poses)
