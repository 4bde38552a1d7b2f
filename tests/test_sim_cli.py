"""``asv sim`` as a process: bad arguments and files stop it with one clear line; signals end it cleanly."""

from __future__ import annotations

import signal
import subprocess
import sys

import pytest

from tests.conftest import CONFIGS, ROOT, free_udp_port
from tests.simproc import MavClient, start_sim


def _run(args, tmp_path, timeout=60):
    cmd = [sys.executable, "-m", "asv", "sim", "--api-port", str(free_udp_port()), "--gcs-port",
           str(free_udp_port()), "--state-dir", str(tmp_path / "state"), "--no-camera", *args]
    return subprocess.run(cmd, cwd=ROOT, capture_output=True, text=True, timeout=timeout)


@pytest.mark.parametrize("args, needle", [
    (["--speed", "fast"], "--speed"),
    (["--speed", "nan"], "--speed"),
    (["--speed", "-2"], "--speed"),
    (["--api-port", "70000"], "--api-port"),
    (["--zenoh-listen", "nonsense"], "--zenoh-listen"),
    (["--vehicle", "balloon"], "--vehicle"),
])
def test_bad_arguments_exit_2_with_a_clear_message(tmp_path, args, needle):
    r = _run(args, tmp_path)
    assert r.returncode == 2
    assert needle in r.stderr
    assert "Traceback" not in r.stderr


def test_bad_world_names_file_and_field(tmp_path):
    world = (CONFIGS / "worlds" / "plant.yaml").read_text().replace("radius_m: 2.0", "radius_m: -2.0")
    bad = tmp_path / "bad_world.yaml"
    bad.write_text(world)
    r = _run(["--world", str(bad)], tmp_path)
    assert r.returncode == 2
    line = r.stderr.strip().splitlines()[-1]
    assert str(bad) in line and "objects[1].radius_m" in line
    assert "Traceback" not in r.stderr
    r = _run(["--world", str(tmp_path / "missing.yaml")], tmp_path)
    assert r.returncode == 2 and "missing.yaml" in r.stderr


def test_bad_sim_config_and_params_file(tmp_path):
    cfg = tmp_path / "sim.yaml"
    cfg.write_text(f"world: {CONFIGS / 'worlds' / 'plant.yaml'}\nprofiles: {CONFIGS / 'profiles.yaml'}\n"
                   f"vehicle_config: {CONFIGS / 'vehicle.yaml'}\ncontrol_rate_hz: 5000\n")
    r = _run(["--config", str(cfg)], tmp_path)
    assert r.returncode == 2
    assert str(cfg) in r.stderr and "control_rate_hz" in r.stderr
    params = tmp_path / "params.json"
    params.write_text('{"params": {"COM_OF_LOSS_T": "soon"}}')
    r = _run(["--params-file", str(params)], tmp_path)
    assert r.returncode == 2
    assert str(params) in r.stderr and "COM_OF_LOSS_T" in r.stderr
    params.write_text("{not json")
    r = _run(["--params-file", str(params)], tmp_path)
    assert r.returncode == 2 and str(params) in r.stderr


def test_sigint_and_sigterm_end_it_cleanly(tmp_path):
    for sig in (signal.SIGINT, signal.SIGTERM):
        sim = start_sim(tmp_path / sig.name, speed=2.0, check_exit=False)
        c = MavClient(sim.api_port)
        c.close()
        assert sim.stop(sig) == 0
        assert "stopped by signal" in sim.stderr_text()
        assert "Traceback" not in sim.stderr_text()


def test_duration_runs_the_requested_sim_time(tmp_path):
    r = _run(["--duration", "3", "--speed", "10"], tmp_path)
    assert r.returncode == 0, r.stderr
    assert "3.0 s simulated" in r.stderr


def test_list_params_shows_px4_names_and_px4_defaults(tmp_path):
    r = _run(["--list-params"], tmp_path)
    assert r.returncode == 0, r.stderr
    rows = {line.split()[0]: line.split() for line in r.stdout.splitlines() if line.strip()}
    for name in ("COM_OF_LOSS_T", "COM_OBL_RC_ACT", "MIS_TAKEOFF_ALT", "RTL_RETURN_ALT", "MPC_XY_VEL_MAX",
                 "MPC_Z_VEL_MAX_UP", "MPC_ACC_HOR", "MPC_JERK_MAX", "MPC_YAWRAUTO_MAX", "ASV_CTRL_PROF",
                 "ASV_COLLISIONS"):
        assert name in rows, name
    # PX4's own defaults (configs/px4_defaults.yaml, read from the PX4 SITL), not a profile of the seed's table
    assert rows["MPC_XY_VEL_MAX"][1:3] == ["REAL32", "12"]
    assert rows["MPC_JERK_MAX"][2] == "8" and rows["MPC_ACC_HOR"][2] == "3" and rows["MPC_Z_VEL_MAX_DN"][2] == "1.5"
    assert rows["MPC_XY_CRUISE"][2] == "5" and rows["MIS_TAKEOFF_ALT"][2] == "2.5" and rows["COM_OF_LOSS_T"][2] == "1"
    assert rows["ASV_CTRL_PROF"][1:3] == ["INT32", "-1"]      # the sim's optional extra: none applied
    assert "MPC_XY_P" in rows                                 # every parameter of PX4's table is served
