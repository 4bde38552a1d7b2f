"""Vehicle faults end to end: ``asv sim`` and ``asv companion`` as processes (real UDP, real zenoh), the
companion flying a short mission, a fault injected into the sim (live with PX4's MAV_CMD_INJECT_FAILURE
on the sim's GCS link, or from a fault script); the executive reacts through the plan library's reactions
(docs/faults.md has the table):

- low battery: ``reaction battery_low_return``, the vehicle flies home and lands, the mission ends failed
  with the reason (CI);
- position lost: the sim descends by itself (PX4's Descend), ``reaction position_lost_land``, landed;
- telemetry stale for 5 s: ``reaction telemetry_stale_hold`` (the vehicle holds), then the mission goes on
  and succeeds;
- telemetry stale for good: hold, then ``reaction telemetry_lost_land`` after 10 s;
- a weak motor and a gust during the mission: the companion's track and whatever reaction they caused.
"""

from __future__ import annotations

import json
import math
import os
import subprocess
import sys
import time
from pathlib import Path

import pytest

from tests.conftest import CONFIGS, ROOT, free_tcp_port
from tests.simproc import MavClient, start_sim

pytestmark = pytest.mark.scenario

SPEED = 4.0
INJECT = 420
MISSION = f"""name: fault_leg
world: {CONFIGS / 'worlds' / 'plant.yaml'}
tasks:
  - {{task: TakeOff, label: up, alt_m: 3}}
  - {{task: MoveTo, label: out, pos: [6, 8, -3]}}
  - {{task: MoveTo, label: back, pos: [0, 0, -3]}}
  - {{task: Land, label: down}}
"""


def _env() -> dict:
    e = dict(os.environ, MAVLINK20="1", PYTHONUNBUFFERED="1")
    e["PYTHONPATH"] = str(ROOT) + (os.pathsep + e["PYTHONPATH"] if e.get("PYTHONPATH") else "")
    return e


def _events(path: Path) -> list[dict]:
    out = []
    if path.is_file():
        for line in path.read_text().splitlines():
            try:
                out.append(json.loads(line))
            except ValueError:
                pass
    return out


def _wait(path: Path, pred, timeout_s: float, proc) -> dict:
    end = time.monotonic() + timeout_s
    while time.monotonic() < end:
        for e in _events(path):
            if pred(e):
                return e
        if proc.poll() is not None:
            raise AssertionError(f"companion ended (rc {proc.returncode}); events: {_events(path)[-6:]}")
        time.sleep(0.1)
    raise AssertionError(f"event not seen in {timeout_s} s; last events: {_events(path)[-6:]}")


class Flight:
    """The sim (SYS_FAILURE_EN 1), a GCS client on its GCS link, the companion flying MISSION."""

    def __init__(self, tmp_path: Path, sim_args=(), mission: str = MISSION):
        self.tmp = tmp_path
        self.sim_cm = start_sim(tmp_path / "sim", speed=SPEED, extra_args=["--param", "SYS_FAILURE_EN=1",
                                                                           *sim_args])
        self.sim = self.sim_cm.__enter__()
        self.gcs = MavClient(self.sim.gcs_port)
        m = tmp_path / "m.yaml"
        m.write_text(mission)
        self.run = tmp_path / "run"
        self.log = tmp_path / "companion.log"
        cmd = [sys.executable, "-m", "asv", "companion", "--autopilot", self.sim.api_url, "--speed", str(SPEED),
               "--run-dir", str(self.run), "--zenoh-listen", f"tcp/127.0.0.1:{free_tcp_port()}",
               "--zenoh-connect", self.sim.zenoh_endpoint, "--mission", str(m), "--on-mission-end", "exit"]
        with open(self.log, "wb") as fh:
            self.proc = subprocess.Popen(cmd, cwd=ROOT, env=_env(), stdout=fh, stderr=fh)
        self.ev = self.run / "executive_events.jsonl"

    def wait(self, pred, timeout_s: float = 90.0) -> dict:
        return _wait(self.ev, pred, timeout_s, self.proc)

    def on_the_out_leg(self) -> None:
        """The out leg is flying: its task started and the sim is in OFFBOARD (streaming), then 1 s more.
        (A fault while the leg's primitive is still starting is another case than the one tested here.)"""
        self.wait(_out_leg)
        self.gcs.wait_mode("OFFBOARD", timeout_s=60)
        time.sleep(1.0)

    def inject(self, unit, ftype, instance=0, p4=0.0, p5=0.0) -> None:
        assert self.gcs.command(INJECT, unit, ftype, instance, p4, p5) == 0

    def finish(self, timeout_s: float = 120.0) -> int:
        try:
            return self.proc.wait(timeout=timeout_s)
        except subprocess.TimeoutExpired:
            raise AssertionError("companion did not end; events: " + str(_events(self.ev)[-6:])) from None

    def close(self) -> None:
        if self.proc.poll() is None:
            self.proc.kill()
            self.proc.wait(10)
        self.gcs.close()
        self.sim_cm.__exit__(None, None, None)

    def reactions(self) -> list[dict]:
        return [e for e in _events(self.ev) if e["kind"] == "reaction"]

    def landed(self) -> bool:
        """On the ground now (fresh messages only: the client's socket buffer holds old ones)."""
        try:
            self.gcs.wait("EXTENDED_SYS_STATE", lambda m: m.landed_state == 1, timeout_s=15, fresh=True)
        except AssertionError:
            return False
        return True


def _out_leg(e) -> bool:
    return e["kind"] == "task_started" and e.get("label") == "out"


def test_low_battery_returns_home_and_lands(tmp_path):
    f = Flight(tmp_path)
    try:
        f.on_the_out_leg()
        f.inject(100, 4, 0, 0.12)           # battery WRONG: 12 % left (below the companion's 20 %)
        r = f.wait(lambda e: e["kind"] == "reaction")
        assert r["reaction"] == "battery_low_return" and r["reason"] == "battery low"
        assert r["beliefs"]["battery_low"] is True
        rc = f.finish()
        assert rc != 0                                       # the mission did not succeed: it was ended
        ev = _events(f.ev)
        failed = [e for e in ev if e["kind"] == "mission_failed"]
        assert failed and "battery low" in failed[0]["reason"]
        assert not [e for e in ev if e["kind"] == "task_started" and e.get("label") == "back"]
        prims = [e["primitive"] for e in ev if e["kind"] == "action_done"]
        assert prims[-2:] == ["FlyLinearTo", "Land"]        # home, then down
        assert f.landed()
        p = f.gcs.wait("LOCAL_POSITION_NED", timeout_s=10, fresh=True)
        assert math.hypot(p.x, p.y) < 1.5                   # landed at home
    finally:
        f.close()


@pytest.mark.slow
def test_gps_loss_the_sim_descends_and_the_companion_lands_without_resuming(tmp_path):
    f = Flight(tmp_path)
    try:
        f.on_the_out_leg()
        f.inject(4, 1)                       # GPS off
        f.gcs.wait_mode("AUTO.LAND", timeout_s=10)          # PX4's Descend without a position
        r = f.wait(lambda e: e["kind"] == "reaction")
        assert r["reaction"] == "position_lost_land" and r["reason"] == "position estimate lost"
        f.finish()
        ev = _events(f.ev)
        assert any(e["kind"] == "mission_failed" and "position estimate lost" in e["reason"] for e in ev)
        assert not [e for e in ev if e["kind"] == "task_started" and e.get("label") == "back"]
        assert f.landed()
    finally:
        f.close()


@pytest.mark.slow
def test_stale_telemetry_holds_then_the_mission_goes_on(tmp_path):
    f = Flight(tmp_path)
    try:
        f.on_the_out_leg()
        # MAVLink signal OFF for 20 s of sim time (5 s wall: past the 1.5 s stale timeout, short of the 10 s
        # after which the companion lands): the streams stop, heartbeats go on
        f.inject(105, 1, 0, 0.0, 5.0 * SPEED)
        r = f.wait(lambda e: e["kind"] == "reaction")
        assert r["reaction"] == "telemetry_stale_hold" and r["mission_policy"] == "suspend"
        f.wait(lambda e: e["kind"] == "goal_resumed")
        rc = f.finish(200)
        ev = _events(f.ev)
        assert rc == 0, ev[-6:]
        assert [e["reaction"] for e in ev if e["kind"] == "reaction"] == ["telemetry_stale_hold"]
        assert any(e["kind"] == "mission_succeeded" for e in ev)
    finally:
        f.close()


@pytest.mark.slow
def test_telemetry_stale_for_good_holds_then_lands(tmp_path):
    f = Flight(tmp_path)
    try:
        f.on_the_out_leg()
        f.inject(105, 1)                     # until OK
        f.wait(lambda e: e["kind"] == "reaction" and e["reaction"] == "telemetry_stale_hold")
        r = f.wait(lambda e: e["kind"] == "reaction" and e["reaction"] == "telemetry_lost_land", 60)
        assert r["reason"] == "telemetry stale for 10 s"
        f.gcs.wait_mode("AUTO.LAND", timeout_s=30)           # the companion's Land reached the autopilot
        f.inject(105, 0)                     # back: the companion sees the landing end
        f.finish(120)
        assert f.landed()
    finally:
        f.close()


@pytest.mark.slow
def test_weak_motor_and_gust_during_the_mission(tmp_path):
    """A rotor at 75 % (injected on the out leg) and a 7 m/s cross gust (from a script, while flying): the
    vehicle stays up and the companion either finishes (tracking held) or reacts with
    tracking_degraded_return; either way it lands and says so.  (At 55 % this airframe cannot take off.)"""
    script = tmp_path / "faults.yaml"
    script.write_text("faults:\n  - {at_s: 60, fault: gust, speed_m_s: 7, direction_deg: 90, duration_s: 16, "
                      "ramp_s: 2}\n")
    f = Flight(tmp_path, sim_args=["--faults", str(script)])
    try:
        f.on_the_out_leg()
        f.inject(101, 4, 2, 0.75)           # motor 2 WRONG: 75 % of its thrust
        f.finish(300)
        ev = _events(f.ev)
        ended = [e for e in ev if e["kind"] in ("mission_succeeded", "mission_failed")]
        assert ended, ev[-6:]
        reacts = [e["reaction"] for e in ev if e["kind"] == "reaction"]
        assert set(reacts) <= {"tracking_degraded_return"}
        if ended[0]["kind"] == "mission_failed":
            assert reacts == ["tracking_degraded_return"], ev[-8:]
        assert f.landed()
        assert "Fault injected: weak_motor" in f.sim.stderr_text()
    finally:
        f.close()


@pytest.mark.slow
def test_a_sim_reboot_under_the_flying_companion_is_noticed_and_nothing_resumes(tmp_path):
    """The autopilot goes away mid-leg and a new one starts on the same port (a reboot: on the ground, its
    clock from zero): the bridge reports autopilot_rebooted, the executive ends the mission
    (autopilot_rebooted_end) instead of resuming the held leg, and the new autopilot is never armed."""
    f = Flight(tmp_path)
    try:
        f.on_the_out_leg()
        api = f.sim.api_port
        f.gcs.close()
        f.sim_cm.__exit__(None, None, None)
        time.sleep(1.0)
        f.sim_cm = start_sim(tmp_path / "sim2", speed=SPEED, extra_args=["--api-port", str(api)])
        f.sim = f.sim_cm.__enter__()
        f.gcs = MavClient(f.sim.gcs_port)
        r = f.wait(lambda e: e["kind"] == "reaction" and e["reaction"] == "autopilot_rebooted_end", 120)
        assert r["reason"] == "autopilot rebooted"
        f.finish(120)
        ev = _events(f.ev)
        assert not [e for e in ev if e["kind"] == "goal_resumed"]
        assert not [e for e in ev if e["kind"] == "task_started" and e.get("label") == "back"]
        assert any(e["kind"] == "mission_failed" and "autopilot rebooted" in e["reason"] for e in ev)
        bridge = _events(f.run / "events.jsonl")
        assert any(e["kind"] == "autopilot_rebooted" for e in bridge)
        f.gcs.pump(1.0)
        assert not [hb for _, hb in f.gcs.hb_log if hb.base_mode & 128]        # never armed again
    finally:
        f.close()
