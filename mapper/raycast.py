"""Compiled ray insertion for the occupancy grid (numba): one scan of rays → hits and free-space misses.

What it is for: the inner loop of ``OccupancyMap.insert_rays``; everything else in the map is numpy.
Consumes the flat int8 log-odds grid, the grid geometry, a ray origin and (N, 3) end points, all in
local NED.  Produces the grid updated in place and the list of cells whose state changed.

Method: Amanatides & Woo (1987) "A fast voxel traversal algorithm for ray tracing" (exact 3D DDA, every
cell a ray crosses), OctoMap's update rule (Hornung et al. 2013): within one scan a cell gets at most
one update, a hit wins over a miss, rays are deduplicated by end cell, rays longer than ``max_range``
carve free space to that range and add no hit.  Single-threaded (``parallel=False``) so its speed is
that of one core; ``cache=True`` keeps the compiled code on disk between runs.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

UNKNOWN_Q = -128
# state codes as in mapper.types.CellState
_FREE, _OCC, _UNK = 0, 1, 2


@njit(cache=True, nogil=True)
def _state(v: int, occ_q: int) -> int:
    if v == UNKNOWN_Q:
        return _UNK
    return _OCC if v > occ_q else _FREE


@njit(cache=True, nogil=True)
def insert_scan(lo, nx, ny, nz, bmin, res, origin, points, min_range, max_range,
                hit_q, miss_q, cmin, cmax, occ_q):
    """Integrate one scan into ``lo`` (flat int8, C order nx×ny×nz).

    Returns (changed_flat int64[K], old_state int8[K], new_state int8[K], n_rays, n_hits).
    """
    n = points.shape[0]
    ox = (origin[0] - bmin[0]) / res
    oy = (origin[1] - bmin[1]) / res
    oz = (origin[2] - bmin[2]) / res
    # end points in cell units, whether each is a hit, and the scan's bounding box of cells
    ex = np.empty(n)
    ey = np.empty(n)
    ez = np.empty(n)
    hit = np.zeros(n, np.bool_)
    valid = np.zeros(n, np.bool_)
    bx0 = math.floor(ox)
    by0 = math.floor(oy)
    bz0 = math.floor(oz)
    bx1, by1, bz1 = bx0, by0, bz0
    for i in range(n):
        px, py, pz = points[i, 0], points[i, 1], points[i, 2]
        if not (math.isfinite(px) and math.isfinite(py) and math.isfinite(pz)):
            continue
        dx, dy, dz = px - origin[0], py - origin[1], pz - origin[2]
        d = math.sqrt(dx * dx + dy * dy + dz * dz)
        if d < min_range or d < 1e-9:
            continue
        if d > max_range:
            s = max_range / d
            px, py, pz = origin[0] + dx * s, origin[1] + dy * s, origin[2] + dz * s
        else:
            hit[i] = True
        valid[i] = True
        ex[i] = (px - bmin[0]) / res
        ey[i] = (py - bmin[1]) / res
        ez[i] = (pz - bmin[2]) / res
        cx, cy, cz = math.floor(ex[i]), math.floor(ey[i]), math.floor(ez[i])
        bx0, bx1 = min(bx0, cx), max(bx1, cx)
        by0, by1 = min(by0, cy), max(by1, cy)
        bz0, bz1 = min(bz0, cz), max(bz1, cz)
    # scratch marks per cell of the scan's box (not clipped to the grid, so that rays to end cells
    # outside it are deduplicated too): 1 hit, 2 crossed, 4 hit-ray cast, 8 cut-ray cast
    bx0, by0, bz0 = bx0 - 1, by0 - 1, bz0 - 1  # one cell of slack for round-off at the ray ends
    bx1, by1, bz1 = bx1 + 1, by1 + 1, bz1 + 1
    sx, sy, sz = bx1 - bx0 + 1, by1 - by0 + 1, bz1 - bz0 + 1
    size = sx * sy * sz
    if size > 128_000_000:
        return (np.zeros(0, np.int64), np.zeros(0, np.int8), np.zeros(0, np.int8), -1, 0)
    mark = np.zeros(sx * sy * sz, np.uint8)
    n_rays = 0
    n_hits = 0
    for i in range(n):
        if not valid[i]:
            continue
        n_rays += 1
        cx, cy, cz = int(math.floor(ex[i])), int(math.floor(ey[i])), int(math.floor(ez[i]))
        inside = 0 <= cx < nx and 0 <= cy < ny and 0 <= cz < nz
        li = ((cx - bx0) * sy + (cy - by0)) * sz + (cz - bz0)
        ray_bit = 4 if hit[i] else 8
        if mark[li] & ray_bit:
            continue  # a ray to this end cell was already cast
        mark[li] |= ray_bit
        if hit[i] and inside:
            mark[li] |= 1
            n_hits += 1
        # 3D DDA from the origin cell towards the end point
        dx, dy, dz = ex[i] - ox, ey[i] - oy, ez[i] - oz
        x, y, z = int(math.floor(ox)), int(math.floor(oy)), int(math.floor(oz))
        # nsteps DDA steps reach the end cell in exact arithmetic; near-ties at the end can put the last
        # step one cell aside (inside the box's one-cell slack; the index is checked anyway)
        stx = 1 if dx > 0 else -1
        sty = 1 if dy > 0 else -1
        stz = 1 if dz > 0 else -1
        inf = 1e30
        tdx = abs(1.0 / dx) if dx != 0 else inf
        tdy = abs(1.0 / dy) if dy != 0 else inf
        tdz = abs(1.0 / dz) if dz != 0 else inf
        tmx = ((x + 1 - ox) if dx > 0 else (ox - x)) * tdx if dx != 0 else inf
        tmy = ((y + 1 - oy) if dy > 0 else (oy - y)) * tdy if dy != 0 else inf
        tmz = ((z + 1 - oz) if dz > 0 else (oz - z)) * tdz if dz != 0 else inf
        nsteps = abs(cx - x) + abs(cy - y) + abs(cz - z)
        # the whole ray lies in the box (it is convex), so walk the box index incrementally
        li = ((x - bx0) * sy + (y - by0)) * sz + (z - bz0)
        dlx, dly, dlz = stx * sy * sz, sty * sz, stz
        stop_before = hit[i]
        for step in range(nsteps + 1):
            if step == nsteps and stop_before:
                break  # the end cell belongs to the hit
            if li < 0 or li >= size:
                break  # cannot happen by more than the slack; never write outside the scratch
            mark[li] |= 2
            if step == nsteps:
                break
            if tmx < tmy:
                if tmx < tmz:
                    li += dlx
                    tmx += tdx
                else:
                    li += dlz
                    tmz += tdz
            else:
                if tmy < tmz:
                    li += dly
                    tmy += tdy
                else:
                    li += dlz
                    tmz += tdz
    # apply: one update per marked cell of the box, hit wins
    nt = 0
    for li in range(size):
        if mark[li] & 3:
            nt += 1
    ch_flat = np.empty(nt, np.int64)
    ch_old = np.empty(nt, np.int8)
    ch_new = np.empty(nt, np.int8)
    k = 0
    for li in range(size):
        m = mark[li]
        if (m & 3) == 0:
            continue  # untouched, or a cut-ray end cell that no ray crossed
        lz = li % sz
        ly = (li // sz) % sy
        lx = li // (sz * sy)
        gx, gy, gz = lx + bx0, ly + by0, lz + bz0
        if not (0 <= gx < nx and 0 <= gy < ny and 0 <= gz < nz):
            continue
        g = (gx * ny + gy) * nz + gz
        old = int(lo[g])
        base = 0 if old == UNKNOWN_Q else old
        new = base + (hit_q if (m & 1) else miss_q)
        new = min(max(new, cmin), cmax)
        lo[g] = new
        so = _state(old, occ_q)
        sn = _state(new, occ_q)
        if so != sn:
            ch_flat[k] = g
            ch_old[k] = so
            ch_new[k] = sn
            k += 1
    return ch_flat[:k], ch_old[:k], ch_new[:k], n_rays, n_hits


@njit(cache=True, nogil=True)
def flat_indices(points, bmin, res, nx, ny, nz):
    """Flat C-order cell index of each (N, 3) point, -1 outside the grid or not finite (one pass)."""
    n = points.shape[0]
    out = np.empty(n, np.int64)
    for i in range(n):
        # divide (not multiply by 1/res): the same rounding as insertion, so a point on a cell face
        # always lands in the same cell whichever path computed it
        x = (points[i, 0] - bmin[0]) / res
        y = (points[i, 1] - bmin[1]) / res
        z = (points[i, 2] - bmin[2]) / res
        # NaN fails every comparison below, so it lands outside
        if x >= 0.0 and y >= 0.0 and z >= 0.0 and x < nx and y < ny and z < nz:
            out[i] = (int(x) * ny + int(y)) * nz + int(z)
        else:
            out[i] = -1
    return out
