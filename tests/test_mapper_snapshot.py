"""Prior rasterization from a world's known geometry, and snapshot round trips (npz, PLY, .bt)."""

import dataclasses

import numpy as np
import pytest

from mapper import snapshot
from mapper.config import MapperConfig
from mapper.occupancy import OccupancyMap
from mapper.prior import map_from_world, rasterize_prior
from mapper.types import CellState, PriorFreeSpace
from asv_common.world import load_world, load_world_text
from tests.conftest import CONFIGS

SMALL = """
name: s
origin: {lat_deg: 0, lon_deg: 0, alt_m: 0}
bounds_ned_m: {min: [0, -4, -4], max: [8, 4, 0]}
objects:
  - {name: wall, type: box, center_ned_m: [6, 0, -2], size_m: [0.3, 6, 4], surface: true}
  - {name: post, type: cylinder, center_ned_m: [3, 2, -1.5], radius_m: 0.3, height_m: 3}
  - {name: ghost, type: box, center_ned_m: [3, -2, -1], size_m: [1, 1, 1], known: false}
"""


@pytest.fixture(scope="module")
def plant_prior():
    return map_from_world(load_world(CONFIGS / "worlds" / "plant.yaml"))


def test_prior_marks_known_objects_and_ground_and_not_unknown_ones(plant_prior):
    m = plant_prior
    w = load_world(CONFIGS / "worlds" / "plant.yaml")
    inside = np.array([[20.0, 0.0, -4.0], [8.0, 12.0, -3.0], [14.0, -8.0, -5.8], [17.0, -9.0, -5.0],
                       [19.7, 4.0, -2.0], [0.0, 0.0, 0.05]])
    assert np.all(m.state_at(inside) == CellState.OCCUPIED)
    # the pallet stack (known: false) is not in the prior; open air stays unknown
    assert m.state_at(np.array([[12.0, -2.0, -1.0], [5.0, 5.0, -5.0]])).tolist() == [CellState.UNKNOWN] * 2
    # every occupied cell lies within half a cell (plus the cell's half diagonal) of known geometry
    occ = m.occupied_centers_ned_m()
    d = w.known_only().signed_distance_m(occ)
    assert np.all(d < 0.5 * m.resolution_m + 1e-9)
    # clearance 1 m in front of the wall's near face (north 19.8)
    c = m.clearance_m(np.array([[18.85, -4.05, -4.05]]))[0]
    assert c == pytest.approx(0.9, abs=0.1)


def test_prior_free_space_option_and_first_hit_overrides_it():
    w = load_world_text(SMALL)
    m = map_from_world(w, MapperConfig(prior_free_space=PriorFreeSpace.FREE))
    occ, free, unk = m.counts()
    assert unk == 0 and occ > 0 and free > occ
    ghost_face = np.array([[2.55, -2.0, -1.0]])
    assert m.state_at(ghost_face)[0] == CellState.FREE
    m.insert_rays((0.5, -2.0, -1.0), ghost_face)  # the camera sees the unknown object once
    assert m.state_at(ghost_face)[0] == CellState.OCCUPIED
    m2 = map_from_world(w, MapperConfig(prior_include_ground=False))
    assert m2.state_at(np.array([[1.0, 1.0, 0.05]]))[0] == CellState.UNKNOWN
    assert m2.state_at(np.array([[3.0, 2.0, -1.5]]))[0] == CellState.OCCUPIED
    ch = rasterize_prior(OccupancyMap.from_world(w), w)
    assert ch.n_became_occupied > 0 and not ch.empty


def test_npz_snapshot_round_trip_is_lossless(tmp_path):
    w = load_world_text(SMALL)
    m = map_from_world(w)
    m.insert_rays((1.0, 0.0, -2.0), np.array([[5.8, 0.0, -2.0], [5.8, 1.0, -1.0], [3.0, 3.5, -3.0]]))
    path = snapshot.save_npz(m, tmp_path / "map.npz")
    m2 = snapshot.load_npz(path)
    assert np.array_equal(m2.logodds_array(), m.logodds_array())
    assert m2.counts() == m.counts() and m2.version >= m.version
    assert np.allclose(m2.bounds_min_ned_m, m.bounds_min_ned_m) and m2.resolution_m == m.resolution_m
    q = np.random.default_rng(1).uniform(m.bounds_min_ned_m, m.bounds_max_ned_m, (500, 3))
    assert np.array_equal(m2.clearance_m(q), m.clearance_m(q))
    assert np.array_equal(m2.state_at(q), m.state_at(q))
    with pytest.raises(snapshot.SnapshotError):
        snapshot.from_npz_bytes(b"not a snapshot")
    with pytest.raises(snapshot.SnapshotError):
        snapshot.load_npz(tmp_path / "missing.npz")


def test_ply_snapshot_holds_the_occupied_cell_centres(tmp_path):
    w = load_world_text(SMALL)
    m = map_from_world(w)
    path = snapshot.save_ply(m, tmp_path / "map.ply")
    assert path.read_bytes().startswith(b"ply")
    pts = snapshot.load_ply_points(path)
    want = m.occupied_centers_ned_m()
    assert len(pts) == len(want)
    key = lambda a: np.unique(np.round(a / 0.05).astype(np.int64), axis=0)  # noqa: E731
    assert np.array_equal(key(pts), key(want))
    m2 = snapshot.map_from_ply(path, MapperConfig(), m.bounds_min_ned_m, m.bounds_max_ned_m)
    assert np.array_equal(m2.occupied_grid(), m.occupied_grid())


def test_octomap_bt_snapshot_opens_in_octomap(tmp_path):
    pyoctomap = pytest.importorskip("pyoctomap", reason="the .bt export is optional (pyoctomap)")
    w = load_world_text(SMALL)
    m = OccupancyMap.from_world(w)
    m.insert_rays((1.05, 0.05, -2.05), np.array([[5.85, 0.05, -2.05]]))
    path = snapshot.save_bt(m, tmp_path / "map.bt")
    tree = pyoctomap.OcTree(0.1)
    assert tree.readBinary(str(path))
    node = tree.search(np.array([5.85, 0.05, -2.05]))
    assert node is not None and tree.isNodeOccupied(node)
    free = tree.search(np.array([3.05, 0.05, -2.05]))
    assert free is not None and not tree.isNodeOccupied(free)
    assert tree.search(np.array([3.05, 2.05, -2.05])) is None  # unknown stays unknown


def test_loading_a_grid_of_the_wrong_shape_is_refused():
    m = OccupancyMap(MapperConfig(), (0, 0, -1), (1, 1, 0))
    with pytest.raises(ValueError):
        m.load_logodds_array(np.zeros((3, 3, 3), np.int8))
    bad = dataclasses.replace(MapperConfig(), resolution_m=5.0)
    with pytest.raises(ValueError):
        OccupancyMap(bad, (0, 0, -1), (1, 1, 0))
