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
caller fills the block, and the search resumes where it stopped.  The search covers the start–goal
bounding box grown by a margin (its arrays cost 11 bytes per cell): a path that must leave it is left to
the RRT solves.

The search releases the GIL while it runs (chunks of up to 4000 expansions, a few milliseconds).

Reference: Hart, Nilsson & Raphael 1968 (A*); Pohl 1970 (weighted heuristic).
"""

from __future__ import annotations

import enum
import math
from dataclasses import dataclass
from typing import Callable

import numpy as np
from numba import njit

GUIDE_HEURISTIC_WEIGHT = 4.0

FOUND = 1
NO_PATH = 0
BUDGET = 2
HEAP_FULL = 3


class GuideStatus(enum.Enum):
    FOUND = "found"
    NO_PATH = "no_path"            # every cell of the box reachable from the start was expanded
    BUDGET = "budget"              # the expansion budget ran out (or the caller stopped it)
    NO_ENTRY = "no_entry"          # no free cell next to the start or the goal can be reached straight


@dataclass(frozen=True)
class GuideResult:
    status: GuideStatus
    path: np.ndarray | None = None     # (N, 4) north, east, down, unwrapped yaw; start and goal included
    expansions: int = 0
    fills: int = 0


@njit(cache=True)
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


@njit(cache=True)
def _pop(hk, hv, meta):
    n = meta[0] - 1
    meta[0] = n
    hk[0] = hk[n]
    hv[0] = hv[n]
    i = 0
    while True:
        lc = 2 * i + 1
        if lc >= n:
            break
        rc = lc + 1
        c = rc if (rc < n and hk[rc] < hk[lc]) else lc
        if hk[i] <= hk[c]:
            break
        hk[c], hk[i] = hk[i], hk[c]
        hv[c], hv[i] = hv[i], hv[c]
        i = c


@njit(cache=True)
def _mask_free(mask, Q, i, j, k):
    """Whether the whole fine cell (i, j, k) keeps the horizon's distance to unknown space."""
    mi, mj, mk = i - int(Q[16]), j - int(Q[17]), k - int(Q[18])
    if 0 <= mi < Q[13] and 0 <= mj < Q[14] and 0 <= mk < Q[15]:
        return mask[mi, mj, mk] - Q[20] >= Q[19]
    return True


@njit(cache=True, nogil=True)
def astar(valid, clear, mask, Q, offs, offl, g, parent, closed, goal_idx, goal_cost, hk, hv, meta,
          max_expansions):
    """Resumable weighted A* over the fine cells of a box (see the module docstring).

    ``Q``: box shape (0..2), fine strides (3, 4), fine cell size (5), box origin in fine cells (6..8),
    whether the proximity cost applies (12), horizon mask shape (13..15) and origin (16..18), the distance
    to unknown space it asks for (19), the fine cell half-diagonal (20), grid lower corner (21..23), goal
    (24..26), p_lng (27), p_obs (28), obstacle range (29), heuristic weight (30), body radius (31).  Box
    cells are numbered (i·ny + j)·nz + k.  ``goal_idx`` > 0 marks goal cells (``goal_cost[goal_idx - 1]``
    is their straight motion's cost to the goal).  Returns FOUND (``meta[2]`` = the goal-side cell),
    NO_PATH, BUDGET, HEAP_FULL, or -(fine index + 1) of a cell whose block must be filled first (then call
    again: the search resumes with the expansion it was in, relaxing is idempotent)."""
    nx, ny, nz = int(Q[0]), int(Q[1]), int(Q[2])
    sx, sy = int(Q[3]), int(Q[4])
    size = Q[5]
    o0, o1, o2 = int(Q[6]), int(Q[7]), int(Q[8])
    csx, csy = ny * nz, nz
    lox, loy, loz = Q[21], Q[22], Q[23]
    gx, gy, gz = Q[24], Q[25], Q[26]
    wl, wo, orng, hw = Q[27], Q[28], Q[29], Q[30]
    with_clear = Q[12] > 0.0
    has_mask = Q[13] > 0
    body = Q[31]
    while True:
        c = meta[3]
        if c < 0:                      # not in the middle of an expansion: take the next cell
            if meta[0] == 0:
                return NO_PATH
            c = hv[0]
            if closed[c] == 0 and goal_idx[c] == 0 and meta[1] >= max_expansions:
                return BUDGET          # (before the pop: a resumed search takes this cell again)
            _pop(hk, hv, meta)
            if closed[c] != 0:
                continue
            if goal_idx[c] > 0:
                meta[2] = c
                return FOUND
            closed[c] = 1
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
            if closed[nidx] != 0:
                continue
            fi = (ni + o0) * sx + (nj + o1) * sy + (nk + o2)
            v = valid[fi]
            if v != 1:
                if v == 2:
                    return -(fi + 1)
                continue
            cl = clear[fi]
            if with_clear and cl != cl:   # NaN: clearance not computed yet
                return -(fi + 1)
            if has_mask and not _mask_free(mask, Q, ni + o0, nj + o1, nk + o2):
                continue
            cl -= body
            prox = 1.0 - cl / orng if (with_clear and cl < orng) else 0.0
            ng = gc + offl[o] * (wl + wo * prox)
            if g[nidx] <= ng:
                continue
            g[nidx] = ng
            parent[nidx] = c
            gi = goal_idx[nidx]
            if gi > 0:
                key = ng + goal_cost[gi - 1]
            else:
                px = lox + (ni + o0 + 0.5) * size - gx
                py = loy + (nj + o1 + 0.5) * size - gy
                pz = loz + (nk + o2 + 0.5) * size - gz
                key = ng + wl * hw * math.sqrt(px * px + py * py + pz * pz)
            if not _push(hk, hv, meta, key, nidx):
                return HEAP_FULL
        meta[3] = -1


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


class _Box:
    """The fine cells the search may use: the start–goal bounding box grown by a margin, inside the map."""

    def __init__(self, grid, s4: np.ndarray, g4: np.ndarray, margin_m: float):
        self.grid = grid
        n_in = np.minimum(np.floor((grid.hi - grid.lo) / grid.res + 1e-9).astype(int), (grid.nx, grid.ny, grid.nz))
        lo = np.minimum(s4[:3], g4[:3]) - margin_m
        hi = np.maximum(s4[:3], g4[:3]) + margin_m
        self.o = np.clip(np.floor((lo - grid.lo) / grid.res).astype(int), 0, n_in)
        e = np.clip(np.ceil((hi - grid.lo) / grid.res).astype(int), 0, n_in)
        self.shape = tuple(int(v) for v in np.maximum(e - self.o, 1))
        self.n = int(np.prod(self.shape))

    def centre(self, idx: int) -> np.ndarray:
        i, rem = divmod(int(idx), self.shape[1] * self.shape[2])
        j, k = divmod(rem, self.shape[2])
        return self.grid.lo + (np.array([i, j, k]) + self.o + 0.5) * self.grid.res

    def centres(self, idx: np.ndarray) -> np.ndarray:
        i, rem = np.divmod(idx, self.shape[1] * self.shape[2])
        j, k = np.divmod(rem, self.shape[2])
        return self.grid.lo + (np.stack([i, j, k], axis=1) + self.o + 0.5) * self.grid.res

    def free(self, i: int, j: int, k: int, Q: np.ndarray, mask: np.ndarray) -> bool:
        """Box cell (i, j, k) entirely free (filling its block first if needed)."""
        g = self.grid
        fi, fj, fk = i + int(self.o[0]), j + int(self.o[1]), k + int(self.o[2])
        idx = fi * g.sx + fj * g.sy + fk
        if g.valid[idx] == 2:
            g.fill_at_index(idx)
        return g.valid[idx] == 1 and (Q[13] <= 0 or bool(_mask_free(mask, Q, fi, fj, fk)))

    def entries(self, checker, p4: np.ndarray, Q, mask, reach: int, toward: bool) -> list[tuple[int, float]]:
        """Free cells near ``p`` joined to it by a valid straight motion: (box index, motion length)."""
        i0 = np.floor((p4[:3] - self.grid.lo) / self.grid.res).astype(int) - self.o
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
            idx = (i * ny + j) * nz + k
            cx, cy, cz = (float(v) for v in self.centre(idx))
            ok = (checker.motion_ok8(cx, cy, cz, yaw, x, y, z, yaw) if toward
                  else checker.motion_ok8(x, y, z, yaw, cx, cy, cz, yaw))
            if ok:
                out.append((idx, math.dist((cx, cy, cz), (x, y, z))))
        return out


def guide_path(grid, checker, s4: np.ndarray, g4: np.ndarray, *, w_length: float, w_obstacle: float,
               obstacle_range_m: float, max_climb_rad: float, max_expansions: int = 200000,
               margin_m: float | None = None, stop: Callable[[], bool] = lambda: False) -> GuideResult:
    """The guide from ``s4`` to ``g4`` (see the module docstring).  The search stays in the start–goal
    bounding box grown by ``margin_m`` (default: max(4 m, half the distance)); a path that must leave it
    is left to the RRT solves."""
    if margin_m is None:
        margin_m = max(4.0, 0.5 * float(np.linalg.norm(g4[:3] - s4[:3])))
    box = _Box(grid, s4, g4, margin_m)
    hz = checker.horizon
    mask = hz.mask if hz is not None else _NO_MASK
    wl = max(w_length, 1e-6)
    Q = np.zeros(32)
    Q[0:3] = box.shape
    Q[3], Q[4], Q[5] = grid.sx, grid.sy, grid.res
    Q[6:9] = box.o
    Q[12] = 1.0 if grid.with_clearance and w_obstacle > 0 else 0.0
    if hz is not None:
        Q[13:16] = hz.mask.shape
        Q[16:19] = hz.origin
        Q[19] = hz.need_m
    Q[20] = grid.half_diag
    Q[21:24] = grid.lo
    Q[24:27] = g4[:3]
    Q[27], Q[28], Q[29], Q[30] = wl, w_obstacle, obstacle_range_m, GUIDE_HEURISTIC_WEIGHT
    Q[31] = checker.cfg.body_radius_m
    fills0 = grid.block_fills
    starts = box.entries(checker, s4, Q, mask, 1, False) or box.entries(checker, s4, Q, mask, 2, False)
    goals = box.entries(checker, g4, Q, mask, 1, True) or box.entries(checker, g4, Q, mask, 2, True)
    if not starts or not goals:
        return GuideResult(GuideStatus.NO_ENTRY, fills=grid.block_fills - fills0)
    n = box.n
    g = np.full(n, np.inf, dtype=np.float32)
    parent = np.empty(n, dtype=np.int32)
    closed = np.zeros(n, dtype=np.uint8)
    goal_idx = np.zeros(n, dtype=np.int16)
    goal_cost = np.array([wl * L for _, L in goals], dtype=np.float64)
    for m, (idx, _L) in enumerate(goals):
        goal_idx[idx] = m + 1
    cap = int(min(1 << 20, max(1024, 4 * n)))
    hk = np.empty(cap, dtype=np.float64)
    hv = np.empty(cap, dtype=np.int64)
    meta = np.zeros(4, dtype=np.int64)
    meta[3] = -1
    for idx, L in starts:
        if wl * L < g[idx]:
            g[idx] = wl * L
            parent[idx] = -1
            h = wl * GUIDE_HEURISTIC_WEIGHT * float(np.linalg.norm(box.centre(idx) - g4[:3]))
            _push(hk, hv, meta, wl * L + h, idx)
    offs, offl = _offsets(max_climb_rad)
    offl = offl * grid.res
    n_fill = 0
    chunk = 4000                        # expansions between looks at the caller's stop condition (~4 ms)
    while True:
        limit = min(max_expansions, int(meta[1]) + chunk)
        code = astar(grid.valid_np, grid.clear_flat, mask, Q, offs, offl, g, parent, closed, goal_idx, goal_cost,
                     hk, hv, meta, limit)
        if code < 0:
            grid.fill_at_index(-code - 1)
            n_fill += 1
            if n_fill % 8 == 0 and stop():
                code = BUDGET
                break
            continue
        if code == BUDGET and limit < max_expansions and not stop():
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
        c = int(parent[c])
    cells.reverse()
    xyz = np.vstack([s4[:3], box.centres(np.array(cells)), g4[:3]])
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


def warm_up() -> None:
    """Compile (or load from the cache) the search kernel."""
    Q = np.zeros(32)
    Q[0:3] = (1, 1, 2)
    Q[3], Q[4], Q[5] = 2, 2, 1.0
    valid = np.ones(2, dtype=np.uint8)
    clear = np.ones(2, dtype=np.float32)
    offs, offl = _offsets(1.0)
    g = np.full(2, np.inf, dtype=np.float32)
    g[0] = 0.0
    meta = np.zeros(4, dtype=np.int64)
    meta[3] = -1
    hk, hv = np.empty(64), np.empty(64, dtype=np.int64)
    _push(hk, hv, meta, 0.0, 0)
    goal_idx = np.array([0, 1], dtype=np.int16)
    astar(valid, clear, _NO_MASK, Q, offs, offl, g, np.zeros(2, dtype=np.int32), np.zeros(2, dtype=np.uint8),
          goal_idx, np.zeros(1), hk, hv, meta, 10)
