"""The shipped contact mission (configs/missions/contact_inspection.yaml) flown by ``asv companion`` against
``asv sim`` (both processes; the force sensor's readings reach the companion over zenoh): take off, approach
wall_a, dock and hold 5 N for 10 s, undock, contact-scan wall_a (two rows of 1 m: dock, slide, undock each),
return and land, with no collision counted."""

from __future__ import annotations

import json
import os
import time

import pytest

from tests.conftest import CONFIGS
from tests.simproc import start_sim
from tests.test_companion_process import start_companion

SPEED = float(os.environ.get("ASV_TEST_SIM_SPEED", "4"))


def _events(run_dir):
    out = []
    for name in ("events.jsonl", "executive_events.jsonl"):
        p = run_dir / name
        if p.exists():
            out += [json.loads(line) for line in p.read_text().splitlines() if line.strip()]
    return out


@pytest.mark.slow      # 140-300 s; the docking itself runs in CI (test_contact_sim), the slide in test_wallslide
@pytest.mark.scenario
def test_contact_inspection_mission_docks_holds_undocks_and_lands(tmp_path):
    mission = CONFIGS / "missions" / "contact_inspection.yaml"
    with start_sim(tmp_path, speed=SPEED) as sim:
        with start_companion(tmp_path, sim.api_url, speed=SPEED,
                             extra=["--mission", str(mission), "--zenoh-connect", sim.zenoh_endpoint],
                             vehicle_id="asv1") as cp:
            t0 = time.monotonic()
            done = None
            while time.monotonic() - t0 < 600:
                ev = _events(cp.run_dir)
                done = next((e for e in ev if e.get("kind") in ("mission_succeeded", "mission_failed")), None)
                if done is not None:
                    break
                time.sleep(1.0)
            ev = _events(cp.run_dir)
            assert done is not None, cp.stderr_text()[-3000:]
            log = cp.stderr_text()
            assert done["kind"] == "mission_succeeded", (done, [e for e in ev if "fail" in e.get("kind", "")][:5],
                                                         cp.stderr_text()[-3000:])
        text = sim.stderr_text()
    assert "collision #" not in text, text[-2000:]
    # the contact loop's own record (companion log): contact, force held, docked, released, back at the standoff
    for kind in ("contact", "holding", "docked", "released", "standoff"):
        assert f"contact: {kind}" in log, log[-3000:]
    started = [e.get("primitive") for e in ev if e.get("kind") == "action_started"]
    assert "Docking" in started and "UnDocking" in started and "ContactScanPass" in started
    # the contact scan: two rows, each docked, slid 1 m and undocked
    assert log.count("contact: slide {") == 2 and log.count("contact: slid {") == 2, log[-3000:]
    assert log.count("contact: docked") == 3 and log.count("contact: standoff") == 3, log[-3000:]
