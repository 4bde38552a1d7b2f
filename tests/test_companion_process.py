"""``asv companion`` as a process: config errors, ready line, zenoh telemetry and commands from a second
real zenoh session, bad operator input rejected, SIGTERM -> clean exit 0 and a run folder.
Here the autopilot is the in-test responder (mavlink_bridge.responder, a test double); flights of
``asv sim`` are in test_companion_sim.py.  ``start_companion`` is shared with those tests."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from contextlib import contextmanager
from pathlib import Path


from tests.conftest import ROOT, free_tcp_port, free_udp_port

READY = "asv companion: ready"


class CompanionProcess:
    def __init__(self, proc, stderr_path: Path, run_dir: Path, zenoh_endpoint: str, vehicle_id: str):
        self.proc, self.stderr_path, self.run_dir = proc, stderr_path, run_dir
        self.zenoh_endpoint, self.vehicle_id = zenoh_endpoint, vehicle_id

    def stderr_text(self) -> str:
        return self.stderr_path.read_text(errors="replace") if self.stderr_path.exists() else ""

    def stop(self, sig=signal.SIGTERM, timeout_s: float = 20.0) -> int:
        if self.proc.poll() is None:
            self.proc.send_signal(sig)
            try:
                self.proc.wait(timeout=timeout_s)
            except subprocess.TimeoutExpired:
                self.proc.kill()
                self.proc.wait(5)
                raise AssertionError("asv companion did not stop on SIGTERM:\n" + self.stderr_text()[-3000:]) from None
        return self.proc.returncode


@contextmanager
def start_companion(tmp_path: Path, autopilot_url: str, *, speed: float = 1.0, config: Path | None = None,
                    extra=(), vehicle_id: str = "t1", ready_timeout_s: float = 40.0):
    zport = free_tcp_port()
    ep = f"tcp/127.0.0.1:{zport}"
    run_dir = tmp_path / f"run-{vehicle_id}-{zport}"
    stderr_path = tmp_path / f"companion-{zport}.stderr"
    cmd = [sys.executable, "-m", "asv", "companion", "--autopilot", autopilot_url, "--speed", str(speed),
           "--run-dir", str(run_dir), "--vehicle-id", vehicle_id, "--zenoh-listen", ep, *extra]
    if config is not None:
        cmd += ["--config", str(config)]
    env = dict(os.environ, MAVLINK20="1", PYTHONUNBUFFERED="1")
    with open(stderr_path, "wb") as err:
        proc = subprocess.Popen(cmd, cwd=ROOT, stdout=subprocess.DEVNULL, stderr=err, env=env)
    cp = CompanionProcess(proc, stderr_path, run_dir, ep, vehicle_id)
    try:
        t0 = time.monotonic()
        while READY not in cp.stderr_text():
            if proc.poll() is not None:
                raise AssertionError(f"asv companion exited {proc.returncode}:\n{cp.stderr_text()[-3000:]}")
            if time.monotonic() - t0 > ready_timeout_s:
                raise AssertionError("asv companion not ready:\n" + cp.stderr_text()[-3000:])
            time.sleep(0.05)
        yield cp
    finally:
        if proc.poll() is None:
            proc.send_signal(signal.SIGTERM)
            try:
                proc.wait(20)
            except subprocess.TimeoutExpired:
                proc.kill()
                proc.wait(5)


@contextmanager
def operator_session(endpoint: str):
    """A second, independent zenoh peer (the operator's)."""
    from companion.zenoh_iface import zenoh_config
    import zenoh

    s = zenoh.open(zenoh_config("peer", connect=(endpoint,)))
    try:
        time.sleep(0.3)
        yield s
    finally:
        s.close()


def query(session, key: str, payload=None, timeout_s: float = 15.0) -> dict:
    from companion.zenoh_iface import query_json
    return query_json(session, key, payload, timeout_s=timeout_s)


def wait_until(pred, timeout_s: float, what: str):
    t0 = time.monotonic()
    while time.monotonic() - t0 < timeout_s:
        v = pred()
        if v:
            return v
        time.sleep(0.05)
    raise AssertionError(f"timed out waiting for {what}")


def test_bad_config_names_file_line_and_field(tmp_path):
    cfg = tmp_path / "bad.yaml"
    cfg.write_text("bridge:\n  deadman_s: 0.5\n  setpoint_rate_hz: 0.1\n")
    r = subprocess.run([sys.executable, "-m", "asv", "companion", "--config", str(cfg)], cwd=ROOT,
                       capture_output=True, text=True, timeout=60)
    assert r.returncode == 2
    assert f"{cfg}:3: bridge.setpoint_rate_hz" in r.stderr
    cfg.write_text("bridge:\n  autopilot_url: 'udp:14540'\n")
    r = subprocess.run([sys.executable, "-m", "asv", "companion", "--config", str(cfg)], cwd=ROOT,
                       capture_output=True, text=True, timeout=60)
    assert r.returncode == 2 and "bridge.autopilot_url" in r.stderr


def test_companion_telemetry_commands_bad_input_and_sigterm(tmp_path):
    from mavlink_bridge.responder import Responder
    from mavlink_bridge.tlog import read_tlog

    port = free_udp_port()
    with Responder(port, heartbeat_hz=2.0) as r:
        with start_companion(tmp_path, f"udpin://127.0.0.1:{port}") as cp:
            with operator_session(cp.zenoh_endpoint) as s:
                prefix = f"asv/{cp.vehicle_id}"
                seen: dict[str, dict] = {}
                sub = s.declare_subscriber(f"{prefix}/telemetry/*", lambda smp: seen.__setitem__(
                    str(smp.key_expr).rsplit("/", 1)[-1], json.loads(smp.payload.to_bytes())))
                zevents: list[dict] = []
                esub = s.declare_subscriber(f"{prefix}/events",
                                            lambda smp: zevents.append(json.loads(smp.payload.to_bytes())))
                wait_until(lambda: {"mode", "armed", "landed", "link", "pose"} <= set(seen), 20, "telemetry topics")
                assert seen["mode"]["mode"] == "AUTO.LOITER" and seen["link"]["ok"] is True

                # bad operator input: clear rejection, nothing reaches the vehicle
                n_cmds = len(r.log.commands)
                for verb, payload, word in [
                    ("goto", {"north_m": 1, "east_m": 2}, "missing field 'down_m'"),
                    ("goto", {"north_m": 1, "east_m": 2, "down_m": "high"}, "must be a number"),
                    ("goto", {"north_m": 1, "east_m": 2, "down_m": -3, "speed": 9}, "unknown field 'speed'"),
                    ("takeoff", {"alt_m": -4}, "below the minimum"),
                    ("goto", {"north_m": 1, "east_m": 2, "down_m": -3}, "not flying"),
                ]:
                    rep = query(s, f"{prefix}/cmd/{verb}", payload)
                    assert rep["accepted"] is False and word in rep["reason"], (verb, rep)
                for raw_payload, word in [(b"{not json", "not valid JSON"), (b"[1, 2, NaN]", "finite"),
                                          (b'{"north_m": 1, "east_m": 1e999, "down_m": -2}', "finite")]:
                    raw = list(s.get(f"{prefix}/cmd/goto", payload=raw_payload, timeout=10))
                    rep = json.loads(raw[0].ok.payload.to_bytes())
                    assert rep["accepted"] is False and word in rep["reason"], rep
                time.sleep(0.3)
                assert [c for c in r.log.commands[n_cmds:] if c[0] != 512] == []   # only REQUEST_MESSAGE(home)
                assert not r.armed

                # a vehicle that refuses, or never answers: the operator hears why
                from mavlink_bridge.responder import DENY, SILENT
                r.behaviour[400] = DENY                           # MAV_CMD_COMPONENT_ARM_DISARM
                rep = query(s, f"{prefix}/cmd/arm")
                assert rep["accepted"] is False and "DENIED" in rep["reason"] and rep["result"] == "DENIED"
                r.behaviour[400] = SILENT
                rep = query(s, f"{prefix}/cmd/arm")
                assert rep["accepted"] is False and "did not answer" in rep["reason"]
                del r.behaviour[400]
                rep = query(s, f"{prefix}/cmd/arm")
                assert rep["accepted"] is True and r.armed
                wait_until(lambda: seen.get("armed", {}).get("armed") is True, 10, "armed telemetry")
                wait_until(lambda: any(e["kind"] == "armed" for e in zevents), 10, "armed event on zenoh")
                assert any(e["kind"] == "operator_command" and e["verb"] == "arm" and e["accepted"] for e in zevents)
                esub.undeclare()
                status = query(s, f"{prefix}/status")
                assert status["accepted"] and status["armed"]["armed"] is True
                help_ = query(s, f"{prefix}/cmd/help")
                assert {"arm", "takeoff", "goto", "hold", "land", "rtl"} <= set(help_["verbs"])
                sub.undeclare()

            # asv op as a user runs it
            out = subprocess.run([sys.executable, "-m", "asv", "op", "--connect", cp.zenoh_endpoint, "--vehicle-id",
                                  cp.vehicle_id, "status", "--once"],
                                 cwd=ROOT, capture_output=True, text=True, timeout=60)
            assert out.returncode == 0, out.stderr
            assert json.loads(out.stdout)["mode"]["mode"] == "AUTO.LOITER"
            out = subprocess.run([sys.executable, "-m", "asv", "op", "--connect", cp.zenoh_endpoint, "--vehicle-id",
                                  cp.vehicle_id, "goto", "1", "2"],
                                 cwd=ROOT, capture_output=True, text=True, timeout=60)
            assert out.returncode == 2          # usage error: DOWN missing
            screen_path = tmp_path / "live.txt"
            with open(screen_path, "w") as screen_f:
                live = subprocess.Popen([sys.executable, "-m", "asv", "op", "--connect", cp.zenoh_endpoint,
                                         "--vehicle-id", cp.vehicle_id, "status"], cwd=ROOT, stdout=screen_f,
                                        stderr=subprocess.DEVNULL, env=dict(os.environ, PYTHONUNBUFFERED="1"))
                try:
                    wait_until(lambda: "armed True" in screen_path.read_text(), 30, "live status view")
                finally:
                    live.send_signal(signal.SIGINT)
                    live.wait(30)
            assert live.returncode == 0 and "mode AUTO.LOITER" in screen_path.read_text()
            assert cp.stop() == 0
        log = cp.stderr_text()
        assert '"msg": "exit"' in log
        events = [json.loads(ln) for ln in (cp.run_dir / "events.jsonl").read_text().splitlines()]
        kinds = [e["kind"] for e in events]
        assert "connected" in kinds and "operator_command" in kinds and kinds[-1] == "stopped"
        rejected = [e for e in events if e["kind"] == "operator_command" and not e["accepted"]]
        assert len(rejected) >= 7
        recs = list(read_tlog(cp.run_dir / "mavlink.tlog"))
        types = {rec.msg.get_type() for rec in recs}
        assert {"HEARTBEAT", "COMMAND_LONG", "COMMAND_ACK"} <= types
        ours = [rec for rec in recs if rec.msg.get_type() == "HEARTBEAT" and rec.msg.get_srcComponent() == 191]
        assert ours and ours[0].msg.type == 18           # MAV_TYPE_ONBOARD_CONTROLLER


def test_companion_signing_from_config(tmp_path):
    """Signing configured in the YAML (key file, persisted timestamp) against a signing responder."""
    from mavlink_bridge.responder import Responder
    from mavlink_bridge.signing import key_from_passphrase

    key = key_from_passphrase("fleet key")
    (tmp_path / "fleet.key").write_text(key.hex())
    (tmp_path / "fleet.key").chmod(0o600)
    cfg = tmp_path / "signed.yaml"
    cfg.write_text("bridge:\n  signing:\n    enabled: true\n    key_file: fleet.key\n    timestamp_file: sig.ts\n")
    port = free_udp_port()
    with Responder(port, signing_key=key) as r:
        with start_companion(tmp_path, f"udpin://127.0.0.1:{port}", config=cfg) as cp:
            with operator_session(cp.zenoh_endpoint) as s:
                rep = query(s, f"asv/{cp.vehicle_id}/cmd/arm")
                assert rep["accepted"] is True and r.armed and r.log.rejected == 0
            assert cp.stop(signal.SIGINT) == 0                     # Ctrl-C ends it as cleanly as SIGTERM
    assert int((cp.run_dir.parent / "sig.ts").read_text()) > 0
    cfg.write_text("bridge:\n  signing:\n    enabled: true\n    key_file: fleet.key\n    unsigned_whitelist: [NOPE]\n")
    r2 = subprocess.run([sys.executable, "-m", "asv", "companion", "--config", str(cfg), "--run-dir",
                         str(tmp_path / "r2"), "--no-zenoh", "--autopilot", f"udpin://127.0.0.1:{free_udp_port()}"],
                        cwd=ROOT, capture_output=True, text=True, timeout=60)
    assert r2.returncode == 2 and "NOPE" in r2.stderr
