"""Inspection coverage (companion/coverage.py) against figures worked out by hand, and the report's new parts
(timeline, tracking against e_max per segment, coverage table, HTML) from a run folder as the companion writes
it."""

from __future__ import annotations

import json
import math

import numpy as np
import pytest

from asv_common.world import World, WorldObject
from companion.coverage import CameraModel, coverage

CAM = CameraModel.from_hfov(640, 480, 80.0)            # fx = 381.4 px, the simulator's camera
FWD = (1.0, 0.0, 0.0, 0.0)                             # body -> NED identity: the camera looks north


def _world(*objs) -> World:
    return World(name="t", origin=(0.0, 0.0, 0.0), bounds_min_ned_m=(-20.0, -20.0, -15.0),
                 bounds_max_ned_m=(30.0, 20.0, 0.0), objects=tuple(objs))


WALL = WorldObject("wall", "box", (10.0, 0.0, -5.0), size_m=(0.2, 40.0, 10.0), surface=True)


def _face(res, name):
    return next(f for f in res.faces if f.name == name)


def test_one_view_of_a_wall_covers_the_image_s_footprint_at_the_distance_s_resolution():
    d = 9.9 - 0.1 - 5.0                                  # face at north 9.9, camera 0.1 m ahead of the body
    [res] = coverage(_world(WALL), CAM, [[5.0, 0.0, -5.0]], [FWD], required_gsd_m=0.02)
    face = _face(res, "side facing south")
    footprint = (2 * d * 320 / CAM.fx_px) * (2 * d * 240 / CAM.fy_px)
    assert face.seen_pct == pytest.approx(100 * footprint / (40 * 10), rel=0.08)
    assert face.best_gsd_mm_px == pytest.approx(1e3 * d / CAM.fx_px, rel=0.02)
    assert _face(res, "side facing north").seen_pct == 0.0          # the back of the wall
    # a stricter requirement than the best resolution there: seen, not covered
    [strict] = coverage(_world(WALL), CAM, [[5.0, 0.0, -5.0]], [FWD], required_gsd_m=0.005)
    assert _face(strict, "side facing south").covered_pct == 0.0 and _face(strict, "side facing south").seen_pct > 0


def test_an_object_in_between_hides_what_is_behind_it_and_looking_away_sees_nothing():
    post = WorldObject("post", "box", (7.0, 0.0, -5.0), size_m=(0.5, 1.0, 10.0))
    [free] = coverage(_world(WALL), CAM, [[5.0, 0.0, -5.0]], [FWD], required_gsd_m=0.02)
    [hidden] = coverage(_world(WALL, post), CAM, [[5.0, 0.0, -5.0]], [FWD], required_gsd_m=0.02)
    lost = _face(free, "side facing south").seen_pct - _face(hidden, "side facing south").seen_pct
    # the post's shadow on the wall: its near face (1 m wide, 1.65 m from the camera) is 2.9 m wide at the
    # wall's 4.8 m, over the whole visible height (the post is as high as the wall)
    shadow = 1.0 * (4.8 / 1.65) * (2 * 4.8 * 240 / CAM.fy_px)
    assert lost == pytest.approx(100 * shadow / 400, rel=0.1)
    back = (math.cos(math.pi / 2), 0.0, 0.0, math.sin(math.pi / 2))          # yaw 180 deg: looking south
    [away] = coverage(_world(WALL), CAM, [[5.0, 0.0, -5.0]], [back], required_gsd_m=0.02)
    assert away.seen_pct == 0.0 and away.best_gsd_mm_px is None


def test_a_cylinder_seen_from_one_side_shows_at_most_its_near_half():
    tank = WorldObject("tank", "cylinder", (10.0, 0.0, -3.0), radius_m=2.0, height_m=6.0, surface=True)
    [res] = coverage(_world(tank), CAM, [[0.0, 0.0, -3.0]], [FWD], required_gsd_m=0.05)
    side = _face(res, "side")
    # from 10 m the tangent points are at +-asin(2/10) from the far side: a bit less than half the side
    assert 35.0 < side.seen_pct < 50.0 and _face(res, "top").seen_pct == 0.0


def _run_folder(tmp_path):
    from asv_common.resources import config_path
    run = tmp_path / "run"
    run.mkdir()
    (run / "world.yaml").write_text(config_path("worlds/plant.yaml").read_text())
    ts = np.arange(0.0, 60.0, 0.2)
    # take off, fly to 2.5 m before wall_a's near face (north 19.8) and along it, facing north
    n = np.clip(ts * 0.5, 0, 17.3)
    e = np.where(ts > 40, (ts - 40) * 0.4 - 4.0, -4.0)
    rows = ["time_s,north_m,east_m,down_m"] + [f"{t:.1f},{a:.3f},{b:.3f},-4.000" for t, a, b in zip(ts, n, e)]
    (run / "track.csv").write_text("\n".join(rows) + "\n")
    mo = ["time_s,roll_rad,pitch_rad,yaw_rad,vel_north_m_s,vel_east_m_s,vel_down_m_s"] + \
        [f"{t:.1f},0,0,0,{0.5 if a < 17.3 else 0.0},{0.4 if t > 40 else 0.0},0" for t, a in zip(ts, n)]
    (run / "motion.csv").write_text("\n".join(mo) + "\n")
    ctl = ["time_s,primitive,profile,e_max_m,tracking_error_max_m"]
    for t in np.arange(1.0, 59.0, 0.1):
        prim, prof, emax = ("FlyLinearTo", "cont1", 0.25) if t < 35 else ("Scan", "cont2", 0.15)
        err = 0.2 if 50 < t < 51 else 0.05             # one excursion past cont2's e_max in the scan
        ctl.append(f"{t:.2f},{prim},{prof},{emax},{err}")
    (run / "control.csv").write_text("\n".join(ctl) + "\n")
    (run / "planner_calls.json").write_text(json.dumps([
        {"label": "to wall", "status": "solved", "elapsed_s": 0.2, "waypoints": 4, "t_s": 0.8},
        {"label": "again", "status": "timeout", "elapsed_s": 3.0, "waypoints": 0, "t_s": 30.0}]))
    (run / "planned_paths.json").write_text(json.dumps([["to wall", [[0, 0, -4], [17.3, -4, -4]]]]))
    (run / "events.jsonl").write_text(json.dumps({"kind": "replan", "source": "executive", "time_s": 30.5}) + "\n")
    (run / "run.json").write_text(json.dumps({"mission": "m", "mission_status": "succeeded", "speed": 1.0,
                                              "tasks": [], "figures": {}}))
    return run


def test_the_report_of_a_run_folder_has_the_timeline_tracking_and_coverage(tmp_path):
    from companion.report import report_run_dir
    run = _run_folder(tmp_path)
    s = report_run_dir(run, required_gsd_mm_px=10.0)
    for p in ("top_view.png", "side_view.png", "timeline.png", "tracking.png", "coverage.png"):
        assert p in s["plots"] and (run / p).stat().st_size > 5000, p
    seg = s["segments"]
    assert [(r["primitive"], r["profile"], r["within_e_max"]) for r in seg] == [
        ("FlyLinearTo", "cont1", True), ("Scan", "cont2", False)]
    assert seg[1]["max_error_m"] == pytest.approx(0.2) and seg[1]["e_max_m"] == 0.15
    wall = next(c for c in s["coverage"] if c["surface"] == "wall_a")
    south = next(f for f in wall["faces"] if f["face"] == "side facing south")
    # 2.4 m from the face (camera 0.1 m ahead of 17.3), 10 mm/px holds out to 37 deg across (2.4 / (fx cos^2))
    # and over the whole 32 deg up and down: a 3.7 x 3.0 m footprint swept 8 m east, ~ 11.7 x 3.0 m of the
    # 16 x 8 m face (27 %); the approach from 17 m away saw all of it, coarser
    assert 22.0 < south["covered_pct"] < 32.0 and south["seen_pct"] > 90.0
    assert south["best_gsd_mm_px"] == pytest.approx(2.4e3 / CAM.fx_px, rel=0.03)
    md = (run / "summary.md").read_text()
    assert "## Inspection coverage" in md and "| wall_a | side facing south |" in md
    assert "## Tracking per segment" in md and "![coverage.png](coverage.png)" in md
    html = (run / "report.html").read_text()
    assert "<img src='tracking.png'" in html and "Inspection coverage" in html and "<td>wall_a</td>" in html
    # without an attitude record the coverage is not computed, and the report says why
    (run / "motion.csv").unlink()
    s = report_run_dir(run)
    assert "coverage" not in s and "no attitude" in s["coverage_note"]
    assert "coverage.png" not in s["plots"] and "timeline.png" in s["plots"]
