"""Clearance field: distance from every cell to the nearest occupied cell, kept current incrementally.

What it is for: the planner's minimum-obstacle-distance constraint and its c_obs cost term, and the
path monitor's collision checks (``OccupancyMap.clearance_m`` / ``segment_collides``).

Consumes: the occupied grid (through a callback that returns the occupied mask of a sub-box) and the
boxes of cells whose occupancy flipped.  Produces: capped clearance per cell.  Method: the exact
Euclidean distance transform (``scipy.ndimage.distance_transform_edt``), recomputed lazily and only in
the dirty box grown by the cap (cells farther than the cap from any change cannot change), reading
occupancy from that box grown by the cap once more.  The transform itself is Felzenszwalb &
Huttenlocher's separable squared-distance transform ("Distance transforms of sampled functions", 2012),
compiled with numba; it is exact like scipy's and several times faster (``asv bench mapper`` prints
both).  The stored value is the centre-to-centre distance
minus half a cell (the distance to the occupied cell's faces along an axis), capped at
``max_clearance_m`` and stored as uint8 (quantum cap/254, rounded down, so never more than the truth).
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

_CAP_CODE = 255  # "at least the cap"


class ClearanceField:
    def __init__(self, shape: tuple[int, int, int], resolution_m: float, cap_m: float):
        self.shape = tuple(shape)
        self.res = float(resolution_m)
        self.cap_m = float(cap_m)
        self.quantum_m = self.cap_m / 254.0
        self._grid = np.full(int(np.prod(self.shape)), _CAP_CODE, dtype=np.uint8)
        self._margin = int(math.ceil(self.cap_m / self.res)) + 1
        self._dirty_lo: np.ndarray | None = None
        self._dirty_hi: np.ndarray | None = None
        self.n_refreshes = 0
        self.cells_recomputed = 0

    @property
    def nbytes(self) -> int:
        return int(self._grid.nbytes)

    @property
    def dirty(self) -> bool:
        return self._dirty_lo is not None

    def mark_dirty(self, ijk_min, ijk_max) -> None:
        lo = np.asarray(ijk_min, dtype=np.int64)
        hi = np.asarray(ijk_max, dtype=np.int64)
        if self._dirty_lo is None:
            self._dirty_lo, self._dirty_hi = lo.copy(), hi.copy()
        else:
            self._dirty_lo = np.minimum(self._dirty_lo, lo)
            self._dirty_hi = np.maximum(self._dirty_hi, hi)

    def mark_all_dirty(self) -> None:
        self.mark_dirty((0, 0, 0), np.asarray(self.shape) - 1)

    def lookup(self, flat: np.ndarray) -> np.ndarray:
        code = self._grid[flat]
        out = code.astype(float) * self.quantum_m
        out[code == _CAP_CODE] = self.cap_m
        return out

    def refresh(self, occupied_of) -> None:
        """Recompute the dirty region.  ``occupied_of(slices)`` returns the occupied mask of a sub-box."""
        if self._dirty_lo is None:
            return
        shape = np.asarray(self.shape)
        m = self._margin
        w_lo = np.maximum(self._dirty_lo - m, 0)          # cells whose value may change
        w_hi = np.minimum(self._dirty_hi + m, shape - 1)
        r_lo = np.maximum(w_lo - m, 0)                     # cells that may be their nearest obstacle
        r_hi = np.minimum(w_hi + m, shape - 1)
        read = tuple(slice(int(a), int(b) + 1) for a, b in zip(r_lo, r_hi))
        occ = occupied_of(read)
        inner = tuple(slice(int(a - c), int(b - c) + 1) for a, b, c in zip(w_lo, w_hi, r_lo))
        if occ.any():
            d2 = edt_squared_cells(np.ascontiguousarray(occ), self._margin)
            code = _encode(d2[inner], self.res, self.cap_m, self.quantum_m)
        else:
            code = np.full(tuple(int(b - a) + 1 for a, b in zip(w_lo, w_hi)), _CAP_CODE, dtype=np.uint8)
        self._grid.reshape(self.shape)[tuple(slice(int(a), int(b) + 1) for a, b in zip(w_lo, w_hi))] = code
        self._dirty_lo = self._dirty_hi = None
        self.n_refreshes += 1
        self.cells_recomputed += int(code.size)


_BIG = 1e18


@njit(cache=True, nogil=True)
def _dt1d(f, n, out, v, z):
    """Squared distance transform of one line (Felzenszwalb & Huttenlocher's lower envelope)."""
    k = 0
    v[0] = 0
    z[0] = -_BIG
    z[1] = _BIG
    for q in range(1, n):
        # z[0] = -BIG bounds the search: f is at most (cap + 1)^2, so s is never below it
        while True:
            vk = v[k]
            s = ((f[q] + q * q) - (f[vk] + vk * vk)) / (2.0 * q - 2.0 * vk)
            if s <= z[k]:
                k -= 1
            else:
                break
        k += 1
        v[k] = q
        z[k] = s
        z[k + 1] = _BIG
    k = 0
    for q in range(n):
        while z[k + 1] < q:
            k += 1
        dq = q - v[k]
        out[q] = dq * dq + f[v[k]]


@njit(cache=True, nogil=True)
def edt_squared_cells(occ, cap_cells):
    """Squared distance (in cells²) from every cell of the 3D boolean grid to the nearest True cell.

    Distances beyond ``cap_cells`` are not needed exactly: lines are seeded with (cap + 1)² so that the
    result is exact below the cap and at least the cap above it.
    """
    nx, ny, nz = occ.shape
    big = float((cap_cells + 1) * (cap_cells + 1))
    d = np.empty((nx, ny, nz), np.float32)
    # pass 1 along z: 1D distance to the nearest occupied cell of a binary line, two sweeps
    for i in range(nx):
        for j in range(ny):
            last = -1
            for k in range(nz):
                if occ[i, j, k]:
                    last = k
                    d[i, j, k] = 0.0
                elif last >= 0:
                    dd = k - last
                    d[i, j, k] = min(float(dd * dd), big)
                else:
                    d[i, j, k] = big
            last = -1
            for k in range(nz - 1, -1, -1):
                if occ[i, j, k]:
                    last = k
                elif last >= 0:
                    dd = last - k
                    if dd * dd < d[i, j, k]:
                        d[i, j, k] = float(dd * dd)
    m = max(nx, ny, nz)
    f = np.empty(m, np.float64)
    out = np.empty(m, np.float64)
    v = np.empty(m, np.int64)
    z = np.empty(m + 1, np.float64)
    # pass 2 along y; lines with no obstacle within the cap stay at the cap (most of the open air)
    for i in range(nx):
        for k in range(nz):
            lo = big
            for j in range(ny):
                f[j] = d[i, j, k]
                lo = min(lo, f[j])
            if lo >= big:
                continue
            _dt1d(f, ny, out, v, z)
            for j in range(ny):
                d[i, j, k] = out[j]
    # pass 3 along x, one (x, z) slab per y through a small transposed buffer (stays in cache)
    buf = np.empty((nz, nx), np.float64)
    for j in range(ny):
        for i in range(nx):
            for k in range(nz):
                buf[k, i] = d[i, j, k]
        for k in range(nz):
            line = buf[k]
            lo = big
            for i in range(nx):
                lo = min(lo, line[i])
            if lo >= big:
                continue
            _dt1d(line, nx, out, v, z)
            for i in range(nx):
                line[i] = out[i]
        for i in range(nx):
            for k in range(nz):
                d[i, j, k] = buf[k, i]
    return d


def _encode(d2_cells: np.ndarray, res: float, cap_m: float, quantum_m: float) -> np.ndarray:
    """Squared centre distances (cells²) → uint8 clearance codes (distance to faces, floor-quantized)."""
    clear = np.sqrt(d2_cells) * res - 0.5 * res
    np.maximum(clear, 0.0, out=clear)
    code = np.minimum(np.floor(clear / quantum_m), 254).astype(np.uint8)
    code[clear >= cap_m] = _CAP_CODE
    return code
