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
            lo = np.array([sl.start for sl in inner], np.int64)
            hi = np.array([sl.stop for sl in inner], np.int64)
            d2 = edt_squared_cells(np.ascontiguousarray(occ), self._margin, lo, hi)
            code = np.empty(d2.shape, np.uint8)
            _encode_into(d2, self.res, self.cap_m, self.quantum_m, code)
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


def edt_squared_cells(occ, cap_cells, lo=None, hi=None):
    """Squared distance (in cells²) from every cell of the 3D boolean grid to the nearest True cell.

    Distances beyond ``cap_cells`` are not needed exactly: lines are seeded with (cap + 1)² so that the
    result is exact below the cap and at least the cap above it.  With ``lo``/``hi`` (cell indices,
    ``hi`` exclusive) only that window is returned, and each pass only computes what the later passes
    need of it (the z pass keeps the window's z, the y pass its y and z), so padding costs less.
    """
    if not 0 <= int(cap_cells) <= 254:
        raise ValueError(f"cap_cells {cap_cells} must be within [0, 254] (squared distances are stored as uint16)")
    shape = np.asarray(occ.shape)
    lo = np.zeros(3, np.int64) if lo is None else np.asarray(lo, np.int64)
    hi = shape.astype(np.int64) if hi is None else np.asarray(hi, np.int64)
    return _edt_window(occ, int(cap_cells), lo, hi)


@njit(cache=True, nogil=True)
def _edt_window(occ, cap_cells, lo, hi):
    """Squared distances are integers up to (cap + 1)², stored exactly as uint16; passes run in place when
    the window spans the box along their axis, so a whole-map refresh needs ~2 bytes per cell."""
    nx, ny, nz = occ.shape
    x0, y0, z0 = lo[0], lo[1], lo[2]
    wx, wy, wz = hi[0] - x0, hi[1] - y0, hi[2] - z0
    big = float((cap_cells + 1) * (cap_cells + 1))
    # pass 1 along z (every column of the box; z kept for the window only): distance along a binary line
    d1 = np.empty((nx, ny, wz), np.uint16)
    col = np.empty(nz, np.float64)
    for i in range(nx):
        for j in range(ny):
            last = -1
            for k in range(nz):
                if occ[i, j, k]:
                    last = k
                    col[k] = 0.0
                elif last >= 0:
                    dd = k - last
                    col[k] = min(float(dd * dd), big)
                else:
                    col[k] = big
            last = -1
            for k in range(nz - 1, -1, -1):
                if occ[i, j, k]:
                    last = k
                elif last >= 0:
                    dd = last - k
                    if dd * dd < col[k]:
                        col[k] = float(dd * dd)
            for k in range(wz):
                d1[i, j, k] = np.uint16(col[z0 + k])
    m = max(nx, ny, nz)
    f = np.empty(m, np.float64)
    out = np.empty(m, np.float64)
    v = np.empty(m, np.int64)
    z = np.empty(m + 1, np.float64)
    # pass 2 along y (all x; y kept for the window); lines with no obstacle within the cap stay at it
    d2 = d1 if wy == ny else np.empty((nx, wy, wz), np.uint16)
    for i in range(nx):
        for k in range(wz):
            low = big
            for j in range(ny):
                f[j] = float(d1[i, j, k])
                low = min(low, f[j])
            if low >= big:
                for j in range(wy):
                    d2[i, j, k] = np.uint16(big)
                continue
            _dt1d(f, ny, out, v, z)
            for j in range(wy):
                d2[i, j, k] = np.uint16(out[y0 + j])  # exact: sums of squares of integers
    # pass 3 along x over the window's (y, z), one slab per y through a small transposed buffer
    d3 = d2 if wx == nx else np.empty((wx, wy, wz), np.uint16)
    buf = np.empty((wz, nx), np.float64)
    for j in range(wy):
        for i in range(nx):
            for k in range(wz):
                buf[k, i] = float(d2[i, j, k])
        for k in range(wz):
            line = buf[k]
            low = big
            for i in range(nx):
                low = min(low, line[i])
            if low < big:
                _dt1d(line, nx, out, v, z)
                for i in range(nx):
                    line[i] = out[i]
        for i in range(wx):
            for k in range(wz):
                d3[i, j, k] = np.uint16(buf[k, x0 + i])
    return d3


@njit(cache=True, nogil=True)
def _encode_into(d2_cells, res, cap_m, quantum_m, out):
    """Squared centre distances (cells²) → uint8 clearance codes (distance to faces, floor-quantized)."""
    nx, ny, nz = d2_cells.shape
    for i in range(nx):
        for j in range(ny):
            for k in range(nz):
                c = math.sqrt(float(d2_cells[i, j, k])) * res - 0.5 * res
                if c >= cap_m:
                    out[i, j, k] = 255
                elif c <= 0.0:
                    out[i, j, k] = 0
                else:
                    out[i, j, k] = min(254, int(math.floor(c / quantum_m)))
