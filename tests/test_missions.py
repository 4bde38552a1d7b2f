"""Mission and plan-library validation: bad files are refused before anything flies, with errors that
name the file, the line and the field."""

from __future__ import annotations

import pytest

from companion.executive.expr import ExprError, parse_expr
from companion.executive.missions import load_mission, load_mission_text, mission_from_dict, mission_to_dict
from companion.executive.plan_library import default_plan_library_path, load_plan_library, load_plan_library_text
from asv_common.world import load_world
from asv_common.yamlio import ConfigError
from tests.conftest import CONFIGS

LIB = load_plan_library(default_plan_library_path())
WORLD = load_world(CONFIGS / "worlds" / "plant.yaml")


def mission(tasks: str, head: str = "") -> str:
    return f"name: m\n{head}tasks:\n{tasks}"


def err(text: str) -> ConfigError:
    with pytest.raises(ConfigError) as ei:
        load_mission_text(text, LIB, WORLD, source="m.yaml")
    return ei.value


def test_the_default_mission_is_valid_and_round_trips():
    m = load_mission(CONFIGS / "missions" / "inspection.yaml", LIB)
    assert [t.task for t in m.tasks] == ["TakeOff", "Approach", "Scan", "Inspect", "MoveCircular", "MoveTo", "Land"]
    assert m.tasks[5].args["pos"] == [0.0, 0.0, -3.0]          # a named pose, resolved
    assert m.tasks[2].constraints == {"min_clearance_m": 0.8, "timeout_s": 900.0, "max_speed_m_s": 0.5}
    assert m.tasks[1].constraints == {"min_clearance_m": 0.8, "timeout_s": 900.0}   # the mission's default
    assert [(t.task, t.args, t.constraints, t.label) for t in mission_from_dict(mission_to_dict(m)).tasks] == \
        [(t.task, t.args, t.constraints, t.label) for t in m.tasks]


@pytest.mark.parametrize("tasks, line, field, words", [
    ("  - {task: Inspect, object: boiler, viewpoints: [[1, 1, -2]]}\n", 3, "tasks[0].object", "unknown object"),
    ("  - {task: Scan, surface: valve_panel}\n", 3, "tasks[0].surface", "not a surface"),
    ("  - {task: Inspect, object: wall_a, viewpoints: [[1, 1, -2]]}\n", 3, "tasks[0].object", "not an inspectable"),
    ("  - {task: MoveTo}\n", 3, "tasks[0].pos", "missing required argument"),
    ("  - {task: MoveTo, pos: fast}\n", 3, "tasks[0].pos", "unknown pose name"),
    ("  - {task: TakeOff, alt_m: high}\n", 3, "tasks[0].alt_m", "expected a number"),
    ("  - {task: MoveTo, pos: [0, 0]}\n", 3, "tasks[0].pos", "expected a pose"),
    ("  - {task: MoveTo, pos: [0, 0, .nan]}\n", 3, "tasks[0].pos", "expected a pose"),
    ("  - {task: MoveTo, pos: [100, 0, -3]}\n", 3, "tasks[0].pos", "outside the geofence"),
    ("  - {task: MoveTo, pos: [8, 12, -3]}\n", 3, "tasks[0].pos", "inside the object 'tank'"),
    ("  - {task: MoveTo, pos: [0, 0, -3], speed: 3}\n", 3, "tasks[0].speed", "has no argument"),
    ("  - {task: Fly, pos: [0, 0, -3]}\n", 3, "tasks[0].task", "unknown task"),
    ("  - {task: Manipulate, object: valve_panel}\n", 3, "tasks[0].task", "not available yet"),
    ("  - {task: Dock, target: wall_a, force_n: 40}\n", 3, "tasks[0].force_n", "may push at most 10 N"),
    ("  - {task: Dock, target: wall_a, force_n: -2}\n", 3, "tasks[0].force_n", "may push"),
    ("  - {task: Dock, target: rack_leg_w}\n", 3, "tasks[0].target", "not a surface"),
    ("  - {task: WallSlide, distance_m: 1}\n", 3, "tasks[0].task", "put a Dock task before it"),
    ("  - {task: Dock, target: wall_a}\n  - {task: UnDock}\n  - {task: WallSlide, distance_m: 1}\n", 5,
     "tasks[2].task", "needs the vehicle docked"),
    ("  - {task: Dock, target: wall_a}\n  - {task: WallSlide, distance_m: 20}\n", 4, "tasks[1].distance_m",
     "the face allows at most 15.70 m"),
    ("  - {task: Dock, target: wall_a}\n  - {task: WallSlide, distance_m: 8, direction: down}\n", 4,
     "tasks[1].distance_m", "at most 7.70 m"),
    ("  - {task: Dock, target: wall_a}\n  - {task: WallSlide, distance_m: 1, speed_m_s: 0.3}\n", 4,
     "tasks[1].speed_m_s", "slides at most 0.15 m/s"),
    ("  - {task: Dock, target: wall_a}\n  - {task: WallSlide, distance_m: 1, direction: sideways}\n", 4,
     "tasks[1].direction", "not one of"),
    ("  - {task: Dock, target: tank}\n  - {task: WallSlide, distance_m: 1}\n", 4, "tasks[1].direction",
     "only up / down"),
    ("  - {task: ContactScan, surface: tank}\n", 3, "tasks[0].surface", "flat (box) surface"),
    ("  - {task: ContactScan, surface: wall_a, length_m: 17}\n", 3, "tasks[0].length_m", "at most 15.70 m"),
    ("  - {task: ContactScan, surface: wall_a, rows: 9}\n", 3, "tasks[0].rows", "7.70 m high"),
    ("  - {task: ContactScan, surface: wall_a, rows: 1.5}\n", 3, "tasks[0].rows", "whole number"),
    ("  - {task: ContactScan, surface: wall_a, speed_m_s: 1}\n", 3, "tasks[0].speed_m_s", "at most 0.15"),
    ("  - {task: ContactScan, surface: wall_a, force_n: 12}\n", 3, "tasks[0].force_n", "may push at most 10 N"),
    ("  - {task: MoveCircular, center: tank, radius_interval_m: [1, 5]}\n", 3, "tasks[0].radius_interval_m",
     "does not clear"),
    ("  - {task: MoveCircular, center: tank, radius_interval_m: [5, 4]}\n", 3, "tasks[0].radius_interval_m",
     "interval"),
    ("  - {task: Inspect, object: valve_panel, viewpoints: []}\n", 3, "tasks[0].viewpoints", "non-empty"),
    ("  - {task: Hover, duration_s: 3, constraints: {max_speed_m_s: -1}}\n", 3,
     "tasks[0].constraints.max_speed_m_s", "must be > 0"),
    ("  - {task: Hover, constraints: {speedy: true}}\n", 3, "tasks[0].constraints.speedy", "unknown constraint"),
    ("  - {task: Approach, target: pallet_stack}\n", 3, "tasks[0].target", "not in the prior map"),
    ("  - {task: Hover}\n  - {task: Hover, label: 1:Hover}\n", 4, "tasks[1].label", "duplicate"),
])
def test_bad_tasks_are_rejected_naming_line_and_field(tasks, line, field, words):
    e = err(mission(tasks))
    assert e.source == "m.yaml" and e.line == line and e.field == field, str(e)
    assert words in str(e), str(e)
    assert str(e).startswith(f"m.yaml:{line}: {field}: ")


def test_geofence_and_top_level_errors():
    e = err(mission("  - {task: Hover}\n", "geofence: {min_ned_m: [-100, -20, -12], max_ned_m: [40, 20, 0]}\n"))
    assert e.field == "geofence.min_ned_m" and "inside the world bounds" in str(e)
    e = err(mission("  - {task: MoveTo, pos: [30, 0, -3]}\n",
                    "geofence: {min_ned_m: [-5, -5, -10], max_ned_m: [25, 5, 0]}\n"))
    assert e.field == "tasks[0].pos" and "geofence" in str(e)
    e = err("name: m\ntasks: []\n")
    assert e.field == "tasks" and "at least one task" in str(e)
    e = err("name: m\nflavour: x\ntasks:\n  - {task: Hover}\n")
    assert e.field == "flavour" and e.line == 2
    e = err(mission("  - {task: Hover}\n", "on_failure: panic\n"))
    assert e.field == "on_failure"
    with pytest.raises(ConfigError) as ei:
        load_mission_text("name: m\ntasks:\n  - {task: Hover}\n", LIB, None, source="m.yaml")
    assert ei.value.field == "world"
    e = err("name: m\ntasks: [\n")
    assert "not valid YAML" in str(e)


def test_unknown_profile_is_rejected_when_profiles_are_given():
    with pytest.raises(ConfigError) as ei:
        load_mission_text(mission("  - {task: Hover, constraints: {profile: turbo}}\n"), LIB, WORLD,
                          source="m.yaml", profiles=("cont1", "cont2", "cont3"))
    assert ei.value.field == "tasks[0].constraints.profile"


# ------------------------------------------------------------------ plan library

LIB_HEAD = """tasks:
  A: {params: {x: {type: number, default: 1}}}
  B: {params: {}}
plans:
"""


def lib_err(plans: str) -> ConfigError:
    with pytest.raises(ConfigError) as ei:
        load_plan_library_text(LIB_HEAD + plans, "lib.yaml")
    return ei.value


def test_plan_library_cycle_is_an_error_naming_the_closing_step():
    e = lib_err("  - {name: a, task: A, body: [{achieve: B}]}\n"
                "  - {name: b, task: B, body: [{do: Brake}, {achieve: A, args: {x: 2}}]}\n")
    assert "cycle" in str(e) and ("A -> B -> A" in str(e) or "B -> A -> B" in str(e))
    assert e.line in (6, 7) and e.field.endswith(".achieve")


@pytest.mark.parametrize("plans, line, field, words", [
    ("  - {name: a, task: A, body: [{do: Teleport}]}\n  - {name: b, task: B, body: [{do: Brake}]}\n",
     5, "plans[0].body[0].do", "unknown motion primitive"),
    ("  - {name: a, task: A, body: [{do: FlyLinearTo}]}\n  - {name: b, task: B, body: [{do: Brake}]}\n",
     5, "plans[0].body[0].args", "needs argument(s) ['to']"),
    ("  - {name: a, task: A, body: [{do: Hover, args: {duration_s: 1, colour: 2}}]}\n"
     "  - {name: b, task: B, body: [{do: Brake}]}\n", 5, "plans[0].body[0].args.colour", "has no argument"),
    ("  - {name: a, task: A, context: 'airbourne', body: [{do: Brake}]}\n"
     "  - {name: b, task: B, body: [{do: Brake}]}\n", 5, "plans[0].context", "unknown name"),
    ("  - {name: a, task: A, context: '__import__(\"os\")', body: [{do: Brake}]}\n"
     "  - {name: b, task: B, body: [{do: Brake}]}\n", 5, "plans[0].context", "only these functions"),
    ("  - {name: a, task: A, body: [{achieve: C}]}\n  - {name: b, task: B, body: [{do: Brake}]}\n",
     5, "plans[0].body[0].achieve", "unknown task"),
    ("  - {name: a, task: A, body: [{do: Brake}]}\n", 3, "tasks.B", "has no plan"),
    ("  - {name: a, task: A, body: []}\n  - {name: b, task: B, body: [{do: Brake}]}\n",
     5, "plans[0].body", "at least one step"),
    ("  - {name: a, task: A, body: [{do: Brake}]}\n  - {name: a, task: B, body: [{do: Brake}]}\n",
     6, "plans[1].name", "duplicate"),
])
def test_plan_library_errors_name_line_and_field(plans, line, field, words):
    e = lib_err(plans)
    assert e.line == line and e.field == field, str(e)
    assert words in str(e), str(e)


def test_contact_tasks_dock_and_undock_available_manipulate_not_yet():
    assert {p.name: p.available for p in LIB.plans if p.task in ("Dock", "UnDock", "Manipulate")} == {
        "dock_after_approach": True, "undock": True, "manipulate_docked": False}
    ok, why = LIB.task_available("Manipulate")
    assert not ok and "Manipulate" in why and "not implemented" in why
    for t in ("TakeOff", "Land", "Hover", "MoveTo", "MoveCircular", "Scan", "Inspect", "Brake", "Approach",
              "Dock", "UnDock"):
        assert LIB.task_available(t)[0], t


@pytest.mark.parametrize("src", ["__import__('os').system('x')", "open('f')", "a.__class__", "(lambda: 1)()",
                                 "[x for x in y]", "x[1:2]", "f'{x}'", "x := 1"])
def test_expression_language_refuses_anything_but_the_whitelist(src):
    with pytest.raises(ExprError):
        e = parse_expr(src)
        e.evaluate(lambda n: 0)


def test_expression_language_evaluates_what_plans_need():
    env = {"airborne": True, "battery_remaining": 0.5, "pos": [1.0, 2.0, -3.0], "inspected": {"a": True},
           "radius_interval_m": [4.0, 6.0]}
    look = env.__getitem__
    assert parse_expr("airborne and battery_remaining > 0.3").evaluate(look) is True
    assert parse_expr("[pos[0], pos[1], pos[2] - 2.0]").evaluate(look) == [1.0, 2.0, -5.0]
    assert parse_expr("linspace(radius_interval_m[1], radius_interval_m[0], 3)").evaluate(look) == [6.0, 5.0, 4.0]
    assert parse_expr("not airborne or pos == None").evaluate(look) is False
    assert parse_expr("'a' in inspected").evaluate(look) is True
    with pytest.raises(ExprError):
        parse_expr("pos[7]").evaluate(look)


def test_the_contact_mission_docks_then_contact_scans_wall_a_and_slides_are_allowed_while_docked():
    m = load_mission(CONFIGS / "missions" / "contact_inspection.yaml", LIB)
    assert [t.task for t in m.tasks] == ["TakeOff", "Approach", "Dock", "UnDock", "ContactScan", "MoveTo", "Land"]
    scan = m.tasks[4].args
    assert scan["surface"] == "wall_a" and scan["rows"] == 2 and scan["length_m"] == 1.0
    ok = load_mission_text("name: m\ntasks:\n  - {task: Dock, target: wall_a}\n"
                           "  - {task: WallSlide, distance_m: 1.5, direction: left, speed_m_s: 0.1}\n"
                           "  - {task: WallSlide, distance_m: 1, direction: up}\n  - {task: UnDock}\n",
                           LIB, WORLD, source="m.yaml")
    assert [(t.task, t.args.get("direction")) for t in ok.tasks] == [("Dock", None), ("WallSlide", "left"),
                                                                   ("WallSlide", "up"), ("UnDock", None)]
    assert "_surface" not in ok.tasks[1].args
