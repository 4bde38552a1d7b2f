"""The executive's asyncio shell with a scripted primitive executor (no vehicle: the flights with the
real sim are in test_executive_e2e.py): run-folder files, refusal of a second mission, operator
answers, and resumption from a checkpoint after the companion stopped mid-mission."""

from __future__ import annotations

import asyncio
import json

from companion.clock import ScaledClock
from companion.executive.engine import Engine
from companion.executive.missions import load_mission
from companion.executive.plan_library import default_plan_library_path, load_plan_library
from companion.executive.runtime import ExecutiveRuntime, Outcome
from tests.conftest import CONFIGS

LIB = load_plan_library(default_plan_library_path())
MISSION = load_mission(CONFIGS / "missions" / "inspection.yaml", LIB)


class ScriptedVehicle:
    """Executes primitives by waiting a little vehicle time; tracks airborne like a vehicle would."""

    def __init__(self, clock, block_on: str | None = None):
        self.clock = clock
        self.airborne = False
        self.done: list[str] = []
        self.holds: list[str] = []
        self.block_on = block_on
        self.blocked = asyncio.Event()

    async def execute(self, a, beliefs):
        if a.primitive == self.block_on:
            self.blocked.set()
            await asyncio.Event().wait()         # never finishes: the test stops the companion here
        await self.clock.sleep(2.0)
        if a.primitive == "TakeOff":
            self.airborne = True
        if a.primitive == "Land":
            self.airborne = False
        self.done.append(a.primitive)
        return Outcome(True)

    async def hold(self, reason):
        self.holds.append(reason)

    def state(self):
        class S:
            pass
        s = S()
        s.armed = self.airborne
        s.position_ned_m = (0.0, 0.0, -3.0 if self.airborne else 0.0)
        s.landed_state = "IN_AIR" if self.airborne else "ON_GROUND"
        return s


async def run_runtime(tmp_path, vehicle, clock, until, published=None):
    rt = ExecutiveRuntime(Engine(LIB), vehicle, clock=clock, run_dir=tmp_path, state_source=vehicle.state,
                          publish=(lambda k, o: published.append((k, o))) if published is not None else None)
    async with asyncio.TaskGroup() as tg:
        await rt.start(tg)
        try:
            await asyncio.wait_for(until(rt), timeout=60)
        finally:
            await rt.stop()
    return rt


def test_mission_completes_and_the_run_folder_holds_events_intentions_and_checkpoint(tmp_path):
    clock = ScaledClock(200.0)
    v = ScriptedVehicle(clock)
    published: list = []
    replies = {}

    async def until(rt):
        replies["first"] = await rt.submit_mission(MISSION)
        replies["second"] = await rt.submit_mission(MISSION)
        replies["bad_verb"] = await rt.operator("fly_faster")
        replies["resume_unpaused"] = await rt.operator("resume")
        return await rt.wait_finished()

    rt = asyncio.run(run_runtime(tmp_path, v, clock, until, published))
    assert rt.base.mission_status == "succeeded"
    assert replies["first"] == (True, "")
    assert replies["second"][0] is False and "never merged" in replies["second"][1]
    assert replies["bad_verb"][0] is False and replies["resume_unpaused"] == (False, "not paused")
    assert v.done[0] == "TakeOff" and v.done[-1] == "Land"
    events = [json.loads(line) for line in (tmp_path / "executive_events.jsonl").read_text().splitlines()]
    kinds = [e["kind"] for e in events]
    assert kinds[0] == "mission_started" and kinds[-1] == "mission_succeeded"
    assert kinds.count("task_done") == 7
    last = json.loads((tmp_path / "executive_intentions.jsonl").read_text().splitlines()[-1])
    assert [g["status"] for g in last["goals"]] == ["done"] * 7
    assert last["beliefs"]["airborne"] is False and last["mission_status"] == "succeeded"
    keys = {k for k, _ in published}
    assert {"events", "executive/intentions", "executive/beliefs"} <= keys


def test_a_companion_stopped_mid_mission_resumes_from_its_checkpoint(tmp_path):
    clock = ScaledClock(200.0)
    v1 = ScriptedVehicle(clock, block_on="FlyCircular")

    async def until_blocked(rt):
        await rt.submit_mission(MISSION)
        await v1.blocked.wait()

    rt1 = asyncio.run(run_runtime(tmp_path, v1, clock, until_blocked))
    assert rt1.base.mission_status == "running"
    assert v1.done == ["TakeOff", "Approach", "Approach", "ScanPass", "FlyLinearTo", "Hover"]
    # a new companion process, same run folder; the vehicle is still in the air
    v2 = ScriptedVehicle(clock)
    v2.airborne = True

    async def until_done(rt):
        assert rt.resumed
        return await rt.wait_finished()

    rt2 = asyncio.run(run_runtime(tmp_path, v2, clock, until_done))
    assert rt2.base.mission_status == "succeeded"
    # the interrupted circle is flown again, then what was left; nothing before it is repeated
    assert v2.done == ["FlyCircular", "FlyLinearTo", "Land"]
    kinds = [json.loads(x)["kind"] for x in (tmp_path / "executive_events.jsonl").read_text().splitlines()]
    assert "mission_resumed" in kinds
    assert rt2.beliefs.get("inspected") == "valve_panel"       # mental beliefs survive the restart


def test_pause_holds_the_vehicle_and_resume_finishes(tmp_path):
    clock = ScaledClock(200.0)
    v = ScriptedVehicle(clock)
    seen = {}

    async def until(rt):
        await rt.submit_mission(MISSION)
        while "ScanPass" not in v.done:
            await asyncio.sleep(0.005)
        seen["pause"] = await rt.operator("pause")
        n = len(v.done)
        await clock.sleep(30.0)
        seen["idle"] = len(v.done) - n
        seen["resume"] = await rt.operator("resume")
        return await rt.wait_finished()

    rt = asyncio.run(run_runtime(tmp_path, v, clock, until))
    assert seen["pause"] == (True, "") and seen["resume"] == (True, "")
    assert seen["idle"] == 0 and v.holds == ["pause"]
    assert rt.base.mission_status == "succeeded"
