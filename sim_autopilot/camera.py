"""The simulated forward stereo camera and forward range finder of ``asv sim``.

For: giving the companion's mapper the same sensor frames a real camera driver would publish (issue 2
section 6), and the sim's DISTANCE_SENSOR stream a forward range (issue 2 section 4).

Consumes: a ``mapper.world.World`` (every object, ``known: false`` ones too, plus the ground at
z = 0) and the vehicle's ground-truth ``VehicleState``.  Produces: ``mapper.frames.StereoFrame``
(mono8 pair, calibration, pose at capture, mount) and, for tests, the ray-cast z-depth of the left
eye; ``forward_range_m`` gives the distance along body x to the first surface.

How it renders: the world is tessellated once into an open3d ``RaycastingScene`` (Embree).  Ray
directions of both eyes are precomputed in the optical frame (pinhole, optionally with OpenCV
distortion and a rotated right eye, which yields an *unrectified* pair the mapper must rectify).  Per
frame each eye casts one ray per pixel; the hit point is textured with a tri-planar lookup (the two
world axes across the hit face's dominant normal) into three band-limited, seamlessly tiling noise
bands (``cv2.remap`` with wrap-around) whose fine bands fade with distance as a mipmap would, so the
pattern is identical for both eyes (a property of the 3D surface) and does not alias at range.
Lambert shading from a fixed sun, per-object albedo, a uniform sky and Gaussian pixel noise (seeded,
injected RNG) complete the image.

Frames: optical x right, y down, z forward; body FRD; local NED.  The camera -> body -> NED chain is
``mapper.frames.camera_pose_ned`` (the one place for it).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import cv2
import numpy as np

from mapper.frames import (CameraMount, FrameError, StereoCalibration, StereoFrame, camera_pose_ned,
                           quat_to_rotmat)
from mapper.world import World, WorldObject

_TILE_TEXELS = 1024          # texture tile size (texels per side), tiles seamlessly
_TEXEL_M = 0.01              # metres per texel of the tile
# noise bands: (shortest wavelength m, longest wavelength m, amplitude in grey levels)
_BANDS = ((0.02, 0.06, 38.0), (0.06, 0.20, 42.0), (0.20, 2.0, 40.0))
_SUN_NED = np.array([0.45, 0.35, -0.82]) / np.linalg.norm([0.45, 0.35, -0.82])  # towards the sun


@dataclass(frozen=True, slots=True)
class CameraConfig:
    """The simulated stereo camera.

    width_px, height_px: image size (px), 16..4096.  hfov_deg: horizontal field of view (deg), 10..170;
    fx = fy = (width_px / 2) / tan(hfov / 2), principal point at the image centre.
    baseline_m: distance between the optical centres (m), > 0.  rate_hz: frame rate the publisher aims
    for (Hz), > 0.  mount: left optical centre and orientation on the body (``mapper.frames.CameraMount``).
    noise_std: Gaussian pixel noise (grey levels, >= 0).  max_range_m: rays longer than this see sky.
    right_rpy_rad: rotation of the right eye relative to the left (roll, pitch, yaw about the left optical
    axes z, x... as ZYX on optical x/y/z) -- non-zero makes the pair unrectified.  distortion: OpenCV
    (k1, k2, p1, p2, k3) of both eyes -- non-zero makes the pair unrectified.  seed: noise RNG seed.
    """

    width_px: int = 640
    height_px: int = 480
    hfov_deg: float = 80.0
    baseline_m: float = 0.12
    rate_hz: float = 10.0
    mount: CameraMount = field(default_factory=CameraMount)
    noise_std: float = 2.0
    max_range_m: float = 80.0
    right_rpy_rad: tuple[float, float, float] = (0.0, 0.0, 0.0)
    distortion: tuple[float, float, float, float, float] = (0.0, 0.0, 0.0, 0.0, 0.0)
    seed: int = 0

    def validate(self) -> None:
        """Raise ``ValueError`` naming the field if the configuration is unusable."""
        for name in ("width_px", "height_px"):
            v = getattr(self, name)
            if not isinstance(v, int) or not 16 <= v <= 4096:
                raise ValueError(f"camera.{name} must be an integer in 16..4096, got {v!r}")
        checks = (("hfov_deg", 10.0, 170.0), ("baseline_m", 1e-3, 10.0), ("rate_hz", 1e-3, 1000.0),
                  ("noise_std", 0.0, 100.0), ("max_range_m", 0.1, 1e4))
        for name, lo, hi in checks:
            v = getattr(self, name)
            if not isinstance(v, (int, float)) or not math.isfinite(v) or not lo <= v <= hi:
                raise ValueError(f"camera.{name} must be a number in [{lo}, {hi}], got {v!r}")
        for name, n in (("right_rpy_rad", 3), ("distortion", 5)):
            v = getattr(self, name)
            if len(v) != n or not all(math.isfinite(float(x)) for x in v):
                raise ValueError(f"camera.{name} must be {n} finite numbers, got {v!r}")
        r = np.asarray(self.mount.r_body_cam, dtype=float)
        if r.shape != (3, 3) or not np.allclose(r @ r.T, np.eye(3), atol=1e-6):
            raise ValueError("camera.mount.r_body_cam must be a 3x3 rotation matrix")

    @property
    def fx_px(self) -> float:
        return (self.width_px / 2.0) / math.tan(math.radians(self.hfov_deg) / 2.0)

    @property
    def rectified(self) -> bool:
        return not any(self.right_rpy_rad) and not any(self.distortion)


def _rpy_matrix(rpy) -> np.ndarray:
    r, p, y = (float(v) for v in rpy)
    cx, sx, cy, sy, cz, sz = math.cos(r), math.sin(r), math.cos(p), math.sin(p), math.cos(y), math.sin(y)
    rx = np.array([[1, 0, 0], [0, cx, -sx], [0, sx, cx]])
    ry = np.array([[cy, 0, sy], [0, 1, 0], [-sy, 0, cy]])
    rz = np.array([[cz, -sz, 0], [sz, cz, 0], [0, 0, 1]])
    return rz @ ry @ rx


def _band_tile(rng: np.random.Generator, lo_m: float, hi_m: float) -> np.ndarray:
    """A periodic (seamless) noise tile holding wavelengths lo_m..hi_m, unit standard deviation."""
    n = _TILE_TEXELS
    white = rng.standard_normal((n, n))
    f = np.fft.fftfreq(n, d=_TEXEL_M)                      # cycles per metre
    fr = np.hypot(f[:, None], f[None, :])
    band = (fr >= 1.0 / hi_m) & (fr <= 1.0 / lo_m)
    spec = np.fft.fft2(white) * band / np.maximum(fr, 1e-6) ** 0.5
    tile = np.real(np.fft.ifft2(spec))
    tile = (tile - tile.mean()) / (tile.std() + 1e-12)
    return tile.astype(np.float32)


def _box_mesh(o: WorldObject):
    import open3d as o3d
    sx, sy, sz = o.size_m
    m = o3d.geometry.TriangleMesh.create_box(sx, sy, sz)
    m.translate((-sx / 2, -sy / 2, -sz / 2))
    c, s = math.cos(o.yaw_rad), math.sin(o.yaw_rad)
    m.rotate(np.array([[c, -s, 0], [s, c, 0], [0, 0, 1]]), center=(0, 0, 0))
    m.translate(o.center_ned_m)
    return m


def _cylinder_mesh(o: WorldObject):
    import open3d as o3d
    m = o3d.geometry.TriangleMesh.create_cylinder(radius=o.radius_m, height=o.height_m, resolution=96)
    m.translate(o.center_ned_m)     # open3d's cylinder is centred on the origin along z: vertical in NED
    return m


def _plane_mesh(point, normal, half_m: float):
    import open3d as o3d
    n = np.asarray(normal, dtype=float)
    a = np.cross(n, [1.0, 0.0, 0.0] if abs(n[0]) < 0.9 else [0.0, 1.0, 0.0])
    a /= np.linalg.norm(a)
    b = np.cross(n, a)
    p = np.asarray(point, dtype=float)
    v = np.array([p + half_m * (sa * a + sb * b) for sa, sb in ((-1, -1), (1, -1), (1, 1), (-1, 1))])
    m = o3d.geometry.TriangleMesh(o3d.utility.Vector3dVector(v),
                                  o3d.utility.Vector3iVector(np.array([[0, 1, 2], [0, 2, 3]])))
    return m


class StereoCamera:
    """Renders stereo frames of a world.  One caller at a time (the publisher's worker thread)."""

    def __init__(self, world: World, config: CameraConfig = CameraConfig()) -> None:
        import open3d as o3d
        config.validate()
        self.world = world
        self.config = config
        self._o3c = o3d.core
        self._rng = np.random.default_rng(config.seed)
        self._seq = 0
        w, h = config.width_px, config.height_px
        fx = config.fx_px
        cx, cy = (w - 1) / 2.0, (h - 1) / 2.0
        self.k = np.array([[fx, 0, cx], [0, fx, cy], [0, 0, 1.0]])
        self._r_lr = _rpy_matrix(config.right_rpy_rad)      # right optical -> left optical
        c_right = np.array([config.baseline_m, 0.0, 0.0])   # right optical centre in the left frame
        if config.rectified:
            self.calibration = StereoCalibration(fx=fx, fy=fx, cx=cx, cy=cy, baseline_m=config.baseline_m)
        else:
            r_cv = self._r_lr.T                              # OpenCV: p_right = R p_left + T
            t_cv = -r_cv @ c_right
            k = tuple(tuple(float(x) for x in row) for row in self.k)
            d = tuple(float(x) for x in config.distortion)
            self.calibration = StereoCalibration(
                fx=fx, fy=fx, cx=cx, cy=cy, baseline_m=config.baseline_m, rectified=False,
                k_left=k, k_right=k, d_left=d, d_right=d,
                r=tuple(tuple(float(x) for x in row) for row in r_cv), t_m=tuple(float(x) for x in t_cv))
        self._c_right_cam = c_right
        # per-pixel ray directions in each eye's optical frame, z = 1 (so t_hit is z-depth)
        uu, vv = np.meshgrid(np.arange(w, dtype=np.float64), np.arange(h, dtype=np.float64))
        pix = np.stack([uu.ravel(), vv.ravel()], axis=1)
        if any(config.distortion):
            xy = cv2.undistortPoints(pix.reshape(-1, 1, 2), self.k, np.asarray(config.distortion)).reshape(-1, 2)
        else:
            xy = (pix - [cx, cy]) / fx
        d_cam = np.concatenate([xy, np.ones((len(xy), 1))], axis=1)
        self._dirs_left_cam = d_cam.astype(np.float32)
        self._dirs_right_in_left = (d_cam @ self._r_lr.T).astype(np.float32)  # right-eye rays, left frame
        self._norm_left = np.linalg.norm(self._dirs_left_cam, axis=1)
        self._norm_right = np.linalg.norm(self._dirs_right_in_left, axis=1)
        self._noise_bank = (self._rng.standard_normal((h + 97, w + 131), dtype=np.float32)
                            * np.float32(config.noise_std))
        self._sun = _SUN_NED.astype(np.float32)
        # the scene: every object and the ground, built once; per-triangle shading and texture axes
        scene = o3d.t.geometry.RaycastingScene()
        bmin, bmax = np.asarray(world.bounds_min_ned_m), np.asarray(world.bounds_max_ned_m)
        centre = (bmin + bmax) / 2.0
        meshes = []
        for o in world.objects:
            make = {"box": _box_mesh, "cylinder": _cylinder_mesh}.get(o.type)
            meshes.append(make(o) if make else _plane_mesh(o.center_ned_m, o.normal_ned, 2000.0))
        meshes.append(_plane_mesh((centre[0], centre[1], 0.0), (0.0, 0.0, -1.0), 2000.0))  # the ground
        base, shade, mode, off_s, off_r = [], [], [], [], []
        n_tri = 0
        for i, mesh in enumerate(meshes):
            scene.add_triangles(o3d.t.geometry.TriangleMesh.from_legacy(mesh))
            mesh.compute_triangle_normals()
            nrm = np.asarray(mesh.triangle_normals)
            ground = i == len(meshes) - 1
            albedo = 0.55 if ground else 0.65 + 0.3 * ((i * 0.618034) % 1.0)
            shade.append(albedo * (0.45 + 0.55 * np.abs(nrm @ _SUN_NED)))
            an = np.abs(nrm)
            m0 = (an[:, 0] >= an[:, 1]) & (an[:, 0] >= an[:, 2])
            mode.append(np.where(m0, 0, np.where(an[:, 2] > an[:, 1], 2, 1)))
            base.append(n_tri)
            n_tri += len(nrm)
            off_s.append(0.0 if ground else (i * 3.731) % 1.0 * _TILE_TEXELS)
            off_r.append(0.0 if ground else (i * 7.117) % 1.0 * _TILE_TEXELS)
        self._n_geom = len(meshes)
        self._geom_base = np.asarray(base + [n_tri], dtype=np.intp)          # last: a miss
        self._tri_shade = np.concatenate(shade + [np.zeros(1)]).astype(np.float32)
        self._tri_mode = np.concatenate(mode + [np.zeros(1, dtype=int)]).astype(np.int8)
        self._geom_off_s = np.asarray(off_s + [0.0], dtype=np.float32)
        self._geom_off_r = np.asarray(off_r + [0.0], dtype=np.float32)
        self._scene = scene
        trng = np.random.default_rng(12345)
        self._bands = [(_band_tile(trng, lo, hi), lo, amp) for lo, hi, amp in _BANDS]

    # ------------------------------------------------------------------ rendering
    def render(self, state, timestamp_us: int) -> StereoFrame:
        """One stereo frame at the vehicle's ``state`` (a ``VehicleState``); ``FrameError`` on bad input."""
        return self.render_with_depth(state, timestamp_us)[0]

    def render_with_depth(self, state, timestamp_us: int) -> tuple[StereoFrame, np.ndarray]:
        """(frame, depth_m): depth is the ray-cast z-depth of each left pixel (inf where sky)."""
        pos, q = _checked_pose(state)
        if not isinstance(timestamp_us, (int, np.integer)) or timestamp_us < 0:
            raise FrameError(f"timestamp_us must be a non-negative integer, got {timestamp_us!r}")
        cfg = self.config
        origin, r_nc = camera_pose_ned(pos, q, cfg.mount)
        r32 = r_nc.T.astype(np.float32)
        left, depth = self._render_eye(origin, self._dirs_left_cam @ r32, self._norm_left)
        right, _ = self._render_eye(origin + r_nc @ self._c_right_cam, self._dirs_right_in_left @ r32,
                                    self._norm_right)
        h, w = cfg.height_px, cfg.width_px
        frame = StereoFrame(seq=self._seq, timestamp_us=int(timestamp_us), width=w, height=h,
                            encoding="mono8", calibration=self.calibration,
                            position_ned_m=tuple(float(v) for v in pos),
                            q_body_to_ned_wxyz=tuple(float(v) for v in q),
                            left=left, right=right, mount=cfg.mount)
        self._seq += 1
        return frame, depth.reshape(h, w)

    def _render_eye(self, origin_ned: np.ndarray, dirs_ned: np.ndarray, ray_norm: np.ndarray
                    ) -> tuple[np.ndarray, np.ndarray]:
        cfg = self.config
        h, w = cfg.height_px, cfg.width_px
        rays = np.empty((len(dirs_ned), 6), dtype=np.float32)
        rays[:, :3] = origin_ned
        rays[:, 3:] = dirs_ned
        ans = self._scene.cast_rays(self._o3c.Tensor(rays))
        t = ans["t_hit"].numpy()
        range_m = t * ray_norm
        hit = range_m <= np.float32(cfg.max_range_m)               # false for inf (a miss) too
        gid = np.where(hit, ans["geometry_ids"].numpy(), self._n_geom).astype(np.intp)
        tri = self._geom_base.take(gid)
        tri += np.where(hit, ans["primitive_ids"].numpy(), 0)
        tz = np.where(hit, t, np.float32(0.0))
        range_m = np.where(hit, range_m, np.float32(0.0))
        # hit points, one world axis at a time (contiguous arrays are several times faster)
        px, py, pz = (dirs_ned[:, k] * tz + np.float32(origin_ned[k]) for k in range(3))
        # tri-planar: the two world axes across the triangle's dominant normal axis, in texels, plus a
        # per-object shift
        mode = self._tri_mode.take(tri)
        inv = np.float32(1.0 / _TEXEL_M)
        s = np.where(mode == 0, py, px)
        s *= inv
        s += self._geom_off_s.take(gid)
        r = np.where(mode == 2, py, pz)
        r *= inv
        r += self._geom_off_r.take(gid)
        for c in (s, r):   # wrap into the tile: remap is several times slower outside the source image
            c -= np.floor(c * np.float32(1.0 / _TILE_TEXELS)) * np.float32(_TILE_TEXELS)
        s, r = s.reshape(h, w), r.reshape(h, w)
        # metres per pixel on the surface (slant ignored): fade bands shorter than ~3 px, like a mipmap
        inv_fp = (np.float32(cfg.fx_px / 3.0) / np.maximum(range_m, np.float32(1e-3))).reshape(h, w)
        tex = np.full((h, w), 150.0, dtype=np.float32)
        for tile, lo_m, amp in self._bands:
            sample = cv2.remap(tile, s, r, cv2.INTER_LINEAR, borderMode=cv2.BORDER_WRAP)
            weight = inv_fp * np.float32(lo_m)
            weight -= np.float32(0.5)
            np.clip(weight, 0.0, 1.0, out=weight)
            weight *= np.float32(amp)
            sample *= weight
            tex += sample
        tex *= self._tri_shade.take(tri).reshape(h, w)
        if cfg.noise_std > 0:
            tex += self._noise_patch()
        sky = ~hit.reshape(h, w)
        tex[sky] = 205.0
        depth = np.where(hit, t, np.float32(np.inf))
        return cv2.convertScaleAbs(tex), depth

    def _noise_patch(self) -> np.ndarray:
        """Gaussian pixel noise: a random window of a pre-drawn bank (drawing 300 k normals is slow)."""
        h, w = self.config.height_px, self.config.width_px
        i = int(self._rng.integers(0, self._noise_bank.shape[0] - h))
        j = int(self._rng.integers(0, self._noise_bank.shape[1] - w))
        return self._noise_bank[i:i + h, j:j + w]


def _checked_pose(state) -> tuple[np.ndarray, np.ndarray]:
    try:
        pos = np.asarray(state.pos_ned_m, dtype=float).reshape(3)
        q = np.asarray(state.q_wxyz, dtype=float).reshape(4)
    except (AttributeError, TypeError, ValueError) as exc:
        raise FrameError(f"vehicle state has no usable pose: {exc}") from None
    if not (np.all(np.isfinite(pos)) and np.all(np.isfinite(q))):
        raise FrameError(f"vehicle pose is not finite: pos {pos.tolist()}, q {q.tolist()}")
    n = float(np.linalg.norm(q))
    if n < 1e-6:
        raise FrameError("vehicle attitude quaternion is zero")
    return pos, q / n


# ---------------------------------------------------------------------- range finder
def ray_distances_m(world: World, origins_ned_m: np.ndarray, dirs_ned: np.ndarray, max_m: float,
                    include_ground: bool = True) -> np.ndarray:
    """Exact distance along each ray (unit ``dirs_ned``) to the first surface of the world; inf if none
    within ``max_m``.  Analytic ray/box (slab), ray/cylinder (side and caps), ray/plane and ground."""
    o = np.asarray(origins_ned_m, dtype=float).reshape(-1, 3)
    d = np.asarray(dirs_ned, dtype=float).reshape(-1, 3)
    d = d / np.linalg.norm(d, axis=1, keepdims=True)
    best = np.full(len(o), np.inf)
    with np.errstate(divide="ignore", invalid="ignore"):
        if include_ground:
            t = np.where(d[:, 2] > 0, -o[:, 2] / d[:, 2], np.inf)
            t = np.where(o[:, 2] >= 0, 0.0, t)      # at or below the ground
            best = np.minimum(best, t)
        for obj in world.objects:
            best = np.minimum(best, _ray_object(obj, o, d))
    best[best < 0] = np.inf
    best[best > max_m] = np.inf
    return best


def _ray_object(obj: WorldObject, o: np.ndarray, d: np.ndarray) -> np.ndarray:
    p = o - np.asarray(obj.center_ned_m)
    if obj.type == "box":
        c, s = math.cos(obj.yaw_rad), math.sin(obj.yaw_rad)
        rot = np.array([[c, s, 0], [-s, c, 0], [0, 0, 1.0]])        # NED -> box frame
        pl, dl = p @ rot.T, d @ rot.T
        half = np.asarray(obj.size_m) / 2.0
        t1, t2 = (-half - pl) / dl, (half - pl) / dl
        tmin = np.nanmax(np.minimum(t1, t2), axis=1)
        tmax = np.nanmin(np.maximum(t1, t2), axis=1)
        inside = np.all(np.abs(pl) <= half, axis=1)
        return np.where(inside, 0.0, np.where((tmax >= tmin) & (tmax >= 0), tmin, np.inf))
    if obj.type == "cylinder":
        r, hh = obj.radius_m, obj.height_m / 2.0
        a = d[:, 0] ** 2 + d[:, 1] ** 2
        b = 2 * (p[:, 0] * d[:, 0] + p[:, 1] * d[:, 1])
        cc = p[:, 0] ** 2 + p[:, 1] ** 2 - r * r
        disc = b * b - 4 * a * cc
        ts = (-b - np.sqrt(np.maximum(disc, 0))) / (2 * a)
        side_ok = (disc >= 0) & (a > 1e-12) & (ts >= 0) & (np.abs(p[:, 2] + ts * d[:, 2]) <= hh)
        out = np.where(side_ok, ts, np.inf)
        for zc in (-hh, hh):
            tc = (zc - p[:, 2]) / d[:, 2]
            q = p[:, :2] + tc[:, None] * d[:, :2]
            cap_ok = (tc >= 0) & (q[:, 0] ** 2 + q[:, 1] ** 2 <= r * r)
            out = np.minimum(out, np.where(cap_ok, tc, np.inf))
        inside = (p[:, 0] ** 2 + p[:, 1] ** 2 <= r * r) & (np.abs(p[:, 2]) <= hh)
        return np.where(inside, 0.0, out)
    n = np.asarray(obj.normal_ned)
    dist = p @ n
    dn = d @ n
    t = np.where(dn < 0, -dist / dn, np.inf)
    return np.where(dist <= 0, 0.0, t)


def forward_range_m(world: World, state, max_m: float, min_m: float = 0.0) -> float | None:
    """Distance (m) along body x from the vehicle's position to the first surface (objects and ground),
    or None when nothing is within ``max_m`` or the pose is unusable (a range finder reporting no echo)."""
    try:
        pos = np.asarray(state.pos_ned_m, dtype=float).reshape(3)
        q = np.asarray(state.q_wxyz, dtype=float).reshape(4)
    except (AttributeError, TypeError, ValueError):
        return None
    if not (np.all(np.isfinite(pos)) and np.all(np.isfinite(q))) or np.linalg.norm(q) < 1e-6:
        return None
    if not (isinstance(max_m, (int, float)) and math.isfinite(max_m) and max_m > 0):
        return None
    fwd = quat_to_rotmat(q / np.linalg.norm(q))[:, 0]
    t = float(ray_distances_m(world, pos, fwd, max_m)[0])
    if not math.isfinite(t):
        return None
    return max(t, min_m)


__all__ = ["CameraConfig", "StereoCamera", "forward_range_m", "ray_distances_m"]
