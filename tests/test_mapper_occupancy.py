"""The occupancy map's logic on exact (ray-cast) depth: carving, hits, clearance, segments, changes."""

import math

import numpy as np
import pytest

from mapper.config import MapperConfig, parse_mapper_config
from mapper.occupancy import OccupancyMap
from mapper.types import CellState
from asv_common.world import load_world, load_world_text
from asv_common.yamlio import ConfigError, load_yaml_text
from planner.types import ClearanceMap
from tests.conftest import CONFIGS
from tests.test_mapper_helpers import WorldCaster

BOX_WORLD = """
name: t
origin: {lat_deg: 0, lon_deg: 0, alt_m: 0}
bounds_ned_m: {min: [-2, -6, -6], max: [12, 6, 0]}
objects:
  - {name: wall, type: box, center_ned_m: [8, 0, -3], size_m: [0.4, 8, 6]}
  - {name: crate, type: box, center_ned_m: [4, 1, -1.5], size_m: [1.0, 1.0, 1.0]}
"""


def small_map(**kw) -> OccupancyMap:
    cfg = MapperConfig(**kw)
    return OccupancyMap(cfg, (-2, -6, -6), (12, 6, 0.1))


def test_map_satisfies_the_planner_protocol():
    m = small_map()
    assert isinstance(m, ClearanceMap)
    assert m.resolution_m == pytest.approx(0.1)
    assert np.all(m.bounds_max_ned_m > m.bounds_min_ned_m)
    assert m.shape == (140, 120, 61)


def test_a_single_ray_carves_free_space_and_marks_its_end():
    m = small_map()
    ch = m.insert_rays((0.05, 0.05, -2.95), np.array([[5.05, 0.05, -2.95]]))
    line = np.stack([np.arange(0.05, 5.0, 0.1), np.full(50, 0.05), np.full(50, -2.95)], axis=1)
    assert np.all(m.state_at(line) == CellState.FREE)
    assert m.state_at(np.array([[5.05, 0.05, -2.95]]))[0] == CellState.OCCUPIED
    assert m.state_at(np.array([[5.25, 0.05, -2.95], [2.0, 1.0, -2.95]])).tolist() == [CellState.UNKNOWN] * 2
    assert ch.n_became_occupied == 1 and ch.n_became_free == 50 and ch.version == 1 == m.version
    occ, free, unk = m.counts()
    assert (occ, free) == (1, 50) and occ + free + unk == int(np.prod(m.shape))


def test_diagonal_rays_cross_every_cell_they_pass():
    """Exact traversal: a diagonal ray leaves no gaps (a sampled ray would skip corner cells)."""
    m = small_map(max_range_m=10.0)
    o = np.array([0.01, 0.02, -3.03])
    end = np.array([6.97, 4.43, -0.51])
    m.insert_rays(o, end[None])
    t = np.linspace(0, 1, 20000)[:-200]
    pts = o + (end - o) * t[:, None]
    assert np.all(m.state_at(pts) != CellState.UNKNOWN)


def test_rays_beyond_max_range_carve_but_add_no_hit():
    m = small_map(max_range_m=3.0)
    m.insert_rays((0.05, 0.05, -2.95), np.array([[9.05, 0.05, -2.95]]))
    assert m.state_at(np.array([[2.85, 0.05, -2.95]]))[0] == CellState.FREE
    assert m.state_at(np.array([[3.25, 0.05, -2.95], [9.05, 0.05, -2.95]])).tolist() == [CellState.UNKNOWN] * 2
    assert m.counts()[0] == 0


def test_log_odds_clamp_so_a_cell_can_change_back():
    """After many hits a cell is clamped; a bounded number of misses frees it again."""
    m = small_map()
    p = np.array([[3.05, 0.05, -2.95]])
    for _ in range(50):
        m.insert_rays((0.05, 0.05, -2.95), p)
    assert m.probability_at(p)[0] == pytest.approx(0.97, abs=0.01)
    n = 0
    while m.state_at(p)[0] == CellState.OCCUPIED:
        m.insert_rays((0.05, 0.05, -2.95), np.array([[6.05, 0.05, -2.95]]))
        n += 1
        assert n < 20
    assert m.state_at(p)[0] == CellState.FREE and n <= 10


def test_map_of_a_world_seen_from_a_few_poses_matches_its_geometry():
    """Exact depth → occupied cells lie on the geometry (precision) and cover what was seen (recall)."""
    w = load_world_text(BOX_WORLD)
    caster = WorldCaster(w)
    m = OccupancyMap.from_world(w, MapperConfig(max_range_m=10.0))
    seen = []
    for y, yaw in ((-2.0, 0.2), (0.0, 0.0), (2.0, -0.2)):
        pts, o = caster.points((0.0, y, -2.0), yaw, width=160, height=120)
        m.insert_rays(o, pts)
        seen.append(pts[np.linalg.norm(pts - o, axis=1) <= 10.0])
    seen = np.concatenate(seen)
    occ = m.occupied_centers_ned_m()
    sdf = w.signed_distance_m(occ)
    precision = np.mean(np.abs(sdf) <= m.resolution_m)
    # recall: every seen surface point has an occupied cell within one voxel
    grid = m.occupied_grid()
    ijk = np.floor((seen - m.bounds_min_ned_m) / m.resolution_m).astype(int)
    from scipy import ndimage
    near = ndimage.binary_dilation(grid, iterations=1)
    ok = np.all((ijk >= 0) & (ijk < np.array(m.shape)), axis=1)
    recall = np.mean(near[tuple(ijk[ok].T)])
    assert precision >= 0.99, precision
    assert recall >= 0.98, recall
    # the space between the camera and the wall is known and free
    corridor = np.array([[x, 0.0, -2.0] for x in np.arange(0.5, 7.5, 0.25)])
    assert np.all(m.state_at(corridor) == CellState.FREE)


def test_an_object_removed_from_the_world_is_carved_away_when_seen_again():
    w = load_world_text(BOX_WORLD)
    m = OccupancyMap.from_world(w)
    crate_face = np.array([[3.55, 1.0, -1.5], [3.55, 0.8, -1.3], [3.55, 1.2, -1.7]])
    for _ in range(3):
        pts, o = WorldCaster(w).points((0.0, 1.0, -1.5), 0.0)
        m.insert_rays(o, pts)
    assert np.all(m.state_at(crate_face) == CellState.OCCUPIED)
    before = m.version
    gone = w.without(["crate"])
    caster = WorldCaster(gone)
    n = 0
    while not np.all(m.state_at(crate_face) == CellState.FREE):
        pts, o = caster.points((0.0, 1.0, -1.5), 0.0)
        ch = m.insert_rays(o, pts)
        n += 1
        assert n <= 10, "three hits must be undone by at most ten looks (OctoMap's hit/miss/clamp)"
    # the change record says where: the crate's box is inside the dirty region since then
    since = m.changes_since(before)
    assert since.touches((3.5, 0.5, -2.0), (4.5, 1.5, -1.0)) and since.n_became_free > 0
    # a crate appearing is a new obstacle; the box of new obstacles says where
    m2 = OccupancyMap.from_world(w)
    pts, o = WorldCaster(gone).points((0.0, 1.0, -1.5), 0.0)
    v0 = m2.insert_rays(o, pts).version
    pts, o = WorldCaster(w).points((0.0, 1.0, -1.5), 0.0)
    appeared = m2.insert_rays(o, pts)
    assert appeared.touches((3.4, 0.4, -2.1), (3.6, 1.6, -0.9), new_obstacles_only=True)
    assert not appeared.touches((0.0, -5.0, -5.0), (2.0, 5.0, 0.0), new_obstacles_only=True)
    assert m2.changes_since(v0).occupied_min_ned_m == appeared.occupied_min_ned_m
    assert ch.version == m.version


def test_clearance_matches_brute_force_after_incremental_updates():
    rng = np.random.default_rng(7)
    cfg = MapperConfig(max_clearance_m=1.0)
    m = OccupancyMap(cfg, (0, 0, -3), (4, 4, 0))
    total = int(np.prod(m.shape))
    from mapper.config import logit
    for rnd in range(4):
        flat = rng.choice(total, 30, replace=False)
        m.set_values(flat, logit(0.97) if rnd % 2 == 0 else logit(0.12))  # add, then free some
        q_flat = rng.choice(total, 400, replace=False)
        q = m.cell_centers_ned_m(q_flat)
        got = m.clearance_m(q)
        occ = m.occupied_centers_ned_m()
        if len(occ) == 0:
            assert np.all(got == pytest.approx(1.0))
            continue
        d = np.sqrt(((q[:, None, :] - occ[None, :, :]) ** 2).sum(-1)).min(axis=1)
        want = np.minimum(np.maximum(d - 0.05, 0.0), 1.0)
        capped = want >= 1.0
        assert np.allclose(got[~capped], want[~capped], atol=1.0 / 254 + 1e-9)
        assert np.all(got[~capped] <= want[~capped] + 1e-9)  # never more than the truth
        assert np.all(got[capped] == pytest.approx(1.0))


def test_clearance_outside_the_map_is_zero_and_at_an_obstacle_is_zero():
    m = small_map()
    m.insert_rays((0.05, 0.05, -2.95), np.array([[5.05, 0.05, -2.95]]))
    c = m.clearance_m(np.array([[5.05, 0.05, -2.95], [4.05, 0.05, -2.95], [100.0, 0.0, -1.0],
                                [np.nan, 0.0, 0.0]]))
    assert c[0] == 0.0 and c[1] == pytest.approx(0.95, abs=0.01) and c[2] == 0.0 and c[3] == 0.0


def test_segment_queries_collision_and_unknown_fraction():
    w = load_world_text(BOX_WORLD)
    m = OccupancyMap.from_world(w, MapperConfig(max_range_m=10.0))
    a, b = np.array([1.0, -1.0, -2.0]), np.array([7.0, -1.0, -2.0])
    assert m.unknown_fraction(a, b) == pytest.approx(1.0)
    pts, o = WorldCaster(w).points((0.0, -1.0, -2.0), 0.0, width=200, height=150)
    m.insert_rays(o, pts)
    assert m.unknown_fraction(a, b) == 0.0
    through_wall = np.array([10.0, -1.0, -2.0])
    res = m.segment_collides(np.stack([a, a, a]), np.stack([b, through_wall, b]), 0.3)
    assert res.tolist() == [False, True, False]
    assert m.segment_collides(a, np.array([7.7, -1.0, -2.0]), 0.3)  # ends 0.1 m from the wall's face
    assert not m.segment_collides(a, b, 0.7)  # 0.8 m from the wall, 1.5 m from the crate
    # passing 0.5 m beside the crate: blocked at 0.6 m, clear at 0.3 m
    a0, b0 = np.array([3.0, 0.0, -1.5]), np.array([5.0, 0.0, -1.5])
    assert m.segment_collides(a0, b0, 0.6) and not m.segment_collides(a0, b0, 0.3)
    assert m.segment_collides(a, b, 0.0, unknown_is_obstacle=False) is False
    with pytest.raises(ValueError):
        m.segment_collides(a, b, 5.0)  # beyond max_clearance_m
    with pytest.raises(ValueError):
        m.unknown_fraction(a, np.array([np.nan, 0, 0]))


def test_nan_and_out_of_map_points_never_corrupt_the_map():
    m = small_map()
    pts = np.array([[np.nan, 0, 0], [np.inf, 1, 1], [50.0, 0.0, -1.0], [3.05, 0.05, -2.95]])
    m.insert_rays((0.05, 0.05, -2.95), pts)
    assert m.state_at(pts[3:])[0] == CellState.OCCUPIED
    occ, free, unk = m.counts()
    grid = m.logodds_array()
    assert occ == int(np.count_nonzero(grid > 0)) and unk == int(np.count_nonzero(grid == -128))
    with pytest.raises(ValueError):
        m.insert_rays((np.nan, 0, 0), pts)
    # an origin outside the map still carves the part of the ray inside it
    m2 = small_map()
    m2.insert_rays((-5.05, 0.05, -2.95), np.array([[3.05, 0.05, -2.95]]))
    assert m2.state_at(np.array([[-1.95, 0.05, -2.95]]))[0] == CellState.FREE


def test_config_from_yaml_and_errors_name_the_field():
    cfg = MapperConfig()
    assert cfg.resolution_m == 0.1 and cfg.max_range_m > 0
    with pytest.raises(ConfigError, match="mapper.resolution_mm"):
        parse_mapper_config(load_yaml_text("resolution_mm: 0.1\n"))
    with pytest.raises(ConfigError, match="prob_hit"):
        parse_mapper_config(load_yaml_text("prob_hit: 0.3\n"))
    with pytest.raises(ConfigError, match="prior_free_space"):
        parse_mapper_config(load_yaml_text("prior_free_space: maybe\n"))
    with pytest.raises(ConfigError, match="max_range_m"):
        parse_mapper_config(load_yaml_text("resolution_m: 0.02\nmax_range_m: 20\n"))
    with pytest.raises(ValueError):
        OccupancyMap(MapperConfig())  # no bounds anywhere


def test_plant_map_memory_is_one_byte_per_cell_plus_clearance():
    w = load_world(CONFIGS / "worlds" / "plant.yaml")
    m = OccupancyMap.from_world(w)
    assert m.memory_bytes == 2 * int(np.prod(m.shape))
    assert math.isclose(m.known_fraction(), 0.0)


def test_rolling_window_keeps_what_stays_inside_and_follows_the_camera():
    m = OccupancyMap(MapperConfig(), (0, 0, -2), (4, 4, 0))
    wall = np.array([[3.05, 2.05, -1.05]])
    m.insert_rays((0.25, 2.05, -1.05), wall)  # frees cells 2..29 along north
    assert m.counts()[:2] == (1, 28)
    v = m.version
    ch = m.recenter((3.0, 2.0, -1.0))  # move the box 1 m north
    assert m.bounds_min_ned_m.tolist() == pytest.approx([1.0, 0.0, -2.0])
    assert m.state_at(wall)[0] == CellState.OCCUPIED  # same place in the world
    assert m.state_at(np.array([[1.55, 2.05, -1.05]]))[0] == CellState.FREE
    assert m.state_at(np.array([[0.5, 2.05, -1.05]]))[0] == CellState.UNKNOWN  # left the box
    assert m.state_at(np.array([[4.5, 2.05, -1.05]]))[0] == CellState.UNKNOWN  # entered it
    assert ch.version == v + 1 and m.changes_since(v).touches((4.5, 0, -1), (4.6, 1, 0))
    occ, free, unk = m.counts()
    assert occ == 1 and free == 20 and occ + free + unk == int(np.prod(m.shape))
    assert m.clearance_m(np.array([[3.05, 2.05, -1.55]]))[0] == pytest.approx(0.45, abs=0.01)
    assert m.recenter((3.01, 2.0, -1.0)).empty  # less than half a cell: no move
    # the pipeline recentres a rolling map when the camera leaves the middle of the box
    from mapper.pipeline import MapUpdater
    rm = OccupancyMap(MapperConfig(rolling_window=True, recenter_distance_m=1.0), (0, 0, -2), (4, 4, 0))
    up = MapUpdater(rm, matcher=object())
    assert up.integrate_points(np.array([[6.0, 2.0, -1.0]]), (4.5, 2.0, -1.0), 1).accepted
    assert rm.bounds_min_ned_m[0] == pytest.approx(2.5)
    assert rm.state_at(np.array([[6.0, 2.0, -1.0]]))[0] == CellState.OCCUPIED
