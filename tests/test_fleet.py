"""The fleet (issue 17): ``asv router`` (zenoh's router mode), companions as its clients, ``asv op fleet``.

- the router's access control for a fleet, over real zenoh sessions: an unauthenticated or wrongly authenticated
  session cannot join; a vehicle cannot publish under another vehicle's keys; an operator reaches a vehicle's
  command only through her own ``@name`` key; a viewer reads status and presence;
- ``asv router`` refuses a non-loopback endpoint without authentication (exit 2, the reason);
- a router, companions each with its own ``asv sim`` (the kinematic stand-in, no camera) as the router's clients:
  ``asv op fleet`` lists every vehicle with its state.
"""

from __future__ import annotations

import json
import subprocess
import sys
import time
from pathlib import Path

import pytest

from tests.conftest import ROOT, free_tcp_port


def _client(ep: str, user: str | None = None, password: str | None = None):
    import zenoh

    from companion.zenoh_iface import zenoh_config
    c = zenoh_config("client", connect=(ep,))
    if user is not None:
        c.insert_json5("transport/auth/usrpwd", json.dumps({"user": user, "password": password}))
    return zenoh.open(c)


def _replies(session, key: str) -> list[bytes]:
    return [r.ok.payload.to_bytes() for r in session.get(key, timeout=2.0) if r.ok is not None]


def test_router_access_control_keeps_each_vehicle_and_user_to_its_own_keys(tmp_path):
    from asv.router import load_router_config, open_router, router_zenoh_entries
    from companion.fleet import discover
    (tmp_path / "users.txt").write_text("alice:pw-a\nbob:pw-b\nasv1:pw-1\nasv2:pw-2\n")
    (tmp_path / "users.txt").chmod(0o600)
    (tmp_path / "roles.yaml").write_text("users: {alice: operator, bob: viewer, asv1: vehicle, asv2: vehicle}\n")
    ep = f"tcp/127.0.0.1:{free_tcp_port()}"
    (tmp_path / "router.yaml").write_text(f"router:\n  listen: [\"{ep}\"]\nsecurity:\n  users_file: users.txt\n"
                                          "  roles_file: roles.yaml\n")
    cfg = load_router_config(tmp_path / "router.yaml")
    entries = router_zenoh_entries(cfg, listen=cfg.router.listen, connect=())
    assert entries["access_control"]["default_permission"] == "deny"
    router = open_router(entries)
    sessions = []
    try:
        v1 = _client(ep, "asv1", "pw-1")
        v2 = _client(ep, "asv2", "pw-2")
        alice = _client(ep, "alice", "pw-a")
        bob = _client(ep, "bob", "pw-b")
        sessions += [v1, v2, alice, bob]
        token = v1.liveliness().declare_token("asv/asv1/alive")
        v1.declare_queryable("asv/asv1/cmd/land/@alice", lambda q: q.reply(q.key_expr, b"landing for alice"))
        v1.declare_queryable("asv/asv1/cmd/land/@bob", lambda q: q.reply(q.key_expr, b"landing for bob"))
        v1.declare_queryable("asv/asv1/status", lambda q: q.reply(q.key_expr, b"asv1 status"))
        seen: list[str] = []
        traj: list[str] = []
        bob.declare_subscriber("asv/*/telemetry/**", lambda s: seen.append(str(s.key_expr)))
        v2.declare_subscriber("asv/*/executive/trajectory", lambda s: traj.append(str(s.key_expr)))
        time.sleep(1.0)
        for _ in range(3):
            v1.put("asv/asv1/telemetry/pose", b"{}")
            v1.put("asv/asv2/telemetry/pose", b"{}")            # asv1 pretending to be asv2
            v1.put("asv/asv1/executive/trajectory", b"{}")
            v1.put("asv/asv2/executive/trajectory", b"{}")
        time.sleep(0.5)
        assert seen and set(seen) == {"asv/asv1/telemetry/pose"}
        assert traj and set(traj) == {"asv/asv1/executive/trajectory"}     # vehicles share trajectories
        assert _replies(alice, "asv/asv1/cmd/land/@alice") == [b"landing for alice"]
        assert _replies(alice, "asv/asv1/cmd/land/@bob") == []             # nobody sends as somebody else
        assert _replies(bob, "asv/asv1/status") == [b"asv1 status"]
        assert discover(bob) == ["asv1"]
        import zenoh
        for user, pw in ((None, None), ("alice", "wrong")):
            with pytest.raises(zenoh.ZError, match="Unable to connect"):
                sessions.append(_client(ep, user, pw))
        token.undeclare()
    finally:
        for s in sessions:
            s.close()
        router.close()


def test_asv_router_refuses_the_network_without_authentication(tmp_path):
    r = subprocess.run([sys.executable, "-m", "asv", "router", "--listen", "tcp/0.0.0.0:7446"], cwd=ROOT,
                       capture_output=True, text=True, timeout=60)
    assert r.returncode == 2
    assert "not loopback" in r.stderr and "authentication" in r.stderr
    r = subprocess.run([sys.executable, "-m", "asv", "router", "--print-config"], cwd=ROOT,
                       capture_output=True, text=True, timeout=60)
    assert r.returncode == 0, r.stderr
    cfg = json.loads(r.stdout)
    assert cfg["mode"] == "router" and cfg["listen/endpoints"] == ["tcp/127.0.0.1:7446"]
    bad = tmp_path / "router.yaml"
    bad.write_text("router:\n  listen: [\"tcp/127.0.0.1\"]\n")
    r = subprocess.run([sys.executable, "-m", "asv", "router", "--config", str(bad)], cwd=ROOT,
                       capture_output=True, text=True, timeout=60)
    assert r.returncode == 2 and "router.listen" in r.stderr and "Traceback" not in r.stderr


def _op_fleet(ep: str, expect: int) -> list[dict]:
    r = subprocess.run([sys.executable, "-m", "asv", "op", "--connect", ep, "--timeout", "60", "fleet", "--json",
                        "--expect", str(expect)], cwd=ROOT, capture_output=True, text=True, timeout=120)
    assert r.returncode == 0, r.stdout + r.stderr
    return json.loads(r.stdout)


def _fleet(tmp_path: Path, n: int):
    from asv.fleet import Fleet, VehicleSpec, start_positions
    world = str(ROOT / "configs" / "worlds" / "open_field.yaml")
    specs = [VehicleSpec(f"asv{i + 1}", None, p) for i, p in enumerate(start_positions(n, 3.0))]
    return Fleet(tmp_path / "fleet", specs, world_path=world, speed=2.0)


def test_op_fleet_lists_a_vehicle_behind_the_router(tmp_path):
    with _fleet(tmp_path, 1) as fleet:
        fleet.wait_ready()
        t0 = time.monotonic()
        while True:      # the first status may come before the autopilot's landed state and battery have
            rows = _op_fleet(fleet.router_endpoint, 1)
            if (rows[0].get("landed_state") == "ON_GROUND" and rows[0].get("battery_remaining") is not None) \
                    or time.monotonic() - t0 > 30:
                break
            time.sleep(1.0)
    assert [r["vehicle_id"] for r in rows] == ["asv1"]
    r = rows[0]
    assert r["reachable"] and r["armed"] is False and r["landed_state"] == "ON_GROUND"
    assert r["position_ned_m"][0] == pytest.approx(0.0, abs=0.2)
    assert r["mission_status"] == "idle" and r["battery_remaining"] is not None


@pytest.mark.slow
def test_op_fleet_lists_three_vehicles_behind_the_router(tmp_path):
    with _fleet(tmp_path, 3) as fleet:
        fleet.wait_ready()
        rows = _op_fleet(fleet.router_endpoint, 3)
        r = subprocess.run([sys.executable, "-m", "asv", "op", "--connect", fleet.router_endpoint, "fleet"],
                           cwd=ROOT, capture_output=True, text=True, timeout=60)
    assert [x["vehicle_id"] for x in rows] == ["asv1", "asv2", "asv3"]
    assert all(x["reachable"] and x["mode"] for x in rows)
    # each at its own start position: a row along east, 3 m apart
    assert [round(x["position_ned_m"][1]) for x in rows] == [-3, 0, 3]
    assert "asv1" in r.stdout and "asv3" in r.stdout and "3 vehicles" in r.stdout


def _events(run_dir: Path) -> list[dict]:
    p = run_dir / "events.jsonl"
    return [json.loads(x) for x in p.read_text().splitlines()] if p.is_file() else []


@pytest.mark.slow
def test_three_vehicles_crossing_paths_keep_their_separation_and_finish(tmp_path):
    """Three crossing legs (configs/missions/fleet: they meet near (4, 0, -3) if nobody yields): with the fleet's
    deconfliction every mission succeeds and no pair comes closer than fleet.min_separation_m (2 m), measured by
    an observer of every pose through the router."""
    from asv.fleet import Fleet, plan_fleet
    specs, world = plan_fleet(3, ROOT / "configs" / "missions" / "fleet", None, 3.0)
    with Fleet(tmp_path / "fleet", specs, world_path=world, speed=2.0) as fleet:
        codes = fleet.wait(400)
    s = fleet.summary()
    assert codes == {"asv1": 0, "asv2": 0, "asv3": 0}, s
    assert s["missions_completed"] == 3
    assert s["separation_samples"] > 100
    assert s["min_separation_m"] >= 2.0, s
    holds = {m.spec.vehicle_id: [e for e in _events(m.folder / "run") if e["kind"] == "deconfliction_hold"]
             for m in fleet.members}
    assert holds["asv1"] == []                     # it has the right of way over everyone
    assert holds["asv2"] or holds["asv3"]          # the legs do cross: somebody had to wait


@pytest.mark.slow
def test_a_vehicle_killed_mid_mission_has_its_task_done_by_another(tmp_path):
    """The field survey (six points) auctioned among three vehicles; asv2 is killed (SIGKILL: no safe ending) once
    it has done its first point: its token disappears, its point not done is auctioned again and flown by another
    vehicle, and every point of the fleet mission is done."""
    import threading

    from asv.coordinator import load_fleet_mission
    from asv.fleet import Fleet, plan_vehicles, run_coordinated
    fm, world = load_fleet_mission(ROOT / "configs" / "fleet_missions" / "field_survey.yaml")
    fleet = Fleet(tmp_path / "fleet", plan_vehicles(3, world, 3.0), world_path=world, speed=3.0)
    killed = threading.Event()

    def killer(coord) -> None:
        def watch() -> None:
            t0 = time.monotonic()
            while time.monotonic() - t0 < 300:
                with coord.lock:
                    asv2_done = [i for i, vs in coord.done.items() if "asv2" in vs]
                if asv2_done:
                    fleet.kill("asv2")
                    killed.set()
                    return
                time.sleep(0.2)
        threading.Thread(target=watch, daemon=True).start()

    with fleet:
        rep = run_coordinated(fleet, fm, 500, on_start=killer)
    assert killed.is_set()
    assert rep.assignment["asv2"] == ["point centre near", "point centre far"]
    assert rep.lost == ["asv2"]
    assert rep.reassigned["asv2"] == {"point centre far": rep.reassigned["asv2"]["point centre far"]}
    taker = rep.reassigned["asv2"]["point centre far"]
    assert taker in ("asv1", "asv3")
    assert rep.all_done, rep.as_dict()
    assert rep.done_by["point centre near"] == ["asv2"]
    assert rep.done_by["point centre far"] == [taker]           # done once, by the vehicle it went to
    assert all(len(vs) == 1 for vs in rep.done_by.values())     # every task done once


@pytest.mark.slow
def test_a_companion_behind_an_authenticating_router_takes_each_users_role_from_the_router(tmp_path):
    """The deployment of configs/deploy/router.yaml + companion-fleet.yaml on loopback: the router authenticates
    everyone and keeps each user to her own keys; the companion (a client that logs in as its vehicle id and does
    not listen) reads the sender from the key and refuses a verb above her role; ``asv op fleet`` with a
    viewer's credentials lists it; a session without credentials cannot join."""
    from asv.fleet import start_router
    from asv.launchers.companion import READY_MARK
    from asv.launchers.sim import child_env, start_sim
    from companion.op_client import OpClient
    for name, text in (("users.txt", "alice:pw-a\nbob:pw-b\nasv1:pw-1\n"), ("asv1.cred", "asv1:pw-1\n"),
                       ("bob.cred", "bob:pw-b\n")):
        (tmp_path / name).write_text(text)
        (tmp_path / name).chmod(0o600)
    (tmp_path / "roles.yaml").write_text("users: {alice: operator, bob: viewer, asv1: vehicle}\n")
    (tmp_path / "router.yaml").write_text("security: {users_file: users.txt, roles_file: roles.yaml}\n")
    router, ep = start_router(tmp_path, config=str(tmp_path / "router.yaml"))
    comp = None
    try:
        (tmp_path / "companion.yaml").write_text(
            f"zenoh: {{mode: client, listen: [], connect: [\"{ep}\"]}}\n"
            "security: {credentials_file: asv1.cred, roles_file: roles.yaml}\nmapping: {enabled: false}\n")
        with start_sim(tmp_path / "sim", speed=2.0, extra_args=["--vehicle", "kinematic", "--no-force-sensor"]) as sim:
            log = tmp_path / "companion.log"
            with open(log, "wb") as f:
                comp = subprocess.Popen([sys.executable, "-m", "asv", "companion", "--config",
                                         str(tmp_path / "companion.yaml"), "--autopilot",
                                         f"udpin://127.0.0.1:{sim.api_port}", "--speed", "2", "--run-dir",
                                         str(tmp_path / "run"), "--vehicle-id", "asv1"],
                                        cwd=ROOT, stdout=f, stderr=f, env=child_env())
            t0 = time.monotonic()
            while READY_MARK not in log.read_text(errors="replace"):
                assert comp.poll() is None and time.monotonic() - t0 < 90, log.read_text()[-2000:]
                time.sleep(0.1)
            alice = OpClient.open((ep,), "asv1", ("alice", "pw-a"), timeout_s=20)
            bob = OpClient.open((ep,), "asv1", ("bob", "pw-b"), timeout_s=20)
            try:
                who = alice.call("who")
                assert who["accepted"] and who["user"] == "alice" and who["role"] == "operator", who
                assert bob.call("who")["role"] == "viewer"
                refused = bob.call("arm")
                assert not refused["accepted"] and "needs the operator role" in refused["reason"]
            finally:
                alice.close()
                bob.close()
            r = subprocess.run([sys.executable, "-m", "asv", "op", "--connect", ep, "--credentials",
                                str(tmp_path / "bob.cred"), "--timeout", "30", "fleet", "--json", "--expect", "1"],
                               cwd=ROOT, capture_output=True, text=True, timeout=90)
            assert r.returncode == 0, r.stdout + r.stderr
            assert [x["vehicle_id"] for x in json.loads(r.stdout)] == ["asv1"]
            r = subprocess.run([sys.executable, "-m", "asv", "op", "--connect", ep, "--timeout", "3", "who"],
                               cwd=ROOT, capture_output=True, text=True, timeout=60)
            assert r.returncode != 0
            comp.terminate()
            comp.wait(timeout=30)
        audit = [json.loads(x) for x in (tmp_path / "run" / "events.jsonl").read_text().splitlines()]
        cmds = [(e["sender"], e["verb"], e["accepted"]) for e in audit if e["kind"] == "operator_command"]
        assert ("alice", "who", True) in cmds and ("bob", "arm", False) in cmds
    finally:
        if comp is not None and comp.poll() is None:
            comp.kill()
        router.terminate()
        router.wait(timeout=20)


def test_the_ports_a_launcher_hands_out_never_repeat():
    from asv.launchers.ports import free_tcp_port, free_udp_port, free_udp_ports
    tcp = [free_tcp_port() for _ in range(150)]
    udp = [free_udp_port() for _ in range(150)] + free_udp_ports(20)
    assert len(set(tcp)) == len(tcp) and len(set(udp)) == len(udp)
