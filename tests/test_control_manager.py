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
    ("profiles:\n  - {name: a, index: 1, e_max_m: 0, max_vel_m_s: [1,1,1], max_acc_m_s2: [1,1,1], max_jerk_m_s3: [1,1,1]}\n"
     "yaw: {max_step_rad: 0.1, max_rate_rad_s: 0.2, max_acc_rad_s2: 1, max_jerk_rad_s3: 1}\n", "p.yaml:2: profiles\\[0\\].e_max_m: 0 must be > 0"),
    ("profiles:\n  - {name: a, index: 1, e_max_m: 1, max_vel_m_s: [1,-1,1], max_acc_m_s2: [1,1,1], max_jerk_m_s3: [1,1,1]}\n"
     "yaw: {max_step_rad: 0.1, max_rate_rad_s: 0.2, max_acc_rad_s2: 1, max_jerk_rad_s3: 1}\n", "max_vel_m_s"),
    ("profiles:\n  - {name: a, index: 1, e_max_m: 1, max_vel_m_s: [1,1,1], max_acc_m_s2: [1,1,1], max_jerk_m_s3: [1,1,1], colour: red}\n"
     "yaw: {max_step_rad: 0.1, max_rate_rad_s: 0.2, max_acc_rad_s2: 1, max_jerk_rad_s3: 1}\n", "unknown field"),
    ("profiles:\n  - {name: a, index: 1, e_max_m: 1, max_vel_m_s: [1,1,1], max_acc_m_s2: [1,1,1], max_jerk_m_s3: [1,1,1]}\n"
     "yaw: {max_step_rad: 0.1, max_rate_rad_s: 0.2, max_acc_rad_s2: 1, max_jerk_rad_s3: 1}\ndefault: b\n", "default"),
])
def test_bad_profile_files_name_the_line_and_field(text, match):
    with pytest.raises(ConfigError, match=match):
        load_profiles_text(text, "p.yaml")


class RecordingParams:
    """In-memory parameter store standing in for mavlink_bridge's ParamClient (same async API)."""

    def __init__(self, has_profile_param: bool):
        self.values = {"ASV_CTRL_PROF": 1} if has_profile_param else {}
        self.sets: list[tuple[str, float]] = []

    async def get(self, name):
        if name not in self.values:
            raise LookupError(f"parameter {name}: no answer")
        return self.values[name]

    async def set(self, name, value):
        self.sets.append((name, value))
        self.values[name] = value
        return value


@pytest.mark.parametrize("has_prof", [True, False])
def test_apply_sets_px4_parameters_with_or_without_the_profile_parameter(has_prof):
    p = RecordingParams(has_prof)
    cm = ControlManager(TABLE, p)
    rec = asyncio.run(cm.apply("cont3"))
    names = [n for n, _ in p.sets]
    assert ("ASV_CTRL_PROF" in names) is has_prof and rec.profile_param is has_prof
    assert p.values["MPC_XY_VEL_MAX"] == 0.1 and p.values["MPC_ACC_HOR"] == pytest.approx(0.4903325)
    assert p.values["MPC_YAWRAUTO_MAX"] == pytest.approx(math.degrees(0.2))
    assert p.values["MPC_XY_ERR_MAX"] == 0.1 and cm.active.name == "cont3"
    if has_prof:
        assert p.values["ASV_CTRL_PROF"] == 3


def test_observed_tracking_slows_a_profile_that_misses_e_max_and_relaxes_back():
    cm = ControlManager(TABLE)
    v0 = cm.select(None, profile="cont1").limits.max_vel_ned_m_s[0]
    assert cm.observe("cont1", 0.30, cycles=500) == pytest.approx(0.9 * 0.25 / 0.30)
    v1 = cm.select(None, profile="cont1").limits.max_vel_ned_m_s[0]
    assert v1 == pytest.approx(v0 * 0.9 * 0.25 / 0.30)
    assert cm.select(None, profile="cont2").limits.max_vel_ned_m_s[0] == pytest.approx(0.25 * cm.speed_margin)  # others untouched
    assert cm.observe("cont1", 0.30, cycles=20) == pytest.approx(0.75)      # too short to learn from
    for _ in range(50):
        cm.observe("cont1", 5.0, cycles=500)
    assert cm.speed_scale["cont1"] == cm.min_speed_scale                  # never below the floor
    for _ in range(50):
        cm.observe("cont1", 0.05, cycles=500)
    assert cm.speed_scale["cont1"] == 1.0
