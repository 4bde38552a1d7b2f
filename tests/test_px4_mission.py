"""The default kind of mission on a real PX4 (SIH): ``asv companion --config configs/px4_sih.yaml --mission
configs/missions/px4_field.yaml`` — take-off, a leg, a circle round a mast, scan rows, return, land — through
the Primitive Supervisor and the Control Manager, completes with every primitive's tracking within the active
profile's e_max (95 % of the time); the usual run folder and report; and the autopilot's parameters are put
back as they were when the companion exits."""

from __future__ import annotations

import json
import subprocess
import sys

import pytest

from asv.launchers.sim import child_env
from tests.conftest import CONFIGS, ROOT, free_tcp_port
from tests.px4fixture import px4, run  # noqa: F401  (fixture)

pytestmark = pytest.mark.px4


def test_the_default_kind_of_mission_completes_on_px4_within_e_max(px4, tmp_path):  # noqa: F811  (px4 fixture)
    async def read(names):
        from mavlink_bridge import System
        s = await System.connect(px4.api_url, timeout_s=30)
        try:
            return {n: await s.params.get(n) for n in names}
        finally:
            await s.close()

    watched = ("MPC_XY_VEL_MAX", "MPC_ACC_HOR", "MPC_XY_P", "MPC_XY_CRUISE", "MPC_JERK_MAX")
    before = run(read(watched))
    out = tmp_path / "run"
    r = subprocess.run([sys.executable, "-m", "asv", "companion", "--config", str(CONFIGS / "px4_sih.yaml"),
                        "--autopilot", px4.api_url, "--mission", str(CONFIGS / "missions" / "px4_field.yaml"),
                        "--run-dir", str(out), "--on-mission-end", "exit", "--zenoh-listen",
                        f"tcp/127.0.0.1:{free_tcp_port()}"], cwd=ROOT, env=child_env(), capture_output=True,
                       text=True, timeout=420)
    run_json = json.loads((out / "run.json").read_text()) if (out / "run.json").is_file() else {}
    assert r.returncode == 0, (run_json.get("tasks"), r.stderr[-3000:])
    assert run_json["mission_status"] == "succeeded"
    prims = json.loads((out / "primitives.json").read_text())
    flown = [p for p in prims if p["primitive"] in ("FlyLinearTo", "FlyCircular") and p["cycles"] > 50]
    assert {p["primitive"] for p in flown} == {"FlyLinearTo", "FlyCircular"}
    for p in flown:
        assert p["status"] == "succeeded", p
        assert p["p95_tracking_error_m"] <= p["e_max_m"], (p["primitive"], p["profile"], p["p95_tracking_error_m"])
    assert {p["profile"] for p in flown} <= {"transit", "cont1"}
    # the report of the run folder, as for any companion run
    rep = subprocess.run([sys.executable, "-m", "asv", "report", str(out), "--json"], cwd=ROOT, env=child_env(),
                         capture_output=True, text=True, timeout=120)
    assert rep.returncode == 0, rep.stderr
    assert json.loads(rep.stdout)["tasks_done"] == 6
    # PX4's parameters are the user's again (PX4 stores what it is sent, and rewrites some itself)
    after = run(read(watched))
    assert after == pytest.approx(before), (before, after)
