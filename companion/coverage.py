"""Inspection coverage: how much of each scanned surface the camera saw, and at what resolution.

What it is for: the figure an inspection customer asks for — "% of the wall imaged at 1 cm/px or better" —
computed from a flight's record: the flown track with the attitude (where the camera looked), the camera's
intrinsics and mount, and the world's surfaces (objects with ``surface: true``).

Method: every surface is sampled on a grid (``spacing_m``, 0.2 m by default) over its faces — a box's four
sides and its top (the bottom stands on the ground or is never in view), a cylinder's side and top — each sample
with its outward normal and area.  For every pose of the track (airborne only), a sample counts as seen when it
projects inside the image (pinhole: ``fx, fy, cx, cy``, ``width x height``), lies in front of the camera, faces
it (the view ray meets the face's front side), and no world object lies between (ray-box and ray-cylinder
tests against every object, the surface itself included).  Its ground sampling distance from that pose is
``distance / (f * cos(incidence))`` (m per pixel across the tilt: the coarser axis of the projected pixel); the
best GSD over all poses is kept per sample.  Coverage = area of samples seen with best GSD <= the requirement /
area of the face.  Camera frames: ``mapper.frames.camera_pose_ned`` (the one camera -> body -> NED transform).

Consumes: a ``World`` (``asv_common.world``), ``CameraModel``, poses (N, 3) positions + (N, 4) body->NED
quaternions.  Produces: ``SurfaceCoverage`` per surface (faces, areas, %, best GSD) and the per-sample grid for
plots.  Pure numpy; no clock, no files.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from mapper.frames import CameraMount, camera_pose_ned


@dataclass(frozen=True, slots=True)
class CameraModel:
    width_px: int
    height_px: int
    fx_px: float
    fy_px: float
    cx_px: float
    cy_px: float
    mount: CameraMount = CameraMount()
    source: str = ""                      # where the figures came from (for the report)

    @classmethod
    def from_hfov(cls, width_px: int, height_px: int, hfov_deg: float, mount: CameraMount = CameraMount(),
                  source: str = "") -> "CameraModel":
        fx = (width_px / 2.0) / math.tan(math.radians(hfov_deg) / 2.0)
        return cls(int(width_px), int(height_px), fx, fx, width_px / 2.0, height_px / 2.0, mount, source)


@dataclass
class FaceSamples:
    name: str                             # e.g. "side facing -north", "top"
    points_ned_m: np.ndarray              # (K, 3)
    normal_ned: np.ndarray                # (K, 3) outward unit normals
    area_m2: np.ndarray                   # (K,) area each sample stands for
    uv_m: np.ndarray                      # (K, 2) unrolled coordinates for plots (along the perimeter, height)


@dataclass
class FaceCoverage:
    name: str
    area_m2: float
    seen_pct: float                       # seen at any resolution
    covered_pct: float                    # seen at the required resolution or better
    best_gsd_mm_px: float | None          # the finest seen, None if never seen


@dataclass
class SurfaceCoverage:
    surface: str
    area_m2: float
    seen_pct: float
    covered_pct: float
    best_gsd_mm_px: float | None
    faces: list[FaceCoverage] = field(default_factory=list)
    samples: list[FaceSamples] = field(default_factory=list)
    best_gsd_m: list[np.ndarray] = field(default_factory=list)   # per face: (K,) best GSD (inf = never seen)


def _grid(length_m: float, spacing_m: float) -> np.ndarray:
    n = max(1, int(math.ceil(length_m / spacing_m - 1e-9)))
    return (np.arange(n) + 0.5) * (length_m / n), length_m / n


def surface_samples(obj, spacing_m: float = 0.2) -> list[FaceSamples]:
    """Grid samples of an object's visible faces (box: 4 sides + top; cylinder: side + top)."""
    c = np.asarray(obj.center_ned_m, dtype=float)
    faces: list[FaceSamples] = []
    if obj.type == "box":
        sx, sy, sz = (float(v) for v in obj.size_m)
        cy, sy_ = math.cos(obj.yaw_rad), math.sin(obj.yaw_rad)
        ax = np.array([cy, sy_, 0.0])                 # the box's own x and y axes in NED
        ay = np.array([-sy_, cy, 0.0])
        down = np.array([0.0, 0.0, 1.0])
        hs, dh = _grid(sz, spacing_m)
        top_z = c[2] - sz / 2.0
        perimeter = 0.0
        # four sides, in order round the box (for the unrolled plot): -x, +y, +x, -y
        for label, normal, along, length in (("-x", -ax, ay, sy), ("+y", ay, ax, sx), ("+x", ax, -ay, sy),
                                             ("-y", -ay, -ax, sx)):
            half = (sx if label[1] == "x" else sy) / 2.0
            us, du = _grid(length, spacing_m)
            uu, hh = np.meshgrid(us, hs, indexing="ij")
            base = c + normal * half - along * (length / 2.0)
            pts = base + uu.reshape(-1, 1) * along + (top_z - c[2] + hh.reshape(-1, 1)) * down
            faces.append(FaceSamples(f"side facing {_dir_name(normal)}", pts, np.tile(normal, (len(pts), 1)),
                                     np.full(len(pts), du * dh), np.stack([perimeter + uu.ravel(),
                                                                           -(top_z + hh.ravel())], axis=1)))
            perimeter += length
        us, du = _grid(sx, spacing_m)
        vs, dv = _grid(sy, spacing_m)
        uu, vv = np.meshgrid(us - sx / 2.0, vs - sy / 2.0, indexing="ij")
        pts = c + uu.reshape(-1, 1) * ax + vv.reshape(-1, 1) * ay + (top_z - c[2]) * down
        faces.append(FaceSamples("top", pts, np.tile(-down, (len(pts), 1)), np.full(len(pts), du * dv),
                                 np.stack([uu.ravel(), vv.ravel()], axis=1)))
    elif obj.type == "cylinder":
        r, h = float(obj.radius_m), float(obj.height_m)
        circ = 2.0 * math.pi * r
        us, du = _grid(circ, spacing_m)
        hs, dh = _grid(h, spacing_m)
        top_z = c[2] - h / 2.0
        uu, hh = np.meshgrid(us, hs, indexing="ij")
        ang = uu.ravel() / r
        normal = np.stack([np.cos(ang), np.sin(ang), np.zeros_like(ang)], axis=1)
        pts = np.stack([c[0] + r * np.cos(ang), c[1] + r * np.sin(ang), top_z + hh.ravel()], axis=1)
        faces.append(FaceSamples("side", pts, normal, np.full(len(pts), du * dh),
                                 np.stack([uu.ravel(), -(top_z + hh.ravel())], axis=1)))
        rs, dr = _grid(r, spacing_m)
        pts_l, area_l = [], []
        for rr in rs:                                  # rings of the top disc, samples ~spacing apart
            n = max(1, int(round(2 * math.pi * rr / spacing_m)))
            a = (np.arange(n) + 0.5) * 2 * math.pi / n
            pts_l.append(np.stack([c[0] + rr * np.cos(a), c[1] + rr * np.sin(a), np.full(n, top_z)], axis=1))
            area_l.append(np.full(n, 2 * math.pi * rr * dr / n))
        pts = np.concatenate(pts_l)
        faces.append(FaceSamples("top", pts, np.tile([0.0, 0.0, -1.0], (len(pts), 1)), np.concatenate(area_l),
                                 pts[:, :2] - c[:2]))
    return faces


def _dir_name(n: np.ndarray) -> str:
    """The compass direction a horizontal normal points to (NED: north = +x, east = +y)."""
    ang = math.degrees(math.atan2(n[1], n[0])) % 360.0
    names = ("north", "north-east", "east", "south-east", "south", "south-west", "west", "north-west")
    return names[int((ang + 22.5) // 45) % 8]


# ---------------------------------------------------------------------------------------------- occlusion


def _ray_hits(o: np.ndarray, d: np.ndarray, obj) -> np.ndarray:
    """Entry distance (M,) along unit rays ``o + t d`` into ``obj`` (inf where they miss); t may be <= 0."""
    m = len(d)
    c = np.asarray(obj.center_ned_m, dtype=float)
    if obj.type == "box":
        cy, sy = math.cos(obj.yaw_rad), math.sin(obj.yaw_rad)
        rot = np.array([[cy, sy, 0.0], [-sy, cy, 0.0], [0.0, 0.0, 1.0]])      # NED -> box frame
        lo = (rot @ (o - c))
        ld = d @ rot.T
        half = np.asarray(obj.size_m, dtype=float) / 2.0
        with np.errstate(divide="ignore", invalid="ignore"):
            t1 = (-half - lo) / ld
            t2 = (half - lo) / ld
        tmin = np.where(np.isnan(t1), -np.inf, np.minimum(t1, t2))
        tmax = np.where(np.isnan(t2), np.inf, np.maximum(t1, t2))
        # a ray parallel to a slab: inside it (any t) or never
        par = ld == 0
        inside = np.abs(lo) <= half
        tmin = np.where(par, np.where(inside, -np.inf, np.inf), tmin)
        tmax = np.where(par, np.where(inside, np.inf, -np.inf), tmax)
        t_in = tmin.max(axis=1)
        t_out = tmax.min(axis=1)
        return np.where((t_in <= t_out) & (t_out > 0), t_in, np.inf)
    if obj.type == "cylinder":
        r, h = float(obj.radius_m), float(obj.height_m)
        oc = o - c
        a = d[:, 0] ** 2 + d[:, 1] ** 2
        b = 2 * (oc[0] * d[:, 0] + oc[1] * d[:, 1])
        cc = oc[0] ** 2 + oc[1] ** 2 - r * r
        disc = b * b - 4 * a * cc
        out = np.full(m, np.inf)
        with np.errstate(divide="ignore", invalid="ignore"):
            sq = np.sqrt(np.maximum(disc, 0.0))
            ts = np.stack([(-b - sq) / (2 * a), (-b + sq) / (2 * a)], axis=1)
            ok = (disc >= 0) & (a > 0)
            for k in range(2):                         # the side
                t = ts[:, k]
                z = oc[2] + t * d[:, 2]
                hit = ok & (np.abs(z) <= h / 2) & (t > -1e9)
                out = np.where(hit & (t < out), t, out)
            for zc in (-h / 2, h / 2):                 # the caps
                t = (zc - oc[2]) / d[:, 2]
                x = oc[0] + t * d[:, 0]
                y = oc[1] + t * d[:, 1]
                hit = np.isfinite(t) & (x * x + y * y <= r * r)
                out = np.where(hit & (t < out), t, out)
        return out
    return np.full(m, np.inf)


# ---------------------------------------------------------------------------------------------- coverage


def coverage(world, camera: CameraModel, positions_ned_m: np.ndarray, q_body_to_ned_wxyz: np.ndarray, *,
             required_gsd_m: float, spacing_m: float = 0.2, max_range_m: float = 20.0,
             min_height_m: float = 0.3) -> list[SurfaceCoverage]:
    """Coverage of every ``surface: true`` object of ``world`` by the camera over the poses."""
    pos = np.asarray(positions_ned_m, dtype=float).reshape(-1, 3)
    qs = np.asarray(q_body_to_ned_wxyz, dtype=float).reshape(-1, 4)
    keep = (-pos[:, 2] >= min_height_m) & np.all(np.isfinite(pos), axis=1) & np.all(np.isfinite(qs), axis=1)
    pos, qs = pos[keep], qs[keep]
    solids = [o for o in world.objects if o.type in ("box", "cylinder")]
    out: list[SurfaceCoverage] = []
    for obj in world.objects:
        if not obj.surface or obj.type not in ("box", "cylinder"):
            continue
        faces = surface_samples(obj, spacing_m)
        pts = np.concatenate([f.points_ned_m for f in faces])
        nrm = np.concatenate([f.normal_ned for f in faces])
        best = np.full(len(pts), np.inf)
        lift = pts + 1e-3 * nrm                        # just off the face: its own box does not occlude it
        for p, q in zip(pos, qs):
            origin, r_nc = camera_pose_ned(p, q, camera.mount)
            v = lift - origin
            dist = np.linalg.norm(v, axis=1)
            cos_inc = -(v * nrm).sum(axis=1) / np.maximum(dist, 1e-9)
            pc = v @ r_nc                              # NED -> optical frame (R is camera -> NED)
            z = pc[:, 2]
            cand = (z > 0.05) & (dist <= max_range_m) & (cos_inc > 0.05)
            if not cand.any():
                continue
            idx = np.flatnonzero(cand)
            u = camera.fx_px * pc[idx, 0] / z[idx] + camera.cx_px
            w = camera.fy_px * pc[idx, 1] / z[idx] + camera.cy_px
            inimg = (u >= 0) & (u < camera.width_px) & (w >= 0) & (w < camera.height_px)
            idx = idx[inimg]
            if not len(idx):
                continue
            gsd = dist[idx] / (min(camera.fx_px, camera.fy_px) * cos_inc[idx])
            better = gsd < best[idx]
            idx, gsd = idx[better], gsd[better]
            if not len(idx):
                continue
            dirs = v[idx] / dist[idx, None]
            blocked = np.zeros(len(idx), dtype=bool)
            for s in solids:
                t = _ray_hits(origin, dirs, s)
                blocked |= (t > 1e-3) & (t < dist[idx] - 1e-3)
            best[idx[~blocked]] = gsd[~blocked]
        res = SurfaceCoverage(obj.name, 0.0, 0.0, 0.0, None)
        k = 0
        seen_a = cov_a = 0.0
        for f in faces:
            b = best[k:k + len(f.points_ned_m)]
            k += len(f.points_ned_m)
            area = float(f.area_m2.sum())
            s_a = float(f.area_m2[np.isfinite(b)].sum())
            c_a = float(f.area_m2[b <= required_gsd_m].sum())
            fin = b[np.isfinite(b)]
            res.faces.append(FaceCoverage(f.name, round(area, 2), 100.0 * s_a / area if area else 0.0,
                                          100.0 * c_a / area if area else 0.0,
                                          float(fin.min() * 1e3) if len(fin) else None))
            res.samples.append(f)
            res.best_gsd_m.append(b)
            res.area_m2 += area
            seen_a += s_a
            cov_a += c_a
        fin = best[np.isfinite(best)]
        res.area_m2 = round(res.area_m2, 2)
        res.seen_pct = 100.0 * seen_a / res.area_m2 if res.area_m2 else 0.0
        res.covered_pct = 100.0 * cov_a / res.area_m2 if res.area_m2 else 0.0
        res.best_gsd_mm_px = float(fin.min() * 1e3) if len(fin) else None
        out.append(res)
    return out


__all__ = ["CameraModel", "FaceCoverage", "FaceSamples", "SurfaceCoverage", "coverage", "surface_samples"]
