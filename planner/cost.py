"""Clearance lookups the planner can afford, the seed's path cost c(path), and the dense path re-check.

For: ``RefineRRT`` (validity checking inside OMPL, cost of candidate paths, final verification).
Consumes: any ``planner.types.ClearanceMap`` and a ``PlannerConfig``.
Produces:
- ``ClearanceGrid``: a two-level lazy lookup grid.  A coarse pass (one map query per block of
  ``block_cells``³ cells) classifies each block as surely free, surely blocked, or mixed; mixed blocks are
  filled at the fine resolution on first touch.  Because clearance is 1-Lipschitz, a fine cell is marked
  valid if ``clearance(centre) - half_diagonal >= min_clearance + check_step/2``: any point inside it, and
  any point between two checked points of a motion, then truly has the required clearance.  Cells just
  short of that are "marginal": a point in one is valid if ``clearance(centre) - |point - centre|`` is
  enough (one square root), so the grid costs almost no free space near surfaces.  The checker is one
  ``bytearray`` index per state (the Python checker is most of OMPL's planning time).
- ``path_cost``: c(path) = p_lng·length + p_ang·angular variation + p_way·waypoints + p_obs·obstacle
  proximity + p_unk·unknown length (AIRobots seed, "Path Planner").
- ``verify_path``: the dense re-check of a finished path against the map itself (not the grid).

Unknown space: in ``forbid`` mode every block that is not surely blocked gets the fine check (unknown is
sampled on a sub-lattice no coarser than the map's cells, dilated by one sample), unless the map says it
has no unknown space (``has_unknown`` False).  The dense re-check of every returned path against the map
itself is the final safety net: a path failing it is never returned as valid.
"""

from __future__ import annotations

import math

import numpy as np

from planner.config import PlannerConfig
from planner.types import ClearanceMap, CostBreakdown

UNFILLED = 2
MARGINAL = 3


class ClearanceGrid:
    """Lazy two-level clearance/validity grid over a map's bounds (see module docstring)."""

    def __init__(self, cmap: ClearanceMap, config: PlannerConfig, with_clearance: bool = True):
        self.map = cmap
        self.with_clearance = with_clearance
        self.config = config
        lo = np.asarray(cmap.bounds_min_ned_m, dtype=float).reshape(3)
        hi = np.asarray(cmap.bounds_max_ned_m, dtype=float).reshape(3)
        if not (np.all(np.isfinite(lo)) and np.all(np.isfinite(hi)) and np.all(hi > lo)):
            raise ValueError(f"map bounds must be finite with max > min, got {lo} .. {hi}")
        res = float(cmap.resolution_m)
        if not (math.isfinite(res) and res > 0):
            raise ValueError(f"map resolution must be > 0, got {res}")
        self.lo, self.hi = lo, hi
        self.res = f = max(config.grid_resolution_m, res)
        r_eff = config.centre_clearance_m + math.sqrt(3.0) / 2.0 * f + config.check_step_m / 2.0
        # maps that cap their clearance (an EDT up to max_clearance_m) need blocks small enough that a
        # block can still be proven free from its centre's capped value
        cap = float(getattr(cmap, "max_clearance_m", math.inf))
        B = config.block_cells
        while B > 2 and math.sqrt(3.0) / 2.0 * f * B > cap - r_eff - f:
            B -= 1
        self.B = B
        self.nb = nb = np.maximum(np.ceil((hi - lo) / (f * B)).astype(int), 1)
        self.n = n = nb * B
        self.nx, self.ny, self.nz = (int(v) for v in n)
        self.inv = 1.0 / f
        self.half_diag = math.sqrt(3.0) / 2.0 * f
        r = config.centre_clearance_m          # what the vehicle's centre keeps (body + margin)
        self.r_pt = r + config.check_step_m / 2.0          # what a checked point needs
        self.r_eff = self.r_pt + self.half_diag             # what a cell centre needs for the whole cell
        self.forbid_unknown = config.unknown == "forbid"
        self.block_fills = 0
        self.hdc = math.sqrt(3.0) / 2.0 * f * B
        self.sx = self.ny * self.nz
        self.sy = self.nz
        self._local = None
        self.coarse_class = np.full(tuple(nb), UNFILLED, dtype=np.uint8)
        self.filled = np.zeros(tuple(nb), dtype=bool)
        self.valid = bytearray(self.nx * self.ny * self.nz)
        self.valid_np = np.frombuffer(self.valid, dtype=np.uint8)
        self.clear = np.empty((self.nx, self.ny, self.nz), dtype=np.float32)
        self.clear_flat = self.clear.reshape(-1)
        self.clear_mv = memoryview(self.clear_flat)   # indexing gives Python floats (fast in the checker)
        self._classify((0, 0, 0), tuple(int(v) for v in nb))

    def _classify(self, b0, b1) -> None:
        """Coarse pass over the blocks [b0, b1): surely valid / surely blocked / to fill; resets their fine
        cells accordingly."""
        B, bs, hdc, cfg = self.B, self.res * self.B, self.hdc, self.config
        b0 = np.maximum(np.asarray(b0, dtype=int), 0)
        b1 = np.minimum(np.asarray(b1, dtype=int), self.nb)
        if np.any(b1 <= b0):
            return
        shape = tuple(int(v) for v in b1 - b0)
        axes = [self.lo[i] + (np.arange(b0[i], b1[i]) + 0.5) * bs for i in range(3)]
        cc = np.stack(np.meshgrid(*axes, indexing="ij"), -1).reshape(-1, 3)
        cclear = np.asarray(self.map.clearance_m(cc), dtype=float).reshape(shape)
        cls = np.full(shape, UNFILLED, dtype=np.uint8)
        cls[cclear - hdc >= self.r_eff] = 1
        cls[cclear + hdc < self.r_pt] = 0
        if self.forbid_unknown and getattr(self.map, "has_unknown", True):
            # no sample of a block can prove it free of unknown pockets: free blocks get the fine check
            cls[cls == 1] = UNFILLED
        # blocks whose validity is settled but whose clearance matters to the proximity cost
        cost_far = cclear - hdc >= cfg.body_radius_m + cfg.obstacle_range_m + self.half_diag
        filled = (cls == 0) | ((cls == 1) & cost_far)
        if not self.with_clearance:
            filled |= cls == 1   # validity only: blocks need filling only where validity is unsettled
        sl = tuple(slice(int(b0[i]), int(b1[i])) for i in range(3))
        self.coarse_class[sl] = cls
        self.filled[sl] = filled
        nb = self.nb
        v6 = self.valid_np.reshape(nb[0], B, nb[1], B, nb[2], B)
        v6[sl[0], :, sl[1], :, sl[2], :] = cls[:, None, :, None, :, None]
        c6 = self.clear.reshape(nb[0], B, nb[1], B, nb[2], B)
        cval = np.where(filled, np.where(cls == 0, 0.0, cclear - hdc), np.nan).astype(np.float32)
        c6[sl[0], :, sl[1], :, sl[2], :] = cval[:, None, :, None, :, None]

    def update_region(self, min_ned_m, max_ned_m, reach_m: float) -> int:
        """The map changed inside [min, max]: re-classify every block within ``reach_m`` of it (how far a
        change can move clearance values, e.g. the map's clearance cap).  Returns the blocks reset."""
        bs = self.res * self.B
        lo = np.asarray(min_ned_m, dtype=float) - reach_m - bs
        hi = np.asarray(max_ned_m, dtype=float) + reach_m + bs
        b0 = np.floor((lo - self.lo) / bs).astype(int)
        b1 = np.ceil((hi - self.lo) / bs).astype(int)
        b0, b1 = np.maximum(b0, 0), np.minimum(b1, self.nb)
        self._classify(b0, b1)
        return int(np.prod(np.maximum(b1 - b0, 0)))

    # ---- fine blocks ---------------------------------------------------------------------------
    def _block_points(self, blocks: np.ndarray) -> np.ndarray:
        B, f = self.B, self.res
        if self._local is None:
            ax = (np.arange(B) + 0.5) * f
            self._local = np.stack(np.meshgrid(ax, ax, ax, indexing="ij"), -1).reshape(-1, 3)
        base = self.lo + blocks.astype(float) * (B * f)
        return (base[:, None, :] + self._local[None, :, :]).reshape(-1, 3)

    def fill_blocks(self, blocks) -> None:
        """Compute the fine cells of the given (K, 3) block indices in one map query."""
        blocks = np.asarray(blocks, dtype=np.int64).reshape(-1, 3)
        if len(blocks) == 0:
            return
        blocks = blocks[~self.filled[blocks[:, 0], blocks[:, 1], blocks[:, 2]]]
        if len(blocks) == 0:
            return
        blocks = np.unique(blocks, axis=0)
        B = self.B
        pts = self._block_points(blocks)
        c = np.asarray(self.map.clearance_m(pts), dtype=float).reshape(len(blocks), B, B, B)
        # 1: every point of the cell is clear; 3: "marginal", a point is clear if clearance(centre) minus
        # its distance to the centre is enough (checked per point); 0: no point of the cell is
        ok = np.where(c >= self.r_eff, 1, np.where(c + self.half_diag >= self.r_pt, MARGINAL, 0)).astype(np.uint8)
        if self.forbid_unknown:
            ok[self._unknown_cells(blocks)] = 0
        v3 = self.valid_np.reshape(self.nx, self.ny, self.nz)
        for n, (bi, bj, bk) in enumerate(blocks):
            i0, j0, k0 = bi * B, bj * B, bk * B
            self.clear[i0:i0 + B, j0:j0 + B, k0:k0 + B] = c[n]
            if self.coarse_class[bi, bj, bk] == UNFILLED:
                v3[i0:i0 + B, j0:j0 + B, k0:k0 + B] = ok[n]
                self.coarse_class[bi, bj, bk] = 3
            self.filled[bi, bj, bk] = True
        self.block_fills += len(blocks)

    def _unknown_cells(self, blocks: np.ndarray) -> np.ndarray:
        """(K, B, B, B) True where a cell may touch unknown space.

        Unknown is sampled on a sub-lattice of spacing <= the map's resolution (k per cell edge) with a
        one-sample border, dilated by one sample, and a cell is unknown if any of its samples is: sound for
        unknown space made of axis-aligned cubes at least one sample wide (map voxels, boxes).
        """
        B, f = self.B, self.res
        k = max(1, int(math.ceil(f / float(self.map.resolution_m) - 1e-9)))
        sub = f / k
        m = B * k + 2
        ax = (np.arange(m) - 1 + 0.5) * sub
        local = np.stack(np.meshgrid(ax, ax, ax, indexing="ij"), -1).reshape(-1, 3)
        base = self.lo + blocks.astype(float) * (B * f)
        pts = (base[:, None, :] + local[None, :, :]).reshape(-1, 3)
        u = np.asarray(self.map.unknown_mask(pts), dtype=bool).reshape(len(blocks), m, m, m)
        if not u.any():
            return np.zeros((len(blocks), B, B, B), dtype=bool)
        d = u.copy()
        for ax_ in (1, 2, 3):
            lo_ = [slice(None)] * 4
            hi_ = [slice(None)] * 4
            lo_[ax_], hi_[ax_] = slice(0, m - 1), slice(1, m)
            d[tuple(lo_)] |= u[tuple(hi_)]
            d[tuple(hi_)] |= u[tuple(lo_)]
            u = d.copy()
        core = d[:, 1:-1, 1:-1, 1:-1].reshape(len(blocks), B, k, B, k, B, k)
        return core.any(axis=(2, 4, 6))

    def fill_block(self, bi: int, bj: int, bk: int) -> None:
        if not self.filled[bi, bj, bk]:
            self.fill_blocks(np.array([[bi, bj, bk]]))

    def fill_at_index(self, idx: int) -> None:
        i, rem = divmod(idx, self.sx)
        j, k = divmod(rem, self.sy)
        self.fill_block(i // self.B, j // self.B, k // self.B)

    def fill_all(self, chunk_blocks: int = 256) -> int:
        """Fill every block that is not settled yet (an eager alternative to the lazy fills)."""
        todo = np.argwhere(~self.filled)
        for s in range(0, len(todo), chunk_blocks):
            self.fill_blocks(todo[s:s + chunk_blocks])
        return len(todo)

    def _blocks_of(self, idx: np.ndarray) -> np.ndarray:
        i, rem = np.divmod(idx, self.sx)
        j, k = np.divmod(rem, self.sy)
        return np.stack([i // self.B, j // self.B, k // self.B], axis=1)

    # ---- vectorized queries ----------------------------------------------------------------------
    def indices(self, pts: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Flat fine-cell index of each point, and whether it lies inside the map bounds."""
        rel = (pts - self.lo) * self.inv
        inside = (rel >= 0).all(axis=1) & (pts <= self.hi).all(axis=1)
        ijk = np.minimum(np.maximum(rel.astype(np.int64), 0), self.n - 1)
        return ijk @ np.array([self.sx, self.sy, 1], dtype=np.int64), inside

    def valid_points(self, pts: np.ndarray) -> np.ndarray:
        idx, inside = self.indices(pts)
        v = self.valid_np[idx]
        need = v == UNFILLED
        if need.any():
            self.fill_blocks(self._blocks_of(idx[need]))
            v = self.valid_np[idx]
        ok = v == 1
        m = v == MARGINAL
        if m.any():
            i, rem = np.divmod(idx[m], self.sx)
            j, k = np.divmod(rem, self.sy)
            centre = self.lo + (np.stack([i, j, k], axis=1) + 0.5) * self.res
            d = np.sqrt(((pts[m] - centre) ** 2).sum(axis=1))
            ok[m] = self.clear_flat[idx[m]] - d >= self.r_pt
        return ok & inside

    def clearance_points(self, pts: np.ndarray) -> np.ndarray:
        """Grid clearance (cell-centre value; a lower bound in settled free blocks) of each point."""
        if not self.with_clearance:
            raise ValueError("this grid was built for validity only")
        idx, inside = self.indices(pts)
        c = self.clear_flat[idx]
        need = np.isnan(c)
        if need.any():
            self.fill_blocks(self._blocks_of(idx[need]))
            c = self.clear_flat[idx]
        return np.where(inside, c.astype(float), 0.0)


def densify(points: np.ndarray, step_m: float) -> tuple[np.ndarray, np.ndarray]:
    """Points along a polyline at most ``step_m`` apart (ends included) and each point's arc weight."""
    pts = np.asarray(points, dtype=float)
    if len(pts) < 2:
        return pts.copy(), np.zeros(len(pts))
    v = pts[1:] - pts[:-1]
    L = np.sqrt((v * v).sum(axis=1))
    n = np.maximum(1, np.ceil(L / step_m).astype(np.int64))
    seg = np.repeat(np.arange(len(v)), n)
    start = np.cumsum(n) - n
    t = (np.arange(int(n.sum())) - np.repeat(start, n) + 1) / np.repeat(n, n)
    d = np.concatenate([pts[:1], pts[:-1][seg] + v[seg] * t[:, None]])
    h = np.repeat(L / n, n)
    w = np.zeros(len(d))
    w[:-1] += h / 2
    w[1:] += h / 2
    return d, w


def angular_variation_rad(path4: np.ndarray) -> float:
    """Sum of |yaw changes| plus the heading turns between consecutive (non-zero) segments."""
    if len(path4) < 2:
        return 0.0
    yaw = np.abs(np.diff(path4[:, 3])).sum()
    v = np.diff(path4[:, :3], axis=0)
    n = np.linalg.norm(v, axis=1)
    v = v[n > 1e-9] / n[n > 1e-9][:, None]
    if len(v) < 2:
        return float(yaw)
    cos = np.clip(np.einsum("ij,ij->i", v[:-1], v[1:]), -1.0, 1.0)
    return float(yaw + np.arccos(cos).sum())


def path_cost(path4: np.ndarray, clearance_fn, unknown_fn, config: PlannerConfig,
              step_m: float = 0.1) -> CostBreakdown:
    """c(path) for a (N, 4) array of north, east, down, unwrapped yaw (rad)."""
    p = np.asarray(path4, dtype=float)
    w = config.weights
    if len(p) == 0:
        return CostBreakdown()
    length = float(np.linalg.norm(np.diff(p[:, :3], axis=0), axis=1).sum()) if len(p) > 1 else 0.0
    ang = angular_variation_rad(p)
    nway = max(0, len(p) - 2)
    d, ds = densify(p[:, :3], step_m)
    clr = clearance_fn(d)
    obs = float((np.clip(1.0 - (clr - config.body_radius_m) / config.obstacle_range_m, 0.0, 1.0) * ds).sum())
    unk = float((np.asarray(unknown_fn(d), dtype=bool) * ds).sum())
    total = w.length * length + w.angular * ang + w.waypoints * nway + w.obstacle * obs + w.unknown * unk
    return CostBreakdown(length_m=length, angular_rad=ang, waypoints=nway, obstacle_m=obs, unknown_m=unk,
                         total=float(total))


def verify_path(path4: np.ndarray, cmap: ClearanceMap, config: PlannerConfig,
                horizon=None) -> tuple[bool, str, float]:
    """Dense re-check against the map itself: bounds, clearance (every min(5 cm, resolution/4, check step),
    except between samples 8 steps apart whose clearance leaves room to spare), unknown (forbid, or within
    the braking ``horizon``, a ``planner.horizon.Horizon``), yaw and climb limits.

    Returns (ok, reason, min clearance in m).
    """
    p = np.asarray(path4, dtype=float)
    if p.ndim != 2 or p.shape[1] != 4 or len(p) < 1 or not np.all(np.isfinite(p)):
        return False, "path is empty or not finite", math.nan
    lo = np.asarray(cmap.bounds_min_ned_m, dtype=float)
    hi = np.asarray(cmap.bounds_max_ned_m, dtype=float)
    for a, b in zip(p[:-1], p[1:]):
        ok, why = segment_limits_ok(a, b, config)
        if not ok:
            return False, why, math.nan
    step = min(0.05, float(cmap.resolution_m) / 4.0, config.check_step_m)
    need = config.centre_clearance_m
    # two passes: every H m first; an interval whose ends both have clearance to spare (H/2, plus twice
    # the error of a map that stores one value per cell) cannot come closer in between; only the others are
    # checked every ``step``
    H = 8.0 * step
    coarse, _ = densify(p[:, :3], H)
    if not np.all((coarse >= lo - 1e-9) & (coarse <= hi + 1e-9)):
        return False, "path leaves the map bounds", math.nan
    cc = np.asarray(cmap.clearance_m(coarse), dtype=float)
    delta = math.sqrt(3.0) / 2.0 * float(cmap.resolution_m)
    doubt = np.minimum(cc[:-1], cc[1:]) < need + H / 2.0 + 2.0 * delta
    pts, clr = [coarse], [cc]
    if doubt.any():
        a, b = coarse[:-1][doubt], coarse[1:][doubt]
        m = int(math.ceil(H / step)) + 1
        t = np.linspace(0.0, 1.0, m)[1:-1]
        fine = (a[:, None, :] + (b - a)[:, None, :] * t[None, :, None]).reshape(-1, 3)
        pts.append(fine)
        clr.append(np.asarray(cmap.clearance_m(fine), dtype=float))
    d, clr = np.concatenate(pts), np.concatenate(clr)
    mc = float(clr.min()) if len(clr) else math.nan
    if mc < need - 1e-9:
        i = int(np.argmin(clr))
        return False, (f"clearance {mc - config.body_radius_m:.3f} m from the body < {config.min_clearance_m} m "
                       f"at {np.round(d[i], 2).tolist()}"), mc
    if config.unknown == "forbid" or horizon is not None:
        d, _ = densify(p[:, :3], step)       # unknown space has no distance to spare: every step
    if config.unknown == "forbid":
        unk = np.asarray(cmap.unknown_mask(d), dtype=bool)
        if unk.any():
            i = int(np.argmax(unk))
            return False, f"path enters unknown space at {np.round(d[i], 2).tolist()}", mc
    if horizon is not None:
        ok = horizon.points_ok(d)
        if not ok.all():
            i = int(np.argmin(ok))
            return False, (f"path comes within {horizon.need_m:.2f} m of unknown space inside the braking "
                           f"horizon at {np.round(d[i], 2).tolist()}"), mc
    return True, "", mc


def segment_limits_ok(a: np.ndarray, b: np.ndarray, config: PlannerConfig) -> tuple[bool, str]:
    """Yaw change and climb/dive angle of one segment (a, b: north, east, down, unwrapped yaw)."""
    dyaw = abs(float(b[3] - a[3]))
    if dyaw > config.max_yaw_change_rad + 1e-9:
        return False, f"yaw change {dyaw:.3f} rad > {config.max_yaw_change_rad:.3f} rad on a segment"
    h = math.hypot(float(b[0] - a[0]), float(b[1] - a[1]))
    dz = abs(float(b[2] - a[2]))
    if dz > 1e-9 and math.atan2(dz, h) > config.max_climb_angle_rad + 1e-9:
        return False, f"climb angle {math.degrees(math.atan2(dz, h)):.1f} deg > limit on a segment"
    return True, ""
