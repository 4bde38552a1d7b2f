"""A guide path for Refine_RRT: A* over the planner's lookup grid, on the seed's cost, compiled with numba.

For: ``planner.rrt.RefineRRT``.  Uniform sampling must hit a narrow passage (a window in a wall) by chance,
which gave RRTConnect a heavy tail there (first solution p95 111 ms in the benchmark's narrow passage);
a search over the grid the planner already keeps finds the passage in a few milliseconds.  The guide path
is one more candidate of Algorithm 1 beside the straight line: pulled tight with the planner's own motion
check, given yaws, and accepted only if it passes the same dense re-check against the map as every other
path.  The RRT solves that follow refine it (and find the alternatives) as before.

Consumes: a ``planner.cost.ClearanceGrid`` (cells: 0 blocked, 1 free, 2 not filled yet, 3 marginal) and
the planner's checker (``planner.rrt._Checker``: motion checks with the limits, the horizon mask), the
start and goal (north, east, down, unwrapped yaw), the cost weights, an expansion budget and the caller's
stop condition.
Produces: ``GuideResult`` (status, the path as an (N, 4) array, expansions, blocks filled on the way).

Search: 26-connected A* over fine cells that are entirely free (value 1; marginal cells are left out, so
the guide is conservative), without moves steeper than ``max_climb_angle_rad``.  An edge between two
free cells is valid: the straight segment between their centres lies in the union of the two closed
cells.  Edge cost = length·(p_lng + p_obs·max(0, 1 − clearance/obstacle_range)), the seed's length and
proximity terms; heuristic = p_lng·distance·``GUIDE_HEURISTIC_WEIGHT`` (weighted A*: at most that factor
above the grid optimum, many fewer expansions).  Cells of blocks not filled yet stop the search, the
caller fills the block, and the search resumes where it stopped (its state lives in reusable arrays).

Reference: Hart, Nilsson & Raphael 1968 (A*); Pohl 1970 (weighted heuristic).
"""

from __future__ import annotations

import enum
import math
from dataclasses import dataclass
from typing import Callable

import numpy as np
from numba import njit

GUIDE_HEURISTIC_WEIGHT = 2.5

FOUND = 1
NO_PATH = 0
BUDGET = 2
HEAP_FULL = 3


class GuideStatus(enum.Enum):
    FOUND = "found"
    NO_PATH = "no_path"            # every cell reachable from the start was expanded
    BUDGET = "budget"              # the expansion budget ran out (or the caller stopped it)
    NO_ENTRY = "no_entry"          # no free cell next to the start or the goal can be reached straight


@dataclass(frozen=True)
class GuideResult:
    status: GuideStatus
    path: np.ndarray | None = None     # (N, 4) north, east, down, unwrapped yaw; start and goal included
    expansions: int = 0
    fills: int = 0


@njit(cache=True, nogil=True)
def _push(hk, hv, meta, key, val):
    n = meta[0]
    if n >= hk.shape[0]:
        return False
    i = n
    hk[i] = key
    hv[i] = val
    while i > 0:
        p = (i - 1) >> 1
        if hk[p] <= hk[i]:
            break
        hk[p], hk[i] = hk[i], hk[p]
        hv[p], hv[i] = hv[i], hv[p]
        i = p
    meta[0] = n + 1
    return True


@njit(cache=True, nogil=True)
def _pop(hk, hv, meta):
    n = meta[0] - 1
    meta[0] = n
    hk[0] = hk[n]
    hv[0] = hv[n]
    i = 0
    while True:
        l = 2 * i + 1
        if l >= n:
            break
        r = l + 1
        c = r if (r < n and hk[r] < hk[l]) else l
        if hk[i] <= hk[c]:
            break
        hk[c], hk[i] = hk[i], hk[c]
        hv[c], hv[i] = hv[i], hv[c]
        i = c


@njit(cache=True, nogil=True)
def _free_cell(valid, clear, mask, Q, ci, cj, ck, F, sx, sy):
    """Whether the search cell (ci, cj, ck) of F³ fine cells is entirely free: 1 free, 0 not, or
    -(fine index + 1) of a cell whose block is not filled yet.  ``out[0]`` gets its smallest clearance."""
    with_clear = Q[12] > 0.0
    i0, j0, k0 = ci * F, cj * F, ck * F
    cmin = np.inf
    for a in range(F):
        for b in range(F):
            for c in range(F):
                i, j, k = i0 + a, j0 + b, k0 + c
                idx = i * sx + j * sy + k
                v = valid[idx]
                if v == 2:
                    return -(idx + 1), 0.0
                if v != 1:
                    return 0, 0.0
                if with_clear:
                    cl = clear[idx]
                    if cl != cl:               # NaN: clearance not computed yet
                        return -(idx + 1), 0.0
                    if cl < cmin:
                        cmin = cl
                if Q[13] > 0:
                    mi, mj, mk = i - int(Q[16]), j - int(Q[17]), k - int(Q[18])
                    if 0 <= mi < Q[13] and 0 <= mj < Q[14] and 0 <= mk < Q[15]:
                        if mask[mi, mj, mk] - Q[20] < Q[19]:
                            return 0, 0.0
    return 1, cmin


@njit(cache=True, nogil=True)
def astar(valid, clear, mask, Q, offs, offl, stamp, g, parent, closed, goal_mark, goal_cost, hk, hv, meta,
          cur, max_expansions):
    """Resumable weighted A* over search cells of F³ fine cells (see the module docstring).  ``Q``: search
    cells inside the map (0..2), fine strides (3, 4), fine cell size (5), F (6), whether the proximity cost
    applies (12), horizon mask shape (13..15), origin (16..18), the distance to unknown space it asks for
    (19), the fine cell half-diagonal (20), grid lower corner (21..23), goal (24..26), p_lng (27), p_obs
    (28), obstacle range (29), heuristic weight (30).  Search cells are numbered i·ny·nz + j·nz + k in
    their own grid.  ``cur`` stamps this search's entries in the reusable arrays.  Returns FOUND
    (``meta[2]`` = the goal-side cell), NO_PATH, BUDGET, HEAP_FULL, or -(fine index + 1) of a cell whose
    block must be filled first."""
    nx, ny, nz = int(Q[0]), int(Q[1]), int(Q[2])
    sx, sy = int(Q[3]), int(Q[4])
    F = int(Q[6])
    size = Q[5] * F
    csx, csy = ny * nz, nz
    lox, loy, loz = Q[21], Q[22], Q[23]
    gx, gy, gz = Q[24], Q[25], Q[26]
    wl, wo, orng, hw = Q[27], Q[28], Q[29], Q[30]
    while True:
        c = meta[3]
        if c < 0:                      # not in the middle of an expansion: take the next cell
            if meta[0] == 0:
                return NO_PATH
            c = hv[0]
            _pop(hk, hv, meta)
            if closed[c] == cur:
                continue
            if goal_mark[c] == cur:
                meta[2] = c
                return FOUND
            if meta[1] >= max_expansions:
                return BUDGET
            closed[c] = cur
            meta[1] += 1
            meta[3] = c
        ci = c // csx
        rem = c - ci * csx
        cj = rem // csy
        ck = rem - cj * csy
        gc = g[c]
        for o in range(offs.shape[0]):
            ni, nj, nk = ci + offs[o, 0], cj + offs[o, 1], ck + offs[o, 2]
            if ni < 0 or nj < 0 or nk < 0 or ni >= nx or nj >= ny or nk >= nz:
                continue
            nidx = ni * csx + nj * csy + nk
            if closed[nidx] == cur:
                continue
            f, cl = _free_cell(valid, clear, mask, Q, ni, nj, nk, F, sx, sy)
            if f < 0:
                return f                # resumed later with this cell's expansion (relaxing is idempotent)
            if f == 0:
                continue
            prox = 1.0 - cl / orng if cl < orng else 0.0
            ng = gc + offl[o] * (wl + wo * prox)
            if stamp[nidx] == cur and g[nidx] <= ng:
                continue
            stamp[nidx] = cur
            g[nidx] = ng
            parent[nidx] = c
            if goal_mark[nidx] == cur:
                key = ng + goal_cost[nidx]
            else:
                px = lox + (ni + 0.5) * size - gx
                py = loy + (nj + 0.5) * size - gy
                pz = loz + (nk + 0.5) * size - gz
                key = ng + wl * hw * math.sqrt(px * px + py * py + pz * pz)
            if not _push(hk, hv, meta, key, nidx):
                return HEAP_FULL
        meta[3] = -1


class _Workspace:
    """Search arrays kept with a grid between plans (stamped, so they need no reset)."""

    def __init__(self, n: int, heap: int):
        self.stamp = np.zeros(n, dtype=np.int32)
        self.closed = np.zeros(n, dtype=np.int32)
        self.goal_mark = np.zeros(n, dtype=np.int32)
        self.goal_cost = np.zeros(n, dtype=np.float64)
        self.g = np.zeros(n, dtype=np.float64)
        self.parent = np.zeros(n, dtype=np.int64)
        self.hk = np.empty(heap, dtype=np.float64)
        self.hv = np.empty(heap, dtype=np.int64)
        self.cur = 0


def _offsets(max_climb_rad: float) -> tuple[np.ndarray, np.ndarray]:
    offs, lens = [], []
    for di in (-1, 0, 1):
        for dj in (-1, 0, 1):
            for dk in (-1, 0, 1):
                if di == dj == dk == 0:
                    continue
                h = math.hypot(di, dj)
                if dk != 0 and math.atan2(abs(dk), h) > max_climb_rad + 1e-9:
                    continue
                offs.append((di, dj, dk))
                lens.append(math.sqrt(di * di + dj * dj + dk * dk))
    return np.array(offs, dtype=np.int64), np.array(lens, dtype=np.float64)


class _Search:
    """One level of the search: cells of F³ fine cells of ``grid``."""

    def __init__(self, grid, F: int):
        self.grid, self.F = grid, F
        n_in = np.floor((grid.hi - grid.lo) / grid.res + 1e-9).astype(int)
        self.shape = tuple(int(v) for v in np.minimum(n_in, (grid.nx, grid.ny, grid.nz)) // F)
        self.size = grid.res * F
        n = int(np.prod(self.shape))
        self.ws = _Workspace(max(n, 1), 1 << 19)

    def centre(self, idx: int) -> np.ndarray:
        i, rem = divmod(int(idx), self.shape[1] * self.shape[2])
        j, k = divmod(rem, self.shape[2])
        return self.grid.lo + (np.array([i, j, k]) + 0.5) * self.size

    def free(self, i: int, j: int, k: int, Q: np.ndarray, mask: np.ndarray) -> bool:
        g = self.grid
        while True:
            f, _ = _free_cell(g.valid_np, g.clear_flat, mask, Q, i, j, k, self.F, g.sx, g.sy)
            if f >= 0:
                return f == 1
            g.fill_at_index(-f - 1)

    def entries(self, checker, p4: np.ndarray, Q, mask, reach: int, toward: bool) -> list[tuple[int, float]]:
        """Free cells near ``p`` joined to it by a valid straight motion: (cell index, motion length)."""
        i0 = np.floor((p4[:3] - self.grid.lo) / self.size).astype(int)
        nx, ny, nz = self.shape
        cand = []
        for di in range(-reach, reach + 1):
            for dj in range(-reach, reach + 1):
                for dk in range(-reach, reach + 1):
                    i, j, k = int(i0[0] + di), int(i0[1] + dj), int(i0[2] + dk)
                    if 0 <= i < nx and 0 <= j < ny and 0 <= k < nz:
                        cand.append((di * di + dj * dj + dk * dk, i, j, k))
        out = []
        x, y, z, yaw = (float(v) for v in p4)
        for _d, i, j, k in sorted(cand):
            if not self.free(i, j, k, Q, mask):
                continue
            c = self.grid.lo + (np.array([i, j, k]) + 0.5) * self.size
            cx, cy, cz = float(c[0]), float(c[1]), float(c[2])
            ok = (checker.motion_ok8(cx, cy, cz, yaw, x, y, z, yaw) if toward
                  else checker.motion_ok8(x, y, z, yaw, cx, cy, cz, yaw))
            if ok:
                out.append(((i * ny + j) * nz + k, math.dist((cx, cy, cz), (x, y, z))))
        return out


def guide_path(grid, checker, s4: np.ndarray, g4: np.ndarray, *, w_length: float, w_obstacle: float,
               obstacle_range_m: float, max_climb_rad: float, max_expansions: int = 60000,
               stop: Callable[[], bool] = lambda: False) -> GuideResult:
    """The guide from ``s4`` to ``g4`` (see the module docstring): first over cells of 2³ fine cells, then,
    if that finds nothing (a passage narrower than two cells), over the fine cells."""
    out = GuideResult(GuideStatus.NO_ENTRY)
    spent = 0
    for F in COARSE_FACTORS:
        r = _search(grid, checker, s4, g4, F, w_length, w_obstacle, obstacle_range_m, max_climb_rad,
                    max_expansions - spent, stop)
        spent += r.expansions
        out = GuideResult(r.status, r.path, spent, out.fills + r.fills)
        if r.status is GuideStatus.FOUND or spent >= max_expansions or stop():
            break
    return out


COARSE_FACTORS = (2, 1)


def _search(grid, checker, s4, g4, F, w_length, w_obstacle, obstacle_range_m, max_climb_rad, max_expansions,
            stop) -> GuideResult:
    cache = grid.__dict__.setdefault("_guide_search", {})
    sr = cache.get(F)
    if sr is None:
        sr = cache[F] = _Search(grid, F)
    ws = sr.ws
    ws.cur += 1
    cur = ws.cur
    hz = checker.horizon
    mask = hz.mask if hz is not None else _NO_MASK
    wl = max(w_length, 1e-6)
    Q = np.zeros(31)
    Q[0:3] = sr.shape
    Q[3], Q[4], Q[5], Q[6] = grid.sx, grid.sy, grid.res, F
    Q[12] = 1.0 if grid.with_clearance and w_obstacle > 0 else 0.0
    if hz is not None:
        Q[13:16] = hz.mask.shape
        Q[16:19] = hz.origin
        Q[19] = hz.need_m
    Q[20] = grid.half_diag
    Q[21:24] = grid.lo
    Q[24:27] = g4[:3]
    Q[27], Q[28], Q[29], Q[30] = wl, w_obstacle, obstacle_range_m, GUIDE_HEURISTIC_WEIGHT
    fills0 = grid.block_fills
    starts = sr.entries(checker, s4, Q, mask, 1, False) or sr.entries(checker, s4, Q, mask, 2, False)
    goals = sr.entries(checker, g4, Q, mask, 1, True) or sr.entries(checker, g4, Q, mask, 2, True)
    if not starts or not goals:
        return GuideResult(GuideStatus.NO_ENTRY, fills=grid.block_fills - fills0)
    for idx, L in goals:
        ws.goal_mark[idx] = cur
        ws.goal_cost[idx] = wl * L
    meta = np.zeros(4, dtype=np.int64)
    meta[3] = -1
    for idx, L in starts:
        ws.stamp[idx] = cur
        ws.g[idx] = wl * L
        ws.parent[idx] = -1
        h = wl * GUIDE_HEURISTIC_WEIGHT * float(np.linalg.norm(sr.centre(idx) - g4[:3]))
        _push(ws.hk, ws.hv, meta, wl * L + h, idx)
    offs, offl = _offsets(max_climb_rad)
    offl = offl * sr.size
    n_fill = 0
    while True:
        code = astar(grid.valid_np, grid.clear_flat, mask, Q, offs, offl, ws.stamp, ws.g, ws.parent, ws.closed,
                     ws.goal_mark, ws.goal_cost, ws.hk, ws.hv, meta, cur, max_expansions)
        if code < 0:
            grid.fill_at_index(-code - 1)
            n_fill += 1
            if n_fill % 8 == 0 and stop():
                code = BUDGET
                break
            continue
        break
    fills = grid.block_fills - fills0
    if code != FOUND:
        st = GuideStatus.NO_PATH if code == NO_PATH else GuideStatus.BUDGET
        return GuideResult(st, expansions=int(meta[1]), fills=fills)
    cells = []
    c = int(meta[2])
    while c >= 0:
        cells.append(c)
        c = int(ws.parent[c])
    cells.reverse()
    xyz = np.vstack([s4[:3]] + [sr.centre(c) for c in cells] + [g4[:3]])
    xyz = _pull_tight(xyz, checker, float(s4[3]))
    path = _with_yaw(xyz, float(s4[3]), float(g4[3]), checker.cfg.max_yaw_change_rad)
    return GuideResult(GuideStatus.FOUND, path, int(meta[1]), fills)


_NO_MASK = np.full((1, 1, 1), np.inf, dtype=np.float32)


def _pull_tight(xyz: np.ndarray, checker, yaw: float) -> np.ndarray:
    """Greedy string pulling: from each kept point, go straight to the farthest later point the motion
    check allows (checked in order, so O(n) motions)."""
    out = [xyz[0]]
    a = 0
    n = len(xyz)
    j = 1
    while j < n:
        # extend from anchor a as far as the straight motion stays valid
        k = j
        while k + 1 < n:
            p, q = xyz[a], xyz[k + 1]
            if not checker.motion_ok8(p[0], p[1], p[2], yaw, q[0], q[1], q[2], yaw):
                break
            k += 1
        out.append(xyz[k])
        a = k
        j = k + 1
    return np.array(out)


def _with_yaw(xyz: np.ndarray, yaw0: float, yaw1: float, max_yaw_change_rad: float) -> np.ndarray:
    """Yaw interpolated by arc length (the least total yaw change); segments that would turn more than
    ``max_yaw_change_rad`` are split."""
    seg = np.linalg.norm(np.diff(xyz, axis=0), axis=1)
    total = float(seg.sum())
    if total <= 0:
        return np.array([[*xyz[0], yaw0], [*xyz[-1], yaw1]])
    pts = [xyz[0]]
    for a, b, L in zip(xyz[:-1], xyz[1:], seg):
        dyaw = abs(yaw1 - yaw0) * L / total
        m = max(1, int(math.ceil(dyaw / (0.9 * max_yaw_change_rad))))
        for t in range(1, m + 1):
            pts.append(a + (b - a) * t / m)
    pts = np.array(pts)
    s = np.concatenate([[0.0], np.cumsum(np.linalg.norm(np.diff(pts, axis=0), axis=1))])
    yaw = yaw0 + (yaw1 - yaw0) * s / s[-1]
    return np.column_stack([pts, yaw])
