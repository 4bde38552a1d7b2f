"""Plane (wall) detection for inspection: RANSAC planes in the map's occupied cells or in recent points.

What it is for: Scan / Approach / Dock tasks need the wall in front of the vehicle as a plane: its
normal (to face it and to approach along it), its extent (to lay out a scan), and the distance to it.

Consumes: (N, 3) local NED points (``OccupancyMap.occupied_centers_ned_m()`` near the vehicle, or a
frame's stereo points) and a viewpoint.  Produces: ``mapper.types.Plane`` values, largest first.
Method: open3d's ``segment_plane`` (RANSAC, Fischler & Bolles 1981) repeated on the remaining points;
each plane's inliers are kept only in their largest connected cluster (DBSCAN) so that two coplanar
walls are not reported as one, and its extent is measured along the principal in-plane axes (PCA).
Deterministic for a given ``seed``.
"""

from __future__ import annotations

import numpy as np

from mapper.types import Plane


def detect_planes(points_ned_m: np.ndarray, viewpoint_ned_m, *, max_planes: int = 4,
                  distance_threshold_m: float = 0.08, min_inliers: int = 200, iterations: int = 500,
                  cluster_eps_m: float = 0.35, merge_distance_m: float = 0.3, merge_angle_deg: float = 10.0,
                  seed: int = 0) -> list[Plane]:
    """Planes in the points, each with its normal pointing towards ``viewpoint_ned_m``.

    Parallel layers of one thick or noisy surface (normals within ``merge_angle_deg``, centroids within
    ``merge_distance_m`` of each other's plane) are merged into one plane."""
    import open3d as o3d

    pts = np.asarray(points_ned_m, dtype=float).reshape(-1, 3)
    pts = pts[np.all(np.isfinite(pts), axis=1)]
    view = np.asarray(viewpoint_ned_m, dtype=float).reshape(3)
    if not np.all(np.isfinite(view)):
        raise ValueError("viewpoint must be finite")
    if distance_threshold_m <= 0 or max_planes < 1 or min_inliers < 3:
        raise ValueError("need distance_threshold_m > 0, max_planes >= 1, min_inliers >= 3")
    o3d.utility.random.seed(int(seed))
    pieces: list[np.ndarray] = []
    rest = pts
    for _ in range(max_planes * 3):  # a few extra rounds for rejected (fragmented) candidates
        if len(pieces) >= max_planes or len(rest) < min_inliers:
            break
        pc = o3d.geometry.PointCloud(o3d.utility.Vector3dVector(rest))
        _model, idx = pc.segment_plane(distance_threshold_m, 3, iterations)
        idx = np.asarray(idx, dtype=np.intp)
        if len(idx) < min_inliers:
            break
        inl = rest[idx]
        # keep the largest connected piece of the inliers
        labels = np.asarray(o3d.geometry.PointCloud(o3d.utility.Vector3dVector(inl))
                            .cluster_dbscan(cluster_eps_m, 4))
        keep = np.ones(len(inl), dtype=bool)
        if len(labels) and labels.max() >= 0:
            best = np.bincount(labels[labels >= 0]).argmax()
            keep = labels == best
        piece = inl[keep]
        mask = np.ones(len(rest), dtype=bool)
        mask[idx[keep]] = False
        rest = rest[mask]
        if len(piece) < min_inliers:
            continue
        cos_tol = np.cos(np.radians(merge_angle_deg))
        new = _plane_of(piece, view)
        for k, other in enumerate(pieces):
            op = _plane_of(other, view)
            if (abs(np.dot(op.normal_ned, new.normal_ned)) >= cos_tol
                    and abs(np.dot(op.normal_ned, new.centroid_ned_m) + op.offset_m) <= merge_distance_m
                    and _overlap(op, piece)):
                pieces[k] = np.concatenate([other, piece])
                break
        else:
            pieces.append(piece)
    planes = sorted((_plane_of(pc_, view) for pc_ in pieces), key=lambda p: -p.n_inliers)
    return planes


def _overlap(plane: Plane, piece: np.ndarray) -> bool:
    """Whether the piece's points fall within the plane's in-plane extent (grown by 0.5 m)."""
    c = np.asarray(plane.centroid_ned_m)
    pu = np.abs((piece - c) @ np.asarray(plane.axis_u_ned))
    pv = np.abs((piece - c) @ np.asarray(plane.axis_v_ned))
    inside = (pu <= plane.extent_m[0] / 2 + 0.5) & (pv <= plane.extent_m[1] / 2 + 0.5)
    return bool(np.mean(inside) > 0.5)


def _plane_of(piece: np.ndarray, view: np.ndarray) -> Plane:
    c = piece.mean(axis=0)
    # refit by least squares on the kept inliers
    _, _, vt = np.linalg.svd(piece - c, full_matrices=False)
    n = vt[2]
    if np.dot(n, view - c) < 0:
        n = -n
    d = -float(np.dot(n, c))
    u_ax, v_ax = vt[0], vt[1]
    pu = (piece - c) @ u_ax
    pv = (piece - c) @ v_ax
    rms = float(np.sqrt(np.mean(((piece - c) @ n) ** 2)))
    return Plane(tuple(n.tolist()), d, tuple(c.tolist()), tuple(u_ax.tolist()), tuple(v_ax.tolist()),
                 (float(np.ptp(pu)), float(np.ptp(pv))), abs(float(np.dot(n, view)) + d), int(len(piece)), rms)


def planes_near(occupancy, viewpoint_ned_m, radius_m: float = 8.0, **kw) -> list[Plane]:
    """Planes among the map's occupied cells within ``radius_m`` of the viewpoint, ground excluded
    (cells in the lowest 0.3 m above z = 0 are left out so the ground does not swamp the walls)."""
    pts = occupancy.occupied_centers_ned_m()
    view = np.asarray(viewpoint_ned_m, dtype=float).reshape(3)
    near = np.linalg.norm(pts - view, axis=1) <= radius_m
    above = pts[:, 2] < -0.3
    return detect_planes(pts[near & above], view, **kw)
