"""Prior map: rasterize a world's known geometry into the occupancy grid before any frame arrives.

What it is for: the companion starts from what the plant's drawings say (objects with ``known: true``)
and discovers the rest with the stereo camera (issue 4, "start from a world's known geometry").

Consumes: a ``asv_common.world.World`` (only ``known_only()`` objects are used) and an ``OccupancyMap``.
Produces: the map with every cell whose centre lies inside an object or within half a cell of its
surface set to occupied (log-odds at ``clamp_max``), the ground (z = 0) too when
``prior_include_ground``; the other cells stay unknown or become free (one miss's worth of evidence,
so the first stereo hit overrides it) per ``prior_free_space``.  Evaluates each object's signed distance
only inside its bounding box (planes: slab by slab), so a 40 × 40 × 15 m map takes well under a second.
"""

from __future__ import annotations

import numpy as np

from mapper.config import logit
from mapper.occupancy import OccupancyMap
from mapper.types import MapChange, PriorFreeSpace

_SLAB_CELLS = 4_000_000


def _box_cells(m: OccupancyMap, lo_ned: np.ndarray, hi_ned: np.ndarray):
    res = m.resolution_m
    bmin = m.bounds_min_ned_m
    shape = np.asarray(m.shape)
    i0 = np.clip(np.floor((lo_ned - bmin) / res - 0.5).astype(np.int64), 0, shape)
    i1 = np.clip(np.ceil((hi_ned - bmin) / res + 0.5).astype(np.int64), 0, shape)
    return i0, i1


def _rasterize(m: OccupancyMap, sdf, i0: np.ndarray, i1: np.ndarray) -> np.ndarray:
    """Flat indices of cells in [i0, i1) whose centre has sdf < resolution/2, slab by slab in x."""
    res = m.resolution_m
    bmin = m.bounds_min_ned_m
    if np.any(i1 <= i0):
        return np.zeros(0, dtype=np.int64)
    ny, nz = int(i1[1] - i0[1]), int(i1[2] - i0[2])
    step = max(1, _SLAB_CELLS // max(1, ny * nz))
    gy, gz = np.meshgrid(np.arange(i0[1], i1[1]), np.arange(i0[2], i1[2]), indexing="ij")
    out = []
    for x0 in range(int(i0[0]), int(i1[0]), step):
        xs = np.arange(x0, min(x0 + step, int(i1[0])))
        ijk = np.stack([np.repeat(xs, ny * nz), np.tile(gy.ravel(), len(xs)), np.tile(gz.ravel(), len(xs))],
                       axis=1)
        centres = bmin + (ijk + 0.5) * res
        inside = sdf(centres) < 0.5 * res - 1e-9  # a centre exactly half a cell away is outside
        out.append(ijk[inside] @ np.array([m.shape[1] * m.shape[2], m.shape[2], 1]))
    return np.concatenate(out) if out else np.zeros(0, dtype=np.int64)


def rasterize_prior(m: OccupancyMap, world) -> MapChange:
    """Mark the world's known geometry occupied in ``m`` (and the rest free, if so configured)."""
    cfg = m.config
    known = world.known_only()
    occ_lo = logit(cfg.clamp_max)
    cells = []
    bmin, bmax = m.bounds_min_ned_m, m.bounds_max_ned_m
    for obj in known.objects:
        lo, hi = obj.aabb_ned_m()
        lo = np.maximum(lo, bmin)
        hi = np.minimum(hi, bmax)
        if np.any(hi < lo):
            continue  # entirely outside the map
        i0, i1 = _box_cells(m, lo, hi)
        cells.append(_rasterize(m, obj.signed_distance_m, i0, i1))
    if cfg.prior_include_ground and bmin[2] < 0.5 * m.resolution_m and bmax[2] > -0.5 * m.resolution_m:
        i0, i1 = _box_cells(m, np.array([bmin[0], bmin[1], -m.resolution_m]),
                            np.array([bmax[0], bmax[1], m.resolution_m]))
        cells.append(_rasterize(m, lambda p: -p[:, 2], i0, i1))
    flat = np.unique(np.concatenate(cells)) if cells else np.zeros(0, dtype=np.int64)
    change = m.set_values(flat, occ_lo)
    if cfg.prior_free_space == PriorFreeSpace.FREE:
        change = m.fill_unknown(logit(cfg.prob_miss))
        change = m.changes_since(change.version - 2)
    return change


def map_from_world(world, config=None) -> OccupancyMap:
    """A new map over the world's bounds with its known geometry rasterized (the companion's start)."""
    from mapper.config import MapperConfig
    m = OccupancyMap.from_world(world, config or MapperConfig())
    rasterize_prior(m, world)
    return m
