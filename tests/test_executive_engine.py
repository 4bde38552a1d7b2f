"""The pure BDI step: plan choice by context, failure → alternative, failure propagation, suspension
and resumption on primitive results, pause/resume, goal drop/suspend, missions refused while running.

No asyncio, no sockets: the engine is a pure function; these tests play the runtime by hand."""

from __future__ import annotations

import pytest

from companion.executive.beliefs import initial_beliefs
from companion.executive.engine import Engine
from companion.executive.missions import load_mission, load_mission_text
from companion.executive.plan_library import default_plan_library_path, load_plan_library, load_plan_library_text
from companion.executive.types import (
    BeliefUpdate, Cancel, Execute, IntentionBase, LoadMission, Notify, OperatorCommand, PostGoal,
    PrimitiveResult, Tick)
from asv_common.world import load_world
from tests.conftest import CONFIGS

LIB = load_plan_library(default_plan_library_path())
WORLD = load_world(CONFIGS / "worlds" / "plant.yaml")


class Driver:
    """Feeds events to the engine and keeps its state, like the runtime does."""

    def __init__(self, library=LIB, beliefs=None):
        self.engine = Engine(library)
        self.beliefs = beliefs or initial_beliefs()
        self.base = IntentionBase()
        self.t = 0.0
        self.log: list = []

    def send(self, event):
        self.t += 1.0
        self.beliefs, self.base, actions = self.engine.step(self.beliefs, self.base, event, self.t)
        self.log.extend(actions)
        return actions

    def executes(self, actions):
        return [a for a in actions if isinstance(a, Execute)]

    def notes(self, kind):
        return [a for a in self.log if isinstance(a, Notify) and a.kind == kind]

    def fly(self, actions, *, fail=lambda ex: None, max_steps=200):
        """Answer every Execute like a vehicle would (updating airborne on TakeOff/Land)."""
        for _ in range(max_steps):
            ex = self.executes(actions)
            if not ex:
                return actions
            (e,) = ex
            reason = fail(e)
            if reason:
                actions = self.send(PrimitiveResult(e.action_id, False, reason))
                continue
            if e.primitive == "TakeOff":
                self.send(BeliefUpdate({"airborne": True, "landed": False, "armed": True}))
            if e.primitive == "Land":
                self.send(BeliefUpdate({"airborne": False, "landed": True, "armed": False}))
            actions = self.send(PrimitiveResult(e.action_id, True))
        raise AssertionError("mission did not settle")


def mission_text(tasks: str, on_failure: str = "land") -> str:
    return f"name: t\non_failure: {on_failure}\ntasks:\n{tasks}"


def test_default_mission_runs_to_success_through_the_expected_primitives():
    d = Driver()
    m = load_mission(CONFIGS / "missions" / "inspection.yaml", LIB)
    d.fly(d.send(LoadMission(m)))
    prims = [a.primitive for a in d.log if isinstance(a, Execute)]
    assert prims == ["TakeOff", "Approach", "Approach", "ScanPass", "FlyLinearTo", "Hover", "FlyCircular",
                     "FlyLinearTo", "Land"]
    assert d.base.mission_status == "succeeded"
    assert all(i.status == "done" for i in d.base.intentions)
    assert d.beliefs.get("inspected") == "valve_panel" and d.beliefs.get("scanned") == "wall_a"


def test_plan_choice_by_context_takeoff_when_already_airborne():
    d = Driver(beliefs=initial_beliefs().updated({"airborne": True, "landed": False,
                                                  "position_ned_m": [1.0, 2.0, -1.0]}))
    (ex,) = d.executes(d.send(PostGoal("TakeOff", {"alt_m": 4.0})))
    assert ex.primitive == "FlyLinearTo" and ex.args["to"] == [1.0, 2.0, -4.0]
    d2 = Driver()
    (ex2,) = d2.executes(d2.send(PostGoal("TakeOff", {"alt_m": 4.0})))
    assert ex2.primitive == "TakeOff" and ex2.args == {"alt_m": 4.0}


def test_unreachable_first_viewpoint_fails_over_to_the_next():
    d = Driver(beliefs=initial_beliefs().updated({"airborne": True, "landed": False}))
    vps = [[17.5, 4.0, -2.0], [17.2, 2.5, -2.5]]
    actions = d.send(PostGoal("Inspect", {"object": "valve_panel", "viewpoints": vps, "dwell_s": 2.0}))
    d.fly(actions, fail=lambda e: "no_path" if e.primitive == "FlyLinearTo" and e.args["to"] == vps[0] else None)
    targets = [a.args["to"] for a in d.log if isinstance(a, Execute) and a.primitive == "FlyLinearTo"]
    # first: the planned move to vp0; then its own alternative (climb over) fails too; then vp1
    assert targets[0] == vps[0] and targets[-1] == vps[1]
    assert d.base.mission_status == "succeeded"
    failed = [n.data["plan"] for n in d.notes("plan_failed")]
    assert "inspect_from_viewpoint#0" in failed and "inspect_from_viewpoint#1" not in failed
    assert d.beliefs.get("inspected") == "valve_panel"


def test_alternative_radius_for_move_circular_largest_first():
    d = Driver(beliefs=initial_beliefs().updated({"airborne": True, "landed": False}))
    actions = d.send(PostGoal("MoveCircular", {"center": "tank", "radius_interval_m": [4.0, 6.0]}))
    d.fly(actions, fail=lambda e: "collision_risk" if e.args.get("radius_m", 0) > 5.5 else None)
    radii = [a.args["radius_m"] for a in d.log if isinstance(a, Execute)]
    assert radii == [6.0, 5.0]
    assert d.base.mission_status == "succeeded"


def test_failure_propagates_up_the_goal_hierarchy_and_fails_the_mission_with_safe_landing():
    d = Driver()
    m = load_mission_text(mission_text(
        "  - {task: TakeOff, alt_m: 3}\n"
        "  - {task: Inspect, object: valve_panel, viewpoints: [[17.5, 4, -2]]}\n"
        "  - {task: MoveTo, pos: [0, 0, -3]}\n"), LIB, WORLD)
    d.fly(d.send(LoadMission(m)), fail=lambda e: "no_path" if e.primitive == "FlyLinearTo" else None)
    assert d.base.mission_status == "failed"
    st = {i.label: i.status for i in d.base.intentions}
    assert st["1:TakeOff"] == "done" and st["2:Inspect"] == "failed" and st["3:MoveTo"] == "dropped"
    # the sub-task failure reached the mission task: MoveTo failed → Inspect instance failed → Inspect failed
    sub = d.notes("subtask_failed")
    assert sub and sub[0].data["task"] == "MoveTo"
    assert "no applicable plan for Inspect" in d.base.intention(2).reason
    # safe ending: a Land goal, and the vehicle was asked to land
    assert [a.primitive for a in d.log if isinstance(a, Execute)][-1] == "Land"
    assert d.notes("mission_failed")


def test_on_failure_continue_runs_the_remaining_tasks_but_reports_failure():
    d = Driver()
    m = load_mission_text(mission_text(
        "  - {task: TakeOff, alt_m: 3}\n"
        "  - {task: Approach, target: wall_a}\n"
        "  - {task: Land}\n", on_failure="continue"), LIB, WORLD)
    d.fly(d.send(LoadMission(m)), fail=lambda e: "denied" if e.primitive == "Approach" else None)
    assert [i.status for i in d.base.intentions] == ["done", "failed", "done"]
    assert d.base.mission_status == "failed"


def test_intention_suspends_while_a_primitive_runs_and_resumes_on_its_result():
    d = Driver()
    (ex,) = d.executes(d.send(PostGoal("TakeOff", {"alt_m": 3.0})))
    # unrelated events do not advance a suspended intention
    assert d.executes(d.send(BeliefUpdate({"battery_remaining": 0.9}))) == []
    assert d.executes(d.send(Tick())) == []
    assert d.base.intentions[0].stack[-1].waiting_action == ex.action_id
    # a result for another action is reported stale and changes nothing
    d.send(PrimitiveResult(ex.action_id + 100, True))
    assert d.notes("stale_result")
    d.send(BeliefUpdate({"airborne": True, "landed": False}))
    d.send(PrimitiveResult(ex.action_id, True))
    assert d.base.intentions[0].status == "done" and d.base.mission_status == "succeeded"


def test_pause_cancels_the_running_primitive_and_resume_reissues_it():
    d = Driver(beliefs=initial_beliefs().updated({"airborne": True, "landed": False}))
    (ex,) = d.executes(d.send(PostGoal("MoveTo", {"pos": [5.0, 0.0, -3.0]})))
    acts = d.send(OperatorCommand("pause"))
    assert [a for a in acts if isinstance(a, Cancel)] == [Cancel(ex.action_id, "pause")]
    assert d.beliefs.get("paused") is True
    # the cancelled primitive's result is ignored
    assert d.executes(d.send(PrimitiveResult(ex.action_id, False, "preempted"))) == []
    assert d.base.intentions[0].status == "active"
    (again,) = d.executes(d.send(OperatorCommand("resume")))
    assert again.primitive == "FlyLinearTo" and again.args["to"] == [5.0, 0.0, -3.0]
    assert again.action_id != ex.action_id
    d.send(PrimitiveResult(again.action_id, True))
    assert d.base.mission_status == "succeeded"


def test_takeover_and_handback_slide_autonomy():
    d = Driver(beliefs=initial_beliefs().updated({"airborne": True, "landed": False}))
    d.send(PostGoal("Hover", {"duration_s": 2.0}))
    d.send(OperatorCommand("takeover"))
    assert d.base.control == "operator" and d.beliefs.get("operator_control") is True
    d.send(OperatorCommand("resume"))
    assert d.notes("refused")[-1].data["reason"].startswith("the operator has control")
    (ex,) = d.executes(d.send(OperatorCommand("handback")))
    assert ex.primitive == "Hover" and d.base.control == "autonomous"


def test_goal_drop_suspend_and_resume():
    d = Driver()
    m = load_mission_text(mission_text(
        "  - {task: TakeOff, alt_m: 3}\n"
        "  - {task: Hover, duration_s: 5}\n"
        "  - {task: Approach, target: wall_a}\n"
        "  - {task: Land}\n"), LIB, WORLD)
    acts = d.send(LoadMission(m))
    (ex,) = d.executes(acts)
    d.send(BeliefUpdate({"airborne": True, "landed": False}))
    acts = d.send(PrimitiveResult(ex.action_id, True))
    (hover,) = d.executes(acts)
    assert hover.primitive == "Hover"
    # suspend the hover goal while it runs: its primitive is cancelled and the next goal starts
    acts = d.send(OperatorCommand("suspend", goal_id=2))
    assert any(isinstance(a, Cancel) for a in acts)
    (appr,) = d.executes(acts)
    assert appr.primitive == "Approach"
    # drop the landing goal (not yet started), resume the hover goal
    d.send(OperatorCommand("drop", goal_id=4))
    d.send(OperatorCommand("resume_goal", goal_id=2))
    acts = d.send(PrimitiveResult(appr.action_id, True))
    (hover2,) = d.executes(acts)   # the resumed goal runs its interrupted step again
    assert hover2.primitive == "Hover"
    d.send(PrimitiveResult(hover2.action_id, True))
    st = [i.status for i in d.base.intentions]
    assert st == ["done", "done", "done", "dropped"]
    assert d.base.mission_status == "failed"   # a required task was dropped: not a success
    assert d.notes("goal_dropped") and d.notes("goal_suspended") and d.notes("goal_resumed")


def test_mission_uploaded_while_one_runs_is_refused_not_merged():
    d = Driver()
    m = load_mission(CONFIGS / "missions" / "inspection.yaml", LIB)
    d.send(LoadMission(m))
    n = len(d.base.intentions)
    d.send(LoadMission(m))
    assert len(d.base.intentions) == n
    assert d.notes("mission_refused")


def test_task_timeout_fails_the_task():
    d = Driver(beliefs=initial_beliefs().updated({"airborne": True, "landed": False}))
    d.send(PostGoal("Hover", {"duration_s": 2.0}, constraints={"timeout_s": 3.0}))
    for _ in range(5):
        d.send(Tick())
    assert d.base.intentions[0].status == "failed" and "timed out" in d.base.intentions[0].reason
    assert [a for a in d.log if isinstance(a, Cancel)]


def test_constraints_are_inherited_by_sub_tasks_and_primitives():
    d = Driver(beliefs=initial_beliefs().updated({"airborne": True, "landed": False}))
    acts = d.send(PostGoal("Land", {"pos": [3.0, 3.0, 0.0]}, constraints={"profile": "cont2"}))
    (ex,) = d.executes(acts)
    assert ex.primitive == "FlyLinearTo" and ex.constraints == {"profile": "cont2"} and ex.task == "MoveTo"


def test_a_plan_that_loops_without_acting_is_stopped():
    text = """
tasks:
  A: {params: {}}
plans:
  - {name: a, task: A, body: [{wait: "airborne"}]}
"""
    lib = load_plan_library_text(text)
    d = Driver(library=lib)
    d.send(PostGoal("A", {}))
    assert d.base.intentions[0].status == "active"        # waiting, not spinning
    d.send(BeliefUpdate({"airborne": True}))
    assert d.base.intentions[0].status == "done"


def test_unavailable_tasks_are_refused_as_goals():
    d = Driver(beliefs=initial_beliefs().updated({"airborne": True, "landed": False}))
    d.send(PostGoal("Manipulate", {"object": "valve_panel"}))
    assert not d.base.intentions
    assert "not available" in d.notes("refused")[0].data["reason"]


@pytest.mark.parametrize("seed", range(20))
def test_random_failures_always_settle(seed):
    """Whatever fails, the mission ends (succeeded or failed) and never issues two primitives at once."""
    import random
    rng = random.Random(seed)
    d = Driver()
    m = load_mission(CONFIGS / "missions" / "inspection.yaml", LIB)
    d.fly(d.send(LoadMission(m)), fail=lambda e: "no_path" if rng.random() < 0.3 else None, max_steps=400)
    assert d.base.mission_status in ("succeeded", "failed")
    running = {}
    for a in d.log:
        if isinstance(a, Execute):
            assert not running, "two primitives at once"
            running[a.action_id] = a
        elif isinstance(a, Notify) and a.kind in ("action_done", "action_failed"):
            running.pop(a.data["action"], None)
        elif isinstance(a, Cancel):
            running.pop(a.action_id, None)


def test_beliefs_from_the_bridge_state_know_when_the_vehicle_flies():
    from companion.executive.beliefs import from_vehicle_state
    from mavlink_bridge.types import LandedState

    class S:
        def __init__(self, landed, armed, down):
            self.landed_state, self.armed, self.position_ned_m = landed, armed, (1.23, 4.56, down)
            self.mode, self.yaw_rad, self.link_ok, self.battery = "OFFBOARD", 0.5, True, None

    for ls in (LandedState.TAKING_OFF, LandedState.IN_AIR, LandedState.LANDING):
        b = from_vehicle_state(S(ls, True, -2.7))
        assert b["airborne"] is True and b["landed"] is False, ls
    b = from_vehicle_state(S(LandedState.ON_GROUND, False, 0.0))
    assert b["airborne"] is False and b["landed"] is True
    b = from_vehicle_state(S(LandedState.UNKNOWN, True, -3.0))      # no landed state: height decides
    assert b["airborne"] is True and b["position_ned_m"] == [1.2, 4.6, -3.0] and b["altitude_m"] == 3.0


def test_operator_status_text_shows_goals_and_stacks():
    from companion.executive.component import executive_text
    from companion.executive.intentions import summary
    d = Driver(beliefs=initial_beliefs().updated({"airborne": True, "landed": False}))
    d.send(PostGoal("Inspect", {"object": "valve_panel", "viewpoints": [[17.5, 4.0, -2.0]]}, label="panel"))
    d.send(OperatorCommand("pause"))
    text = executive_text(summary(d.base))
    assert "PAUSED" in text and "panel" in text and "active" in text
    assert "Inspect(object=valve_panel" in text and "MoveTo(pos=[17.5, 4, -2]" in text
