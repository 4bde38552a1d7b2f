"""The mapper's stereo front end: accuracy on a real Middlebury pair, the camera -> body -> NED chain
end to end on simulated frames, rectification of unrectified pairs, and bad input.

Real parts: scikit-image's Middlebury 2014 motorcycle pair with ground truth (calibration in
../shared/data/README.md), the simulator's ray-cast camera and the plant world.  No mocks.
"""

from __future__ import annotations

import dataclasses
import math

import cv2
import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings, strategies as st

from asv_common.mathx import quat_from_euler
from mapper.frames import FrameError, StereoCalibration, StereoFrame
from mapper.stereo import (StereoConfig, StereoMatcher, depth_from_disparity, points_from_frame,
                           rectification_for)
from asv_common.world import load_world
from sim_autopilot.camera import CameraConfig, StereoCamera
from sim_autopilot.types import VehicleState
from tests.conftest import CONFIGS

# Middlebury 2014 "Motorcycle" at the size scikit-image ships (../shared/data/README.md)
MB_F_PX, MB_DOFFS_PX, MB_BASELINE_M = 994.978, 31.086, 0.193001


def vstate(pos, yaw=0.0, pitch=0.0, roll=0.0) -> VehicleState:
    return VehicleState(time_s=0.0, pos_ned_m=tuple(pos), vel_ned_m_s=(0.0, 0.0, 0.0), acc_ned_m_s2=(0.0, 0.0, 0.0),
                        q_wxyz=quat_from_euler(roll, pitch, yaw), rates_frd_rad_s=(0.0, 0.0, 0.0), roll_rad=roll,
                        pitch_rad=pitch, yaw_rad=yaw, on_ground=False, thrust=0.5, battery_voltage_v=16.0,
                        battery_current_a=1.0, battery_remaining=1.0, collisions=0, in_contact=False,
                        contact_force_n=0.0)


@pytest.fixture(scope="module")
def world():
    return load_world(CONFIGS / "worlds" / "plant.yaml")


@pytest.fixture(scope="module")
def camera(world):
    return StereoCamera(world, CameraConfig())


@pytest.fixture(scope="module")
def motorcycle():
    import skimage.data
    left, right, gt = skimage.data.stereo_motorcycle()
    return cv2.cvtColor(left, cv2.COLOR_RGB2GRAY), cv2.cvtColor(right, cv2.COLOR_RGB2GRAY), gt


def middlebury_scores(matcher: StereoMatcher, motorcycle) -> dict[str, float]:
    left, right, gt = motorcycle
    d = matcher.disparity(left, right)
    known = np.isfinite(gt)
    both = known & np.isfinite(d)
    z_gt = depth_from_disparity(gt, MB_F_PX, MB_BASELINE_M, MB_DOFFS_PX)
    z = depth_from_disparity(d, MB_F_PX, MB_BASELINE_M, MB_DOFFS_PX)
    return {"bad2": float(np.mean(np.abs(d[both] - gt[both]) > 2.0)),
            "density": float(both.sum() / known.sum()),
            "depth_rel": float(np.median(np.abs(z[both] - z_gt[both]) / z_gt[both]))}


# --------------------------------------------------------------------------------------- Middlebury
def test_middlebury_default_matcher_accuracy(motorcycle):
    # measured: bad2 7.1 %, density 83 %, median |dz|/z 0.28 % (SGBM 3-way, full columns, half rows)
    s = middlebury_scores(StereoMatcher(StereoConfig()), motorcycle)
    assert s["bad2"] < 0.09, s
    assert s["density"] > 0.75, s
    assert s["depth_rel"] < 0.005, s


@pytest.mark.parametrize("scale,rows,bad2,rel", [(1.0, None, 0.08, 0.005), (0.5, None, 0.12, 0.01)])
def test_middlebury_other_match_grids(motorcycle, scale, rows, bad2, rel):
    # measured: full resolution bad2 5.5 %, density 82 %, median |dz|/z 0.22 %;
    # half resolution bad2 8.7 %, density 85 %, 0.44 %
    s = middlebury_scores(StereoMatcher(StereoConfig(scale=scale, scale_rows=rows)), motorcycle)
    assert s["bad2"] < bad2, s
    assert s["density"] > 0.70, s
    assert s["depth_rel"] < rel, s


def test_left_padding_matches_the_left_columns(motorcycle):
    plain = StereoMatcher(StereoConfig()).disparity(motorcycle[0], motorcycle[1])
    padded = StereoMatcher(StereoConfig(pad_left=True)).disparity(motorcycle[0], motorcycle[1])
    assert np.isfinite(plain[:, :60]).mean() < 0.01 < 0.5 < np.isfinite(padded[:, 40:60]).mean()
    s = middlebury_scores(StereoMatcher(StereoConfig(pad_left=True)), motorcycle)
    assert s["bad2"] < 0.09 and s["density"] > 0.85, s     # measured 6.7 %, 87 %


def test_subpixel_refinement_removes_the_sim_bias(camera):
    # square-on at 5 m, half resolution: SGM's sub-pixel step is biased (+0.11 px of the match grid
    # measured); the parabola refinement is not (+0.00 px, median |error| 0.045 px)
    f, gt = camera.render_with_depth(vstate((14.7, 0.0, -4.0)), 0)
    truth = f.calibration.fx * f.calibration.baseline_m / gt            # input pixels
    errs = {}
    for refine in (False, True):
        d = StereoMatcher(StereoConfig(scale=0.5, scale_rows=None, subpixel_refine=refine)).disparity(f.left, f.right)
        ok = np.isfinite(d) & np.isfinite(truth)
        errs[refine] = d[ok] - truth[ok]
    assert abs(np.median(errs[True])) < 0.08 < abs(np.median(errs[False]))
    assert np.median(np.abs(errs[True])) < 0.7 * np.median(np.abs(errs[False]))


def test_depth_from_disparity_formula():
    d = np.array([[10.0, 0.0, np.nan, -5.0]], dtype=np.float32)
    z = depth_from_disparity(d, 500.0, 0.1, 0.0)
    assert z[0, 0] == pytest.approx(5.0)
    assert np.all(np.isnan(z[0, 1:]))
    assert depth_from_disparity(np.float32([[10.0]]), 500.0, 0.1, 2.5)[0, 0] == pytest.approx(4.0)


# --------------------------------------------------------------------------------------- simulated
@pytest.mark.parametrize("scale,rows,bound", [(0.5, None, 0.05), (1.0, None, 0.01), (1.0, 0.5, 0.01)])  # last: default
def test_sim_depth_matches_ray_cast_ground_truth(camera, scale, rows, bound):
    # facing wall_a square-on from 5 m (near face at north 19.8, camera at 14.8): a constant disparity of
    # 9.0 px (4.5 px at half resolution), where SGM's sub-pixel "pixel locking" is worst.
    # measured median |dz|/z: 3.1 % at half resolution, 0.4 % at full resolution, 0.3 % with full
    # columns and half rows (the default)
    f, gt = camera.render_with_depth(vstate((14.7, 0.0, -4.0)), 0)
    di = StereoMatcher(StereoConfig(scale=scale, scale_rows=rows)).depth_image(f)
    z = cv2.resize(di.depth_m, (f.width, f.height), interpolation=cv2.INTER_NEAREST)
    ok = np.isfinite(z) & np.isfinite(gt)
    assert ok.mean() > 0.75                      # the wall fills the view and is matched almost everywhere
    rel = np.abs(z[ok] - gt[ok]) / gt[ok]
    assert np.median(rel) < bound


@pytest.mark.parametrize("pose", [
    ((14.7, -1.0, -4.0), 0.25, 0.15, 0.05),      # yawed, pitched up, rolled: wall from ~5 m
    ((15.5, 2.0, -2.5), -0.3, -0.2, 0.0),        # yawed the other way, pitched down: wall, valve panel, ground
    ((4.0, 8.0, -3.0), 0.0, 0.0, 0.0),           # tank beside, wall far
])
def test_points_in_ned_lie_on_world_surfaces(camera, world, pose):
    pos, yaw, pitch, roll = pose
    f = camera.render(vstate(pos, yaw, pitch, roll), 0)
    pts, origin = points_from_frame(f)
    assert len(pts) > 10_000
    d = world.signed_distance_m(pts)
    assert np.median(np.abs(d)) < 0.10           # measured 0.04 - 0.09 m
    assert np.percentile(np.abs(d), 90) < 0.25
    # the origin is the left optical centre: 0.1 m ahead of the vehicle on body x
    assert np.linalg.norm(origin - np.asarray(pos)) == pytest.approx(0.1, abs=1e-9)
    # every point is within the configured depth range of the origin
    assert np.max(np.linalg.norm(pts - origin, axis=1)) < StereoConfig().max_depth_m * 1.6


@pytest.mark.parametrize("scale,rows", [(1.0, 0.5), (0.5, 1.0), (1.0, None)])
def test_points_on_surfaces_for_any_match_grid(camera, world, scale, rows):
    # the match grid's intrinsics (fx, fy, cx, cy scaled per axis) must follow the resampling
    f = camera.render(vstate((15.5, 2.0, -2.5), -0.3, -0.2, 0.1), 0)
    pts, _ = StereoMatcher(StereoConfig(scale=scale, scale_rows=rows)).points_from_frame(f)
    assert len(pts) > 10_000
    assert np.median(np.abs(world.signed_distance_m(pts))) < 0.08


@settings(max_examples=6, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(yaw=st.floats(-0.5, 0.5), pitch=st.floats(-0.3, 0.3), roll=st.floats(-0.3, 0.3),
       dist=st.floats(2.5, 7.0), east=st.floats(-4.0, 4.0))
def test_chain_holds_for_any_attitude_facing_the_wall(camera, world, yaw, pitch, roll, dist, east):
    f = camera.render(vstate((19.8 - dist, east, -4.0), yaw, pitch, roll), 0)
    pts, _ = points_from_frame(f)
    assert len(pts) > 5_000
    d = world.signed_distance_m(pts)
    # stereo's depth resolution: dz = z^2 / (fx B) * dd; with full columns (fx 381 px, B 0.12 m) the
    # matcher's sub-pixel error is up to ~0.15 px (worst square-on, where SGM "pixel-locks"): allow 0.2 px
    z = dist - 0.1
    assert np.median(np.abs(d)) < 0.05 + z * z / (f.calibration.fx * 0.12) * 0.2


def test_unrectified_pair_is_rectified(world):
    cfg = CameraConfig(right_rpy_rad=(0.002, 0.01, -0.004), distortion=(-0.08, 0.02, 0.0005, -0.0003, 0.0))
    f = StereoCamera(world, cfg).render(vstate((14.7, -1.0, -4.0), 0.25, 0.15, 0.05), 0)
    assert not f.calibration.rectified
    m = StereoMatcher()
    pts, _ = m.points_from_frame(f)
    d = np.abs(world.signed_distance_m(pts))
    assert len(pts) > 10_000 and np.median(d) < 0.12            # measured 0.09 m
    # ignoring the calibration (treating the raw pair as rectified) is far worse: rectification matters
    c = f.calibration
    raw = dataclasses.replace(f, calibration=StereoCalibration(fx=c.fx, fy=c.fy, cx=c.cx, cy=c.cy,
                                                               baseline_m=c.baseline_m))
    pts_raw, _ = StereoMatcher().points_from_frame(raw)
    assert np.median(np.abs(world.signed_distance_m(pts_raw))) > 3 * np.median(d)
    # the maps are computed once per calibration
    assert m.rectification(f.calibration, f.width, f.height) is m.rectification(f.calibration, f.width, f.height)


def test_outlier_removal_keeps_the_surface(camera, world):
    f = camera.render(vstate((15.5, 2.0, -2.5), -0.3, -0.2), 0)
    plain, _ = StereoMatcher(StereoConfig(stride_px=2)).points_from_frame(f)
    for kind in ("statistical", "radius"):
        kept, _ = StereoMatcher(StereoConfig(stride_px=2, outlier=kind)).points_from_frame(f)
        assert 0.5 * len(plain) < len(kept) <= len(plain)
        assert np.percentile(np.abs(world.signed_distance_m(kept)), 99) <= \
            np.percentile(np.abs(world.signed_distance_m(plain)), 99) + 1e-9


# ------------------------------------------------------------------------------------------ bad input
def _frame(camera, **kw):
    f = camera.render(vstate((14.7, 0.0, -4.0)), 0)
    return dataclasses.replace(f, **kw)


def test_wrong_size_images_raise_frame_error(camera):
    f = camera.render(vstate((14.7, 0.0, -4.0)), 0)
    with pytest.raises(FrameError):
        points_from_frame(dataclasses.replace(f, right=f.right[:, :600]))
    with pytest.raises(FrameError):
        points_from_frame(dataclasses.replace(f, left=f.left[:400], right=f.right[:400]))   # header says 480
    with pytest.raises(FrameError):
        StereoMatcher().disparity(f.left, f.right[:, :320])
    with pytest.raises(FrameError):
        StereoMatcher().disparity(f.left[:20, :40], f.right[:20, :40])                     # smaller than the search
    with pytest.raises(FrameError):
        StereoMatcher().disparity(f.left.astype(np.float32), f.right)


def test_nan_pose_raises_frame_error(camera):
    with pytest.raises(FrameError):
        points_from_frame(_frame(camera, position_ned_m=(math.nan, 0.0, -4.0)))
    with pytest.raises(FrameError):
        points_from_frame(_frame(camera, q_body_to_ned_wxyz=(0.5, 0.0, 0.0, 0.0)))   # not a unit quaternion


def test_missing_calibration_raises_frame_error(camera):
    f = camera.render(vstate((14.7, 0.0, -4.0)), 0)
    unrect = StereoCalibration(fx=f.calibration.fx, fy=f.calibration.fy, cx=f.calibration.cx,
                               cy=f.calibration.cy, baseline_m=0.12, rectified=False)
    with pytest.raises(FrameError, match="k_left"):
        points_from_frame(dataclasses.replace(f, calibration=unrect))
    bad_r = dataclasses.replace(unrect, k_left=((1.0,),), k_right=((1.0,),), d_left=(0.0,) * 5, d_right=(0.0,) * 5,
                                r=((1.0, 0.0, 0.0),), t_m=(-0.12, 0.0, 0.0))
    with pytest.raises(FrameError):
        points_from_frame(dataclasses.replace(f, calibration=bad_r))
    with pytest.raises(FrameError):
        rectification_for(f.calibration, f.width, f.height)       # already rectified
    with pytest.raises(FrameError):
        points_from_frame(dataclasses.replace(f, calibration=dataclasses.replace(f.calibration, fx=math.nan)))
    with pytest.raises(FrameError):
        points_from_frame("not a frame")


@pytest.mark.parametrize("dist_m", [0.4, 0.65])
def test_wall_nearer_than_the_search_range_gives_few_points(camera, dist_m):
    # nearest measurable depth: fx * B / 64 px = 381 * 0.12 / 64 = 0.71 m. Nearer, the true disparity is
    # outside the search and matches are random: the speckle filter must remove nearly all of them
    # (measured: none survive with the default grid, ~3 k of 77 k at half resolution), or the map
    # would carve free space through the wall.
    f = camera.render(vstate((19.7 - dist_m, 0.0, -4.0)), 0)
    grid_points = (f.width // 2) * (f.height // 4)            # full columns, half rows, stride 2
    pts, _ = points_from_frame(f)
    assert len(pts) < 0.02 * grid_points
    half, _ = StereoMatcher(StereoConfig(scale=0.5, scale_rows=None, stride_px=1)).points_from_frame(f)
    assert len(half) < 0.08 * (f.width // 2) * (f.height // 2)
    # with a search range that covers it, the wall is measured
    pts_wide, _ = StereoMatcher(StereoConfig(num_disparities_px=128)).points_from_frame(f)
    assert len(pts_wide) > 0.6 * grid_points


def test_textureless_pair_gives_no_points_not_garbage(camera):
    f = camera.render(vstate((14.7, 0.0, -4.0)), 0)
    blank = np.full_like(f.left, 128)
    pts, origin = points_from_frame(dataclasses.replace(f, left=blank, right=blank.copy()))
    assert pts.shape == (0, 3) and np.all(np.isfinite(origin))
    # sky only: nothing either
    up = camera.render(vstate((0.0, 0.0, -3.0), pitch=1.2), 0)
    pts_up, _ = points_from_frame(up)
    assert len(pts_up) < 0.01 * up.width * up.height / 4


def test_bad_stereo_config_is_refused():
    for bad in (dict(method="magic"), dict(block_size_px=4), dict(scale=0.1), dict(min_depth_m=5.0, max_depth_m=2.0),
                dict(p1_per_px=8, p2_per_px=4), dict(outlier="all"), dict(num_disparities_px=0),
                dict(scale_rows=2.0), dict(scale_rows=math.nan)):
        with pytest.raises(ValueError):
            StereoMatcher(StereoConfig(**bad))


def test_decoded_frame_gives_the_same_points(camera):
    f = camera.render(vstate((14.7, 0.0, -4.0), 0.2), 0)
    m = StereoMatcher()
    a, oa = m.points_from_frame(f)
    b, ob = m.points_from_frame(StereoFrame.decode(f.encode()))
    assert np.array_equal(a, b) and np.array_equal(oa, ob)


def test_colour_frames_are_matched_like_mono(camera, world):
    f = camera.render(vstate((15.5, 2.0, -2.5), -0.3, -0.2), 0)
    bgr = dataclasses.replace(f, encoding="bgr8", left=cv2.cvtColor(f.left, cv2.COLOR_GRAY2BGR),
                              right=cv2.cvtColor(f.right, cv2.COLOR_GRAY2BGR))
    g = StereoFrame.decode(bgr.encode())
    pts, _ = points_from_frame(g)
    ref, _ = points_from_frame(f)
    assert len(pts) == len(ref) and np.allclose(pts, ref)
