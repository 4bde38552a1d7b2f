"""Helpers for the mapper tests: exact depth by ray casting a world's geometry with open3d.

``WorldCaster(world).points(position_ned_m, yaw_rad, ...)`` returns the NED points a perfect depth camera
(forward-looking, mounted as ``mapper.frames.CameraMount()``) would see, and the camera origin.  This
is the ground truth the stereo front end approximates; tests of the map's logic use it so that a
failure points at the map, not at stereo matching.
"""

from __future__ import annotations

import math

import numpy as np
import open3d as o3d

from asv_common.mathx import quat_from_euler
from mapper.frames import CameraMount, camera_pose_ned


def _box_mesh(obj) -> o3d.geometry.TriangleMesh:
    sx, sy, sz = obj.size_m
    m = o3d.geometry.TriangleMesh.create_box(sx, sy, sz)
    m.translate((-sx / 2, -sy / 2, -sz / 2))
    c, s = math.cos(obj.yaw_rad), math.sin(obj.yaw_rad)
    m.rotate(np.array([[c, -s, 0], [s, c, 0], [0, 0, 1.0]]), center=(0, 0, 0))
    m.translate(obj.center_ned_m)
    return m


def _cyl_mesh(obj) -> o3d.geometry.TriangleMesh:
    m = o3d.geometry.TriangleMesh.create_cylinder(obj.radius_m, obj.height_m, resolution=64, split=1)
    m.translate(obj.center_ned_m)  # open3d cylinders are along z, centred
    return m


class WorldCaster:
    def __init__(self, world, ground_half_m: float = 60.0):
        self.scene = o3d.t.geometry.RaycastingScene()
        for obj in world.objects:
            if obj.type == "box":
                mesh = _box_mesh(obj)
            elif obj.type == "cylinder":
                mesh = _cyl_mesh(obj)
            else:
                continue
            self.scene.add_triangles(o3d.t.geometry.TriangleMesh.from_legacy(mesh))
        g = o3d.geometry.TriangleMesh.create_box(2 * ground_half_m, 2 * ground_half_m, 0.01)
        g.translate((-ground_half_m, -ground_half_m, 0.0))  # top face at z = 0 (NED ground)
        self.scene.add_triangles(o3d.t.geometry.TriangleMesh.from_legacy(g))

    def points(self, position_ned_m, yaw_rad: float, *, pitch_rad: float = 0.0, width: int = 160,
               height: int = 120, hfov_rad: float = math.radians(90), max_m: float = 12.0,
               mount: CameraMount = CameraMount()):
        """(points (N, 3) NED, camera origin (3,) NED) for a pinhole camera at this pose."""
        q = quat_from_euler(0.0, pitch_rad, yaw_rad)
        origin, r_ned_cam = camera_pose_ned(position_ned_m, q, mount)
        fx = (width / 2) / math.tan(hfov_rad / 2)
        u, v = np.meshgrid(np.arange(width) + 0.5, np.arange(height) + 0.5)
        d_cam = np.stack([(u - width / 2) / fx, (v - height / 2) / fx, np.ones_like(u)], axis=-1).reshape(-1, 3)
        d_ned = d_cam @ r_ned_cam.T
        d_ned /= np.linalg.norm(d_ned, axis=1, keepdims=True)
        rays = np.concatenate([np.broadcast_to(origin, d_ned.shape), d_ned], axis=1).astype(np.float32)
        t = self.scene.cast_rays(o3d.core.Tensor(rays))["t_hit"].numpy()
        ok = np.isfinite(t) & (t <= max_m)
        return origin + d_ned[ok] * t[ok, None], origin
