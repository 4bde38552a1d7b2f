"""The executive end to end against ``asv sim`` (a real process, real UDP, real zenoh sessions):

- a mission whose first viewpoint cannot be reached (a closed cage) completes through the next one;
- pause and resume sent as zenoh commands hold the vehicle, then the mission finishes;
- a companion killed mid-mission (SIGKILL: no goodbye) and started again on the same run folder
  resumes from its checkpoint and finishes, without repeating the tasks already done;
- a mission uploaded over zenoh while one runs is refused.

The default mission with the camera and the mapper is flown by ``tests/test_demo.py``.
"""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from tests.conftest import CONFIGS, ROOT, free_tcp_port
from tests.simproc import start_sim

pytestmark = pytest.mark.scenario

SPEED = 4.0
PLANT = (CONFIGS / "worlds" / "plant.yaml").read_text()
CAGE = """
  # a closed cage around (6, 0, -3): free inside, no way in
  - {name: cage_n, type: box, center_ned_m: [7.5, 0, -3], size_m: [0.2, 3.2, 4.2]}
  - {name: cage_s, type: box, center_ned_m: [4.5, 0, -3], size_m: [0.2, 3.2, 4.2]}
  - {name: cage_e, type: box, center_ned_m: [6, 1.5, -3], size_m: [3.2, 0.2, 4.2]}
  - {name: cage_w, type: box, center_ned_m: [6, -1.5, -3], size_m: [3.2, 0.2, 4.2]}
  - {name: cage_top, type: box, center_ned_m: [6, 0, -5], size_m: [3.2, 3.2, 0.2]}
  - {name: cage_bottom, type: box, center_ned_m: [6, 0, -0.95], size_m: [3.2, 3.2, 0.1]}
  - {name: gauge, type: box, center_ned_m: [6, 3.5, -3], size_m: [0.3, 0.3, 0.3], object: true}
"""


def env() -> dict:
    e = dict(os.environ, MAVLINK20="1", PYTHONUNBUFFERED="1")
    e["PYTHONPATH"] = str(ROOT) + (os.pathsep + e["PYTHONPATH"] if e.get("PYTHONPATH") else "")
    return e


def read_events(path: Path) -> list[dict]:
    if not path.is_file():
        return []
    out = []
    for line in path.read_text().splitlines():
        try:
            out.append(json.loads(line))
        except ValueError:
            pass
    return out


def wait_event(path: Path, pred, timeout_s: float, proc=None) -> dict:
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        for e in read_events(path):
            if pred(e):
                return e
        if proc is not None and proc.poll() is not None:
            raise AssertionError(f"process ended (rc {proc.returncode}) before the event")
        time.sleep(0.2)
    raise AssertionError(f"event not seen within {timeout_s} s; last events: {read_events(path)[-5:]}")


@pytest.mark.slow      # the plan alternatives are tested in-process (test_executive_engine)
def test_unreachable_first_viewpoint_completes_through_the_alternative(tmp_path):
    world = tmp_path / "cage_world.yaml"
    world.write_text(PLANT + CAGE)
    mission = tmp_path / "m.yaml"
    mission.write_text(f"""name: cage_inspection
world: {world}
on_failure: land
constraints: {{min_clearance_m: 0.6, planner_timeout_s: 1.5}}
tasks:
  - {{task: TakeOff, alt_m: 3}}
  - {{task: Inspect, label: gauge, object: gauge, dwell_s: 1,
     viewpoints: [[6, 0, -3], [6, 5.2, -3]]}}
  - {{task: Land}}
""")
    out = tmp_path / "run"
    r = subprocess.run([sys.executable, "-m", "asv", "demo", "--speed", str(SPEED), "--no-camera", "--quiet",
                        "--mission", str(mission), "--out", str(out)], cwd=ROOT, env=env(),
                       capture_output=True, text=True, timeout=400)
    assert r.returncode == 0, r.stdout[-3000:] + r.stderr[-3000:]
    ev = read_events(out / "executive_events.jsonl")
    failed = [e for e in ev if e["kind"] == "plan_failed" and e.get("task") == "Inspect"]
    assert [e["plan"] for e in failed] == ["inspect_from_viewpoint#0"]
    chosen = [e["plan"] for e in ev if e["kind"] == "plan_selected" and e.get("task") == "Inspect"]
    assert chosen == ["inspect_from_viewpoint#0", "inspect_from_viewpoint#1"]
    # the first viewpoint failed in the planner (nothing flew towards the cage's inside)
    assert any(e["kind"] == "action_failed" and e["reason"] in ("no_path", "timeout", "approximate") for e in ev)
    summary = json.loads((out / "summary.json").read_text())
    assert summary["succeeded"] and summary["plan_failures_recovered_by_alternatives"] >= 1
    assert summary["min_clearance_m"] > 0.3


def _zenoh_session(endpoint: str):
    from companion.zenoh_iface import zenoh_config
    import zenoh
    return zenoh.open(zenoh_config("peer", connect=(endpoint,)))


def test_pause_and_resume_over_zenoh_hold_the_vehicle_then_the_mission_finishes(tmp_path):
    from companion.zenoh_iface import query_json
    mission = tmp_path / "m.yaml"
    mission.write_text(f"""name: long_leg
world: {CONFIGS / 'worlds' / 'plant.yaml'}
tasks:
  - {{task: TakeOff, alt_m: 3}}
  - {{task: MoveTo, label: out, pos: [-6, 14, -4]}}
  - {{task: MoveTo, label: back, pos: [0, 0, -3]}}
  - {{task: Land}}
""")
    out = tmp_path / "run"
    ep = f"tcp/127.0.0.1:{free_tcp_port()}"
    proc = subprocess.Popen([sys.executable, "-m", "asv", "demo", "--speed", str(SPEED), "--no-camera", "--quiet",
                             "--mission", str(mission), "--out", str(out), "--zenoh-listen", ep], cwd=ROOT,
                            env=env(), stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
    session = None
    try:
        evf = out / "executive_events.jsonl"
        wait_event(evf, lambda e: e["kind"] == "action_started" and e.get("primitive") == "FlyLinearTo",
                   120, proc)
        session = _zenoh_session(ep)
        time.sleep(0.5)
        telem = []

        def on_pose(sample):
            telem.append((time.monotonic(), json.loads(sample.payload.to_bytes())))
        sub = session.declare_subscriber("asv/asv1/telemetry/pose", on_pose)
        time.sleep(1.0)
        rep = query_json(session, "asv/asv1/cmd/pause", {}, timeout_s=20)
        assert rep["accepted"], rep
        again = query_json(session, "asv/asv1/cmd/pause", {}, timeout_s=20)
        assert not again["accepted"] and "already paused" in again["reason"]
        # a second mission while this one runs is refused, never merged
        up = query_json(session, "asv/asv1/cmd/mission", {"yaml": mission.read_text()}, timeout_s=20)
        assert not up["accepted"] and "never merged" in up["reason"]
        bad = query_json(session, "asv/asv1/cmd/mission", {"yaml": "name: x\ntasks: [{task: Fly}]\n"}, timeout_s=20)
        assert not bad["accepted"] and "unknown task" in bad["reason"]
        st = query_json(session, "asv/asv1/cmd/executive", {}, timeout_s=20)
        assert st["accepted"] and st["paused"] is True
        assert [g["status"] for g in st["goals"]][:2] == ["done", "active"]
        # what an operator sees: asv op status shows the executive's goals and stacks
        op = subprocess.run([sys.executable, "-m", "asv", "op", "--connect", ep, "--vehicle-id", "asv1", "status",
                             "--once", "--text"], cwd=ROOT, env=env(), capture_output=True, text=True, timeout=60)
        assert op.returncode == 0, op.stdout + op.stderr
        assert "executive: mission 'long_leg' running  PAUSED" in op.stdout, op.stdout
        assert "out" in op.stdout and "MoveTo(pos=[-6, 14, -4])" in op.stdout, op.stdout
        # while paused the vehicle stays put (braked, then holding)
        time.sleep(2.0)
        t_mark = time.monotonic()
        time.sleep(2.5)
        held = [p for t, p in telem if t >= t_mark]
        assert len(held) >= 3
        ns = [p["north_m"] for p in held]
        es = [p["east_m"] for p in held]
        assert max(ns) - min(ns) < 0.5 and max(es) - min(es) < 0.5, held
        assert not (out / "summary.json").exists()
        rep = query_json(session, "asv/asv1/cmd/resume", {}, timeout_s=20)
        assert rep["accepted"], rep
        sub.undeclare()
        rc = proc.wait(timeout=400)
        text = proc.stdout.read()
        assert rc == 0, text[-3000:]
    finally:
        if session is not None:
            session.close()
        if proc.poll() is None:
            proc.kill()
            proc.wait()
    ev = read_events(out / "executive_events.jsonl")
    kinds = [e["kind"] for e in ev]
    assert kinds.index("paused") < kinds.index("resumed") < kinds.index("mission_succeeded")
    # the interrupted MoveTo was flown again after the resume, and every task is done
    summary = json.loads((out / "summary.json").read_text())
    assert summary["succeeded"] and summary["tasks_done"] == 4


def _companion(sim, run_dir: Path, mission: Path | None, ep: str) -> subprocess.Popen:
    cmd = [sys.executable, "-m", "asv", "companion", "--autopilot", sim.api_url, "--speed", str(SPEED),
           "--run-dir", str(run_dir), "--zenoh-listen", ep, "--zenoh-connect", sim.zenoh_endpoint]
    if mission is not None:
        cmd += ["--mission", str(mission)]
    log = open(run_dir.parent / f"companion_{int(time.monotonic() * 1000)}.log", "wb")
    try:
        return subprocess.Popen(cmd, cwd=ROOT, env=env(), stdout=log, stderr=log)
    finally:
        log.close()


@pytest.mark.slow      # resuming from a checkpoint is tested in-process too (test_executive_runtime)
def test_companion_killed_mid_mission_resumes_from_its_checkpoint(tmp_path):
    mission = tmp_path / "m.yaml"
    mission.write_text(f"""name: restartable
world: {CONFIGS / 'worlds' / 'plant.yaml'}
tasks:
  - {{task: TakeOff, label: up, alt_m: 3}}
  - {{task: MoveTo, label: first, pos: [6, 0, -3]}}
  - {{task: MoveTo, label: second, pos: [6, 8, -4]}}
  - {{task: MoveTo, label: third, pos: [0, 6, -3]}}
  - {{task: Land, label: down}}
""")
    run_dir = tmp_path / "companion_run"
    run_dir.mkdir()
    evf = run_dir / "executive_events.jsonl"
    with start_sim(tmp_path / "sim", speed=SPEED) as sim:
        c1 = _companion(sim, run_dir, mission, f"tcp/127.0.0.1:{free_tcp_port()}")
        try:
            wait_event(evf, lambda e: e["kind"] == "task_started" and e.get("label") == "second", 180, c1)
            time.sleep(1.0)
            c1.send_signal(signal.SIGKILL)              # no safe ending, no goodbye
            c1.wait(timeout=10)
        finally:
            if c1.poll() is None:
                c1.kill()
        ck = json.loads((run_dir / "executive_checkpoint.json").read_text())
        assert ck["intentions"]["mission_status"] == "running"
        done_before = {i["label"] for i in ck["intentions"]["intentions"] if i["status"] == "done"}
        assert done_before == {"up", "first"}
        time.sleep(2.0)        # the vehicle is on its own: PX4's offboard-loss failsafe holds it
        n_before = len(read_events(evf))
        c2 = _companion(sim, run_dir, None, f"tcp/127.0.0.1:{free_tcp_port()}")
        try:
            wait_event(evf, lambda e: e["kind"] in ("mission_succeeded", "mission_failed"), 300, c2)
        finally:
            c2.send_signal(signal.SIGTERM)
            try:
                c2.wait(timeout=30)
            except subprocess.TimeoutExpired:
                c2.kill()
    after = read_events(evf)[n_before:]
    kinds = [e["kind"] for e in after]
    assert kinds[0] == "mission_resumed"
    assert "mission_succeeded" in kinds, after[-5:]
    started = [e["label"] for e in after if e["kind"] in ("task_started", "task_resumed")]
    assert started[0] == "second" and "up" not in started and "first" not in started
    assert [e["label"] for e in after if e["kind"] == "task_done"] == ["second", "third", "down"]


def test_takeover_then_handback_sliding_autonomy_over_zenoh(tmp_path):
    """The operator takes control (the executive brakes and holds), flies the vehicle with the companion's
    goto verb (planned) and then with teleop, hands back; the executive flies its interrupted task again from
    wherever the operator left the vehicle (not from the mission's start) and finishes the mission."""
    from companion.zenoh_iface import query_json
    mission = tmp_path / "m.yaml"
    mission.write_text(f"""name: shared_control
world: {CONFIGS / 'worlds' / 'plant.yaml'}
tasks:
  - {{task: TakeOff, alt_m: 3}}
  - {{task: MoveTo, label: out, pos: [-6, 14, -4]}}
  - {{task: Land}}
""")
    out = tmp_path / "run"
    ep = f"tcp/127.0.0.1:{free_tcp_port()}"
    proc = subprocess.Popen([sys.executable, "-m", "asv", "demo", "--speed", str(SPEED), "--no-camera", "--quiet",
                             "--mission", str(mission), "--out", str(out), "--zenoh-listen", ep], cwd=ROOT,
                            env=env(), stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
    session = None
    try:
        evf = out / "executive_events.jsonl"
        wait_event(evf, lambda e: e["kind"] == "action_started" and e.get("primitive") == "FlyLinearTo", 120, proc)
        session = _zenoh_session(ep)
        time.sleep(0.5)
        rep = query_json(session, "asv/asv1/cmd/takeover", {}, timeout_s=20)
        assert rep["accepted"], rep
        st = query_json(session, "asv/asv1/cmd/executive", {}, timeout_s=20)
        assert st["control"] == "operator" and st["paused"] is True
        assert not query_json(session, "asv/asv1/cmd/resume", {}, timeout_s=20)["accepted"]   # hand back first
        go = query_json(session, "asv/asv1/cmd/goto", {"north_m": 3.0, "east_m": -3.0, "down_m": -5.0}, timeout_s=20)
        assert go["accepted"], go
        deadline = time.monotonic() + 60
        while time.monotonic() < deadline:
            s = query_json(session, "asv/asv1/status", {}, timeout_s=10)
            p = s.get("pose", {})
            # arrived: within 0.3 m of the goal (Euclidean, as the track is checked below), not merely passing
            if p and ((p["north_m"] - 3.0) ** 2 + (p["east_m"] + 3.0) ** 2 + (p["down_m"] + 5.0) ** 2) ** 0.5 < 0.3:
                break
            time.sleep(0.5)
        else:
            raise AssertionError(f"the operator's goto did not arrive: {s.get('pose')}")
        # then a little teleop: east at 0.5 m/s for 3 s of wall time (the dead-man stops it after)
        pub = session.declare_publisher("asv/asv1/teleop")
        for _ in range(30):
            pub.put(json.dumps({"vel_ned_m_s": [0.0, 0.5, 0.0], "yaw_rate_rad_s": 0.0}).encode())
            time.sleep(0.1)
        time.sleep(2.0)
        p = query_json(session, "asv/asv1/status", {}, timeout_s=10)["pose"]
        assert p["east_m"] > -3.0 + 1.0, p                       # it went east
        rep = query_json(session, "asv/asv1/cmd/handback", {}, timeout_s=20)
        assert rep["accepted"], rep
        rc = proc.wait(timeout=400)
        assert rc == 0, proc.stdout.read()[-3000:]
    finally:
        if session is not None:
            session.close()
        if proc.poll() is None:
            proc.kill()
            proc.wait()
    kinds = [e["kind"] for e in read_events(out / "executive_events.jsonl")]
    assert kinds.index("takeover") < kinds.index("handback") < kinds.index("mission_succeeded")
    import numpy as np
    track = np.loadtxt(out / "track.csv", delimiter=",", skiprows=1)
    d = np.linalg.norm(track[:, 1:] - np.array([3.0, -3.0, -5.0]), axis=1)
    assert d.min() < 0.5                                   # the operator's detour is in the flown track
    assert np.linalg.norm(track[:, 1:3] - np.array([-6.0, 14.0]), axis=1).min() < 0.5   # then the task's goal


def test_a_pallet_stack_missing_from_the_prior_map_is_seen_and_flown_around(tmp_path):
    """The plant's pallet stack is not in the prior map (known: false).  A leg straight through it is
    planned on what is known; the stereo camera and the mapper reveal it, and the path monitor stops the
    leg and the executor plans around it (or, when the mapper saw it before the leg, the first plan
    already avoids it).  Either way the vehicle never touches it and the mission finishes."""
    import numpy as np
    mission = tmp_path / "m.yaml"
    mission.write_text(f"""name: through_the_yard
world: {CONFIGS / 'worlds' / 'plant.yaml'}
constraints: {{min_clearance_m: 0.6}}
tasks:
  - {{task: TakeOff, alt_m: 1.5}}
  - {{task: MoveTo, label: start line, pos: [5, -2, -1.2, 0.0]}}
  - {{task: MoveTo, label: across the yard, pos: [17, -2, -1.2, 0.0]}}
  - {{task: Land}}
""")
    out = tmp_path / "run"
    r = subprocess.run([sys.executable, "-m", "asv", "demo", "--speed", str(SPEED), "--quiet",
                        "--mission", str(mission), "--out", str(out)], cwd=ROOT, env=env(),
                       capture_output=True, text=True, timeout=400)
    assert r.returncode == 0, r.stdout[-3000:] + r.stderr[-3000:]
    track = np.loadtxt(out / "track.csv", delimiter=",", skiprows=1)
    assert track[:, 1].max() > 16.0                        # it got across
    from asv_common.world import load_world
    pallet = load_world(CONFIGS / "worlds" / "plant.yaml").object("pallet_stack")
    assert pallet.signed_distance_m(track[:, 1:]).min() > 0.3
    assert "collisions 0" in (out / "sim.stderr").read_text()
    s = json.loads((out / "summary.json").read_text())
    assert s["map_frames_integrated"] > 5
    replans = [e for e in read_events(out / "events.jsonl") if e["kind"] == "replan"]
    assert all("obstacle" in e["reason"] for e in replans)
    assert s["replans"] == len(replans)
