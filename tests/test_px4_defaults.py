"""``configs/px4_defaults.yaml``: PX4's companion-relevant parameters with their ranges, as data.  The file is
complete for what the companion touches and consistent (each value inside its range); the values agree with
a live PX4 (in test_px4_bridge.py, which has one running)."""

from __future__ import annotations

from pathlib import Path

import yaml

from asv.launchers.px4_defaults import wanted

PATH = Path(__file__).resolve().parent.parent / "configs" / "px4_defaults.yaml"


def load() -> dict:
    return yaml.safe_load(PATH.read_text())["params"]


def test_defaults_cover_what_the_companion_sets_and_are_consistent():
    p = load()
    needed = ["COM_OF_LOSS_T", "COM_OBL_RC_ACT", "MIS_TAKEOFF_ALT", "MPC_XY_VEL_MAX", "MPC_Z_VEL_MAX_UP",
              "MPC_Z_VEL_MAX_DN", "MPC_ACC_HOR", "MPC_ACC_UP_MAX", "MPC_ACC_DOWN_MAX", "MPC_JERK_MAX",
              "MPC_YAWRAUTO_MAX", "MPC_XY_ERR_MAX", "MPC_XY_P", "MPC_XY_VEL_P_ACC", "MPC_XY_VEL_I_ACC",
              "MPC_XY_VEL_D_ACC", "MPC_XY_CRUISE", "MPC_JERK_AUTO", "MPC_ACC_HOR_MAX", "NAV_RCL_ACT",
              "NAV_ACC_RAD", "RTL_RETURN_ALT", "RTL_MIN_DIST", "GF_ACTION", "GF_MAX_HOR_DIST"]
    missing = [n for n in needed if n not in p]
    assert not missing, missing
    assert all(wanted(n) for n in p)
    for name, d in p.items():
        assert d["type"] in ("REAL32", "INT32"), name
        assert isinstance(d["doc"], str) and d["doc"], name
        if "min" in d:
            assert d["value"] >= d["min"], (name, d)
        if "max" in d:
            assert d["value"] <= d["max"], (name, d)
        if d["type"] == "INT32":
            assert isinstance(d["value"], int), name
    # PX4's own values, not the seed's table
    assert p["MPC_XY_VEL_MAX"]["value"] == 12.0 and p["MPC_JERK_MAX"]["value"] == 8.0
    assert (p["MPC_JERK_MAX"]["min"], p["MPC_JERK_MAX"]["max"]) == (0.5, 500.0)
    assert p["MPC_ACC_HOR"]["min"] == 2.0            # the seed's 1.96 / 0.98 / 0.49 are below PX4's range
    assert p["COM_OBL_RC_ACT"]["values"][0] == "Position mode"
