"""Reactions of the plan library (vehicle health): low battery → return and land, position lost → land,
stale telemetry → hold and wait (the mission resumes) then land, tracking degraded → return; the beliefs
derived from the bridge's state; the library's validation of reactions.  Pure engine, no sockets."""

from __future__ import annotations

from types import SimpleNamespace

import pytest

from asv_common.yamlio import ConfigError
from companion.executive.beliefs import HealthLimits, cells_of, health_beliefs
from companion.executive.checkpoint import load, save
from companion.executive.missions import load_mission
from companion.executive.plan_library import load_plan_library_text
from companion.executive.types import BeliefUpdate, Cancel, Execute, LoadMission, PrimitiveResult
from tests.conftest import CONFIGS
from tests.test_executive_engine import LIB, Driver

MISSION = load_mission(CONFIGS / "missions" / "inspection.yaml", LIB)


def _airborne_in_mission():
    d = Driver()
    acts = d.send(LoadMission(MISSION))
    (take,) = d.executes(acts)
    d.send(BeliefUpdate({"airborne": True, "landed": False, "armed": True}))
    acts = d.send(PrimitiveResult(take.action_id, True))
    (nxt,) = d.executes(acts)
    return d, nxt


def test_low_battery_ends_the_mission_returns_home_and_lands_with_a_reason():
    d, running = _airborne_in_mission()
    acts = d.send(BeliefUpdate({"battery_low": True, "battery_remaining": 0.18, "position_ned_m": [5, 3, -3]}))
    assert any(isinstance(a, Cancel) and a.action_id == running.action_id for a in acts)
    (r,) = d.notes("reaction")
    assert r.data["reaction"] == "battery_low_return" and r.data["reason"] == "battery low"
    assert r.data["beliefs"]["battery_low"] is True and r.data["preempted"] is not None
    (fly,) = d.executes(acts)
    assert fly.primitive == "FlyLinearTo" and list(fly.args["to"]) == [0.0, 0.0, -3]   # over home, same height
    d.fly(d.send(PrimitiveResult(fly.action_id, True)))
    prims = [a.primitive for a in d.log if isinstance(a, Execute)]
    assert prims[-1] == "Land"
    assert d.base.mission_status == "failed" and "battery low" in d.base.mission_reason
    # edge-triggered: still low, nothing fires again
    d.send(BeliefUpdate({"battery_remaining": 0.17}))
    assert len(d.notes("reaction")) == 1


def test_position_lost_lands_and_stale_telemetry_holds_then_resumes():
    d, running = _airborne_in_mission()
    acts = d.send(BeliefUpdate({"telemetry_fresh": False, "telemetry_age_s": 2.0, "position_valid": False}))
    (r,) = d.notes("reaction")                   # a stale stream is not a lost position: hold, do not land
    assert r.data["reaction"] == "telemetry_stale_hold" and r.data["mission_policy"] == "suspend"
    assert any(isinstance(a, Cancel) for a in acts) and not d.executes(acts)
    assert d.base.intention(running.intention_id).status == "suspended"
    acts = d.send(BeliefUpdate({"telemetry_fresh": True, "telemetry_age_s": 0.0, "position_valid": True}))
    (again,) = d.executes(acts)                  # the interrupted primitive runs again from where it is
    assert again.primitive == running.primitive and again.intention_id == running.intention_id
    assert d.notes("goal_resumed")
    # stale for 10 s: land, mission over
    d.send(BeliefUpdate({"telemetry_fresh": False, "telemetry_age_s": 2.0}))
    acts = d.send(BeliefUpdate({"telemetry_age_s": 10.0}))
    assert [n.data["reaction"] for n in d.notes("reaction")][-1] == "telemetry_lost_land"
    assert [a.primitive for a in d.executes(acts)] == ["Land"]
    # a lost position with the telemetry fresh: land
    d2, _ = _airborne_in_mission()
    acts = d2.send(BeliefUpdate({"position_valid": False}))
    assert d2.notes("reaction")[0].data["reaction"] == "position_lost_land"
    assert [a.primitive for a in d2.executes(acts)] == ["Land"]


def test_tracking_failures_make_tracking_not_ok_and_return():
    d, running = _airborne_in_mission()
    acts = d.send(PrimitiveResult(running.action_id, False, "tracking_error: left the tube"))
    assert d.beliefs.get("tracking_failures") == 1 and d.beliefs.get("tracking_ok")
    (alt,) = d.executes(acts)
    d.send(PrimitiveResult(alt.action_id, False, "tracking_error: again"))
    assert d.beliefs.get("tracking_ok") is False
    assert d.notes("reaction")[0].data["reaction"] == "tracking_degraded_return"


def test_operator_in_control_or_no_mission_defers_the_reaction():
    d, _ = _airborne_in_mission()
    from companion.executive.types import OperatorCommand
    d.send(OperatorCommand("takeover"))
    acts = d.send(BeliefUpdate({"battery_low": True}))
    assert not d.executes(acts) and d.notes("reaction_deferred") and not d.notes("reaction")
    idle = Driver()                           # flying on the operator's verbs, no mission: theirs to decide
    acts = idle.send(BeliefUpdate({"airborne": True, "landed": False, "battery_low": True}))
    assert not idle.executes(acts) and idle.notes("reaction_deferred")[0].data["detail"] == "no mission is running"


def test_checkpoint_keeps_reaction_state(tmp_path):
    d, _ = _airborne_in_mission()
    d.send(BeliefUpdate({"telemetry_fresh": False, "telemetry_age_s": 2.0}))
    save(tmp_path / "c.json", d.beliefs, d.base, mission=None, now_s=1.0)
    _, base, _ = load(tmp_path / "c.json")
    assert base.reactions_active == ("telemetry_stale_hold",)
    assert base.intentions[0].reaction == "telemetry_stale_hold" and base.intentions[0].resumes


def test_health_beliefs_from_a_state_snapshot():
    lim = HealthLimits(telemetry_timeout_s=1.5, battery_low_fraction=0.2, battery_low_cell_v=3.5)
    ok = SimpleNamespace(heartbeat_time_s=9.9, attitude_time_s=9.8, sys_status_time_s=9.5, position_time_s=9.9,
                         link_ok=True, health=SimpleNamespace(gps_ok=True),
                         battery=SimpleNamespace(remaining=0.5, voltage_v=15.6),
                         home=SimpleNamespace(position_ned_m=(1.0, 2.0, 0.2)))
    b = health_beliefs(ok, 10.0, lim, cells=4)
    assert b == {"telemetry_fresh": True, "telemetry_age_s": 0.0, "position_valid": True, "battery_low": False,
                 "home_ned_m": [1.0, 2.0, 0.2]}
    gps = SimpleNamespace(**{**vars(ok), "position_time_s": 7.0, "health": SimpleNamespace(gps_ok=False)})
    assert health_beliefs(gps, 10.0, lim)["position_valid"] is False
    assert health_beliefs(gps, 10.0, lim)["telemetry_fresh"] is True
    stale = SimpleNamespace(**{**vars(ok), "attitude_time_s": 6.0})
    assert health_beliefs(stale, 10.0, lim)["telemetry_fresh"] is False
    assert health_beliefs(stale, 10.0, lim)["telemetry_age_s"] == 4.0
    sag = SimpleNamespace(**{**vars(ok), "battery": SimpleNamespace(remaining=0.6, voltage_v=13.2)})
    assert health_beliefs(sag, 10.0, lim, cells=4)["battery_low"] is True        # 3.3 V a cell
    assert health_beliefs(sag, 10.0, lim, cells=0)["battery_low"] is False       # cell count unknown
    assert cells_of(16.8) == 4 and cells_of(12.6) == 3 and cells_of(0.0) == 0
    assert health_beliefs(stale, 10.0, lim, speed=4.0)["telemetry_fresh"] is True   # 6 s timeout at 4x


LIB_HEAD = """
tasks:
  Land:
    params: {}
plans:
  - name: land
    task: Land
    body:
      - do: Land
"""


@pytest.mark.parametrize("reactions, where", [
    ("  - {name: r, when: 'batt_low', task: Land}\n", "reactions[0].when: unknown name"),
    ("  - {name: r, when: 'battery_low', task: Fly}\n", "reactions[0].task: unknown task"),
    ("  - {name: r, when: 'battery_low', task: Land, mission: later}\n", "reactions[0].mission"),
    ("  - {name: r, when: 5, task: Land}\n", "reactions[0].when: expected a condition"),
    ("  - {name: r, when: 'battery_low', task: Land, args: {x: 1}}\n", "reactions[0].args.x"),
    ("  - {name: r, when: 'battery_low', task: Land}\n  - {name: r, when: 'airborne', task: Land}\n",
     "reactions[1].name: duplicate"),
])
def test_bad_reactions_are_load_errors(reactions, where):
    with pytest.raises(ConfigError) as e:
        load_plan_library_text(LIB_HEAD + "reactions:\n" + reactions, "lib.yaml")
    assert where in str(e.value) and "lib.yaml:" in str(e.value)


def test_an_autopilot_reboot_ends_the_mission_even_while_holding_for_telemetry():
    d, _ = _airborne_in_mission()
    d.send(BeliefUpdate({"telemetry_fresh": False, "telemetry_age_s": 2.0, "link_ok": False}))
    assert d.notes("reaction")[-1].data["reaction"] == "telemetry_stale_hold"
    # the link is back and the autopilot's clock went back in the same poll: it restarted, nothing resumes
    acts = d.send(BeliefUpdate({"telemetry_fresh": True, "telemetry_age_s": 0.0, "link_ok": True,
                                "autopilot_rebooted": True, "airborne": False, "landed": True}))
    assert d.notes("reaction")[-1].data["reaction"] == "autopilot_rebooted_end"
    assert not d.notes("goal_resumed")
    assert [a.primitive for a in d.executes(acts)] == []          # on the ground: Land is a check
    assert d.base.mission_status == "failed" and "autopilot rebooted" in d.base.mission_reason
    st = SimpleNamespace(attitude_time_s=9.9, sys_status_time_s=9.9, reboot_time_s=5.0)
    assert health_beliefs(st, 10.0)["autopilot_rebooted"] is True
    assert health_beliefs(st, 40.0)["autopilot_rebooted"] is False


def test_tracking_failures_count_only_in_a_row():
    d, running = _airborne_in_mission()
    acts = d.send(PrimitiveResult(running.action_id, False, "tracking_error: once"))
    (alt,) = d.executes(acts)
    d.send(PrimitiveResult(alt.action_id, True))                 # the alternative flew: the count starts again
    assert d.beliefs.get("tracking_failures") == 0 and d.beliefs.get("tracking_ok") is True
    assert not d.notes("reaction")


def test_a_stream_not_seen_yet_is_as_old_as_the_link_not_stale_at_once():
    """A mission may start within milliseconds of the link coming up, before a 1 Hz stream (SYS_STATUS)
    has sent its first message: that is not stale telemetry (a CI flight once landed at once on it)."""
    lim = HealthLimits(telemetry_timeout_s=1.5)
    young = SimpleNamespace(heartbeat_time_s=10.0, attitude_time_s=None, sys_status_time_s=None,
                            position_time_s=None, link_up_time_s=9.9, link_ok=True,
                            health=SimpleNamespace(gps_ok=True), battery=None, home=None)
    b = health_beliefs(young, 10.0, lim)
    assert b["telemetry_fresh"] is True and b["telemetry_age_s"] == 0.0 and b["position_valid"] is True
    # position arriving, SYS_STATUS not yet: its default health (gps_ok False) is not a lost position
    early = SimpleNamespace(**{**vars(young), "position_time_s": 9.95, "health": SimpleNamespace(gps_ok=False)})
    assert health_beliefs(early, 10.0, lim)["position_valid"] is True
    old = SimpleNamespace(**{**vars(young), "link_up_time_s": 5.0})       # up 5 s, still nothing
    b = health_beliefs(old, 10.0, lim)
    assert b["telemetry_fresh"] is False and b["telemetry_age_s"] == 5.0 and b["position_valid"] is False
    never = SimpleNamespace(**{**vars(young), "link_up_time_s": None})    # no link ever: infinitely old
    assert health_beliefs(never, 10.0, lim)["telemetry_age_s"] == 1e6


def test_ages_across_the_clocks_sync_jump_count_from_the_jump():
    """The companion's clock jumps forward when it first syncs to the vehicle's time (by the time the
    autopilot has already run: 5.5 s seen at --speed 4); stamps from before it are not old telemetry."""
    lim = HealthLimits(telemetry_timeout_s=1.5)
    st = SimpleNamespace(heartbeat_time_s=6.4, attitude_time_s=6.4, sys_status_time_s=6.0, position_time_s=6.4,
                         link_up_time_s=6.0, link_ok=True, health=SimpleNamespace(gps_ok=True), battery=None,
                         home=None)
    assert health_beliefs(st, 12.3, lim)["telemetry_fresh"] is False              # what it looked like
    b = health_beliefs(st, 12.3, lim, since_s=12.2)                               # the clock jumped to 12.2
    assert b["telemetry_fresh"] is True and b["position_valid"] is True
    assert health_beliefs(st, 14.0, lim, since_s=12.2)["telemetry_fresh"] is False  # then nothing for 1.8 s


def test_the_vehicle_clock_says_when_it_jumped():
    from companion.clock import VehicleClock
    c = VehicleClock(4.0)
    assert c.jumped_at_s is None
    c.observe(c._wall(), 100.0)
    assert c.jumped_at_s is not None and abs(c.jumped_at_s - 100.0) < 0.5
