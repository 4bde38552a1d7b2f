"""``asv companion`` (a process) flying a real PX4 SITL while the operator commands it with ``asv op`` (more
processes) and watches over a separate zenoh session: arm, takeoff, goto (offboard), hold, rtl (back over
home), land; then SIGTERM and a clean exit with the run folder."""

from __future__ import annotations

import json
import math
import time

import pytest

from tests.conftest import CONFIGS
from tests.px4fixture import px4  # noqa: F401  (fixture)
from tests.test_companion_process import operator_session, start_companion, wait_until
from tests.test_companion_sim import op

pytestmark = pytest.mark.px4


def test_operator_flies_px4_through_the_companion(px4, tmp_path):  # noqa: F811  (px4 fixture)
    # the settings for PX4's SIH (docs/px4.md): its EKF2 noise figures and the gains that keep e_max there
    with start_companion(tmp_path, px4.api_url, speed=1.0, vehicle_id="px4op",
                         config=CONFIGS / "px4_sih.yaml") as cp:
        with operator_session(cp.zenoh_endpoint) as s:
            tel: dict[str, dict] = {}
            s.declare_subscriber(f"asv/{cp.vehicle_id}/telemetry/*", lambda smp: tel.__setitem__(
                str(smp.key_expr).rsplit("/", 1)[-1], json.loads(smp.payload.to_bytes())))

            def mode():
                return tel.get("mode", {}).get("mode")

            def pose():
                p = tel.get("pose", {})
                return None if p.get("north_m") is None else (p["north_m"], p["east_m"], p["down_m"])

            def landed_disarmed():
                return (tel.get("landed", {}).get("landed_state") == "ON_GROUND"
                        and tel.get("armed", {}).get("armed") is False)

            wait_until(lambda: landed_disarmed() and pose() is not None and mode() == "AUTO.LOITER", 30,
                       "PX4 on the ground in the companion's telemetry")
            home = pose()

            rep = op(cp, "arm")
            assert rep["accepted"] is True, rep
            wait_until(lambda: tel.get("armed", {}).get("armed") is True, 10, "armed")

            rep = op(cp, "takeoff", "2.5")
            assert rep["accepted"] is True, rep
            # heights above the ground point: PX4's local origin is the EKF's, not the ground
            wait_until(lambda: pose() and abs(home[2] - pose()[2] - 2.5) < 0.3 and mode() == "AUTO.LOITER", 40,
                       "take-off to 2.5 m, then PX4 holds")

            target = (home[0] + 3.0, home[1] + 1.0, home[2] - 2.5)
            rep = op(cp, "goto", str(target[0]), str(target[1]), str(target[2]))
            assert rep["accepted"] is True, rep
            wait_until(lambda: mode() == "OFFBOARD", 5, "OFFBOARD for goto")
            wait_until(lambda: pose() and math.dist(pose(), target) < 0.5, 30, "goto target")

            rep = op(cp, "hold")
            assert rep["accepted"] is True, rep
            wait_until(lambda: mode() == "AUTO.LOITER", 5, "AUTO.LOITER on hold")
            here = pose()
            time.sleep(3.0)
            assert mode() == "AUTO.LOITER" and math.dist(pose(), here) < 0.6       # it holds there
            assert tel["link"]["offboard"] != "streaming"     # nothing streams into a mode that did not ask

            rep = op(cp, "rtl")
            assert rep["accepted"] is True, rep
            wait_until(lambda: mode() == "AUTO.RTL", 5, "AUTO.RTL")
            # closer than RTL_MIN_DIST (10 m): PX4 returns at its height and lands; land on the way home
            wait_until(lambda: pose() and math.hypot(pose()[0] - home[0], pose()[1] - home[1]) < 1.0, 30,
                       "back over home")
            rep = op(cp, "land")
            assert rep["accepted"] is True, rep
            wait_until(lambda: mode() == "AUTO.LAND", 5, "AUTO.LAND")
            wait_until(landed_disarmed, 60, "landed and disarmed")
            assert math.hypot(pose()[0] - home[0], pose()[1] - home[1]) < 1.0       # at home
    assert cp.proc.returncode == 0
    events = [json.loads(line) for line in (cp.run_dir / "events.jsonl").read_text().splitlines()]
    verbs = [(e["verb"], e["accepted"]) for e in events if e["kind"] == "operator_command"]
    goto_end = [e for e in events if e["kind"] == "operator_goto"]
    # the goto's end is told: arrived, or overtaken by the hold sent once it was within 0.5 m
    assert goto_end and (goto_end[0]["ok"] is True or "cancelled" in goto_end[0]["reason"]), goto_end
    for v in ("arm", "takeoff", "goto", "hold", "rtl", "land"):
        assert (v, True) in verbs, verbs
    assert not any(e["kind"] == "speed_mismatch" for e in events)
    assert (cp.run_dir / "mavlink.tlog").stat().st_size > 100_000
