"""Vehicle faults in ``asv sim`` (sim_autopilot/faults.py): the fault script, PX4's MAV_CMD_INJECT_FAILURE,
and what the simulated autopilot does about each fault (docs/faults.md, "Vehicle faults")."""

from __future__ import annotations

import math
import subprocess
import sys

import pytest

from asv_common.yamlio import ConfigError, load_yaml_text
from sim_autopilot.faults import FaultInjector, parse_fault_script
from tests.simproc import MavClient, start_sim

INJECT = 420
CMD_ARM, CMD_TAKEOFF = 400, 22
ACCEPTED, TEMP_REJECTED, DENIED, UNSUPPORTED = 0, 1, 2, 3
NAN = float("nan")


def _script(text: str):
    return parse_fault_script(load_yaml_text(text, "f.yaml"), "f.yaml")


def test_fault_script_is_validated_with_file_line_field():
    ok = _script("faults:\n  - {at_s: 20, fault: gps_loss, duration_s: 10}\n"
                 "  - {at_s: 5, fault: weak_motor, motor: 2, thrust_factor: 0.6}\n"
                 "  - {at_s: 1, fault: telemetry_stale, streams: [LOCAL_POSITION_NED]}\n")
    assert [f.fault for f in ok] == ["telemetry_stale", "weak_motor", "gps_loss"]      # sorted by time
    assert ok[2].end_s() == 30.0 and ok[1].motor == 2
    bad = {
        "faults:\n  - {at_s: 1, fault: warp}\n": "f.yaml:2: faults[0].fault",
        "faults:\n  - {at_s: -1, fault: gps_loss}\n": "f.yaml:2: faults[0].at_s",
        "faults:\n  - {fault: weak_motor, motor: 5}\n": "f.yaml:2: faults[0].motor",
        "faults:\n  - {fault: gps_loss, motor: 1}\n": "f.yaml:2: faults[0].motor: unknown field",
        "faults:\n  - {fault: telemetry_stale, streams: [NOPE]}\n": "f.yaml:2: faults[0].streams",
        "faults:\n  - {fault: gps_loss, duration_s: 0}\n": "f.yaml:2: faults[0].duration_s",
        "faults:\n  - {fault: gust, speed_m_s: .nan}\n": "faults[0].speed_m_s",
        "faults:\n  - 7\n": "faults[0]: expected a mapping",
        "fault: []\n": "f.yaml:1: fault: unknown field",
    }
    for text, where in bad.items():
        with pytest.raises(ConfigError) as e:
            _script(text)
        assert where in str(e.value), (text, str(e.value))


def test_injector_effects_start_end_and_inject_semantics():
    fi = FaultInjector(list(_script("faults:\n  - {at_s: 1, fault: gps_loss, duration_s: 2}\n"
                                    "  - {at_s: 0, fault: gust, speed_m_s: 4, direction_deg: 90, duration_s: 4,"
                                    " ramp_s: 1}\n")))
    assert fi.update(0.5).position_valid
    assert fi.effects.gust_ned_m_s[1] == pytest.approx(2.0, abs=1e-6)       # half way up the 1-cosine ramp
    assert not fi.update(1.0).position_valid
    assert fi.update(2.0).gust_ned_m_s[1] == pytest.approx(4.0)
    assert fi.update(3.0).position_valid                                     # the GPS is back after 2 s
    assert any("gps_loss" in t for t in fi.texts)
    # PX4 semantics: unit GPS type OFF, then OK; motor 3 WRONG at 0.5; unknown unit -> unsupported
    assert fi.inject(4, 1, 0, NAN, NAN).ok and not fi.effects.position_valid
    assert fi.inject(4, 0, 0, NAN, NAN).ok and fi.effects.position_valid
    assert fi.inject(101, 4, 3, 0.5, NAN).ok and fi.effects.motor_factors == (1.0, 1.0, 0.5, 1.0)
    assert fi.inject(101, 0, 3, NAN, NAN).ok and fi.effects.motor_factors == (1.0, 1.0, 1.0, 1.0)
    assert fi.inject(100, 5, 0, 2.0, 1.0).ok and fi.effects.battery_sag_v == 2.0
    assert fi.update(fi.t_s + 1.5).battery_sag_v == 0.0                     # param5: 1 s
    assert fi.inject(0, 1, 0, NAN, NAN).unsupported                          # gyro: not simulated
    assert not fi.inject(101, 4, 9, 0.5, NAN).ok                             # no motor 9
    assert not fi.inject(4, NAN, 0, 0, 0).ok


def test_bad_fault_script_exits_2_naming_the_line(tmp_path):
    f = tmp_path / "faults.yaml"
    f.write_text("faults:\n  - {at_s: 2, fault: gps_loss}\n  - {at_s: 3, fault: weak_motor, thrust_factor: 2}\n")
    r = subprocess.run([sys.executable, "-m", "asv", "sim", "--faults", str(f), "--no-camera",
                        "--state-dir", str(tmp_path / "st")], capture_output=True, text=True, timeout=60)
    assert r.returncode == 2
    assert f"{f}:3: faults[1].thrust_factor" in r.stderr and "Traceback" not in r.stderr


def _takeoff(c: MavClient, alt_m: float = 1.5) -> None:
    c.set_param("MIS_TAKEOFF_ALT", alt_m)
    assert c.command(CMD_ARM, 1) == ACCEPTED
    assert c.command(CMD_TAKEOFF, *[NAN] * 7) == ACCEPTED
    c.wait_mode("AUTO.LOITER", timeout_s=120)


def test_inject_failure_gps_loss_descends_like_px4_and_battery_failsafe(tmp_path):
    """MAV_CMD_INJECT_FAILURE is refused until SYS_FAILURE_EN is 1 (as on PX4); GPS off while hovering:
    the position messages stop, GPS_RAW_INT has no fix, the GPS health bit clears, modes that need a
    position are refused and the vehicle descends (PX4's Descend, reported as AUTO.LAND) and lands."""
    with start_sim(tmp_path, speed=5.0, extra_args=["--param", "COM_LOW_BAT_ACT=3"]) as sim:
        c = MavClient(sim.api_port)
        assert c.command(INJECT, 4, 1, 0) == DENIED                  # SYS_FAILURE_EN 0
        assert c.set_param("SYS_FAILURE_EN", 1, int32=True) == 1
        assert c.command(INJECT, 0, 1, 0) == UNSUPPORTED             # gyro: not simulated
        _takeoff(c)
        # a battery at its critical level: COM_LOW_BAT_ACT 3 returns home (RTL)
        assert c.command(INJECT, 100, 4, 0, 0.06) == ACCEPTED
        c.wait_mode("AUTO.RTL", timeout_s=30)
        assert c.wait("BATTERY_STATUS", lambda m: m.battery_remaining <= 6, timeout_s=10, fresh=True)
        assert c.wait("SYS_STATUS", lambda m: m.battery_remaining <= 6, timeout_s=10, fresh=True)
        assert any("battery critical" in t for t in c.texts)
        # GPS off: Descend
        assert c.command(INJECT, 4, 1, 0) == ACCEPTED
        c.wait_mode("AUTO.LAND", timeout_s=30)
        assert any("no local position" in t for t in c.texts)
        gps = c.wait("GPS_RAW_INT", lambda m: m.fix_type == 1, timeout_s=5, fresh=True)
        assert gps.satellites_visible == 0
        ss = c.wait("SYS_STATUS", fresh=True)
        assert not ss.onboard_control_sensors_health & 32 and ss.onboard_control_sensors_present & 32
        c.pump(1.0)
        c.last.pop("LOCAL_POSITION_NED", None)
        c.pump(1.5)
        assert "LOCAL_POSITION_NED" not in c.last and c.last.get("ATTITUDE") is not None
        assert c.set_mode("POSCTL") == TEMP_REJECTED
        c.wait("EXTENDED_SYS_STATE", lambda m: m.landed_state == 1, timeout_s=120)
        assert c.command(INJECT, 4, 0, 0) == ACCEPTED                # GPS back: position again
        assert c.wait("LOCAL_POSITION_NED", timeout_s=5, fresh=True)


def test_fault_script_telemetry_stale_weak_motor_gust(tmp_path):
    """A script: telemetry stale (the position stops, heartbeats go on), a weak motor and a gust while
    hovering (the vehicle is pushed and held, and stays up); the sim logs each fault."""
    f = tmp_path / "faults.yaml"
    f.write_text("faults:\n"
                 "  - {at_s: 14, fault: weak_motor, motor: 1, thrust_factor: 0.75, duration_s: 6}\n"
                 "  - {at_s: 22, fault: gust, speed_m_s: 6, direction_deg: 90, duration_s: 6, ramp_s: 1}\n"
                 "  - {at_s: 30, fault: telemetry_stale, streams: [LOCAL_POSITION_NED], duration_s: 6}\n")
    with start_sim(tmp_path, speed=4.0, extra_args=["--faults", str(f)]) as sim:
        c = MavClient(sim.api_port)
        _takeoff(c)
        hover = c.latest("LOCAL_POSITION_NED")
        c.wait("STATUSTEXT", lambda m: "weak_motor" in m.text, timeout_s=120)
        c.wait("STATUSTEXT", lambda m: "gust" in m.text and "injected" in m.text, timeout_s=120)
        end = c.wait("STATUSTEXT", lambda m: "Fault ended: gust" in m.text, timeout_s=120)
        assert end is not None
        p = c.latest("LOCAL_POSITION_NED")
        assert math.hypot(p.x - hover.x, p.y - hover.y) < 1.5 and -p.z > 0.8   # held, still flying
        c.wait("STATUSTEXT", lambda m: "telemetry_stale" in m.text, timeout_s=120)
        c.pump(0.3)
        c.last.pop("LOCAL_POSITION_NED", None)
        n_hb = len(c.hb_log)
        c.pump(1.0)
        assert "LOCAL_POSITION_NED" not in c.last and len(c.hb_log) > n_hb
        assert c.latest("ATTITUDE") is not None
        c.wait("LOCAL_POSITION_NED", timeout_s=60)        # back after 6 s of sim time
    text = sim.stderr_text()
    assert "fault script" in text and "Fault injected: weak_motor" in text
