"""Map snapshots: save and load an ``OccupancyMap``.

What it is for: the run folder's final map, the companion's snapshot queryable, and starting a flight
from a saved map (issue 4, "save and load snapshots in a format a user can open elsewhere").

Formats:
- ``.npz`` (lossless): the int8 log-odds grid (quantum ``LOGODDS_QUANTUM``, -128 unknown), bounds,
  resolution, version and the config values that give the grid its meaning.  ``load_npz`` rebuilds
  an identical map.
- ``.ply`` (for viewers such as MeshLab, CloudCompare, Blender, open3d): one vertex per occupied cell
  centre, local NED metres, coloured by height; written with open3d.  ``load_ply_points`` reads the
  centres back (``map_from_ply`` rebuilds an occupied-only map from them: free/unknown are not in PLY).
- ``.bt`` (OctoMap binary, ``octovis``): occupied and free cells as an OctoMap tree, when ``pyoctomap``
  is installed (optional).

Both directions validate: a file that does not fit is a ``SnapshotError`` naming the problem.
"""

from __future__ import annotations

import io
import json
from dataclasses import asdict, replace
from pathlib import Path

import numpy as np

from mapper.config import LOGODDS_QUANTUM, MapperConfig
from mapper.occupancy import OccupancyMap
from mapper.types import PriorFreeSpace

FORMAT = "asv-occupancy-v1"


class SnapshotError(ValueError):
    """A snapshot cannot be written or read; the message says why."""


def _config_json(cfg: MapperConfig) -> str:
    d = asdict(cfg)
    d["prior_free_space"] = cfg.prior_free_space.value
    return json.dumps(d)


def to_npz_bytes(m: OccupancyMap) -> bytes:
    """The lossless snapshot as bytes (what the companion's snapshot queryable serves)."""
    buf = io.BytesIO()
    np.savez_compressed(buf, format=np.array(FORMAT), logodds=m.logodds_array(),
                        bounds_min_ned_m=m.bounds_min_ned_m, bounds_max_ned_m=m.bounds_max_ned_m,
                        resolution_m=np.array(m.resolution_m), version=np.array(m.version),
                        logodds_quantum=np.array(LOGODDS_QUANTUM), config=np.array(_config_json(m.config)))
    return buf.getvalue()


def save_npz(m: OccupancyMap, path: str | Path) -> Path:
    path = Path(path)
    path.write_bytes(to_npz_bytes(m))
    return path


def from_npz_bytes(data: bytes) -> OccupancyMap:
    try:
        with np.load(io.BytesIO(data), allow_pickle=False) as z:
            if str(z["format"]) != FORMAT:
                raise SnapshotError(f"not an {FORMAT} snapshot (format {str(z['format'])!r})")
            if float(z["logodds_quantum"]) != LOGODDS_QUANTUM:
                raise SnapshotError("snapshot uses a different log-odds quantum")
            cfg_d = json.loads(str(z["config"]))
            cfg_d["prior_free_space"] = PriorFreeSpace(cfg_d["prior_free_space"])
            for k in ("bounds_min_ned_m", "bounds_max_ned_m"):
                if cfg_d.get(k) is not None:
                    cfg_d[k] = tuple(cfg_d[k])
            cfg = MapperConfig(**cfg_d)
            bmin, bmax = z["bounds_min_ned_m"], z["bounds_max_ned_m"]
            if float(z["resolution_m"]) != cfg.resolution_m:
                raise SnapshotError("snapshot resolution disagrees with its config")
            grid = z["logodds"]
            version = int(z["version"])
    except SnapshotError:
        raise
    except Exception as exc:  # noqa: BLE001 - any malformed archive
        raise SnapshotError(f"cannot read snapshot: {exc}") from None
    m = OccupancyMap(replace(cfg, bounds_min_ned_m=None, bounds_max_ned_m=None), bmin, bmax)
    if m.shape != grid.shape:
        raise SnapshotError(f"snapshot grid {grid.shape} does not match its bounds {m.shape}")
    m.load_logodds_array(grid.astype(np.int8, copy=False), version)
    return m


def load_npz(path: str | Path) -> OccupancyMap:
    path = Path(path)
    try:
        data = path.read_bytes()
    except OSError as exc:
        raise SnapshotError(f"{path}: {exc.strerror}") from None
    return from_npz_bytes(data)


def save_ply(m: OccupancyMap, path: str | Path) -> Path:
    """Occupied cell centres as a coloured PLY point cloud (NED metres)."""
    import open3d as o3d
    path = Path(path)
    pts = m.occupied_centers_ned_m()
    pc = o3d.geometry.PointCloud(o3d.utility.Vector3dVector(pts))
    if len(pts):
        h = -pts[:, 2]
        t = (h - h.min()) / max(1e-9, float(np.ptp(h)))
        pc.colors = o3d.utility.Vector3dVector(np.stack([t, 0.3 + 0.4 * (1 - t), 1 - t], axis=1))
    if not o3d.io.write_point_cloud(str(path), pc, write_ascii=False):
        raise SnapshotError(f"{path}: open3d could not write the PLY file")
    return path


def load_ply_points(path: str | Path) -> np.ndarray:
    import open3d as o3d
    path = Path(path)
    if not path.is_file():
        raise SnapshotError(f"{path}: no such file")
    pc = o3d.io.read_point_cloud(str(path), format="ply")
    return np.asarray(pc.points, dtype=float)


def map_from_ply(path: str | Path, config: MapperConfig, bounds_min_ned_m, bounds_max_ned_m) -> OccupancyMap:
    """An occupied-only map from a PLY of points (everything else unknown)."""
    from mapper.config import logit
    pts = load_ply_points(path)
    m = OccupancyMap(config, bounds_min_ned_m, bounds_max_ned_m)
    flat, inside = m._flat_index(pts)  # noqa: SLF001 - same package
    m.set_values(np.unique(flat[inside]), logit(config.clamp_max))
    return m


def save_bt(m: OccupancyMap, path: str | Path) -> Path:
    """OctoMap binary tree (.bt) of the occupied and free cells; needs ``pyoctomap``."""
    try:
        import pyoctomap
    except ImportError:
        raise SnapshotError("writing .bt needs the optional pyoctomap package") from None
    path = Path(path)
    tree = pyoctomap.OcTree(m.resolution_m)
    grid = m.logodds_array()
    occ_q = m.config.occupied_q
    known = grid != -128
    for flat, occupied in ((np.flatnonzero(known & (grid <= occ_q)), False),
                           (np.flatnonzero(known & (grid > occ_q)), True)):
        if len(flat):
            tree.updateNodes(np.ascontiguousarray(m.cell_centers_ned_m(flat)), occupied, lazy_eval=True)
    tree.updateInnerOccupancy()
    if not tree.writeBinary(str(path)):
        raise SnapshotError(f"{path}: pyoctomap could not write the .bt file")
    return path
