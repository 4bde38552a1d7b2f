"""The Foxglove messages of the companion (companion/viz.py): frames, the map's changed blocks, the track, the
live server's access rule, and the shipped layout.  Pure: no sockets (test_foxglove_live.py flies)."""

from __future__ import annotations

import json
import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from asv_common.mathx import quat_from_euler, quat_rotate, quat_to_rotmat
from companion import viz


def _decoder(schema):
    from google.protobuf import descriptor_pb2, descriptor_pool, message_factory
    fds = descriptor_pb2.FileDescriptorSet.FromString(schema.data)
    pool = descriptor_pool.DescriptorPool()
    for f in fds.file:
        pool.Add(f)
    return message_factory.GetMessageClass(pool.FindMessageTypeByName(schema.name))


def _scene_decoder():
    from foxglove.messages import SceneUpdate
    return _decoder(SceneUpdate.get_schema())


def test_local_ned_sits_in_the_enu_world_frame_by_one_fixed_rotation():
    x, y, z, w = viz.Q_WORLD_NED
    q = (w, x, y, z)
    # north, east and down of local NED are the world's +y, +x and -z (ENU)
    assert np.allclose(quat_rotate(q, (1.0, 0.0, 0.0)), (0.0, 1.0, 0.0), atol=1e-12)
    assert np.allclose(quat_rotate(q, (0.0, 1.0, 0.0)), (1.0, 0.0, 0.0), atol=1e-12)
    assert np.allclose(quat_rotate(q, (0.0, 0.0, 1.0)), (0.0, 0.0, -1.0), atol=1e-12)
    from foxglove.messages import FrameTransform
    tf = _decoder(FrameTransform.get_schema()).FromString(viz.world_transform(5_000_000_007).encode())
    assert (tf.parent_frame_id, tf.child_frame_id) == (viz.FRAME_WORLD, viz.FRAME_NED)
    assert np.allclose((tf.rotation.x, tf.rotation.y, tf.rotation.z, tf.rotation.w), viz.Q_WORLD_NED)


@settings(max_examples=200, deadline=None)
@given(st.floats(-3.1, 3.1), st.floats(-1.5, 1.5), st.floats(-3.1, 3.1))
def test_rotation_matrices_become_the_same_rotation_as_a_quaternion(roll, pitch, yaw):
    q = quat_from_euler(roll, pitch, yaw)
    back = viz.rotmat_to_quat_wxyz(quat_to_rotmat(q))
    assert np.allclose(quat_to_rotmat(back), quat_to_rotmat(q), atol=1e-9)
    assert back[0] >= 0 and abs(math.sqrt(sum(v * v for v in back)) - 1.0) < 1e-12


def test_the_vehicle_pose_and_transform_carry_position_attitude_and_the_stamp():
    from foxglove.messages import PoseInFrame
    q = quat_from_euler(0.1, -0.2, 1.0)
    msg = _decoder(PoseInFrame.get_schema()).FromString(viz.vehicle_pose(12_345_678_901, (1.0, 2.0, -3.0), q).encode())
    assert msg.frame_id == viz.FRAME_NED
    assert (msg.timestamp.seconds, msg.timestamp.nanos) == (12, 345_678_901)
    assert (msg.pose.position.x, msg.pose.position.y, msg.pose.position.z) == (1.0, 2.0, -3.0)
    o = msg.pose.orientation
    assert np.allclose((o.w, o.x, o.y, o.z), q)


def _plant_map():
    from asv_common.resources import config_path
    from asv_common.world import load_world
    from mapper.config import MapperConfig
    from mapper.occupancy import OccupancyMap
    from mapper.prior import rasterize_prior
    world = load_world(config_path("worlds/plant.yaml"))
    m = OccupancyMap.from_world(world, MapperConfig())
    rasterize_prior(m, world.known_only())
    return m


def test_the_numpy_encoded_map_blocks_decode_with_foxglove_s_schema_as_the_sdk_would_encode_them():
    from foxglove.messages import Color, CubePrimitive, Pose, Quaternion, SceneEntity, SceneUpdate, Vector3
    m = _plant_map()
    blocks = viz.MapBlocks(m)
    data, n_blocks, n_cubes = blocks.full(7_000_000_123)
    cls = _scene_decoder()
    dec = cls.FromString(data)
    assert len(dec.entities) == n_blocks > 10 and sum(len(e.cubes) for e in dec.entities) == n_cubes > 1000
    # no cube of the ground layer, none of a solid object's inside
    z = np.array([c.pose.position.z for e in dec.entities for c in e.cubes])
    assert z.max() < -m.resolution_m
    e0 = dec.entities[0]
    assert e0.id.startswith("map/") and e0.frame_id == viz.FRAME_NED and e0.timestamp.nanos == 123
    # the same entity through the SDK's own objects decodes to the same message
    cubes = [CubePrimitive(pose=Pose(position=Vector3(x=c.pose.position.x, y=c.pose.position.y,
                                                      z=c.pose.position.z), orientation=Quaternion(w=1.0)),
                           size=Vector3(x=m.resolution_m, y=m.resolution_m, z=m.resolution_m),
                           color=Color(r=c.color.r, g=c.color.g, b=c.color.b, a=1.0)) for c in e0.cubes]
    sdk = SceneUpdate(entities=[SceneEntity(timestamp=viz.timestamp(7_000_000_123), frame_id=viz.FRAME_NED,
                                            id=e0.id, frame_locked=True, cubes=cubes)]).encode()
    assert cls.FromString(sdk).entities[0] == e0


def test_a_map_change_sends_only_the_blocks_whose_surface_changed_and_deletes_emptied_ones():
    from mapper.types import CellState
    m = _plant_map()
    blocks = viz.MapBlocks(m)
    blocks.full(0)
    # carving free space in front of the wall changes no surface: nothing to send
    lo, hi = (17.0, -2.0, -5.0), (19.5, 2.0, -1.0)
    data, n, _ = blocks.update(lo, hi, 1)
    assert data == b"" and n == 0
    # a new obstacle (a 0.5 m cube in the open) appears: one or two blocks go out, nothing else
    c = np.array([5.05, -5.05, -2.05])
    ax = np.arange(-2, 3) * m.resolution_m
    cells = np.stack(np.meshgrid(ax, ax, ax, indexing="ij"), axis=-1).reshape(-1, 3) + c
    ijk = tuple(np.floor((cells - m.bounds_min_ned_m) / m.resolution_m).astype(int).T)

    def set_cells(value: int) -> None:              # through the map's public raw copy and load
        g = m.logodds_array()
        g[ijk] = value
        m.load_logodds_array(g)
    set_cells(100)
    assert np.all(m.state_at(cells) == CellState.OCCUPIED)
    data, n, n_cubes = blocks.update(c - 0.3, c + 0.3, 2)
    dec = _scene_decoder().FromString(data)
    assert 1 <= n <= 8 and len(dec.entities) == n and n_cubes == 98    # 5^3 cells, 3^3 of them inside
    pts = np.array([[q.pose.position.x, q.pose.position.y, q.pose.position.z] for e in dec.entities for q in e.cubes])
    assert np.abs(pts - c).max() <= 0.2 + 1e-9
    # it goes away again: the blocks that held only it are deleted
    set_cells(-100)
    data, n, _ = blocks.update(c - 0.3, c + 0.3, 3)
    dec = _scene_decoder().FromString(data)
    assert not dec.entities and {d.id for d in dec.deletions} and n == len(dec.deletions)


def test_the_track_goes_out_in_chunks_that_join_without_a_gap():
    tr = viz.TrackChunks(chunk=4, min_step_m=0.05)
    ids, pts = [], []
    from foxglove.messages import SceneEntity
    dec = _decoder(SceneEntity.get_schema())
    for k in range(10):
        tr.add((k * 1.0, 0.0, -3.0))
        e = tr.current(0)
        if e is not None:
            d = dec.FromString(e.encode())
            ids.append(d.id)
            pts.append([p.x for p in d.lines[0].points])
    assert ids[0] == "track/0" and ids[-1] == "track/2"
    # each chunk starts where the one before ended; together they hold every point
    starts = [p[0] for i, p in zip(ids, pts) if ids.count(i) and p is pts[[j for j, x in enumerate(ids) if x == i][-1]]]
    assert starts == [0.0, 3.0, 6.0]
    assert pts[-1] == [6.0, 7.0, 8.0, 9.0]
    tr.add((9.01, 0.0, -3.0))
    assert not tr.dirty                          # closer than min_step_m: not a new point


@pytest.mark.parametrize("host,auth,anon,allow,ok", [
    ("127.0.0.1", False, "operator", False, True),
    ("localhost", False, "viewer", False, True),
    ("0.0.0.0", False, "operator", False, False),        # the network: no authentication to ask for
    ("192.168.1.10", False, "operator", True, True),     # ... unless explicitly allowed
    ("127.0.0.1", True, "none", False, False),           # zenoh authentication is on: loopback is not enough
    ("127.0.0.1", False, "none", False, False),          # unauthenticated peers may not even watch
])
def test_the_live_server_admits_only_viewers_the_operator_interface_would(host, auth, anon, allow, ok):
    from companion.config import FoxgloveSettings
    from companion.foxglove_view import check_live_access
    from companion.security import Access, SecurityError
    s = FoxgloveSettings(enabled=True, host=host, allow_unauthenticated_viewers=allow)
    access = Access(auth, {}, {}, "none" if auth else anon, None)
    if ok:
        check_live_access(s, access)
    else:
        with pytest.raises(SecurityError) as ei:
            check_live_access(s, access)
        assert "foxglove.allow_unauthenticated_viewers" in str(ei.value)
    check_live_access(FoxgloveSettings(enabled=False, host=host), access)     # off: nothing to refuse


def test_a_non_loopback_live_server_is_refused_at_start_up_with_exit_2(tmp_path):
    import subprocess
    import sys
    r = subprocess.run([sys.executable, "-m", "asv", "companion", "--autopilot", "udpin://127.0.0.1:9",
                        "--no-zenoh", "--run-dir", str(tmp_path / "run"),
                        "--set", "foxglove.enabled=true", "--set", "foxglove.host=0.0.0.0"],
                       capture_output=True, text=True, timeout=120)
    assert r.returncode == 2, r.stderr[-2000:]
    assert "foxglove" in r.stderr and "not loopback" in r.stderr


def test_the_shipped_layout_is_the_layout_module_s_and_names_published_topics():
    from asv_common.resources import config_path
    from companion.foxglove_layout import layout_json
    from companion.foxglove_view import TOPICS_TYPED
    shipped = config_path("foxglove/layout.json").read_text()
    assert shipped == layout_json(), "regenerate: python -m companion.foxglove_layout > configs/foxglove/layout.json"
    text = json.dumps(json.loads(shipped))
    published = set(TOPICS_TYPED) | set(viz.SCHEMAS)
    used = {t for t in published if f'"{t}' in text}
    assert {"/map/occupied", "/vehicle/track", "/planner/path", "/camera/left/compressed", "/control", "/log",
            "/vehicle/state"} <= used
