"""The executor between the engine and the low level, with the real path planner on the plant world and
a recording stand-in for the Primitive Supervisor (it moves the vehicle to where it was sent): planned
paths keep clear of the plant, unreachable goals fail with the planner's reason (which makes the
engine try the alternative), blocked circles are refused, and the default mission plans end to end."""

from __future__ import annotations

import asyncio

import numpy as np

from companion.executive.beliefs import initial_beliefs
from companion.executive.engine import Engine
from companion.executive.executor import MotionExecutor
from companion.executive.missions import load_mission, load_mission_text
from companion.executive.plan_library import default_plan_library_path, load_plan_library
from companion.executive.runtime import Outcome
from companion.executive.types import Execute, IntentionBase, LoadMission, PrimitiveResult
from asv_common.world import load_world, load_world_text
from tests.conftest import CONFIGS

LIB = load_plan_library(default_plan_library_path())
WORLD = load_world(CONFIGS / "worlds" / "plant.yaml")


class State:
    def __init__(self):
        self.position_ned_m = (0.0, 0.0, 0.0)
        self.yaw_rad = 0.0
        self.armed = False
        self.landed_state = "ON_GROUND"


class Teleport:
    """Stands in for the Primitive Supervisor: records what it is asked and moves the vehicle there."""

    def __init__(self, st: State):
        self.st = st
        self.calls: list = []
        self.flown: list = [np.asarray(st.position_ned_m)]

    def _go(self, p):
        self.st.position_ned_m = tuple(float(x) for x in p[:3])
        self.flown.append(np.asarray(self.st.position_ned_m))

    async def takeoff(self, alt_m, cons):
        self.calls.append(("takeoff", alt_m))
        self.st.armed, self.st.landed_state = True, "IN_AIR"
        self._go((self.st.position_ned_m[0], self.st.position_ned_m[1], -alt_m))
        return Outcome(True)

    async def land(self, cons):
        self.calls.append(("land",))
        self._go((self.st.position_ned_m[0], self.st.position_ned_m[1], 0.0))
        self.st.armed, self.st.landed_state = False, "ON_GROUND"
        return Outcome(True)

    async def fly_path(self, poses, cons, segments=None):
        self.calls.append(("path", list(poses)))
        for q in poses:
            self._go(q)
        return Outcome(True)

    async def fly_circle(self, p1, p2, p3, face, cons, arc=False):
        self.calls.append(("circle", p1, p2, p3))
        return Outcome(True)

    async def approach(self, wall_point, d, n, cons):
        self.calls.append(("approach", wall_point, d, n))
        self._go(np.asarray(wall_point) + np.asarray(n) * d)
        return Outcome(True)

    async def hover(self, duration_s, yaw, cons):
        self.calls.append(("hover", duration_s, yaw))
        return Outcome(True)

    async def brake(self):
        return Outcome(True)

    async def hold(self, reason):
        pass


def run_mission(mission, world=WORLD):
    st = State()
    fl = Teleport(st)
    ex = MotionExecutor(fl, world, state_source=lambda: st, planner_timeout_s=0.5)
    eng = Engine(LIB)
    from companion.executive.beliefs import from_vehicle_state
    b, base = initial_beliefs(), IntentionBase()
    b, base, acts = eng.step(b, base, LoadMission(mission), 0.0)
    results = []
    for k in range(200):
        exe = [a for a in acts if isinstance(a, Execute)]
        if not exe:
            break
        out = asyncio.run(ex.execute(exe[0], b))
        results.append((exe[0].primitive, out))
        b = b.updated(from_vehicle_state(st))
        b, base, acts = eng.step(b, base, PrimitiveResult(exe[0].action_id, out.ok, out.reason), float(k))
    return base, fl, ex, results


def test_default_mission_plans_clear_paths_through_the_plant():
    m = load_mission(CONFIGS / "missions" / "inspection.yaml", LIB)
    base, fl, ex, results = run_mission(m)
    assert base.mission_status == "succeeded", results
    kinds = [c[0] for c in fl.calls]
    assert kinds[0] == "takeoff" and kinds[-1] == "land" and "circle" in kinds and "approach" in kinds
    # every planned free-flight path keeps the mission's clearance from the plant (dense re-check)
    for label, path in ex.planned_paths:
        if label.startswith("circle") or label.startswith("Scan"):
            continue
        p = np.asarray(path)
        dense = np.concatenate([np.linspace(a, b, max(2, int(np.linalg.norm(b - a) / 0.05)))
                                for a, b in zip(p[:-1], p[1:])])
        d = WORLD.known_only().signed_distance_m(dense)
        assert d.min() >= 0.8 - 0.05, (label, d.min())
    # the inspection hover faces the valve panel
    (hover,) = [c for c in fl.calls if c[0] == "hover"]
    assert abs(hover[2]) < 0.6      # panel is north-east-ish of the viewpoint, wall faces north


CAGE = """
name: cage
origin: {lat_deg: 47.0, lon_deg: 8.0, alt_m: 400.0}
bounds_ned_m: {min: [-10, -10, -10], max: [20, 20, 0]}
objects:
  - {name: panel, type: box, center_ned_m: [12, 0, -2], size_m: [0.1, 1.0, 0.8], object: true}
  # a closed box of walls around the point (6, 0, -3): free inside, unreachable from outside
  - {name: cage_n, type: box, center_ned_m: [7.5, 0, -3], size_m: [0.2, 3.2, 4.2]}
  - {name: cage_s, type: box, center_ned_m: [4.5, 0, -3], size_m: [0.2, 3.2, 4.2]}
  - {name: cage_e, type: box, center_ned_m: [6, 1.5, -3], size_m: [3.2, 0.2, 4.2]}
  - {name: cage_w, type: box, center_ned_m: [6, -1.5, -3], size_m: [3.2, 0.2, 4.2]}
  - {name: cage_top, type: box, center_ned_m: [6, 0, -5], size_m: [3.2, 3.2, 0.2]}
  - {name: cage_bottom, type: box, center_ned_m: [6, 0, -1], size_m: [3.2, 3.2, 0.2]}
"""


def test_an_unreachable_viewpoint_fails_with_the_planner_reason_and_the_next_one_is_used():
    world = load_world_text(CAGE)
    m = load_mission_text("name: t\ntasks:\n  - {task: TakeOff, alt_m: 3}\n"
                          "  - {task: Inspect, object: panel, viewpoints: [[6, 0, -3], [9, 2, -2.5]]}\n"
                          "  - {task: Land}\n", LIB, world)
    base, fl, ex, results = run_mission(m, world)
    assert base.mission_status == "succeeded"
    fails = [(p, o.reason) for p, o in results if not o.ok]
    assert fails and all(p == "FlyLinearTo" for p, _ in fails)
    assert {r for _, r in fails} <= {"no_path", "timeout", "approximate"}
    ends = [c[1][-1][:3] for c in fl.calls if c[0] == "path"]
    assert any(np.allclose(e, [9, 2, -2.5], atol=0.1) for e in ends)
    assert not any(np.allclose(e, [6, 0, -3], atol=0.5) for e in ends)
    # the hover happened after reaching the second viewpoint
    i_hover = next(i for i, c in enumerate(fl.calls) if c[0] == "hover")
    assert np.allclose(fl.calls[i_hover - 1][1][-1][:3], [9, 2, -2.5], atol=0.1)


def test_a_blocked_circle_is_refused_and_a_smaller_radius_flown():
    world = load_world_text("""
name: w
origin: {lat_deg: 47.0, lon_deg: 8.0, alt_m: 400.0}
bounds_ned_m: {min: [-20, -20, -10], max: [20, 20, 0]}
objects:
  - {name: tank, type: cylinder, center_ned_m: [10, 0, -3], radius_m: 1.0, height_m: 6.0, surface: true}
  - {name: post, type: cylinder, center_ned_m: [10, 6, -3], radius_m: 0.3, height_m: 6.0}
""")
    m = load_mission_text("name: t\ntasks:\n  - {task: TakeOff, alt_m: 3}\n"
                          "  - {task: MoveCircular, center: tank, radius_interval_m: [3, 6], down_m: -3}\n"
                          "  - {task: Land}\n", LIB, world)
    base, fl, ex, results = run_mission(m, world)
    assert base.mission_status == "succeeded"
    circ = [o for p, o in results if p == "FlyCircular"]
    assert not circ[0].ok and circ[0].reason.startswith("circle_blocked")
    (call,) = [c for c in fl.calls if c[0] == "circle"]
    r = np.hypot(call[1][0] - 10.0, call[1][1])
    assert abs(r - 4.5) < 1e-6          # 6 m blocked by the post, 4.5 m (the next candidate) flown


class Crawler:
    """Stands in for the low level of a vehicle that takes time to fly: 2 m/s along the path, stoppable."""

    def __init__(self, st: State):
        self.st = st
        self.st.velocity_ned_m_s = (0.0, 0.0, 0.0)
        self.flown: list = []
        self.holds = 0
        self._stop = False

    async def fly_path(self, poses, cons, segments=None):
        self._stop = False
        for q in poses:
            a = np.asarray(self.st.position_ned_m)
            b = np.asarray(q[:3], dtype=float)
            n = max(1, int(np.linalg.norm(b - a) / 0.1))
            for k in range(1, n + 1):
                if self._stop:
                    self.st.velocity_ned_m_s = (0.0, 0.0, 0.0)
                    return Outcome(False, "preempted")
                p = a + (b - a) * k / n
                self.st.velocity_ned_m_s = tuple((b - a) / max(np.linalg.norm(b - a), 1e-9) * 2.0)
                self.st.position_ned_m = tuple(float(x) for x in p)
                self.flown.append(p)
                await asyncio.sleep(0.01)
        self.st.velocity_ned_m_s = (0.0, 0.0, 0.0)
        return Outcome(True)

    async def hold(self, reason):
        self.holds += 1
        self._stop = True


def test_an_obstacle_seen_in_flight_stops_the_transit_and_it_is_planned_again_around_it():
    from planner.worldmap import SdfMap
    world = load_world_text("""
name: yard
origin: {lat_deg: 47.0, lon_deg: 8.0, alt_m: 400.0}
bounds_ned_m: {min: [-5, -10, -8], max: [25, 10, 0]}
objects: []
""")
    st = State()
    st.position_ned_m, st.armed, st.landed_state = (0.0, 0.0, -2.0), True, "IN_AIR"
    fl = Crawler(st)
    seen = {"box": False}
    box_c = np.array([10.0, 0.0, -2.0])

    def sdf(p):
        d = world.signed_distance_m(p)
        if seen["box"]:                                    # a 1 m box appears on the straight line
            q = np.abs(np.asarray(p) - box_c) - 0.5
            d = np.minimum(d, np.linalg.norm(np.maximum(q, 0), axis=1) + np.minimum(q.max(axis=1), 0))
        return d
    maps = {}

    def current():
        key = seen["box"]
        if key not in maps:
            maps[key] = SdfMap(sdf, world.bounds_min_ned_m, world.bounds_max_ned_m, 0.1, version=int(key))
        return maps[key]
    events = []
    ex = MotionExecutor(fl, world, state_source=lambda: st, map_source=current, planner_timeout_s=0.5,
                        monitor_period_s=0.02, on_event=lambda kind, **d: events.append((kind, d)))

    async def go():
        task = asyncio.ensure_future(ex._transit((20.0, 0.0, -2.0), 0.0, {"min_clearance_m": 0.5}, "yard"))
        while st.position_ned_m[0] < 4.0:
            await asyncio.sleep(0.01)
        seen["box"] = True                                   # the mapper has just seen it
        return await task
    out = asyncio.run(go())
    assert out.ok, out
    # the monitor's decision is published with the numbers that decided it, then the replan
    kinds = [k for k, _ in events]
    assert kinds[-1] == "replan" and fl.holds == 1 and len(kinds) == 2, kinds
    decision = events[0][1]
    assert kinds[0] in ("monitor_brake", "monitor_escape") and decision["t_c_s"] < decision["t_e_s"]
    assert "obstacle" in events[-1][1]["reason"]
    flown = np.asarray(fl.flown)
    assert np.allclose(flown[-1], [20.0, 0.0, -2.0], atol=1e-6)
    q = np.abs(flown - box_c) - 0.5
    d_box = np.linalg.norm(np.maximum(q, 0), axis=1) + np.minimum(q.max(axis=1), 0)
    assert d_box.min() > 0.3                                 # it never went through where the box is


def test_a_start_inside_the_clearance_margin_escapes_then_plans_and_arrives():
    """The vehicle finds itself 0.55 m from wall_a's face (inside body + margin): not a planner failure —
    the seed's Escape moves it out along the clearance gradient, then the transit is planned and flown."""
    st = State()
    st.position_ned_m = (19.8 - 0.55, 0.0, -3.0)          # wall_a's near face is at north 19.8
    st.armed, st.landed_state = True, "IN_AIR"
    st.velocity_ned_m_s = (0.0, 0.0, 0.0)
    fl = Teleport(st)
    events = []
    ex = MotionExecutor(fl, WORLD, state_source=lambda: st, planner_timeout_s=1.0,
                        on_event=lambda kind, **d: events.append((kind, d)))
    out = asyncio.run(ex.goto((10.0, 2.0, -3.0), 0.0, {"min_clearance_m": 0.5}, "away"))
    assert out.ok, out
    assert [k for k, _ in events][:1] == ["escape"] and ex.escapes == 1
    esc_end = np.asarray(fl.flown[1])
    assert WORLD.known_only().signed_distance_m(esc_end[None, :])[0] >= 0.3 + 0.5      # out of the margin
    assert np.allclose(fl.flown[-1], [10.0, 2.0, -3.0], atol=1e-6)
