"""Seeded property tests of the map's pure core: ray insertion invariants and incremental clearance."""

import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st

from mapper.config import MapperConfig, logit
from mapper.occupancy import OccupancyMap
from mapper.types import CellState

BMIN, BMAX = (0.0, 0.0, -3.0), (4.0, 3.0, 0.0)
coord = st.tuples(st.floats(-1.0, 5.0), st.floats(-1.0, 4.0), st.floats(-4.0, 1.0))
inner = st.tuples(st.floats(0.01, 3.99), st.floats(0.01, 2.99), st.floats(-2.99, -0.01))
SETTINGS = settings(max_examples=60, deadline=None, derandomize=True)


def fresh(**kw):
    return OccupancyMap(MapperConfig(max_clearance_m=1.0, **kw), BMIN, BMAX)


@SETTINGS
@given(origin=coord, ends=st.lists(coord, min_size=1, max_size=40), repeats=st.integers(1, 3))
def test_counts_version_and_dirty_box_stay_consistent(origin, ends, repeats):
    m = fresh()
    for _ in range(repeats):
        before = m.logodds_array()
        v = m.version
        ch = m.insert_rays(origin, np.array(ends))
        after = m.logodds_array()
        assert m.version == v + 1 == ch.version
        grid = m.logodds_array()
        occ, free, unk = m.counts()
        assert unk == np.count_nonzero(grid == -128)
        assert occ == np.count_nonzero(grid > 0)
        assert occ + free + unk == grid.size
        s_before = np.where(before == -128, 2, (before > 0).astype(int))
        s_after = np.where(after == -128, 2, (after > 0).astype(int))
        changed = np.argwhere(s_before != s_after)
        assert len(changed) == ch.n_changed
        if len(changed):
            lo = np.asarray(BMIN) + changed.min(0) * 0.1
            hi = np.asarray(BMIN) + (changed.max(0) + 1) * 0.1
            assert np.all(lo >= np.asarray(ch.dirty_min_ned_m) - 1e-9)
            assert np.all(hi <= np.asarray(ch.dirty_max_ned_m) + 1e-9)
        else:
            assert ch.empty


@SETTINGS
@given(origin=inner, end=inner)
def test_one_ray_frees_the_cells_it_crosses_and_occupies_its_end(origin, end):
    o, e = np.asarray(origin), np.asarray(end)
    length = float(np.linalg.norm(e - o))
    m = fresh()
    m.insert_rays(o, e[None])
    if length < m.config.min_range_m:
        assert m.counts()[2] == int(np.prod(m.shape))  # ignored
        return
    end_cell = np.floor((e - np.asarray(BMIN)) / 0.1).astype(int)
    assert m.state_at(e[None])[0] == CellState.OCCUPIED
    t = np.linspace(0.0, 1.0, 4000)
    pts = o + (e - o) * t[:, None]
    cells = np.floor((pts - np.asarray(BMIN)) / 0.1).astype(int)
    # skip samples within 1e-6 of a cell face (either neighbour is a correct traversal there)
    g = (pts - np.asarray(BMIN)) / 0.1
    clear_of_faces = np.all(np.abs(g - np.round(g)) > 1e-6, axis=1)
    before_end = np.any(cells != end_cell, axis=1) & clear_of_faces
    assert np.all(m.state_at(pts[before_end]) == CellState.FREE)
    # nothing beyond the ray's own cells became known: at most one cell per axis step, plus the end
    steps = int(np.abs(end_cell - np.floor((o - np.asarray(BMIN)) / 0.1).astype(int)).sum())
    occ, free, _ = m.counts()
    assert occ == 1 and free <= steps + 1


@SETTINGS
@given(seed=st.integers(0, 10_000))
def test_incremental_clearance_equals_a_fresh_full_recompute(seed):
    rng = np.random.default_rng(seed)
    m = fresh()
    total = int(np.prod(m.shape))
    m.clearance_m(np.zeros((1, 3)))  # an up-to-date field that later updates must keep current
    for k in range(3):
        flat = rng.choice(total, int(rng.integers(1, 25)), replace=False)
        m.set_values(flat, logit(0.97) if k != 1 else logit(0.12))
        q = rng.uniform(BMIN, BMAX, (300, 3))
        incremental = m.clearance_m(q)
        full = OccupancyMap(m.config, BMIN, BMAX)
        full.load_logodds_array(m.logodds_array())
        assert np.array_equal(incremental, full.clearance_m(q))


@SETTINGS
@given(points=st.lists(coord, min_size=1, max_size=30), seed=st.integers(0, 1000))
def test_one_point_queries_agree_with_batch_queries(points, seed):
    """The planner's one-point fast path gives exactly what the vectorized path gives."""
    rng = np.random.default_rng(seed)
    m = fresh()
    m.insert_rays((2.0, 1.5, -1.5), rng.uniform(BMIN, BMAX, (50, 3)))
    q = np.array(points + [(np.nan, 0.0, 0.0)])
    for f in (m.clearance_m, m.state_at, m.unknown_mask):
        batch = f(q)
        one = np.concatenate([f(p[None]) for p in q])
        assert np.array_equal(one, batch) and one.dtype == batch.dtype
        assert np.array_equal(np.concatenate([f(p) for p in q]), batch)  # (3,) input too


_GOOD = {}


def _good_frame():
    if "f" not in _GOOD:
        from types import SimpleNamespace

        from asv_common.mathx import quat_from_euler
        from asv_common.world import load_world
        from sim_autopilot.camera import CameraConfig, StereoCamera
        from tests.conftest import CONFIGS
        w = load_world(CONFIGS / "worlds" / "plant.yaml")
        cam = StereoCamera(w, CameraConfig(width_px=160, height_px=120))
        _GOOD["f"] = cam.render(SimpleNamespace(pos_ned_m=(15.0, 0.0, -3.0), q_wxyz=quat_from_euler(0, 0, 0)), 10)
    return _GOOD["f"]


bad_value = st.one_of(st.none(), st.floats(allow_nan=True, allow_infinity=True), st.integers(-10**9, 10**9),
                      st.text(max_size=5), st.lists(st.floats(allow_nan=True), max_size=5))


@settings(max_examples=80, deadline=None, derandomize=True)
@given(field=st.sampled_from(["width", "height", "encoding", "calibration", "position_ned_m",
                              "q_body_to_ned_wxyz", "left", "right", "timestamp_us", "seq"]),
       value=bad_value, shape=st.tuples(st.integers(0, 70), st.integers(0, 70)))
def test_mangled_frames_never_raise_and_never_touch_the_map(field, value, shape):
    import dataclasses

    from mapper.pipeline import MapUpdater
    good = _good_frame()
    if field in ("left", "right"):
        value = np.zeros(shape, dtype=np.uint8) if value is None else np.full(shape, 7, dtype=np.float32)
    try:
        bad = dataclasses.replace(good, **{field: value})
    except TypeError:
        return
    m = OccupancyMap(MapperConfig(), (10.0, -5.0, -6.0), (22.0, 5.0, 0.1))
    up = MapUpdater(m)
    grid = m.logodds_array()
    r = up.integrate(bad, now_us=20)
    if not r.accepted:
        assert r.dropped is not None and r.reason
        assert m.version == 0 and np.array_equal(m.logodds_array(), grid)
    occ, free, unk = m.counts()
    assert occ + free + unk == grid.size
