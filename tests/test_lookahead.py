"""Look where you go: legs into space the map has never seen free are flown facing the way (the stereo camera
looks along the body's x axis); legs through known free space keep the planner's yaws."""

from __future__ import annotations

import math

import numpy as np

from companion.executive.lookahead import look_where_you_go


def unknown_east_of(e_m: float):
    return lambda pts: np.asarray(pts)[:, 1] > e_m


def test_a_leg_into_unseen_space_turns_first_flies_facing_it_then_faces_the_goal():
    path = [(0.0, 6.0, -3.0, 0.0)]                          # due east, the planner kept yaw 0 (north)
    out = look_where_you_go((0.0, 0.0, -3.0), 0.0, path, unknown_east_of(2.0))
    assert out[0] == (0.0, 0.0, -3.0, math.pi / 2)          # turn on the spot to look east first
    assert out[1][:3] == (0.0, 6.0, -3.0) and out[1][3] == math.pi / 2
    assert out[2] == (0.0, 6.0, -3.0, 0.0)                  # then the goal's own yaw


def test_legs_through_known_free_space_keep_their_yaws():
    path = [(0.0, 6.0, -3.0, 0.3), (4.0, 6.0, -3.0, 0.7)]
    assert look_where_you_go((0.0, 0.0, -3.0), 0.0, path, lambda p: np.zeros(len(p), bool)) == \
        [(0.0, 6.0, -3.0, 0.3), (4.0, 6.0, -3.0, 0.7)]


def test_only_the_blind_leg_changes_and_short_legs_keep_their_yaw():
    path = [(3.0, 0.0, -3.0, 0.0), (3.0, 0.5, -3.0, 0.0), (3.0, 8.0, -3.0, 1.0)]
    out = look_where_you_go((0.0, 0.0, -3.0), 0.0, path, unknown_east_of(4.0))
    assert out[0] == (3.0, 0.0, -3.0, 0.0) and out[1] == (3.0, 0.5, -3.0, 0.0)
    assert out[2] == (3.0, 0.5, -3.0, math.pi / 2) and out[3] == (3.0, 8.0, -3.0, math.pi / 2)
    assert out[4] == (3.0, 8.0, -3.0, 1.0)
    # positions are the planner's: only turns were added
    assert [q[:3] for q in out if q[:3] not in [p[:3] for p in path]] == []
