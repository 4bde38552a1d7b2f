"""``asv companion`` (a process) flying ``asv sim`` (a process) while an operator, in a third process
(``asv op``) and a separate zenoh session, watches telemetry and commands: takeoff, goto, land; then
SIGTERM in flight -> the safe ending lands the vehicle and the daemon exits 0."""

from __future__ import annotations

import json
import math
import os
import subprocess
import sys
import time

import pytest

from tests.conftest import ROOT
from tests.simproc import start_sim
from tests.test_companion_process import operator_session, start_companion, wait_until

SPEED = 4.0


def op(cp, *args, timeout_s=60) -> dict:
    r = subprocess.run([sys.executable, "-m", "asv", "op", "--connect", cp.zenoh_endpoint, "--vehicle-id",
                        cp.vehicle_id, *args], cwd=ROOT, capture_output=True, text=True, timeout=timeout_s,
                       env=dict(os.environ, MAVLINK20="1"))
    assert r.stdout.strip(), r.stderr
    return json.loads(r.stdout)


@pytest.mark.scenario
def test_operator_flies_sim_through_companion_then_sigterm_lands(tmp_path):
    from pymavlink import mavutil

    with start_sim(tmp_path, speed=SPEED) as sim:
        with start_companion(tmp_path, sim.api_url, speed=SPEED) as cp:
            with operator_session(cp.zenoh_endpoint) as s:
                tel: dict[str, dict] = {}
                s.declare_subscriber(f"asv/{cp.vehicle_id}/telemetry/*", lambda smp: tel.__setitem__(
                    str(smp.key_expr).rsplit("/", 1)[-1], json.loads(smp.payload.to_bytes())))
                wait_until(lambda: tel.get("landed", {}).get("landed_state") == "ON_GROUND", 30, "on ground")

                rep = op(cp, "goto", "1", "1", "-2")
                assert rep["accepted"] is False and "not flying" in rep["reason"]
                rep = op(cp, "takeoff", "3")
                assert rep["accepted"] is True, rep
                wait_until(lambda: (tel.get("pose", {}).get("down_m") or 0) < -2.6, 60, "takeoff altitude")
                rep = op(cp, "goto", "2", "1", "-3", "0.5")
                assert rep["accepted"] is True, rep

                def near(tol_m=0.3):
                    p = tel.get("pose", {})
                    return (p.get("north_m") is not None
                            and math.dist((p["north_m"], p["east_m"], p["down_m"]), (2, 1, -3)) < tol_m
                            and tel["mode"]["mode"] == "OFFBOARD")

                wait_until(near, 60, "goto target")
                rep = op(cp, "goto", "2", "1", "-300")        # bad input in flight: refused, vehicle stays
                assert rep["accepted"] is False and "maximum" in rep["reason"]
                time.sleep(1.0)
                assert near(0.5), (tel.get("pose"), tel.get("mode"), tel.get("link"),
                                   (cp.run_dir / "events.jsonl").read_text()[-2000:])
                rep = op(cp, "land")
                assert rep["accepted"] is True
                wait_until(lambda: tel.get("landed", {}).get("landed_state") == "ON_GROUND"
                           and tel.get("armed", {}).get("armed") is False, 90, "landed and disarmed")
                assert tel["link"]["ok"] is True and tel["link"]["offboard"] != "streaming"

                # take off again and stop the daemon in flight: the configured safe ending (land) happens
                assert op(cp, "takeoff", "1.5")["accepted"] is True
                wait_until(lambda: (tel.get("pose", {}).get("down_m") or 0) < -1.2, 60, "second takeoff")
            gcs = mavutil.mavlink_connection(f"udpin:127.0.0.1:{sim.gcs_port}", source_system=250)
            try:
                assert cp.stop() == 0
                modes = set()
                t0 = time.monotonic()
                landed = False
                while time.monotonic() - t0 < 60 and not landed:
                    m = gcs.recv_match(type=["HEARTBEAT", "EXTENDED_SYS_STATE"], blocking=True, timeout=1)
                    if m is None or m.get_srcComponent() != 1:
                        continue
                    if m.get_type() == "HEARTBEAT":
                        modes.add(mavutil.mode_string_v10(m))
                    elif m.landed_state == 1:
                        landed = True
                assert landed, modes
            finally:
                gcs.close()
        events = [json.loads(ln) for ln in (cp.run_dir / "events.jsonl").read_text().splitlines()]
        ending = [e for e in events if e["kind"] == "safe_ending"]
        assert ending and ending[0]["action"] == "land" and ending[0]["ok"] is True
        assert not any(e["kind"] == "speed_mismatch" for e in events)      # same --speed on both sides
        verbs = [(e["verb"], e["accepted"]) for e in events if e["kind"] == "operator_command"]
        assert ("takeoff", True) in verbs and ("goto", True) in verbs and ("land", True) in verbs
        assert (cp.run_dir / "mavlink.tlog").stat().st_size > 10_000


@pytest.mark.scenario
def test_speed_mismatch_between_vehicle_and_companion_is_reported(tmp_path):
    with start_sim(tmp_path, speed=3.0, extra_args=("--vehicle", "kinematic")) as sim:
        with start_companion(tmp_path, sim.api_url, speed=1.0) as cp:
            def mismatch():
                p = cp.run_dir / "events.jsonl"
                if not p.exists():
                    return None
                evs = [json.loads(ln) for ln in p.read_text().splitlines()]
                return [e for e in evs if e["kind"] == "speed_mismatch"]

            found = wait_until(mismatch, 30, "speed_mismatch event")
            assert found[0]["vehicle_time_rate"] == pytest.approx(3.0, rel=0.3)
            assert cp.stop() == 0
    r = subprocess.run([sys.executable, "-m", "asv", "companion", "--vehicle-id", "a/b"], cwd=ROOT,
                       capture_output=True, text=True, timeout=60)
    assert r.returncode == 2 and "companion.vehicle_id" in r.stderr


@pytest.mark.scenario
def test_takeoff_after_landing_in_offboard(tmp_path):
    """PX4 (and asv sim) stay in OFFBOARD after landing in it and refuse to arm; the operator's takeoff
    verb leaves OFFBOARD first, so the operator is not stuck."""
    import asyncio

    from companion.clock import ScaledClock
    from companion.config import load_config
    from companion.operator import Operator, VehicleVerbs
    from asv_common.setpoint import TrajectorySetpoint
    from mavlink_bridge import CommandError, System
    from mavlink_bridge.types import LandedState

    async def main(sim):
        clock = ScaledClock(SPEED)
        s = await System.connect(sim.api_url, clock=clock, timeout_s=30)
        op = Operator(None, clock=clock)
        VehicleVerbs(op, s, load_config(None).operator, clock=clock)
        try:
            await s.wait_for(lambda st: st.health.all_ok and st.landed_state == LandedState.ON_GROUND, 30)
            assert (await op.handle("takeoff", {"alt_m": 2})).accepted
            await s.wait_for(lambda st: st.position_ned_m is not None and st.position_ned_m[2] < -1.7, 60)
            down = TrajectorySetpoint(0.0, velocity_ned_m_s=(0, 0, 0.6))
            s.offboard.feed(down)

            async def producer():
                while True:
                    s.offboard.feed(down)
                    await clock.sleep(0.05)

            prod = asyncio.ensure_future(producer())
            await s.offboard.start()
            await s.wait_for(lambda st: not st.armed, 60)          # landed in OFFBOARD, auto-disarmed
            prod.cancel()
            await s.offboard.stop()
            assert s.state.mode == "OFFBOARD"
            with pytest.raises(CommandError, match="TEMPORARILY_REJECTED"):
                await s.action.arm()
            rep = await op.handle("takeoff", {"alt_m": 2})
            assert rep.accepted, rep
            await s.wait_for(lambda st: st.position_ned_m is not None and st.position_ned_m[2] < -1.7, 60)
            assert (await op.handle("land", {})).accepted
            await s.wait_for(lambda st: st.landed_state == LandedState.ON_GROUND, 60)
        finally:
            await s.close()

    with start_sim(tmp_path, speed=SPEED, extra_args=("--vehicle", "kinematic")) as sim:
        asyncio.run(asyncio.wait_for(main(sim), 150))
