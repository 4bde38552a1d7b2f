"""Surprises flown through the whole stack (issue 13): ``asv demo --world W --mission M`` with the camera on, against
``asv sim`` as a process.  The worlds script objects the prior map never holds (asv_common/world.py: a pillar that
appears in the path, a box that slides into it); only the stereo camera shows them.

What a user relies on: the vehicle never touches them (the sim counts any touch of its body, at any speed, and
announces it; the report shows the count), the path monitor decides by time to collision (Brake / Escape /
Replan, with the numbers in its events), and the mission still ends at the goal.  Each flight takes 3-6 min
of wall time: marked ``slow`` (the in-process parts are tested in test_world, test_sim_camera and
test_sim_vehicle).
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from tests.conftest import ROOT

pytestmark = [pytest.mark.scenario, pytest.mark.slow]

# 2x, not the demo's 4x: on a loaded machine asv sim drops simulated time at 4x (40 s dropped in a 150 s flight
# was seen with four test sessions on two cores) and the jumps fail the flight on tracking error
SPEED = 2.0
HEAD = """name: surprise
origin: {lat_deg: 47.397742, lon_deg: 8.545594, alt_m: 488.0}
bounds_ned_m: {min: [-6, -12, -10], max: [32, 12, 0]}
objects:
"""
MISSION = """name: surprise_crossing
world: world.yaml
constraints: {min_clearance_m: 0.6}
tasks:
  - {task: TakeOff, alt_m: 1.5}
  - {task: MoveTo, label: far goal, pos: [GOAL, 0, -1.5, 0.0]}
  - {task: Land}
"""


def fly(tmp_path: Path, objects: str, goal_n: float) -> tuple[Path, dict, list[dict]]:
    (tmp_path / "world.yaml").write_text(HEAD + objects)
    (tmp_path / "mission.yaml").write_text(MISSION.replace("GOAL", f"{goal_n:g}"))
    out = tmp_path / "run"
    env = dict(os.environ, MAVLINK20="1", PYTHONUNBUFFERED="1")
    env["PYTHONPATH"] = str(ROOT) + (os.pathsep + env["PYTHONPATH"] if env.get("PYTHONPATH") else "")
    r = subprocess.run([sys.executable, "-m", "asv", "demo", "--speed", str(SPEED), "--quiet",
                        "--world", str(tmp_path / "world.yaml"), "--mission", str(tmp_path / "mission.yaml"),
                        "--out", str(out)], cwd=ROOT, env=env, capture_output=True, text=True, timeout=1500)
    assert r.returncode == 0, r.stdout[-3000:] + r.stderr[-3000:]
    s = json.loads((out / "summary.json").read_text())
    events = [json.loads(x) for x in (out / "events.jsonl").read_text().splitlines() if x.strip()]
    return out, s, events


def never_touched(out: Path, s: dict, name: str) -> None:
    """No collision and no touch, counted by the sim and shown in the report; the track never came within the
    body radius of the scripted object where it was at each instant (script clock: from the take-off)."""
    from asv_common.world import load_world
    from companion.report import script_times_s
    assert s["collisions"] == 0 and s["touches"] == 0
    assert "collisions 0, touches 0" in (out / "sim.stderr").read_text()
    world = load_world(out / "world.yaml")
    track = np.loadtxt(out / "track.csv", delimiter=",", skiprows=1, ndmin=2)
    script_t = script_times_s(track[:, 0], track[:, 1:])
    d = [world.at(t).object(name).signed_distance_m(p.reshape(1, 3))[0]
         for t, p in zip(script_t, track[:, 1:]) if t >= world.object(name).appears_at_s]
    assert d and min(d) > 0.3, min(d)


@pytest.mark.timeout(1800)
def test_a_pillar_that_appears_in_the_path_is_seen_and_flown_around_never_hit(tmp_path):
    out, s, events = fly(tmp_path, "  - {name: pillar, type: cylinder, center_ned_m: [13, 0, -4], radius_m: 0.4, "
                                   "height_m: 8.0, appears_at_s: 12}\n", 26.0)
    assert s["succeeded"] and [t["status"] for t in s["tasks"]] == ["done"] * 3
    track = np.loadtxt(out / "track.csv", delimiter=",", skiprows=1, ndmin=2)
    assert track[:, 1].max() > 25.0                        # it got past the pillar to the goal
    never_touched(out, s, "pillar")
    appeared = next(float(x.split("vehicle time ")[1].split(" s")[0]) for x in
                    (out / "sim.stderr").read_text().splitlines() if "pillar appears" in x)
    # the straight line was planned before the pillar existed: it was seen, and the monitor acted on it
    acted = [e for e in events if e["kind"].startswith("monitor_") and e["time_s"] > appeared - 1.0]
    assert acted and all("t_c_s" in e for e in acted)


@pytest.mark.timeout(1800)
def test_a_panel_that_moves_into_the_path_is_decided_on_by_time_to_collision(tmp_path):
    """A 3 m wide panel slides south down the flight line toward the vehicle (0.5 m/s for 18 s) and stops between
    it and the goal: the path monitor sees the path blocked by it and decides by time to collision (Brake if
    t_c < t_b, Escape if t_c < t_e, else Replan, with the numbers in the event), the decision is carried out
    (a replan or an escape), the panel is never touched and the vehicle gets round it to the goal."""
    from asv_common.world import load_world
    from companion.report import script_times_s
    out, s, events = fly(tmp_path, "  - {name: panel, type: box, center_ned_m: [20, 0, -3], size_m: [0.6, 3.0, 6.0], "
                                   "velocity_ned_m_s: [-0.5, 0, 0], moves_at_s: 8, moves_for_s: 18}\n", 18.0)
    assert s["succeeded"]
    never_touched(out, s, "panel")
    decisions = [e for e in events if e["kind"] in ("monitor_brake", "monitor_escape", "monitor_replan")]
    assert decisions, [e["kind"] for e in events]
    for d in decisions:            # the seed's rule, with the numbers that decided it
        want = "monitor_brake" if d["t_c_s"] < d["t_b_s"] else "monitor_escape" if d["t_c_s"] < d["t_e_s"] \
            else "monitor_replan"
        assert d["kind"] == want, d
    # at least one decision was about the panel: its predicted collision point lies on the panel where it was
    world = load_world(out / "world.yaml")
    track = np.loadtxt(out / "track.csv", delimiter=",", skiprows=1, ndmin=2)
    script = script_times_s(track[:, 0], track[:, 1:])
    t0 = float(track[-1, 0] - script[-1])
    near = [d for d in decisions if d.get("collision_ned_m") is not None and
            world.at(max(0.0, d["time_s"] - t0)).object("panel").signed_distance_m(
                np.asarray(d["collision_ned_m"]).reshape(1, 3))[0] < 1.0]
    assert near, decisions
    # each decision about it was carried out: a replan or an escape follows it
    kinds = [e["kind"] for e in events if e["kind"] in ("monitor_brake", "monitor_escape", "monitor_replan",
                                                         "escape", "replan")]
    assert any(k in ("replan", "escape") for k in kinds[kinds.index(near[0]["kind"]):])
