"""The companion as one system: the config's defaults are the shipped file, ``--set`` overrides, the setpoint
stream has one producer at a time (a lease), the companion's clock follows the vehicle's (TIMESYNC), the path
monitor's braking figures come from the active profile, and ``asv report`` reads any run folder."""

from __future__ import annotations

import dataclasses
import json
import math
import subprocess
import sys

import pytest

from companion.config import SECTIONS, _resolve, default_config_path, describe, load_config, load_config_text
from asv_common.yamlio import ConfigError


def test_the_built_in_defaults_are_the_shipped_config():
    shipped = load_config(None)
    assert shipped.source == str(default_config_path())
    for name, spec in SECTIONS.items():
        cls = _resolve(spec)
        default = cls.default() if hasattr(cls, "schema") else cls()
        assert shipped.section(name) == default, name
    # and the shipped zenoh endpoint is loopback: operators on this machine only, unless told otherwise
    assert shipped.zenoh.listen == ("tcp/127.0.0.1:7447",)


def test_every_section_and_setting_is_described():
    text = describe()
    for name in ("planner.min_clearance_m", "mapper.resolution_m", "monitor.period_s", "supervisor.error_grace_s",
                 "control.speed_margin", "executive.on_mission_end", "mapping.enabled", "world.file"):
        assert f"\n{name} = " in "\n" + text, name
    # units and bounds come with the companion's own settings
    assert "monitor.period_s = 0.25 s [0.01..5]" in text


def test_set_overrides_and_its_errors():
    cfg = load_config(None, ("bridge.deadman_s=2", "planner.min_clearance_m=0.9", "mapping.enabled=false"))
    assert cfg.bridge.deadman_s == 2.0 and cfg.planner.min_clearance_m == 0.9 and cfg.mapping.enabled is False
    with pytest.raises(ConfigError, match="bridge.nope: unknown field"):
        load_config(None, ("bridge.nope=1",))
    with pytest.raises(ConfigError, match="expected section.field=value"):
        load_config(None, ("bridge.deadman_s",))
    with pytest.raises(ConfigError, match="planner.min_clearance_m"):
        load_config(None, ("planner.min_clearance_m=-1",))


def test_planner_section_errors_name_the_line():
    with pytest.raises(ConfigError) as e:
        load_config_text("companion:\n  vehicle_id: a\nplanner:\n  unknown: maybe\n", "c.yaml")
    assert str(e.value).startswith("c.yaml:4: planner.unknown:")


def test_a_lease_makes_one_producer_of_the_setpoint_stream():
    import asyncio

    from mavlink_bridge.errors import OffboardError
    from mavlink_bridge.offboard import SetpointStreamer
    from asv_common.setpoint import TrajectorySetpoint

    class Conn:
        link = type("L", (), {"can_send": False, "thread_safe_send": False})()

        def emit(self, *a, **k):
            pass

    async def main():
        s = SetpointStreamer(Conn())
        sp = TrajectorySetpoint(0.0, position_ned_m=(0.0, 0.0, -1.0))
        s.feed(sp)                                  # nobody holds it: a single producer may feed
        lease = s.lease("supervisor")
        assert s.holder == "supervisor"
        with pytest.raises(OffboardError, match="held by 'supervisor'"):
            s.feed(sp)
        with pytest.raises(OffboardError, match="held by 'supervisor'"):
            s.lease("operator")
        with pytest.raises(OffboardError, match="held by 'supervisor'"):
            await s.stop()
        lease.feed(sp)
        await lease.start(set_mode=False)
        assert s.streaming
        await s.shutdown()                          # the service's safe ending takes it back
        assert not s.streaming and s.holder is None and not lease.held
        with pytest.raises(OffboardError, match="released"):
            lease.feed(sp)
    asyncio.run(main())


def test_the_vehicle_clock_follows_a_slower_vehicle_without_going_back():
    from companion.clock import VehicleClock
    wall = [1000.0]
    clock = VehicleClock(4.0, wall=lambda: wall[0])
    vehicle = lambda w: 50.0 + 3.5 * (w - 1000.0)       # the sim runs at 3.5x, not the 4x it was asked
    readings, errors = [], []
    for k in range(60):
        wall[0] += 0.25
        rtt = 0.05 if k % 7 == 3 else 0.001                   # now and then a queued exchange
        clock.observe(wall[0] - rtt / 2, vehicle(wall[0] - rtt / 2), rtt)
        for _ in range(5):                                    # the clock read between exchanges
            wall[0] += 0.05
            readings.append(clock.now_s())
        errors.append(abs(clock.now_s() - vehicle(wall[0])))
    assert all(b >= a for a, b in zip(readings, readings[1:]))          # never backwards
    assert max(errors[-20:]) < 0.01                                      # on the vehicle's time line
    assert clock.fitted_rate == pytest.approx(3.5, rel=1e-3) and clock.speed == pytest.approx(3.5, rel=0.01)
    # the autopilot reboots: its clock restarts, ours does not go back
    before = clock.now_s()
    wall[0] += 0.25
    clock.observe(wall[0], 1.0, 0.001)
    assert clock.now_s() >= before


def test_monitor_brakes_with_the_active_profiles_figures():
    from asv_common.resources import config_path
    from companion.compose import make_monitor_limits
    from asv_common.profiles import load_profiles
    from companion.control_manager import ControlManager
    from companion.monitor import braking_distance_m

    cfg = load_config(None)
    cm = ControlManager(load_profiles(config_path("profiles.yaml")), None)

    class TimeSync:
        rtt_s = 0.004

    system = type("S", (), {"timesync": TimeSync()})()
    limits = make_monitor_limits(cfg, cm, system)
    for name in ("cont1", "cont2", "cont3"):
        cm.active = cm.table.by_name(name)
        lim = limits({})
        assert lim.max_decel_m_s2 == pytest.approx(min(cm.active.max_acc_m_s2))
        assert lim.latency_s == pytest.approx(0.002 + 1 / cfg.telemetry.pose_hz + cfg.monitor.period_s
                                              + cfg.monitor.decision_latency_s)
    # cont3 brakes at 0.05 g: from 0.1 m/s the distance is v^2/2a + v*a/2j + v*latency
    cm.active = cm.table.by_name("cont3")
    lim = limits({})
    a, j = 0.05 * 9.80665, min(min(cm.active.max_jerk_m_s3), cfg.control.airframe_max_jerk_m_s3)
    assert braking_distance_m(0.1, lim) == pytest.approx(0.01 / (2 * a) + 0.1 * a / (2 * j) + 0.1 * lim.latency_s)
    assert math.isfinite(lim.max_jerk_m_s3)


def test_asv_report_refuses_a_folder_that_is_not_a_run(tmp_path):
    r = subprocess.run([sys.executable, "-m", "asv", "report", str(tmp_path)], capture_output=True, text=True,
                       timeout=120)
    assert r.returncode == 2 and "no run.json" in r.stderr


def test_asv_report_of_a_run_folder(tmp_path):
    """A run folder as the companion writes it (world, track, planned paths, run.json) gives the summary."""
    from asv_common.resources import config_path
    run = tmp_path / "run"
    run.mkdir()
    (run / "world.yaml").write_text(config_path("worlds/plant.yaml").read_text())
    rows = ["time_s,north_m,east_m,down_m"] + [f"{t:.1f},{t * 0.5:.3f},0.000,{-3.0 if t > 0 else 0.0:.3f}"
                                                for t in range(0, 21)]
    (run / "track.csv").write_text("\n".join(rows) + "\n")
    (run / "planned_paths.json").write_text(json.dumps([["leg", [[0, 0, -3], [10, 0, -3]]]]))
    (run / "executive_events.jsonl").write_text(json.dumps({"kind": "replan", "source": "executive"}) + "\n")
    # what the simulator announced (STATUSTEXT, as the companion's events.jsonl records them)
    texts = ["Touch #1: body touched tank at 0.12 m/s", "Collision with tank", "Touch #2: body touched tank at 0.9 m/s",
             "Takeoff detected"]
    (run / "events.jsonl").write_text("".join(json.dumps({"kind": "status_text", "source": "bridge", "severity": 2,
                                                          "text": t}) + "\n" for t in texts))
    (run / "run.json").write_text(json.dumps({
        "mission": "m", "mission_status": "succeeded", "speed": 2.0,
        "tasks": [{"label": "a", "task": "MoveTo", "status": "done", "reason": ""}],
        "figures": {"max_tracking_error_m": 0.12}}))
    r = subprocess.run([sys.executable, "-m", "asv", "report", str(run), "--json"], capture_output=True,
                       text=True, timeout=120)
    assert r.returncode == 0, r.stderr
    s = json.loads(r.stdout)
    assert s["succeeded"] and s["tasks_done"] == 1 and s["replans"] == 1
    assert s["distance_flown_m"] == pytest.approx(math.hypot(0.5, 3.0) + 19 * 0.5, abs=0.01)
    assert s["max_tracking_error_m"] == 0.12
    assert s["collisions"] == 1 and s["touches"] == 2
    assert "| touches | 2 |" in (run / "summary.md").read_text()
    assert (run / "summary.md").is_file() and (run / "top_view.png").stat().st_size > 1000


def test_dataclass_sections_are_frozen():
    cfg = load_config(None)
    with pytest.raises(dataclasses.FrozenInstanceError):
        cfg.monitor.period_s = 1.0


def test_a_mission_naming_an_unknown_controller_profile_is_refused_before_anything_connects(tmp_path):
    from asv_common.resources import config_path
    m = tmp_path / "m.yaml"
    m.write_text(f"name: x\nworld: {config_path('worlds/plant.yaml')}\ntasks:\n"
                 "  - {task: TakeOff, alt_m: 3, constraints: {profile: cont9}}\n")
    r = subprocess.run([sys.executable, "-m", "asv", "companion", "--mission", str(m), "--no-zenoh",
                        "--autopilot", "udpin://127.0.0.1:9"], capture_output=True, text=True, timeout=120)
    assert r.returncode == 2
    assert f"{m}:4: tasks[0].constraints.profile: 'cont9' is not one of" in r.stderr


def test_the_reports_clearance_sees_a_popup_only_once_it_has_appeared():
    """The report's minimum clearance takes scripted objects where they were (script clock from the lift-off):
    a pillar that pops up where the vehicle flew through 10 s before does not count; one it passes later does."""
    import numpy as np

    from asv_common.world import load_world_text
    from companion.report import RunRecord, summarize
    w = load_world_text("""name: s
origin: {lat_deg: 47.0, lon_deg: 8.0, alt_m: 400}
bounds_ned_m: {min: [-10, -10, -10], max: [30, 10, 0]}
objects:
  - {name: late, type: cylinder, center_ned_m: [2, 0, -3], radius_m: 0.3, height_m: 6, appears_at_s: 10}
  - {name: early, type: cylinder, center_ned_m: [15, 1.5, -3], radius_m: 0.3, height_m: 6, appears_at_s: 5}
""", "s.yaml")
    t = np.arange(0.0, 40.0, 0.2)
    track = np.stack([np.clip((t - 4.0) * 1.0, 0.0, 20.0), 0 * t, np.where(t < 4.0, 0.0, -3.0)], axis=1)
    s = summarize(RunRecord("m", "succeeded", t, track, world=w))
    assert s["min_clearance_m"] == pytest.approx(1.2, abs=0.05)          # from "early", not through "late"
