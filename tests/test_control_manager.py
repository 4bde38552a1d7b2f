"""Control Manager: the profile table (configs/profiles.yaml) read by the companion's own loader, profile
choice by segment demand and operative mode, and the switch as PX4 parameters.

The parameter client here is an in-memory stand-in recording what would be sent (the switch against the
real ``asv sim`` over MAVLink is in tests/test_supervisor_sim.py)."""

from __future__ import annotations

import asyncio
import math

import pytest

from asv_common.profiles import load_profiles, load_profiles_text
from asv_common.yamlio import ConfigError
from companion.control_manager import ControlError, ControlManager, OperativeMode, SegmentDemand
from planner.types import SegmentConstraints

TABLE = load_profiles()


def test_shipped_table_has_the_seeds_three_controllers():
    c1, c2, c3 = (TABLE.by_name(n) for n in ("cont1", "cont2", "cont3"))
    assert (c1.e_max_m, c2.e_max_m, c3.e_max_m) == (0.25, 0.15, 0.1)
    assert c1.max_vel_m_s == (0.5, 0.5, 0.3) and c3.max_vel_m_s == (0.1, 0.1, 0.1)
    assert c2.max_acc_m_s2[0] == pytest.approx(0.1 * 9.80665)
    assert c1.yaw_max_rate_rad_s == 0.2 and c1.yaw_max_step_rad == 0.1
    assert TABLE.default.name == "cont1"


def test_selection_by_mode_and_demand():
    cm = ControlManager(TABLE)
    assert cm.select(None, OperativeMode.CONTACT).profile.name == "cont3"
    assert cm.select(None, OperativeMode.APPROACH).profile.name == "cont2"
    assert cm.select(SegmentDemand(e_max_m=0.2)).profile.name == "cont2"      # cont1's 0.25 m is too coarse
    assert cm.select(SegmentDemand(e_max_m=0.12)).profile.name == "cont3"
    # near obstacles: stopping distance + e_max must fit in the clearance
    assert cm.select(SegmentDemand(min_clearance_m=0.4)).profile.name == "cont1"
    assert cm.select(SegmentDemand(min_clearance_m=0.3)).profile.name == "cont2"
    # the planner's own SegmentConstraints is accepted as the demand
    ch = cm.select(SegmentConstraints(max_speed_m_s=0.3, min_clearance_m=5.0, e_max_m=0.25))
    assert ch.profile.name == "cont1" and max(ch.limits.max_vel_ned_m_s) <= 0.3
    assert ch.limits.e_max_m == 0.25 and ch.limits.profile_name == "cont1"


def test_limits_handed_to_trajectory_generation():
    cm = ControlManager(TABLE, airframe_max_jerk_m_s3=10.0, speed_margin=0.97)
    lim = cm.select(None, profile="cont2").limits
    assert lim.max_vel_ned_m_s == pytest.approx((0.25 * 0.97, 0.25 * 0.97, 0.2 * 0.97))
    assert lim.max_jerk_ned_m_s3 == (10.0, 10.0, 10.0)            # capped at what the airframe follows
    raw = ControlManager(TABLE, airframe_max_jerk_m_s3=None, speed_margin=1.0).select(None, profile="cont2").limits
    assert raw.max_jerk_ned_m_s3 == (1000.0, 1000.0, 1000.0) and raw.max_vel_ned_m_s == (0.25, 0.25, 0.2)


def test_impossible_or_unknown_requests_are_clear_errors():
    cm = ControlManager(TABLE)
    with pytest.raises(ControlError, match="unknown controller profile 'cont9'"):
        cm.select(None, profile="cont9")
    with pytest.raises(ControlError, match="no controller profile .* meets"):
        cm.select(SegmentDemand(e_max_m=0.05))
    with pytest.raises(ControlError, match="cannot meet"):
        cm.select(SegmentDemand(e_max_m=0.1), OperativeMode.FREE_FLIGHT, profile="cont1")
    with pytest.raises(ControlError, match="operative mode"):
        cm.select(None, "hovering")
    for bad in (0.0, -1.0, math.nan):
        with pytest.raises(ControlError, match="e_max_m"):
            SegmentDemand(e_max_m=bad)
    with pytest.raises(ControlError, match="airframe"):
        ControlManager(TABLE, airframe_max_jerk_m_s3=0.0)


@pytest.mark.parametrize("text, match", [
    ("profiles: []\nyaw: {max_step_rad: 0.1, max_rate_rad_s: 0.2, max_acc_rad_s2: 1, max_jerk_rad_s3: 1}\n",
     "at least one"),
    ("profiles:\n  - {name: a, index: 1, e_max_m: 0, max_vel_m_s: [1,1,1], max_acc_m_s2: [1,1,1], "
     "max_jerk_m_s3: [1,1,1]}\n"
     "yaw: {max_step_rad: 0.1, max_rate_rad_s: 0.2, max_acc_rad_s2: 1, max_jerk_rad_s3: 1}\n",
     "p.yaml:2: profiles\\[0\\].e_max_m: 0 must be > 0"),
    ("profiles:\n  - {name: a, index: 1, e_max_m: 1, max_vel_m_s: [1,-1,1], max_acc_m_s2: [1,1,1], "
     "max_jerk_m_s3: [1,1,1]}\n"
     "yaw: {max_step_rad: 0.1, max_rate_rad_s: 0.2, max_acc_rad_s2: 1, max_jerk_rad_s3: 1}\n", "max_vel_m_s"),
    ("profiles:\n  - {name: a, index: 1, e_max_m: 1, max_vel_m_s: [1,1,1], max_acc_m_s2: [1,1,1], "
     "max_jerk_m_s3: [1,1,1], colour: red}\n"
     "yaw: {max_step_rad: 0.1, max_rate_rad_s: 0.2, max_acc_rad_s2: 1, max_jerk_rad_s3: 1}\n", "unknown field"),
    ("profiles:\n  - {name: a, index: 1, e_max_m: 1, max_vel_m_s: [1,1,1], max_acc_m_s2: [1,1,1], "
     "max_jerk_m_s3: [1,1,1]}\n"
     "yaw: {max_step_rad: 0.1, max_rate_rad_s: 0.2, max_acc_rad_s2: 1, max_jerk_rad_s3: 1}\ndefault: b\n", "default"),
])
def test_bad_profile_files_name_the_line_and_field(text, match):
    with pytest.raises(ConfigError, match=match):
        load_profiles_text(text, "p.yaml")


class RecordingParams:
    """In-memory parameter store standing in for mavlink_bridge's ParamClient (same async API), booted with a
    PX4's values (configs/px4_defaults.yaml); ``refuse`` names parameters it keeps at its own value."""

    def __init__(self, refuse: tuple[str, ...] = (), missing: tuple[str, ...] = ()):
        import yaml
        from asv_common.resources import config_path
        data = yaml.safe_load(config_path("px4_defaults.yaml").read_text())["params"]
        self.values = {k: float(v["value"]) for k, v in data.items() if k not in missing}
        self.boot = dict(self.values)
        self.refuse = set(refuse)
        self.sets: list[tuple[str, float]] = []

    async def get(self, name):
        if name not in self.values:
            raise LookupError(f"parameter {name}: no answer")
        return self.values[name]

    async def set(self, name, value):
        if name not in self.values:
            raise LookupError(f"parameter {name}: no answer")
        self.sets.append((name, value))
        if name not in self.refuse:
            self.values[name] = value
        return self.values[name]


def test_apply_writes_the_profile_inside_px4s_ranges_with_speed_headroom_and_restores():
    from asv_common.px4 import param_ranges
    p = RecordingParams(missing=("MPC_VEL_MANUAL",))
    events = []
    cm = ControlManager(TABLE, p, on_event=lambda kind, **d: events.append((kind, d)),
                        extra_params=(("MPC_XY_P", 1.5),))
    rec = asyncio.run(cm.apply("cont3"))
    ranges = param_ranges()
    assert cm.active.name == "cont3" and "ASV_CTRL_PROF" not in [n for n, _ in p.sets]
    for name, value in rec.params.items():                 # nothing outside PX4's own ranges
        lo, hi = ranges.get(name, (None, None))
        assert (lo is None or value >= lo) and (hi is None or value <= hi), (name, value)
    assert p.values["MPC_ACC_HOR"] == ranges["MPC_ACC_HOR"][0]     # the seed's 0.05 g is below PX4's minimum
    assert ("param_clamped", "MPC_ACC_HOR") in {(k, d.get("name")) for k, d in events}
    # the speed limit leaves the position loop room: trajectory speed + MPC_XY_P x 2 e_max
    assert p.values["MPC_XY_VEL_MAX"] == pytest.approx(0.1 * cm.speed_margin + 1.5 * 2 * 0.1)
    assert p.values["MPC_YAWRAUTO_MAX"] == pytest.approx(math.degrees(0.2))
    assert ("param_missing", "MPC_VEL_MANUAL") in {(k, d.get("name")) for k, d in events}
    p.values["MPC_XY_CRUISE"] = 0.1                        # PX4 rewrites some parameters itself
    asyncio.run(cm.restore())
    assert p.values == p.boot                              # the user's values, all of them, back


def test_a_refused_speed_limit_keeps_the_autopilots_value_and_derates_the_profile():
    p = RecordingParams(refuse=("MPC_XY_VEL_MAX",))
    events = []
    cm = ControlManager(TABLE, p, on_event=lambda kind, **d: events.append(kind))
    rec = asyncio.run(cm.apply("cont1"))
    assert "MPC_XY_VEL_MAX" not in rec.params and p.values["MPC_XY_VEL_MAX"] == p.boot["MPC_XY_VEL_MAX"]
    assert "param_refused" in events and "profile_derated" in events
    assert cm.speed_scale["cont1"] == pytest.approx(0.5)
    assert cm.active.name == "cont1"


def test_observed_tracking_slows_a_profile_that_misses_e_max_and_relaxes_back():
    cm = ControlManager(TABLE)
    v0 = cm.select(None, profile="cont1").limits.max_vel_ned_m_s[0]
    assert cm.observe("cont1", 0.30, cycles=500) == pytest.approx(0.9 * 0.25 / 0.30)
    v1 = cm.select(None, profile="cont1").limits.max_vel_ned_m_s[0]
    assert v1 == pytest.approx(v0 * 0.9 * 0.25 / 0.30)
    # others untouched
    assert cm.select(None, profile="cont2").limits.max_vel_ned_m_s[0] == pytest.approx(0.25 * cm.speed_margin)
    assert cm.observe("cont1", 0.30, cycles=20) == pytest.approx(0.75)      # too short to learn from
    for _ in range(50):
        cm.observe("cont1", 5.0, cycles=500)
    assert cm.speed_scale["cont1"] == cm.min_speed_scale                  # never below the floor
    for _ in range(50):
        cm.observe("cont1", 0.05, cycles=500)
    assert cm.speed_scale["cont1"] == 1.0
