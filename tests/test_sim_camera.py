"""The simulated stereo camera, the forward range finder and the zenoh sensor publisher.

Real parts: open3d ray casting of the plant world, real zenoh sessions over TCP loopback (peer mode,
no multicast scouting).  The only stand-in is ``_SlowCamera`` (a camera that waits on an event), used
to hold a render "in flight" deterministically: it wraps the real camera and renders a real frame.
"""

from __future__ import annotations

import json
import math
import threading

import numpy as np
import pytest

from asv_common.mathx import quat_from_euler
from mapper.frames import FrameError, StereoFrame, camera_pose_ned
from asv_common.world import load_world
from sim_autopilot.camera import CameraConfig, StereoCamera, forward_range_m, ray_distances_m
from sim_autopilot.sensor_pub import SensorPublisher, stereo_key
from sim_autopilot.types import VehicleState
from tests.conftest import CONFIGS, free_tcp_port

PLANT = CONFIGS / "worlds" / "plant.yaml"


def vstate(pos, yaw=0.0, pitch=0.0, roll=0.0, t=0.0, script_t=0.0) -> VehicleState:
    return VehicleState(time_s=t, pos_ned_m=tuple(pos), vel_ned_m_s=(0.0, 0.0, 0.0), acc_ned_m_s2=(0.0, 0.0, 0.0),
                        q_wxyz=quat_from_euler(roll, pitch, yaw), rates_frd_rad_s=(0.0, 0.0, 0.0), roll_rad=roll,
                        pitch_rad=pitch, yaw_rad=yaw, on_ground=False, thrust=0.5, battery_voltage_v=16.0,
                        battery_current_a=1.0, battery_remaining=1.0, collisions=0, in_contact=False,
                        contact_force_n=0.0, script_time_s=script_t)


@pytest.fixture(scope="module")
def world():
    return load_world(PLANT)


@pytest.fixture(scope="module")
def camera(world):
    return StereoCamera(world, CameraConfig())


# ------------------------------------------------------------------------------------------ camera
def test_frame_has_contract_size_calibration_and_pose(camera):
    s = vstate((14.0, 0.0, -4.0), yaw=0.1)
    f = camera.render(s, 1_234_567)
    assert (f.width, f.height, f.encoding) == (640, 480, "mono8")
    assert f.left.shape == (480, 640) and f.right.shape == (480, 640)
    assert f.calibration.rectified and f.calibration.baseline_m == pytest.approx(0.12)
    # HFOV 80 deg: fx = 320 / tan(40 deg)
    assert f.calibration.fx == pytest.approx(320 / math.tan(math.radians(40)))
    assert f.timestamp_us == 1_234_567
    assert np.allclose(f.position_ned_m, s.pos_ned_m) and np.allclose(f.q_body_to_ned_wxyz, s.q_wxyz)
    g = StereoFrame.decode(f.encode())          # the wire format round-trips what the sim sends
    assert np.array_equal(g.left, f.left) and g.calibration == f.calibration


def test_wall_is_textured_and_sky_is_uniform(camera):
    # facing wall_a from 5 m: the image centre is wall (strong texture), looking up is sky (flat)
    f = camera.render(vstate((14.7, 0.0, -4.0)), 0)
    centre = f.left[190:290, 270:370].astype(float)
    assert centre.std() > 12.0, "the wall must carry texture for stereo matching"
    up = camera.render(vstate((0.0, 0.0, -3.0), pitch=1.2), 0)   # nose up 69 deg: sky
    assert up.left[:100].std() < 3.0 and up.left[:100].mean() > 180


def test_ray_cast_depth_matches_the_wall_distance(camera, world):
    s = vstate((14.7, 0.0, -4.0))
    f, depth = camera.render_with_depth(s, 0)
    origin, _ = camera_pose_ned(s.pos_ned_m, s.q_wxyz, f.mount)
    near_face = world.object("wall_a").center_ned_m[0] - 0.2
    # centre pixel looks straight north at the wall's near face
    assert depth[240, 320] == pytest.approx(near_face - origin[0], abs=0.01)


def test_unknown_objects_are_rendered(world):
    # pallet_stack is known: false; the simulator must still show it: the depth differs with and without it
    s = vstate((8.0, -2.0, -1.0))                       # 4 m in front of the pallet stack (north face at 11.4)
    with_it = StereoCamera(world).render_with_depth(s, 0)[1]
    without = StereoCamera(world.without(["pallet_stack"])).render_with_depth(s, 0)[1]
    assert with_it[240, 320] == pytest.approx(11.4 - 8.1, abs=0.02)
    assert without[240, 320] > with_it[240, 320] + 1.0


def test_scripted_objects_are_rendered_where_they_are_at_the_frames_time():
    """A pop-up pillar is not in the picture before appears_at_s and is after; a box moving into the view is
    seen where it is at the state's script time (the depth of the centre pixel follows it)."""
    from asv_common.world import load_world_text
    w = load_world_text("""name: s
origin: {lat_deg: 47.0, lon_deg: 8.0, alt_m: 400}
bounds_ned_m: {min: [-10, -20, -10], max: [20, 20, 0]}
objects:
  - {name: popup, type: cylinder, center_ned_m: [6, 0, -3], radius_m: 0.5, height_m: 6, appears_at_s: 5}
  - {name: cart, type: box, center_ned_m: [3, -8, -3], size_m: [1, 1, 1], velocity_ned_m_s: [0, 2, 0],
     moves_at_s: 10, moves_for_s: 4}
""", "s.yaml")
    cam = StereoCamera(w)
    depth = lambda t: cam.render_with_depth(vstate((0.0, 0.0, -3.0), t=t + 30.0, script_t=t), int(t * 1e6))[1][240, 320]
    assert not np.isfinite(depth(4.9)) or depth(4.9) > 10.0          # sky or ground far away
    assert depth(5.0) == pytest.approx(5.5 - 0.1, abs=0.05)          # the pillar's near face (camera 0.1 m ahead)
    assert depth(11.0) == pytest.approx(5.4, abs=0.05)               # the cart is still 6 m to the west
    assert depth(14.0) == pytest.approx(2.5 - 0.1, abs=0.05)         # the cart in front of the pillar
    assert forward_range_m(w, vstate((0.0, 0.0, -3.0), script_t=14.0), 30.0) == pytest.approx(2.5, abs=0.01)
    assert forward_range_m(w, vstate((0.0, 0.0, -3.0), script_t=1.0), 30.0) is None


def test_rendering_is_deterministic_for_a_seed(world):
    s = vstate((10.0, 3.0, -2.0), yaw=0.4)
    a = StereoCamera(world, CameraConfig(seed=3)).render(s, 0)
    b = StereoCamera(world, CameraConfig(seed=3)).render(s, 0)
    assert np.array_equal(a.left, b.left) and np.array_equal(a.right, b.right)


@pytest.mark.parametrize("pos,q", [((float("nan"), 0.0, -2.0), (1.0, 0.0, 0.0, 0.0)),
                                   ((0.0, 0.0, -2.0), (0.0, 0.0, 0.0, 0.0)),
                                   ((0.0, 0.0, -2.0), (float("inf"), 0.0, 0.0, 0.0))])
def test_bad_pose_raises_frame_error(camera, pos, q):
    import dataclasses
    s = dataclasses.replace(vstate((0.0, 0.0, -2.0)), pos_ned_m=pos, q_wxyz=q)
    with pytest.raises(FrameError):
        camera.render(s, 0)


def test_bad_camera_config_is_refused(world):
    for bad in (CameraConfig(width_px=8), CameraConfig(hfov_deg=200.0), CameraConfig(baseline_m=-0.1),
                CameraConfig(rate_hz=float("nan"))):
        with pytest.raises(ValueError):
            StereoCamera(world, bad)


def test_unrectified_config_publishes_full_calibration(world):
    cam = StereoCamera(world, CameraConfig(right_rpy_rad=(0.0, 0.01, 0.0), distortion=(-0.05, 0.01, 0, 0, 0)))
    f = cam.render(vstate((14.0, 0.0, -4.0)), 0)
    assert not f.calibration.rectified
    f.calibration.validate()                      # every field an unrectified pair needs is there
    assert f.calibration.t_m[0] == pytest.approx(-0.12, abs=1e-3)   # OpenCV: p_right = R p_left + T


# ------------------------------------------------------------------------------------ range finder
def test_forward_range_reads_the_wall(world):
    assert forward_range_m(world, vstate((15.0, 0.0, -4.0)), 40.0) == pytest.approx(4.8, abs=1e-6)
    # yawed 90 deg (east) from (8, 0): the tank (centre (8, 12), radius 2) 10 m away
    assert forward_range_m(world, vstate((8.0, 0.0, -3.0), yaw=math.pi / 2), 40.0) == pytest.approx(10.0, abs=1e-6)
    # pitched down 90 deg at 3 m height: the ground
    assert forward_range_m(world, vstate((0.0, 0.0, -3.0), pitch=-math.pi / 2), 40.0) == pytest.approx(3.0, abs=1e-6)
    # nothing within range
    assert forward_range_m(world, vstate((0.0, 0.0, -3.0), yaw=math.pi), 5.0) is None


def test_forward_range_agrees_with_the_world_sdf(world):
    rng = np.random.default_rng(7)
    lo, hi = np.array(world.bounds_min_ned_m), np.array(world.bounds_max_ned_m)
    n_hits = 0
    for _ in range(300):
        pos = rng.uniform(lo, np.minimum(hi, [hi[0], hi[1], -0.3]))
        if world.signed_distance_m(pos)[0] < 0.05:
            continue
        s = vstate(pos, yaw=rng.uniform(-math.pi, math.pi), pitch=rng.uniform(-1.2, 1.2), roll=rng.uniform(-0.5, 0.5))
        r = forward_range_m(world, s, 60.0)
        from asv_common.mathx import quat_to_rotmat
        fwd = quat_to_rotmat(s.q_wxyz)[:, 0]
        if r is None:
            # sampled along the ray, the SDF never reaches zero within range
            ts = np.linspace(0, 60.0, 2000)
            assert np.all(world.signed_distance_m(pos + ts[:, None] * fwd) > -1e-6)
            continue
        n_hits += 1
        hit = pos + r * fwd
        assert abs(world.signed_distance_m(hit)[0]) < 1e-6      # on a surface
        before = pos + np.linspace(0, r * 0.999, 200)[:, None] * fwd
        assert np.all(world.signed_distance_m(before) > -1e-6)   # nothing earlier on the ray
    assert n_hits > 100


def test_forward_range_bad_input_gives_no_reading(world):
    import dataclasses
    assert forward_range_m(world, dataclasses.replace(vstate((0, 0, -2)), pos_ned_m=(math.nan, 0, -2)), 10.0) is None
    assert forward_range_m(world, vstate((15.0, 0.0, -4.0)), float("nan")) is None


def test_camera_depth_agrees_with_the_range_finder_ray_caster(world):
    # the camera's depth (open3d scene here) and the range finder's exact caster see the same world
    s = vstate((3.0, -6.0, -2.5), yaw=0.35, pitch=-0.1)
    f, depth = StereoCamera(world, CameraConfig(renderer="open3d")).render_with_depth(s, 0)
    origin, r_nc = camera_pose_ned(s.pos_ned_m, s.q_wxyz, f.mount)
    cal = f.calibration
    vv, uu = np.mgrid[0:480:16, 0:640:16]
    d_cam = np.stack([(uu.ravel() - cal.cx) / cal.fx, (vv.ravel() - cal.cy) / cal.fy, np.ones(uu.size)], axis=1)
    d_ned = d_cam @ r_nc.T
    norm = np.linalg.norm(d_ned, axis=1)
    t = ray_distances_m(world, np.broadcast_to(origin, d_ned.shape), d_ned / norm[:, None], 80.0)
    z_ref = t / norm
    z = depth[vv.ravel(), uu.ravel()]
    both = np.isfinite(z_ref) & np.isfinite(z)
    assert both.mean() > 0.5
    # cylinders are 96-gons in the scene: allow a few millimetres
    assert np.percentile(np.abs(z[both] - z_ref[both]), 99) < 0.01
    assert np.array_equal(np.isfinite(z_ref), np.isfinite(z)) or np.mean(np.isfinite(z_ref) != np.isfinite(z)) < 0.01


@pytest.mark.parametrize("pose", [((14.7, -1.0, -4.0), 0.25, 0.15, 0.05), ((0.0, -3.0, -3.0), 0.3, -0.1, 0.0),
                                  ((8.0, -2.0, -7.0), -0.5, -0.6, 0.1), ((17.0, -7.0, -5.0), -2.0, 0.0, 0.0)])
def test_analytic_and_open3d_renderers_agree(world, pose):
    pos, yaw, pitch, roll = pose
    s = vstate(pos, yaw, pitch, roll)
    fa, da = StereoCamera(world, CameraConfig(renderer="analytic", noise_std=0.0)).render_with_depth(s, 0)
    fo, do = StereoCamera(world, CameraConfig(renderer="open3d", noise_std=0.0)).render_with_depth(s, 0)
    assert np.mean(np.isfinite(da) != np.isfinite(do)) < 1e-3          # same sky / surface split
    both = np.isfinite(da) & np.isfinite(do)
    assert np.percentile(np.abs(da[both] - do[both]), 99) < 0.01       # cylinders are 96-gons in open3d
    diff = np.abs(fa.right.astype(int) - fo.right.astype(int))
    assert np.median(diff) == 0 and np.percentile(diff, 99) <= 8


ODD_WORLD = """
name: odd
origin: {lat_deg: 47.0, lon_deg: 8.0, alt_m: 400.0}
bounds_ned_m: {min: [-20, -20, -15], max: [20, 20, 0]}
objects:
  - {name: slab, type: box, center_ned_m: [8, 1, -2], size_m: [0.5, 6, 4], yaw_rad: 0.6}
  - {name: crate, type: box, center_ned_m: [5, -3, -0.5], size_m: [1, 1, 1], yaw_rad: -1.1, known: false}
  - {name: silo, type: cylinder, center_ned_m: [6, 5, -2], radius_m: 1.0, height_m: 4.0}
  - {name: slope, type: plane, point_ned_m: [15, 0, 0], normal_ned: [-0.7, 0, -0.7]}
"""


@pytest.mark.parametrize("pose", [((0.0, 0.0, -2.0), 0.0, 0.0, 0.0), ((2.0, 6.0, -7.0), 0.2, -0.9, 0.0),
                                  ((6.0, 7.5, -5.0), -1.5708, -0.8, 0.0), ((3.0, -6.0, -1.5), 0.9, -0.1, 0.3)])
def test_renderers_agree_on_yawed_boxes_planes_and_cylinder_caps(pose):
    from asv_common.world import load_world_text
    odd = load_world_text(ODD_WORLD)
    pos, yaw, pitch, roll = pose
    s = vstate(pos, yaw, pitch, roll)
    da = StereoCamera(odd, CameraConfig(renderer="analytic")).render_with_depth(s, 0)[1]
    do = StereoCamera(odd, CameraConfig(renderer="open3d")).render_with_depth(s, 0)[1]
    assert np.mean(np.isfinite(da) != np.isfinite(do)) < 2e-3
    both = np.isfinite(da) & np.isfinite(do)
    assert np.percentile(np.abs(da[both] - do[both]), 99) < 0.01


def test_renderers_agree_on_a_rotated_right_eye(world):
    # an unrectified pair without distortion: the analytic renderer handles the rotated right eye
    cfg = dict(right_rpy_rad=(0.01, 0.03, -0.02), noise_std=0.0)
    s = vstate((11.0, -6.0, -2.0), 0.1, -0.05)            # pallet stack, rack legs, pipes, vent stack
    fa = StereoCamera(world, CameraConfig(renderer="analytic", **cfg)).render(s, 0)
    fo = StereoCamera(world, CameraConfig(renderer="open3d", **cfg)).render(s, 0)
    diff = np.abs(fa.right.astype(int) - fo.right.astype(int))
    assert np.mean(diff > 20) < 2e-3 and np.median(diff) == 0


def test_auto_renderer_uses_open3d_only_for_distortion(world):
    assert StereoCamera(world, CameraConfig()).renderer == "analytic"
    assert StereoCamera(world, CameraConfig(distortion=(-0.05, 0, 0, 0, 0))).renderer == "open3d"
    with pytest.raises(ValueError):
        StereoCamera(world, CameraConfig(renderer="analytic", distortion=(-0.05, 0, 0, 0, 0)))


# --------------------------------------------------------------------------------------- publisher
def _zenoh_pair():
    import zenoh
    port = free_tcp_port()

    def cfg(listen: bool):
        c = zenoh.Config()
        c.insert_json5("mode", json.dumps("peer"))
        c.insert_json5("scouting/multicast/enabled", "false")
        key = "listen/endpoints" if listen else "connect/endpoints"
        c.insert_json5(key, json.dumps([f"tcp/127.0.0.1:{port}"]))
        return c

    a = zenoh.open(cfg(True))
    b = zenoh.open(cfg(False))
    return a, b


def _wait_for_subscriber(session, key: str) -> None:
    """Wait until the subscriber's declaration has reached the publishing session."""
    probe = session.declare_publisher(key)
    try:
        pause = threading.Event()
        for _ in range(100):
            if probe.matching_status.matching:
                return
            pause.wait(0.05)
        pytest.fail(f"no subscriber on {key} became visible")
    finally:
        probe.undeclare()


class _SlowCamera:
    """Wraps the real camera; each render waits until ``release`` is set (holds a render in flight)."""

    def __init__(self, camera):
        self.camera, self.config = camera, camera.config
        self.release, self.started = threading.Event(), threading.Event()

    def render(self, state, timestamp_us):
        self.started.set()
        assert self.release.wait(10.0)
        return self.camera.render(state, timestamp_us)


def test_publisher_delivers_decodable_frames_over_zenoh(camera):
    pub_s, sub_s = _zenoh_pair()
    got, ev = [], threading.Event()
    try:
        def on_sample(sample):
            got.append(StereoFrame.decode(sample.payload.to_bytes()))
            if len(got) >= 3:
                ev.set()

        sub = sub_s.declare_subscriber(stereo_key("v1"), on_sample)
        _wait_for_subscriber(pub_s, stereo_key("v1"))
        with SensorPublisher(pub_s, "v1", camera, rate_hz=10.0) as sp:
            t_us = 0
            while len(got) < 3 and t_us < 100_000_000:
                if sp.offer(vstate((14.7, 0.0, -4.0), t=t_us / 1e6), t_us):
                    assert sp.wait_idle(10.0)
                t_us += 20_000                       # 50 Hz physics steps
            assert ev.wait(10.0)
            st = sp.stats
        sub.undeclare()
    finally:
        pub_s.close()
        sub_s.close()
    assert len(got) >= 3
    assert [f.seq for f in got[:3]] == sorted(f.seq for f in got[:3])
    # frames at 10 Hz of sim time: capture timestamps 100 ms apart
    assert got[1].timestamp_us - got[0].timestamp_us == 100_000
    assert got[0].width == 640 and got[0].calibration.rectified
    assert st.published >= 3 and st.errors == 0 and st.dropped_busy == 0


def test_offer_returns_at_once_while_a_render_is_in_flight_and_counts_drops(camera):
    pub_s, sub_s = _zenoh_pair()
    slow = _SlowCamera(camera)
    try:
        with SensorPublisher(pub_s, "v2", slow, rate_hz=10.0) as sp:
            assert sp.offer(vstate((14.7, 0.0, -4.0)), 0) is True
            assert slow.started.wait(5.0)
            # the render is blocked in the worker; the physics loop keeps stepping at 50 Hz for 1 s of sim time
            results = [sp.offer(vstate((14.7, 0.0, -4.0)), t) for t in range(20_000, 1_000_001, 20_000)]
            assert sp.busy
            st = sp.stats
            assert not any(results)
            assert st.dropped_busy == 10            # 10 frames were due in that second, all dropped
            slow.release.set()
            assert sp.wait_idle(10.0)
            assert sp.offer(vstate((14.7, 0.0, -4.0)), 1_100_000) is True   # free again: the next due frame goes
            assert sp.wait_idle(10.0)
            assert sp.stats.published == 2
    finally:
        slow.release.set()
        pub_s.close()
        sub_s.close()


class _ReplayCamera:
    """Renders one real frame, then hands out copies with new seq/timestamp at once: a flood source
    (the real renderer is too slow to flood a link, which is the point of this test)."""

    def __init__(self, camera):
        self.config = camera.config
        self._frame = camera.render(vstate((14.7, 0.0, -4.0)), 0)
        self._seq = 0

    def render(self, state, timestamp_us):
        import dataclasses
        self._seq += 1
        return dataclasses.replace(self._frame, seq=self._seq, timestamp_us=timestamp_us)


def test_slow_subscriber_loses_nothing_that_was_published(camera):
    """RELIABLE + BLOCK: back-pressure from a slow consumer becomes counted drops at the source, never
    frames that were published and lost on the way (with zenoh's default, DROP, frames go missing here:
    1 of 131 in one run; 60 of 150 when put back to back without the worker)."""
    import time
    pub_s, sub_s = _zenoh_pair()
    got, lock = [], threading.Lock()
    try:
        def on_sample(sample):
            time.sleep(0.02)                                   # a consumer slower than the source
            with lock:
                got.append(StereoFrame.decode(sample.payload.to_bytes()).seq)

        sub = sub_s.declare_subscriber(stereo_key("v4"), on_sample)
        _wait_for_subscriber(pub_s, stereo_key("v4"))
        with SensorPublisher(pub_s, "v4", _ReplayCamera(camera), rate_hz=10.0) as sp:
            for i in range(150):                               # 150 frames due as fast as the worker takes them
                sp.offer(vstate((14.7, 0.0, -4.0)), i * 100_000)
                sp.wait_idle(0.002)
            assert sp.wait_idle(60.0)
            st = sp.stats
        pause = threading.Event()
        for _ in range(600):
            with lock:
                if len(got) >= st.published:
                    break
            pause.wait(0.1)
        sub.undeclare()
    finally:
        pub_s.close()
        sub_s.close()
    assert st.due == 150 and st.published + st.dropped_busy == 150 and st.errors == 0
    assert st.published >= 30
    assert got == sorted(got) and len(got) == st.published     # every published frame arrived, in order


def test_publisher_carries_on_when_the_subscriber_goes_away(camera):
    pub_s, sub_s = _zenoh_pair()
    replay = _ReplayCamera(camera)
    try:
        sub = sub_s.declare_subscriber(stereo_key("v5"), lambda sample: None)
        _wait_for_subscriber(pub_s, stereo_key("v5"))
        with SensorPublisher(pub_s, "v5", replay, rate_hz=10.0) as sp:
            for i in range(20):
                if i == 5:
                    sub.undeclare()
                    sub_s.close()                                  # the consumer vanishes mid-stream
                sp.offer(vstate((14.7, 0.0, -4.0)), i * 100_000)
                assert sp.wait_idle(10.0)
            st = sp.stats
    finally:
        pub_s.close()
        if not sub_s.is_closed():
            sub_s.close()
    assert st.due == 20 and st.published + st.dropped_busy + st.errors == 20 and st.published >= 5


def test_publisher_rejects_bad_states_and_survives_render_errors(camera):
    import dataclasses
    pub_s, sub_s = _zenoh_pair()
    try:
        with SensorPublisher(pub_s, "v3", camera, rate_hz=10.0) as sp:
            bad = dataclasses.replace(vstate((0, 0, -2)), pos_ned_m=(math.nan, 0.0, -2.0))
            assert sp.offer(bad, 0) is False
            assert sp.offer(vstate((0, 0, -2)), float("nan")) is False
            st = sp.stats
            assert st.rejected == 2 and st.published == 0
            # a state that passes the cheap check but the camera refuses (zero quaternion) is counted, not fatal
            zero_q = dataclasses.replace(vstate((0, 0, -2)), q_wxyz=(0.0, 0.0, 0.0, 0.0))
            assert sp.offer(zero_q, 200_000) is True
            assert sp.wait_idle(10.0)
            assert sp.stats.errors == 1 and "quaternion" in sp.stats.last_error
            assert sp.offer(vstate((14.7, 0, -4)), 300_000) is True
            assert sp.wait_idle(10.0)
            assert sp.stats.published == 1
    finally:
        pub_s.close()
        sub_s.close()
    with pytest.raises(ValueError):
        stereo_key("a/b")


# ------------------------------------------------------------------------------- asv sim, as a process
def test_asv_sim_process_publishes_frames_the_mapper_can_use(tmp_path, world):
    """``asv sim --camera`` in its own process; a zenoh peer connects to its endpoint and receives frames."""
    import zenoh

    from mapper.stereo import points_from_frame
    from tests.simproc import start_sim

    with start_sim(tmp_path, speed=1.0, camera=True) as sim:
        c = zenoh.Config()
        c.insert_json5("mode", json.dumps("peer"))
        c.insert_json5("scouting/multicast/enabled", "false")
        c.insert_json5("connect/endpoints", json.dumps([sim.zenoh_endpoint]))
        session = zenoh.open(c)
        got, ev = [], threading.Event()
        try:
            def on_sample(sample):
                if len(got) < 3:
                    got.append(StereoFrame.decode(sample.payload.to_bytes()))
                if len(got) >= 3:
                    ev.set()

            sub = session.declare_subscriber(stereo_key("asv1"), on_sample)
            assert ev.wait(30.0), f"no frames from asv sim\n{sim.stderr_text()[-2000:]}"
            sub.undeclare()
        finally:
            session.close()
    a, b = got[0], got[1]
    info = f"frames {[(f.seq, f.timestamp_us, f.position_ned_m) for f in got]}"
    assert b.seq > a.seq and b.timestamp_us > a.timestamp_us, info
    # 10 Hz of sim time at most, captured at the first physics step at or after each due time (busy
    # drops skip periods; a sim that lags re-synchronises the schedule)
    assert b.timestamp_us - a.timestamp_us >= 90_000, info
    # the vehicle sits on the ground at the start pose, facing north
    assert abs(a.position_ned_m[0]) < 0.1 and abs(a.position_ned_m[1]) < 0.1, info
    assert -0.5 < a.position_ned_m[2] <= 0.05, info
    pts, origin = points_from_frame(a)
    assert len(pts) > 1_500, info                 # the textured ground ahead (and the yard beyond)
    med = float(np.median(np.abs(world.signed_distance_m(pts))))
    assert med < 0.1, (med, info)


def test_empty_world_shows_ground_and_sky():
    from asv_common.world import load_world_text
    bare = load_world_text("name: bare\norigin: {lat_deg: 47.0, lon_deg: 8.0, alt_m: 400.0}\n"
                           "bounds_ned_m: {min: [-10, -10, -10], max: [10, 10, 0]}\n")
    f, depth = StereoCamera(bare).render_with_depth(vstate((0.0, 0.0, -2.0), pitch=-0.3), 0)
    assert np.isinf(depth[0]).all()                         # the top row looks above the horizon: sky
    assert f.left[0].std() < 3.0 and f.left[-60:].std() > 8.0   # flat sky, textured ground
    # bottom centre pixel: the ground below, at the z-depth a flat plane gives
    cam_down_m = 2.0 - 0.1 * math.sin(0.3)                   # camera 0.1 m ahead on a nose-down body
    below = math.atan((479 - 239.5) / f.calibration.fy)      # the pixel's angle below the optical axis
    rng_m = cam_down_m / math.sin(0.3 + below)
    assert depth[479, 320] == pytest.approx(rng_m * math.cos(below), rel=2e-3)
