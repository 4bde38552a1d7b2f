"""Frames → map through the real stereo front end and the simulator's camera; bad frames are dropped."""

import dataclasses
import math
from types import SimpleNamespace

import numpy as np
import pytest
from scipy import ndimage

from mapper.config import MapperConfig
from asv_common.mathx import quat_from_euler
from mapper.frames import StereoCalibration
from mapper.occupancy import OccupancyMap
from mapper.pipeline import MapUpdater
from mapper.planes import planes_near
from mapper.stereo import StereoConfig, StereoMatcher
from mapper.types import CellState, DropReason
from asv_common.world import load_world
from sim_autopilot.camera import CameraConfig, StereoCamera
from tests.conftest import CONFIGS
from tests.test_mapper_helpers import WorldCaster


def pose(n, e, d, yaw_rad=0.0):
    return SimpleNamespace(pos_ned_m=(n, e, d), q_wxyz=quat_from_euler(0.0, 0.0, yaw_rad))


@pytest.fixture(scope="module")
def plant():
    return load_world(CONFIGS / "worlds" / "plant.yaml")


@pytest.fixture(scope="module")
def flown(plant):
    """The sim camera (320×240) flown past wall_a, the valve panel and the unknown pallet stack."""
    cam = StereoCamera(plant, CameraConfig(width_px=320, height_px=240))
    m = OccupancyMap.from_world(plant)
    up = MapUpdater(m, StereoMatcher(StereoConfig(scale=1.0)))  # match at full 320×240
    poses = [pose(9.0, e, -2.5, yaw) for e, yaw in ((-4.0, 0.25), (-2.0, 0.1), (0.0, 0.0), (2.0, -0.1),
                                                     (4.0, -0.25))]
    poses += [pose(14.0, e, -3.0, 0.0) for e in (-3.0, 0.0, 3.0)]
    results = [up.integrate(cam.render(p, 1_000_000 + 100_000 * i)) for i, p in enumerate(poses)]
    return m, up, poses, results


def test_map_from_simulated_stereo_matches_the_plant(plant, flown):
    m, up, poses, results = flown
    assert all(r.accepted for r in results), [r.reason for r in results]
    occ = m.occupied_centers_ned_m()
    assert len(occ) > 3000
    # precision: occupied cells lie on real geometry, within one voxel (plus stereo's noise at range)
    sdf = plant.signed_distance_m(occ)
    precision = float(np.mean(np.abs(sdf) <= 2 * m.resolution_m))
    precision_1 = float(np.mean(np.abs(sdf) <= m.resolution_m))
    # recall: the surfaces the camera saw (exact ray cast from the same poses) are in the map
    caster = WorldCaster(plant)
    grid = ndimage.binary_dilation(m.occupied_grid(), iterations=1)
    hits = []
    for p in poses:
        pts, o = caster.points(p.pos_ned_m, 0.0 if p.q_wxyz == (1, 0, 0, 0) else _yaw(p.q_wxyz),
                               width=80, height=60, hfov_rad=math.radians(80))
        hits.append(pts[np.linalg.norm(pts - o, axis=1) <= 5.5])
    hits = np.concatenate(hits)
    ijk = np.floor((hits - m.bounds_min_ned_m) / m.resolution_m).astype(int)
    ok = np.all((ijk >= 0) & (ijk < np.array(m.shape)), axis=1)
    recall = float(np.mean(grid[tuple(ijk[ok].T)]))
    print(f"precision {precision:.3f} (within one voxel {precision_1:.3f}) recall {recall:.3f}")
    assert precision >= 0.9 and precision_1 >= 0.7, (precision, precision_1)
    assert recall >= 0.8, recall
    # known space: the box in front of the wall the camera looked through is mostly known
    box = np.stack(np.meshgrid(np.arange(10.0, 19.5, 0.3), np.arange(-3.0, 3.0, 0.3),
                               np.arange(-4.5, -1.0, 0.3), indexing="ij"), -1).reshape(-1, 3)
    known = float(np.mean(m.state_at(box) != CellState.UNKNOWN))
    print(f"known {known:.3f}")
    assert known >= 0.75, known
    # the pallet stack, absent from any prior, is discovered
    stack = plant.object("pallet_stack")
    near_stack = np.abs(stack.signed_distance_m(occ)) <= 1.5 * m.resolution_m
    assert int(near_stack.sum()) >= 100  # its 1.2 m × 2 m near face is 240 cells


def _yaw(q):
    w, x, y, z = q
    return math.atan2(2 * (w * z + x * y), 1 - 2 * (y * y + z * z))


def test_wall_detected_as_a_plane_from_rendered_frames(flown):
    m, *_ = flown
    planes = planes_near(m, (14.0, 0.0, -3.0), radius_m=7.0)
    assert planes, "no plane found"
    wall = planes[0]
    assert abs(wall.normal_ned[0] + 1.0) < 0.01  # faces the vehicle (-north)
    assert math.degrees(math.acos(min(1.0, -wall.normal_ned[0]))) < 5.0
    assert wall.distance_m == pytest.approx(5.8, abs=0.2)  # near face at north 19.8
    assert max(wall.extent_m) > 4.0


def test_bad_frames_are_counted_by_reason_and_never_touch_the_map(plant):
    cam = StereoCamera(plant, CameraConfig(width_px=160, height_px=120))
    m = OccupancyMap.from_world(plant)
    up = MapUpdater(m)
    good = cam.render(pose(12.0, 0.0, -3.0), 5_000_000)
    assert up.integrate(good, now_us=5_100_000).accepted
    grid0, v0 = m.logodds_array(), m.version

    def frame(**kw):
        return dataclasses.replace(good, **kw)

    bad = [
        (frame(timestamp_us=6_000_000, left=good.left[:, :-1]), DropReason.INVALID),               # wrong size
        (frame(timestamp_us=6_000_000, width=200), DropReason.INVALID),                           # header/size
        (frame(timestamp_us=6_000_000, calibration=StereoCalibration(math.nan, 1, 1, 1, 0.1)),
         DropReason.INVALID),                                                                     # calibration
        (frame(timestamp_us=6_000_000, calibration=dataclasses.replace(good.calibration, rectified=False)),
         DropReason.INVALID),                                                                     # missing K/D
        (frame(timestamp_us=6_000_000, position_ned_m=(math.nan, 0.0, -3.0)), DropReason.NAN_POSE),
        (frame(timestamp_us=6_000_000, q_body_to_ned_wxyz=(math.inf, 0, 0, 0)), DropReason.NAN_POSE),
        (frame(timestamp_us=4_000_000), DropReason.OUT_OF_ORDER),
        (frame(timestamp_us=5_000_000), DropReason.OUT_OF_ORDER),                                 # repeated
        (frame(timestamp_us=5_500_000), DropReason.STALE),                                        # now is 9 s
        (frame(timestamp_us=6_000_000, left=np.zeros_like(good.left), right=np.zeros_like(good.right)),
         DropReason.EMPTY),                                                                       # no texture
        ("not a frame", DropReason.INVALID),
    ]
    for f, reason in bad:
        r = up.integrate(f, now_us=9_000_000 if reason == DropReason.STALE else 6_100_000)
        assert not r.accepted and r.dropped == reason, (reason, r)
        assert r.reason
    assert m.version == v0 and np.array_equal(m.logodds_array(), grid0)
    counts = up.counts
    assert counts.accepted == 1 and counts.dropped == len(bad)
    assert counts.by_reason == {"invalid": 5, "nan_pose": 2, "out_of_order": 2, "stale": 1, "empty": 1}
    # the stream recovers: the next good frame is integrated
    assert up.integrate(dataclasses.replace(good, timestamp_us=7_000_000), now_us=7_050_000).accepted
    # the camera's clock restarting (a reboot: time far back) is not "out of order" forever
    assert up.integrate(dataclasses.replace(good, timestamp_us=40_000_000), now_us=40_050_000).accepted
    assert up.integrate(dataclasses.replace(good, timestamp_us=100_000), now_us=150_000).accepted
    assert up.clock_resets == 1
    assert up.integrate(dataclasses.replace(good, timestamp_us=90_000)).dropped == DropReason.OUT_OF_ORDER


def test_matcher_failure_is_a_drop_not_a_crash(plant):
    class Broken:
        def points_from_frame(self, frame):
            raise RuntimeError("matcher exploded")

    cam = StereoCamera(plant, CameraConfig(width_px=64, height_px=48))
    m = OccupancyMap(MapperConfig(), (0, -2, -3), (4, 2, 0))
    up = MapUpdater(m, Broken())
    r = up.integrate(cam.render(pose(1.0, 0.0, -1.0), 1))
    assert not r.accepted and r.dropped == DropReason.INVALID and "exploded" in r.reason
    assert m.version == 0
    r = up.integrate_points(np.zeros((0, 3)), (0, 0, -1), 2)
    assert r.dropped == DropReason.EMPTY
    r = up.integrate_points(np.ones((5, 3)), (np.nan, 0, -1), 3)
    assert r.dropped == DropReason.NAN_POSE
    r = up.integrate_points(np.array([[3.0, 0.0, -1.0]]), (1.0, 0, -1), 4)
    assert r.accepted and m.state_at(np.array([[3.0, 0.0, -1.0]]))[0] == CellState.OCCUPIED


def test_absurd_poses_and_points_are_dropped_not_raised():
    m = OccupancyMap(MapperConfig(), (0, -2, -3), (4, 2, 0))
    up = MapUpdater(m, matcher=object())
    for origin in ((1e300, 0.0, -1.0), (-1e12, 5.0, 0.0)):
        r = up.integrate_points(np.array([[1.0, 0.0, -1.0]]), origin, 10)
        assert not r.accepted and r.dropped == DropReason.INVALID, r
    r = up.integrate_points(np.array([[1e300, 0.0, -1.0], [np.nan, 1, 1], [2.0, 0.0, -1.0]]), (0.5, 0.0, -1.0), 11)
    assert r.accepted and m.state_at(np.array([[2.0, 0.0, -1.0]]))[0] == CellState.OCCUPIED
    occ, free, unk = m.counts()
    assert occ + free + unk == int(np.prod(m.shape)) and occ == 1


def test_wall_plane_from_one_frame_of_stereo_points(plant):
    """Planes from recent points (no map): one rendered frame facing wall_a from 4 m."""
    from mapper.planes import detect_planes
    cam = StereoCamera(plant, CameraConfig(width_px=320, height_px=240))
    f = cam.render(pose(15.7, -4.0, -4.0), 1)
    pts, origin = StereoMatcher(StereoConfig(scale=1.0)).points_from_frame(f)
    pts = pts[(pts[:, 2] < -0.3) & (np.linalg.norm(pts - origin, axis=1) < 6.0)]
    planes = detect_planes(pts, origin, distance_threshold_m=0.1, min_inliers=500)
    assert planes
    wall = planes[0]
    assert math.degrees(math.acos(min(1.0, -wall.normal_ned[0]))) < 5.0
    assert wall.distance_m == pytest.approx(19.8 - origin[0], abs=0.15)
    assert wall.rms_m < 0.1 and wall.n_inliers > 1000


def test_removed_pallets_are_carved_from_the_map_through_stereo(plant):
    """Seen with stereo, the pallet stack is mapped; once removed and seen again, its cells are freed."""
    before = StereoCamera(plant, CameraConfig(width_px=320, height_px=240))
    after = StereoCamera(plant.without(["pallet_stack"]), CameraConfig(width_px=320, height_px=240))
    m = OccupancyMap.from_world(plant)
    up = MapUpdater(m, StereoMatcher(StereoConfig(scale=1.0)))
    stack = plant.object("pallet_stack")
    views = [pose(8.5, e, -1.5, yaw) for e, yaw in ((-3.0, 0.2), (-2.0, 0.0), (-1.0, -0.2))]

    def on_stack():
        occ = m.occupied_centers_ned_m()
        return int(np.count_nonzero((stack.signed_distance_m(occ) <= 0.1) & (occ[:, 2] < -0.3)))

    t = 1_000_000
    for p in views:
        t += 100_000
        assert up.integrate(before.render(p, t)).accepted
    seen = on_stack()
    assert seen >= 100, seen
    for _ in range(4):
        for p in views:
            t += 100_000
            assert up.integrate(after.render(p, t)).accepted
    print(f"pallet cells before {seen}, after {on_stack()}")
    assert on_stack() <= 0.05 * seen, (on_stack(), seen)
    # and the space it stood in is now known free
    inside = np.array([[12.0, e, d] for e in (-2.3, -2.0, -1.7) for d in (-1.6, -1.0, -0.6)])
    assert np.mean(m.state_at(inside) == CellState.FREE) >= 0.6
