"""The random world generator ``asv bench safety`` flies (asv_common/worldgen.py): every world it makes is a valid
world file, the same for a seed, holds the kinds of obstacle the issue names with about a third unknown and
pop-ups scripted, and leaves the start and the goal free; the mission it writes loads."""

from __future__ import annotations

import math
from collections import Counter

import numpy as np
import pytest

from asv_common.worldgen import WorldGenConfig, generate_world, mission_yaml


def test_worlds_are_valid_deterministic_and_hold_every_kind():
    kinds: Counter = Counter()
    unknown = total = 0
    for seed in range(60):
        g = generate_world(seed)
        assert g.yaml_text == generate_world(seed).yaml_text
        w = g.world()
        kinds.update(g.kinds)
        statics = [o for o in w.objects if not o.scripted]
        total += len(statics)
        unknown += sum(1 for o in statics if not o.known)
        for o in w.objects:
            if o.name.startswith("popup"):
                assert o.scripted and o.appears_at_s > 0 and not o.known
        # start and goal free at every instant (pop-ups included), on the line's height
        late = w.at(1e6)
        for p in (g.start_ned_m, g.goal_ned_m):
            assert late.signed_distance_m(np.array([p]), include_ground=False)[0] > 2.0
        assert math.hypot(g.goal_ned_m[0], g.goal_ned_m[1]) == pytest.approx(35.0, abs=4.0)
    assert set(kinds) == {"pillar", "slab", "box", "wall", "popup"}
    assert 0.25 < unknown / total < 0.45
    assert generate_world(1).yaml_text != generate_world(2).yaml_text


def test_the_mission_flies_takeoff_moveto_the_goal_land(tmp_path):
    from companion.executive.missions import load_mission
    from companion.executive.plan_library import load_plan_library
    from asv_common.resources import config_path
    g = generate_world(7)
    (tmp_path / "world.yaml").write_text(g.yaml_text)
    (tmp_path / "mission.yaml").write_text(mission_yaml(g, "world.yaml"))
    m = load_mission(tmp_path / "mission.yaml", load_plan_library(config_path("plan_library.yaml")), g.world())
    assert [t.task for t in m.tasks] == ["TakeOff", "MoveTo", "Land"]


def test_bad_generator_settings_are_refused():
    with pytest.raises(ValueError, match="goal_distance_m"):
        WorldGenConfig(goal_distance_m=5.0, keep_out_m=3.0)
    with pytest.raises(ValueError, match="unknown_share"):
        WorldGenConfig(unknown_share=1.5)


def test_bench_safety_figures_count_what_failed_and_why(tmp_path):
    from asv.bench.safety import figures
    ok = {"seed": 0, "succeeded": True, "passed": True, "collisions": 0, "touches": 0, "min_clearance_m": 1.2,
          "replans": 2, "brakes": 0, "escapes": 1, "sim_dropped_s": 0.0,
          "worst_segment": {"primitive": "FlyLinearTo", "profile": "cont2", "max_error_m": 0.1, "e_max_m": 0.15}}
    touched = {**ok, "seed": 1, "passed": False, "touches": 1, "min_clearance_m": 0.28,
               "cause": "0 collisions, 1 touches",
               "worst_segment": {"primitive": "FlyLinearTo", "profile": "cont3", "max_error_m": 0.3, "e_max_m": 0.1}}
    failed = {**ok, "seed": 2, "succeeded": False, "passed": False,
              "cause": "far goal: no applicable plan for MoveTo (last failure: FlyLinearTo failed: tracking_error: "
                       "tracking error 0.327 m > 2 x e_max 0.15 m for 1.09 s); 3:Land: mission ended"}
    by = {}
    for f in figures([ok, touched, failed], tmp_path):
        by.setdefault(f.name, []).append(f)
    assert by["success_rate"][0].value == pytest.approx(200 / 3)
    assert by["passed"][0].value == 1 and by["touches"][0].value == 1 and by["collisions"][0].value == 0
    assert by["min_clearance"][0].value == 0.28 and by["min_clearance"][0].context["worlds_below"] == 1
    assert by["escapes"][0].value == 3
    assert by["max_tracking_error"][0].value == 0.3 and by["max_tracking_error"][0].context["seed"] == 1
    assert by["max_tracking_error"][0].context["worlds_over_e_max"] == 1
    assert sorted(f.context["cause"] for f in by["failures"]) == ["touch", "tracking_error"]
    assert all(f.value == 1 for f in by["failures"])
