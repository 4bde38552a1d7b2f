"""The operator interface over real zenoh sessions, against ``asv companion`` flying ``asv sim`` (processes):

- with authentication configured, a peer without credentials gets nothing; a viewer may watch but not command;
  an operator's command is accepted and audited with its sender; wildcard keys and another user's key are refused;
- oversized, deeply nested, duplicate-key and YAML-bomb payloads are refused with short reasons while the vehicle
  stays in OFFBOARD (the setpoint stream keeps its rate);
- one controller at a time: while alice holds control, carol's motion is refused until she takes over;
- goto through a wall is planned around it; teleop toward a wall stops with the configured clearance;
- the companion refuses to start when it would listen on the network without authentication.
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from tests.conftest import ROOT, free_tcp_port
from tests.simproc import start_sim
from tests.test_companion_process import start_companion, wait_until

pytestmark = pytest.mark.scenario
SPEED = 3.0
USERS = {"alice": ("alicepw", "operator"), "bob": ("bobpw", "viewer"), "carol": ("carolpw", "admin")}


def _private(path: Path, text: str) -> Path:
    path.write_text(text)
    os.chmod(path, 0o600)
    return path


def security_config(tmp_path: Path) -> Path:
    users = _private(tmp_path / "users.txt", "".join(f"{u}:{pw}\n" for u, (pw, _) in USERS.items()))
    roles = tmp_path / "roles.yaml"
    roles.write_text("users:\n" + "".join(f"  {u}: {r}\n" for u, (_, r) in USERS.items()))
    for u, (pw, _) in USERS.items():
        _private(tmp_path / f"{u}.cred", f"{u}:{pw}\n")
    cfg = tmp_path / "companion.yaml"
    cfg.write_text(f"security:\n  users_file: {users}\n  roles_file: {roles}\nmapping:\n  enabled: false\n")
    return cfg


def op(cp, user: str | None, *args, timeout_s: float = 60) -> dict:
    cmd = [sys.executable, "-m", "asv", "op", "--connect", cp.zenoh_endpoint, "--vehicle-id", cp.vehicle_id,
           "--timeout", "8"]
    if user is not None:
        cmd += ["--credentials", str(cp.run_dir.parent / f"{user}.cred")]
    r = subprocess.run(cmd + list(args), cwd=ROOT, capture_output=True, text=True, timeout=timeout_s,
                       env=dict(os.environ, MAVLINK20="1"))
    assert r.stdout.strip(), r.stderr
    return json.loads(r.stdout)


def client(cp, user: str | None):
    from companion.op_client import OpClient
    creds = (user, USERS[user][0]) if user else None
    return OpClient.open((cp.zenoh_endpoint,), cp.vehicle_id, creds, timeout_s=8.0, settle_s=0.5)


def events(cp) -> list[dict]:
    p = cp.run_dir / "events.jsonl"
    return [json.loads(line) for line in p.read_text().splitlines()] if p.exists() else []


def test_authenticated_roles_audited_senders_and_hostile_payloads(tmp_path):
    cfg = security_config(tmp_path)
    with start_sim(tmp_path, speed=SPEED, extra_args=("--vehicle", "kinematic")) as sim:
        with start_companion(tmp_path, sim.api_url, speed=SPEED, config=cfg) as cp:
            # nobody without credentials gets an answer (zenoh refuses the session's traffic)
            anon = op(cp, None, "status", "--once", timeout_s=90)
            assert anon["accepted"] is False and "no reply" in anon["reason"]
            anon_cmd = op(cp, None, "takeoff", "3")
            assert anon_cmd["accepted"] is False
            # a viewer watches but may not command
            bob = client(cp, "bob")
            try:
                assert bob.status()["accepted"] is True
                who = bob.call("who")
                assert who["accepted"] and who["user"] == "bob" and who["role"] == "viewer"
                r = bob.call("takeoff", {"alt_m": 3})
                assert not r["accepted"] and "needs the operator role" in r["reason"]
            finally:
                bob.close()
            alice = client(cp, "alice")
            carol = client(cp, "carol")
            try:
                r = alice.call("takeoff", {"alt_m": 3}, timeout_s=60)
                assert r["accepted"], r
                # wildcards and other users' keys: refused (by the companion, or not even delivered by zenoh)
                from companion.zenoh_iface import query_json
                w = query_json(alice.session, f"{alice.prefix}/cmd/*/@alice", {}, timeout_s=5)
                assert not w["accepted"] and ("wildcard" in w["reason"] or "no reply" in w["reason"])
                w2 = query_json(alice.session, "asv/*/cmd/land/@alice", {}, timeout_s=5)
                assert not w2["accepted"]
                forged = query_json(alice.session, f"{alice.prefix}/cmd/land/@carol", {}, timeout_s=5)
                assert not forged["accepted"] and "no reply" in forged["reason"]
                # one controller at a time: alice holds control (her take-off took it)
                r = carol.call("goto", {"north_m": 2, "east_m": 0, "down_m": -3})
                assert not r["accepted"] and "alice holds control" in r["reason"], r
                # goto through wall_a (x = 20) is planned around it, not flown through
                r = alice.call("goto", {"north_m": 24, "east_m": 0, "down_m": -4}, timeout_s=60)
                assert r["accepted"] and r["waypoints"] >= 2, r
                # hostile payloads: short reasons, and the vehicle keeps its offboard stream meanwhile
                big = alice.call("goto", {"north_m": 1, "east_m": 1, "down_m": -3, "x": "a" * 400_000})
                assert not big["accepted"] and "larger than the limit" in big["reason"] and len(big["reason"]) < 300
                nested = b"[" * 5000 + b"]" * 5000
                rep = _raw_query(alice, "goto", nested)
                assert not rep["accepted"] and "deeper than" in rep["reason"]
                rep = _raw_query(alice, "goto", b'{"north_m": 1, "north_m": 2, "east_m": 0, "down_m": -3}')
                assert not rep["accepted"] and "duplicate key" in rep["reason"]
                bomb = "a: &a [x,x,x,x,x,x,x,x,x]\n" + "".join(
                    f"{c}: &{c} [*{p},*{p},*{p},*{p},*{p},*{p},*{p},*{p},*{p}]\n"
                    for p, c in zip("abcdefgh", "bcdefghi"))
                t0 = time.monotonic()
                rep = alice.call("mission", {"yaml": bomb}, timeout_s=30)
                assert not rep["accepted"] and len(json.dumps(rep)) < 2000, str(rep)[:500]
                assert time.monotonic() - t0 < 20
                st = alice.status()
                assert st["mode"]["mode"] == "OFFBOARD", st["mode"]       # the stream never stopped
                wait_until(lambda: np.hypot(alice.status()["pose"]["north_m"] - 24,
                                            alice.status()["pose"]["east_m"]) < 1.0, 240, "goto around the wall")
                # carol takes over (an admin may), alice's motion is then refused
                r = carol.call("takeover")
                assert r["accepted"] and r["holder"] == "carol", r
                r = alice.call("goto", {"north_m": 20, "east_m": 10, "down_m": -4})
                assert not r["accepted"] and "carol holds control" in r["reason"]
                assert carol.call("land", timeout_s=30)["accepted"]
            finally:
                alice.close()
                carol.close()
            ev = events(cp)
            cmds = [e for e in ev if e["kind"] == "operator_command"]
            assert {("takeoff", "alice", True), ("takeoff", "bob", False), ("takeover", "carol", True)} <= \
                {(e["verb"], e["sender"], e["accepted"]) for e in cmds}
            assert all(len(json.dumps(e)) < 4000 for e in ev)           # nothing echoes a whole payload
            # the flown track (round or over wall_a) kept the body radius plus the clearance from every object
            from asv_common.world import load_world
            track = np.loadtxt(cp.run_dir / "track.csv", delimiter=",", skiprows=1)
            world = load_world(cp.run_dir / "world.yaml")
            airborne = track[track[:, 3] < -0.5][:, 1:4]
            assert len(airborne) > 100 and airborne[:, 0].max() > 21.0      # it did get past the wall
            assert float(np.min(world.signed_distance_m(airborne, include_ground=False))) > 0.5


def _raw_query(c, verb: str, raw: bytes) -> dict:
    for r in c.session.get(c.command_key(verb), payload=raw, timeout=8.0):
        if r.ok is not None:
            return json.loads(r.ok.payload.to_bytes())
    return {"accepted": False, "reason": "no reply"}


def test_the_companion_refuses_to_listen_on_the_network_without_authentication(tmp_path):
    r = subprocess.run([sys.executable, "-m", "asv", "companion", "--zenoh-listen", f"tcp/0.0.0.0:{free_tcp_port()}",
                        "--autopilot", "udpin://127.0.0.1:9", "--run-dir", str(tmp_path / "r")], cwd=ROOT,
                       capture_output=True, text=True, timeout=60)
    assert r.returncode == 2 and "not loopback" in r.stderr and "authentication" in r.stderr
    users = tmp_path / "users.txt"
    users.write_text("alice:pw\n")
    os.chmod(users, 0o644)
    roles = tmp_path / "roles.yaml"
    roles.write_text("users: {alice: operator}\n")
    r = subprocess.run([sys.executable, "-m", "asv", "companion", "--set", f"security.users_file={users}",
                        "--set", f"security.roles_file={roles}", "--autopilot", "udpin://127.0.0.1:9",
                        "--run-dir", str(tmp_path / "r2")], cwd=ROOT, capture_output=True, text=True, timeout=60)
    assert r.returncode == 2 and "readable by others" in r.stderr and "chmod 600" in r.stderr


def test_teleop_toward_a_wall_stops_with_the_configured_clearance(tmp_path):
    """Anonymous loopback operator (no authentication: this machine only): take off, fly north at 1 m/s toward
    wall_a with the keyboard's stream; the filter stops the vehicle at the teleop clearance."""
    import zenoh

    from companion.config import load_config
    clearance = load_config(None).teleop.min_clearance_m
    cfg = tmp_path / "c.yaml"
    cfg.write_text("mapping:\n  enabled: false\n")
    with start_sim(tmp_path, speed=SPEED, extra_args=("--vehicle", "kinematic")) as sim:
        with start_companion(tmp_path, sim.api_url, speed=SPEED, config=cfg) as cp:
            c = client(cp, None)
            try:
                assert c.call("takeoff", {"alt_m": 3}, timeout_s=60)["accepted"]
                r = c.call("goto", {"north_m": 15, "east_m": 0, "down_m": -3}, timeout_s=60)
                assert r["accepted"], r
                wait_until(lambda: abs(c.status()["pose"]["north_m"] - 15) < 0.3, 200, "at 15 m north")
                pub = c.session.declare_publisher(f"{c.prefix}/teleop", congestion_control=zenoh.CongestionControl.DROP)
                t_end = time.monotonic() + 40.0
                while time.monotonic() < t_end:          # 10 Hz of "forward at 1 m/s"
                    pub.put(json.dumps({"vel_ned_m_s": [1.0, 0.0, 0.0], "yaw_rate_rad_s": 0.0}).encode())
                    time.sleep(0.1)
                pose = c.status()["pose"]
            finally:
                c.close()
            ev = events(cp)
    assert any(e["kind"] == "teleop_started" for e in ev)
    # wall_a's near face is at x = 19.8: the vehicle came close and stopped outside the clearance
    gap = 19.8 - pose["north_m"]
    assert clearance - 0.05 <= gap < clearance + 1.5, gap
    track = np.loadtxt(cp.run_dir / "track.csv", delimiter=",", skiprows=1)
    assert 19.8 - track[:, 1].max() >= clearance - 0.05


@pytest.mark.slow      # ~125 s: three supervised repairs in a row
def test_supervised_repairs_wait_for_the_operator_approved_vetoed_and_timed_out(tmp_path):
    """Supervised autonomy: three inspections whose first viewpoint cannot be reached (a closed cage); each
    alternative plan is proposed to the operator: the first is approved (it flies on), the second vetoed and the
    third left unanswered (both hold, paused, until resumed)."""
    from tests.conftest import CONFIGS
    from tests.test_executive_e2e import CAGE, read_events
    world = tmp_path / "cage_world.yaml"
    world.write_text((CONFIGS / "worlds" / "plant.yaml").read_text() + CAGE)
    tasks = "".join(f"  - {{task: Inspect, label: look{k}, object: gauge, dwell_s: 1, "
                    f"viewpoints: [[6, 0, -3], [6, {4.8 + 0.4 * k}, -3]]}}\n" for k in range(3))
    mission = tmp_path / "m.yaml"
    mission.write_text(f"name: supervised\nworld: {world}\n"
                       f"constraints: {{min_clearance_m: 0.6, planner_timeout_s: 1.0}}\n"
                       f"tasks:\n  - {{task: TakeOff, alt_m: 3}}\n{tasks}  - {{task: Land}}\n")
    cfg = tmp_path / "c.yaml"
    cfg.write_text("mapping:\n  enabled: false\n")
    proposals: list[dict] = []
    with start_sim(tmp_path, speed=SPEED, world=world, extra_args=("--vehicle", "kinematic")) as sim:
        with start_companion(tmp_path, sim.api_url, speed=SPEED, config=cfg, extra=("--world", str(world))) as cp:
            c = client(cp, None)
            try:
                c.session.declare_subscriber(f"{c.prefix}/executive/proposal",
                                             lambda smp: proposals.append(json.loads(smp.payload.to_bytes())))
                r = c.call("autonomy", {"level": "supervised"})
                assert r["accepted"] and r["executive_level"] == "supervised", r
                assert c.call("mission", {"yaml": mission.read_text()}, timeout_s=30)["accepted"]
                # look0: approve every repair; look1: veto the first, then approve; look2: let the first time
                # out, then approve.  A veto or a timeout leaves the mission paused until resumed.
                answered: set[int] = set()
                first = {"look1": "veto", "look2": "timeout"}
                deadline = time.monotonic() + 280
                while c.call("executive")["mission_status"] != "succeeded":
                    assert time.monotonic() < deadline, proposals[-3:]
                    for p in [p for p in proposals if p["decision"] == "open" and p["id"] not in answered]:
                        assert p["kind"] == "alternative" and "failed" in p["reason"], p
                        answered.add(p["id"])
                        how = first.pop(p.get("label"), "approve")
                        if how == "timeout":
                            wait_until(lambda p=p: any(q["id"] == p["id"] and q["decision"] == "timeout"
                                                       for q in proposals), 120, "the proposal to time out")
                        else:
                            assert c.call(how, {"proposal_id": p["id"]})["accepted"]
                        if how != "approve":
                            wait_until(lambda: c.call("executive")["paused"], 60, f"paused after {how}")
                            assert c.call("resume")["accepted"]
                    time.sleep(0.2)
                decided = [(p.get("label"), p["decision"]) for p in proposals if p["decision"] != "open"]
            finally:
                c.close()
            ev = read_events(cp.run_dir / "executive_events.jsonl")
    assert ("look1", "vetoed") in decided and ("look2", "timeout") in decided
    assert all(d == "approved" for label, d in decided if label == "look0")
    assert sum(1 for e in ev if e["kind"] == "task_done" and str(e.get("label", "")).startswith("look")) == 3
