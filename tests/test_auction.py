"""Sharing a fleet mission (companion/auction.py, asv/coordinator.py): the auction, re-auction, the mission file."""

from __future__ import annotations

import itertools

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from companion.auction import auction, reassign, route_length, task_place
from tests.conftest import ROOT

FIELD = ROOT / "configs" / "fleet_missions" / "field_survey.yaml"


def test_the_survey_is_shared_among_three_vehicles_each_taking_its_side():
    from asv.coordinator import load_fleet_mission
    from asv.fleet import start_positions
    fm, world = load_fleet_mission(FIELD)
    starts = dict(zip(("asv1", "asv2", "asv3"), start_positions(3, 3.0)))
    got = auction(fm.places, starts)
    labels = {v: [fm.tasks[i]["label"] for i in ts] for v, ts in got.items()}
    assert labels == {"asv1": ["point west near", "point west far"],
                      "asv2": ["point centre near", "point centre far"],
                      "asv3": ["point east near", "point east far"]}
    text = fm.mission_yaml("asv2", got["asv2"], 1)
    assert "TakeOff" in text and "Land" in text and "point centre far" in text and "point west" not in text


def test_a_lost_vehicles_tasks_not_done_go_to_the_others_who_keep_theirs():
    places = [(0, -8, -3), (10, -8, -3), (0, 0, -3), (10, 0, -3), (0, 8, -3), (10, 8, -3)]
    first = auction(places, {"a": (0, -8, 0), "b": (0, 0, 0), "c": (0, 8, 0)})
    assert first == {"a": [0, 1], "b": [2, 3], "c": [4, 5]}
    new = reassign(first, done={0, 2}, lost="b", positions={"a": (0, -8, -3), "c": (0, 8, -3)}, places=places)
    assert sorted(new) == ["a", "c"]
    assert new["a"][:1] == [1] and new["c"][:2] == [4, 5]          # each keeps its own first
    assert sorted(new["a"] + new["c"]) == [1, 3, 4, 5]             # b's task 3 (not done) is taken; 2 was done
    with pytest.raises(ValueError):
        reassign(first, set(), "a", {"a": (0, 0, 0)}, places)


pt = st.tuples(*[st.integers(-20, 20)] * 3)


@settings(max_examples=100, deadline=None)
@given(places=st.lists(pt, min_size=1, max_size=7), starts=st.lists(pt, min_size=1, max_size=3))
def test_every_task_goes_to_exactly_one_vehicle_and_one_vehicle_gets_the_best_route(places, starts):
    vehicles = {f"v{i}": p for i, p in enumerate(starts)}
    got = auction(places, vehicles)
    assert sorted(itertools.chain(*got.values())) == list(range(len(places)))
    if len(vehicles) == 1 and len(places) <= 6:      # one vehicle: the greedy route is never shorter than the best
        best = min(route_length(starts[0], [places[i] for i in perm])
                   for perm in itertools.permutations(range(len(places))))
        assert route_length(starts[0], [places[i] for i in got["v0"]]) >= best - 1e-9


def test_task_places_and_a_bad_fleet_mission_is_refused_with_the_field(tmp_path):
    from asv.coordinator import load_fleet_mission
    from asv_common.world import load_world
    from asv_common.yamlio import ConfigError
    world = load_world(ROOT / "configs" / "worlds" / "open_field.yaml")
    assert task_place({"pos": [1, 2, -3]}) == (1.0, 2.0, -3.0)
    assert task_place({"task": "Scan", "surface": "panel"}, world) == (0.0, 12.0, -3.0)
    assert task_place({"task": "Hover"}, world) is None
    head = f"name: t\nworld: {ROOT / 'configs' / 'worlds' / 'open_field.yaml'}\ntasks:\n"
    twice = "  - {task: MoveTo, label: a, pos: [1, 0, -3]}\n  - {task: MoveTo, label: a, pos: [2, 0, -3]}\n"
    for body, what in ((twice, "tasks[1].label"),
                       ("  - {task: TakeOff, label: up, alt_m: 3}\n", "tasks[0]"),
                       ("  - {task: MoveTo, label: far, pos: [500, 0, -3]}\n", "")):
        f = tmp_path / "m.yaml"
        f.write_text(head + body)
        with pytest.raises(ConfigError) as e:
            load_fleet_mission(f)
        assert what in str(e.value)
