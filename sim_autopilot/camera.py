"""The simulated forward stereo camera and forward range finder of ``asv sim``.

For: giving the companion's mapper the same sensor frames a real camera driver would publish (issue 2
section 6), and the sim's DISTANCE_SENSOR stream a forward range (issue 2 section 4).

Consumes: a ``asv_common.world.World`` (every object, ``known: false`` ones too, scripted ones where they are
at the state's ``script_time_s`` — pop-ups only once they have appeared —, plus the ground at z = 0) and the
vehicle's ground-truth ``VehicleState``.  Produces: ``mapper.frames.StereoFrame`` (mono8 pair, calibration,
pose at capture, mount) and, for tests, the ray-cast z-depth of the left eye;
``forward_range_m`` gives the distance along body x to the first surface.

How it renders: ray directions of both eyes are precomputed in the optical frame (pinhole, optionally
with OpenCV distortion and a rotated right eye, which yields an *unrectified* pair the mapper must
rectify).  Each eye casts one ray per pixel, either exactly in numpy (``renderer="analytic"``: boxes,
vertical cylinders, planes and the ground; each object only inside the image block its bounding box
projects to; about 4x faster than Embree here) or with open3d's ``RaycastingScene`` (Embree, on the
world tessellated once; needed for lens distortion).  The hit point is textured with a tri-planar
lookup (the two world axes across the hit face's dominant normal) into three band-limited, seamlessly
tiling noise bands (``cv2.remap`` with wrap-around) whose fine bands fade with distance as a mipmap
would, so the pattern is a property of the 3D surface (identical for both eyes) and does not alias at
range.  Lambert shading from a fixed sun, per-object albedo, a uniform sky and Gaussian pixel noise
(seeded, injected RNG) complete the image.

Frames: optical x right, y down, z forward; body FRD; local NED.  The camera -> body -> NED chain is
``mapper.frames.camera_pose_ned`` (the one place for it).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import cv2
import numpy as np

from asv_common.mathx import quat_to_rotmat
from mapper.frames import CameraMount, FrameError, StereoCalibration, StereoFrame, camera_pose_ned
from asv_common.world import World, WorldObject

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
    right_rpy_rad: rotation of the right eye relative to the left: angles (rad) about the left optical
    x, y, z axes, composed Rz Ry Rx (right optical -> left optical) -- non-zero makes the pair unrectified.
    distortion: OpenCV (k1, k2, p1, p2, k3) of both eyes -- non-zero makes the pair unrectified.  seed: noise
    RNG seed.
    renderer: "analytic" (exact numpy ray casting of the primitives, fastest, no distortion), "open3d"
    (Embree on the tessellated world) or "auto" (analytic unless there is distortion).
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
    renderer: str = "auto"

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
        if self.renderer not in ("auto", "analytic", "open3d"):
            raise ValueError(f"camera.renderer must be auto, analytic or open3d, got {self.renderer!r}")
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
    white = rng.standard_normal((n, n), dtype=np.float32)
    fy = np.fft.fftfreq(n, d=_TEXEL_M)                     # cycles per metre
    fx = np.fft.rfftfreq(n, d=_TEXEL_M)
    fr = np.hypot(fy[:, None], fx[None, :])
    gain = ((fr >= 1.0 / hi_m) & (fr <= 1.0 / lo_m)) / np.maximum(fr, 1e-6) ** 0.5
    tile = np.fft.irfft2(np.fft.rfft2(white) * gain, s=(n, n))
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


def _albedo(i: int, ground: bool) -> float:
    return 0.55 if ground else 0.65 + 0.3 * ((i * 0.618034) % 1.0)


def _shade_of(albedo: float, normal) -> float:
    return albedo * (0.45 + 0.55 * abs(float(np.dot(normal, _SUN_NED))))


def _mode_of(normal) -> int:
    """Tri-planar texture axis pair: 0 -> (east, down), 1 -> (north, down), 2 -> (north, east)."""
    a = np.abs(np.asarray(normal, dtype=float))
    if a[0] >= a[1] and a[0] >= a[2]:
        return 0
    return 2 if a[2] > a[1] else 1


@dataclass(frozen=True, slots=True)
class _Hits:
    """What one eye's rays hit, per pixel (flat arrays of H*W): z-depth ``t`` (inf = nothing),
    ``gid`` (object index; n_geom = none), ``shade`` (albedo x Lambert), tri-planar ``mode``, and the
    hit point's NED coordinates ``px, py, pz``."""

    t: np.ndarray
    gid: np.ndarray
    shade: np.ndarray
    mode: np.ndarray
    px: np.ndarray
    py: np.ndarray
    pz: np.ndarray


class _Open3dCaster:
    """Embree ray casting of the tessellated world (any pinhole, with distortion)."""

    def __init__(self, world: World, dirs_left_cam: np.ndarray, dirs_right_in_left: np.ndarray) -> None:
        import open3d as o3d
        self._o3c = o3d.core
        self._dirs = (dirs_left_cam, dirs_right_in_left)
        scene = o3d.t.geometry.RaycastingScene()
        bmin, bmax = np.asarray(world.bounds_min_ned_m), np.asarray(world.bounds_max_ned_m)
        centre = (bmin + bmax) / 2.0
        meshes = []
        for o in world.objects:
            make = {"box": _box_mesh, "cylinder": _cylinder_mesh}.get(o.type)
            meshes.append(make(o) if make else _plane_mesh(o.center_ned_m, o.normal_ned, 2000.0))
        meshes.append(_plane_mesh((centre[0], centre[1], 0.0), (0.0, 0.0, -1.0), 2000.0))  # the ground
        base, shade, mode = [], [], []
        n_tri = 0
        for i, mesh in enumerate(meshes):
            scene.add_triangles(o3d.t.geometry.TriangleMesh.from_legacy(mesh))
            mesh.compute_triangle_normals()
            nrm = np.asarray(mesh.triangle_normals)
            albedo = _albedo(i, i == len(meshes) - 1)
            shade.append([_shade_of(albedo, n) for n in nrm])
            mode.append([_mode_of(n) for n in nrm])
            base.append(n_tri)
            n_tri += len(nrm)
        self.n_geom = len(meshes)
        self._geom_base = np.asarray(base + [n_tri], dtype=np.intp)          # last: a miss
        self._tri_shade = np.concatenate(shade + [[0.0]]).astype(np.float32)
        self._tri_mode = np.concatenate(mode + [[0]]).astype(np.int8)
        self._scene = scene

    def cast(self, eye: int, origin_ned: np.ndarray, r_nc: np.ndarray, time_s: float = 0.0) -> _Hits:
        dirs_ned = self._dirs[eye] @ r_nc.T.astype(np.float32)
        rays = np.empty((len(dirs_ned), 6), dtype=np.float32)
        rays[:, :3] = origin_ned
        rays[:, 3:] = dirs_ned
        ans = self._scene.cast_rays(self._o3c.Tensor(rays))
        t = ans["t_hit"].numpy()
        hit = np.isfinite(t)
        gid = np.where(hit, ans["geometry_ids"].numpy(), self.n_geom).astype(np.intp)
        tri = self._geom_base.take(gid)
        tri += np.where(hit, ans["primitive_ids"].numpy(), 0)
        tz = np.where(hit, t, np.float32(0.0))
        # hit points, one world axis at a time (contiguous arrays are several times faster)
        px, py, pz = (dirs_ned[:, k] * tz + np.float32(origin_ned[k]) for k in range(3))
        return _Hits(t, gid, self._tri_shade.take(tri), self._tri_mode.take(tri), px, py, pz)


class _AnalyticCaster:
    """Exact ray casting of boxes, vertical cylinders, planes and the ground in numpy, for pinholes
    without distortion: a ray's direction is linear in the pixel's (x, y), so each component over an
    image block is an outer sum of a row and a column vector, and each object is only tested inside
    the image rectangle its bounding box projects to.  Several times faster than Embree here."""

    def __init__(self, world: World, fx: float, cx: float, cy: float, w: int, h: int,
                 r_lr: np.ndarray) -> None:
        self.w, self.h, self.fx, self.cx, self.cy = w, h, fx, cx, cy
        self._x = ((np.arange(w) - cx) / fx).astype(np.float32)
        self._y = ((np.arange(h) - cy) / fx).astype(np.float32)
        self._r_eye = (np.eye(3), np.asarray(r_lr, dtype=float))   # eye optical -> left optical
        self._objects = list(world.objects)
        self.n_geom = len(self._objects) + 1                       # + the ground
        self._albedo = [_albedo(i, False) for i in range(len(self._objects))] + [_albedo(0, True)]
        self._box_lut = []
        for i, o in enumerate(self._objects):
            if o.type == "box":
                rb = _yaw_matrix(o.yaw_rad)
                self._box_lut.append((np.asarray([_shade_of(self._albedo[i], rb[:, k]) for k in range(3)],
                                                 dtype=np.float32),
                                      np.asarray([_mode_of(rb[:, k]) for k in range(3)], dtype=np.int8)))
            else:
                self._box_lut.append(None)

    def _rect(self, o: WorldObject, origin: np.ndarray, r_nc: np.ndarray):
        """Pixel block (i0, i1, j0, j1) that may see the object, or None if it is behind the camera."""
        if o.type == "plane":
            return 0, self.h, 0, self.w
        lo, hi = o.aabb_ned_m()
        corners = np.array([[a, b, c] for a in (lo[0], hi[0]) for b in (lo[1], hi[1]) for c in (lo[2], hi[2])])
        pc = (corners - origin) @ r_nc                 # NED -> optical (r_nc^T applied to rows)
        z = pc[:, 2]
        if np.all(z <= 1e-6):
            return None
        if np.any(z <= 1e-3):                          # straddles the camera plane: test everything
            return 0, self.h, 0, self.w
        u = self.fx * pc[:, 0] / z + self.cx
        v = self.fx * pc[:, 1] / z + self.cy
        j0, j1 = max(0, int(np.floor(u.min())) - 1), min(self.w, int(np.ceil(u.max())) + 2)
        i0, i1 = max(0, int(np.floor(v.min())) - 1), min(self.h, int(np.ceil(v.max())) + 2)
        if j0 >= j1 or i0 >= i1:
            return None
        return i0, i1, j0, j1

    def cast(self, eye: int, origin_ned: np.ndarray, r_nc: np.ndarray, time_s: float = 0.0) -> _Hits:
        """One eye's hits at vehicle time ``time_s`` (scripted objects where they are then; absent ones not)."""
        h, w = self.h, self.w
        r_eye = r_nc @ self._r_eye[eye]                 # eye optical -> NED
        inf = np.float32(np.inf)
        T = np.full((h, w), inf, dtype=np.float32)
        G = np.full((h, w), self.n_geom, dtype=np.intp)
        S = np.zeros((h, w), dtype=np.float32)
        M = np.zeros((h, w), dtype=np.int8)
        x, y = self._x, self._y

        def lin(row, i0, i1, j0, j1):
            """row . (x, y, 1) over a block: (i1-i0, j1-j0) float32."""
            return (np.float32(row[0]) * x[None, j0:j1] + np.float32(row[2])) + np.float32(row[1]) * y[i0:i1, None]

        with np.errstate(divide="ignore", invalid="ignore", over="ignore"):
            # the ground, z = 0 (everything below the horizon)
            dz_all = lin(r_eye[2], 0, h, 0, w)
            if origin_ned[2] < 0:
                tg = np.float32(-origin_ned[2]) / dz_all
                ok = dz_all > 0
                np.copyto(T, tg, where=ok)
                G[ok] = self.n_geom - 1
                S[ok] = _shade_of(self._albedo[-1], (0.0, 0.0, -1.0))
                M[ok] = 2
            for gi, o in enumerate(self._objects):
                o = o.at(time_s)
                if o is None:
                    continue
                rect = self._rect(o, origin_ned, r_eye)
                if rect is None:
                    continue
                i0, i1, j0, j1 = rect
                blk = (slice(i0, i1), slice(j0, j1))
                Tb = T[blk]
                p = origin_ned - np.asarray(o.center_ned_m)
                if o.type == "box":
                    rb = _yaw_matrix(o.yaw_rad)
                    m = rb.T @ r_eye                       # eye optical -> box frame
                    ob = rb.T @ p
                    half = np.asarray(o.size_m) / 2.0
                    tnear = tfar = face = None
                    for k in range(3):
                        inv = np.float32(1.0) / lin(m[k], i0, i1, j0, j1)
                        ta = np.float32(-half[k] - ob[k]) * inv
                        tb = np.float32(half[k] - ob[k]) * inv
                        tn, tf = np.minimum(ta, tb), np.maximum(ta, tb)
                        if k == 0:
                            tnear, tfar, face = tn, tf, np.zeros(tn.shape, dtype=np.intp)
                        else:
                            face[tn > tnear] = k
                            tnear = np.maximum(tnear, tn)
                            tfar = np.minimum(tfar, tf)
                    hit = (tnear <= tfar) & (tnear > 0) & (tnear < Tb)
                    shade_lut, mode_lut = self._box_lut[gi]
                    np.copyto(Tb, tnear, where=hit)
                    G[blk][hit] = gi
                    np.copyto(S[blk], shade_lut.take(face), where=hit)
                    np.copyto(M[blk], mode_lut.take(face), where=hit)
                elif o.type == "cylinder":
                    r, hh = o.radius_m, o.height_m / 2.0
                    dx, dy, dz = (lin(r_eye[k], i0, i1, j0, j1) for k in range(3))
                    a = dx * dx + dy * dy
                    b = np.float32(p[0]) * dx + np.float32(p[1]) * dy
                    cc = np.float32(p[0] ** 2 + p[1] ** 2 - r * r)
                    disc = b * b - a * cc
                    ts = (-b - np.sqrt(np.maximum(disc, 0))) / a
                    zs = np.float32(p[2]) + ts * dz
                    side = (disc >= 0) & (ts > 0) & (np.abs(zs) <= hh) & (cc > 0)
                    tc = np.full(ts.shape, inf, dtype=np.float32)
                    if abs(p[2]) > hh:                     # above the top (or below the bottom) cap
                        zc = -hh if p[2] < 0 else hh
                        tcap = np.float32(zc - p[2]) / dz
                        qx, qy = np.float32(p[0]) + tcap * dx, np.float32(p[1]) + tcap * dy
                        cap = (tcap > 0) & (qx * qx + qy * qy <= r * r)
                        np.copyto(tc, tcap, where=cap)
                    tcyl = np.where(side, ts, inf)
                    on_cap = tc < tcyl
                    tcyl = np.minimum(tcyl, tc)
                    hit = tcyl < Tb
                    np.copyto(Tb, tcyl, where=hit)
                    G[blk][hit] = gi
                    nx = (np.float32(p[0]) + tcyl * dx) / np.float32(r)
                    ny = (np.float32(p[1]) + tcyl * dy) / np.float32(r)
                    alb = self._albedo[gi]
                    sh = np.float32(alb) * (np.float32(0.45) + np.float32(0.55) * np.abs(
                        nx * np.float32(_SUN_NED[0]) + ny * np.float32(_SUN_NED[1])))
                    sh = np.where(on_cap, np.float32(_shade_of(alb, (0.0, 0.0, 1.0))), sh)
                    md = np.where(on_cap, 2, np.where(np.abs(nx) >= np.abs(ny), 0, 1)).astype(np.int8)
                    np.copyto(S[blk], sh, where=hit)
                    np.copyto(M[blk], md, where=hit)
                else:                                      # plane: hit when approaching its free side
                    n = np.asarray(o.normal_ned)
                    dist = float(p @ n)
                    if dist <= 0:
                        continue
                    dn = lin(r_eye.T @ n, 0, h, 0, w)
                    tp = np.float32(-dist) / dn
                    hit = (dn < 0) & (tp < T)
                    np.copyto(T, tp, where=hit)
                    G[hit] = gi
                    S[hit] = _shade_of(self._albedo[gi], n)
                    M[hit] = _mode_of(n)
            t = T.ravel()
            tz = np.where(np.isfinite(T), T, np.float32(0.0))
            px, py, pz = ((lin(r_eye[k], 0, h, 0, w) * tz + np.float32(origin_ned[k])).ravel() for k in range(3))
        return _Hits(t, G.ravel(), S.ravel(), M.ravel(), px, py, pz)


def _yaw_matrix(yaw_rad: float) -> np.ndarray:
    c, s = math.cos(yaw_rad), math.sin(yaw_rad)
    return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])   # box frame -> NED


class StereoCamera:
    """Renders stereo frames of a world.  One caller at a time (the publisher's worker thread)."""

    def __init__(self, world: World, config: CameraConfig = CameraConfig()) -> None:
        config.validate()
        self.world = world
        self.config = config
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
        self._ray_norm = np.linalg.norm(d_cam, axis=1).astype(np.float32)   # the same for both eyes
        renderer = config.renderer
        if renderer == "auto":
            renderer = "open3d" if any(config.distortion) else "analytic"
        if renderer == "analytic":
            if any(config.distortion):
                raise ValueError("camera.renderer 'analytic' cannot render lens distortion; use 'open3d'")
            self._caster = _AnalyticCaster(world, fx, cx, cy, w, h, self._r_lr)
        else:
            if world.scripted:
                raise ValueError("camera.renderer 'open3d' draws the world as tessellated once: a world with "
                                 "scripted objects (appears_at_s, velocity_ned_m_s, path, falls_at_s) needs "
                                 "'analytic' (no lens distortion)")
            self._caster = _Open3dCaster(world, d_cam.astype(np.float32),
                                         (d_cam @ self._r_lr.T).astype(np.float32))
        self.renderer = renderer
        n_geom = self._caster.n_geom
        self._geom_off_s = np.asarray([(i * 3.731) % 1.0 * _TILE_TEXELS for i in range(n_geom - 1)] + [0.0, 0.0],
                                      dtype=np.float32)          # per-object texture shift; ground, miss: 0
        self._geom_off_r = np.asarray([(i * 7.117) % 1.0 * _TILE_TEXELS for i in range(n_geom - 1)] + [0.0, 0.0],
                                      dtype=np.float32)
        self._noise_bank = (self._rng.standard_normal((h + 97, w + 131), dtype=np.float32)
                            * np.float32(config.noise_std))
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
        t_s = float(getattr(state, "script_time_s", 0.0))   # where the world's scripted objects are
        left, depth = self._render_eye(self._caster.cast(0, origin, r_nc, t_s))
        right, _ = self._render_eye(self._caster.cast(1, origin + r_nc @ self._c_right_cam, r_nc, t_s))
        h, w = cfg.height_px, cfg.width_px
        frame = StereoFrame(seq=self._seq, timestamp_us=int(timestamp_us), width=w, height=h,
                            encoding="mono8", calibration=self.calibration,
                            position_ned_m=tuple(float(v) for v in pos),
                            q_body_to_ned_wxyz=tuple(float(v) for v in q),
                            left=left, right=right, mount=cfg.mount)
        self._seq += 1
        return frame, depth.reshape(h, w)

    def _render_eye(self, hits: _Hits) -> tuple[np.ndarray, np.ndarray]:
        cfg = self.config
        h, w = cfg.height_px, cfg.width_px
        range_m = hits.t * self._ray_norm
        hit = range_m <= np.float32(cfg.max_range_m)               # false for inf (a miss) too
        range_m = np.where(hit, range_m, np.float32(0.0))
        gid = np.where(hit, hits.gid, self._caster.n_geom)
        # tri-planar: the two world axes across the surface's dominant normal axis, in texels, plus a
        # per-object shift
        inv = np.float32(1.0 / _TEXEL_M)
        s = np.where(hits.mode == 0, hits.py, hits.px)
        s *= inv
        s += self._geom_off_s.take(gid)
        r = np.where(hits.mode == 2, hits.py, hits.pz)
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
        tex *= hits.shade.reshape(h, w)
        if cfg.noise_std > 0:
            tex += self._noise_patch()
        sky = ~hit.reshape(h, w)
        tex[sky] = 205.0
        depth = np.where(hit, hits.t, np.float32(np.inf))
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
    t = float(ray_distances_m(world.at(float(getattr(state, "script_time_s", 0.0))), pos, fwd, max_m)[0])
    if not math.isfinite(t):
        return None
    return max(t, min_m)


__all__ = ["CameraConfig", "StereoCamera", "forward_range_m", "ray_distances_m"]
