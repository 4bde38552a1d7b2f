"""``asv bench executive``: the BDI executive's costs, pure (no vehicle): deliberation step latency on the
default mission with scripted primitive results (and with random failures, so alternatives and failure
propagation run), plan-library and mission validation, checkpoint writes.  Baseline in the same run: the
cost of one ``Beliefs.updated`` (the cheapest state change an event can make).
"""

from __future__ import annotations

import random
import tempfile
import time
from pathlib import Path

from asv.bench.report import Figure, percentile


def add_arguments(parser) -> None:
    parser.add_argument("--runs", type=int, default=20, help="missions replayed per figure")
    parser.add_argument("--seed", type=int, default=1)


def _replay(engine, mission, rng, fail_p: float, times: list) -> int:
    from companion.executive.beliefs import initial_beliefs
    from companion.executive.types import BeliefUpdate, Execute, IntentionBase, LoadMission, PrimitiveResult
    b, base = initial_beliefs(), IntentionBase()
    t0 = time.perf_counter()
    b, base, acts = engine.step(b, base, LoadMission(mission), 0.0)
    times.append(time.perf_counter() - t0)
    n = 0
    for k in range(1000):
        ex = [a for a in acts if isinstance(a, Execute)]
        if not ex:
            break
        e = ex[0]
        n += 1
        if e.primitive == "TakeOff":
            b, base, _ = engine.step(b, base, BeliefUpdate({"airborne": True, "landed": False}), k)
        ok = rng.random() >= fail_p
        t0 = time.perf_counter()
        b, base, acts = engine.step(b, base, PrimitiveResult(e.action_id, ok, "" if ok else "no_path"), float(k))
        times.append(time.perf_counter() - t0)
    return n


def run(args) -> list[Figure]:
    from companion.executive import checkpoint as C
    from companion.executive.beliefs import initial_beliefs
    from companion.executive.engine import Engine
    from companion.executive.missions import default_mission_path, load_mission
    from companion.executive.plan_library import default_plan_library_path, load_plan_library
    from asv_common.world import load_world

    figs: list[Figure] = []
    t = []
    for _ in range(10):
        t0 = time.perf_counter()
        lib = load_plan_library(default_plan_library_path())
        t.append(time.perf_counter() - t0)
    figs.append(Figure("plan_library_load_validate", percentile(t, 50) * 1e3, "ms", {"plans": len(lib.plans)}))
    world = load_world(default_mission_path().parent.parent / "worlds" / "plant.yaml")
    t = []
    for _ in range(10):
        t0 = time.perf_counter()
        mission = load_mission(default_mission_path(), lib, world)
        t.append(time.perf_counter() - t0)
    figs.append(Figure("mission_load_validate", percentile(t, 50) * 1e3, "ms", {"tasks": len(mission.tasks)}))

    engine = Engine(lib)
    rng = random.Random(args.seed)
    for fail_p, label in ((0.0, "all primitives succeed"), (0.3, "30% of primitives fail")):
        times: list[float] = []
        prims = [_replay(engine, mission, rng, fail_p, times) for _ in range(args.runs)]
        ctx = {"method": "Engine.step", "case": label, "events": len(times)}
        figs.append(Figure("step_latency_p50", percentile(times, 50) * 1e6, "us", ctx))
        figs.append(Figure("step_latency_p99", percentile(times, 99) * 1e6, "us", ctx))
        figs.append(Figure("primitives_per_mission", sum(prims) / len(prims), "count", ctx))
    b = initial_beliefs()
    base_t = []
    for i in range(2000):
        t0 = time.perf_counter()
        b = b.updated({"position_ned_m": [i * 0.1, 0.0, -3.0]})
        base_t.append(time.perf_counter() - t0)
    figs.append(Figure("step_latency_p50", percentile(base_t, 50) * 1e6, "us",
                       {"method": "baseline: Beliefs.updated", "case": "one belief change", "events": 2000}))

    from companion.executive.types import IntentionBase, LoadMission
    _, base, _ = engine.step(initial_beliefs(), IntentionBase(), LoadMission(mission), 0.0)
    with tempfile.TemporaryDirectory() as d:
        p = Path(d) / C.FILENAME
        t = []
        for _ in range(50):
            t0 = time.perf_counter()
            C.save(p, b, base, mission=None, now_s=0.0)
            t.append(time.perf_counter() - t0)
        figs.append(Figure("checkpoint_write_p50", percentile(t, 50) * 1e3, "ms", {"bytes": p.stat().st_size}))
    return figs
