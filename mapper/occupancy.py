"""The occupancy voxel map: a dense log-odds grid over a box in local NED, with free and unknown space.

What it is for: the seed's "3D grid-map continuously updated from stereo" that the path planner plans on
(it satisfies ``planner.types.ClearanceMap`` without importing the planner) and the path monitor watches.

Consumes: point clouds in local NED with the camera origin they were seen from (``insert_rays``), or
the prior (``mapper.prior``).  Produces: per-point cell states, clearance (distance to the nearest
occupied cell, ``mapper.clearance``), unknown fraction and collision tests along segments, and after each
update a ``MapChange`` (version + dirty box) so that only affected paths are re-checked.

Model: OctoMap's (Hornung et al. 2013) occupancy update: each ray end adds log-odds ``logit(prob_hit)``
to its cell, each cell the ray crosses before it adds ``logit(prob_miss)`` (free-space carving), values
clamped to [logit(clamp_min), logit(clamp_max)]; a hit wins over a miss in the same scan.  Rays longer
than ``max_range_m`` are cut there and carve free space only.  Storage: one int8 per cell, log-odds in
units of ``LOGODDS_QUANTUM`` (0.05), -128 = never observed (unknown).  The dense grid was chosen over
OctoMap (``pyoctomap``) and open3d's VoxelBlockGrid by measurement: ``asv bench mapper`` prints the
side-by-side figures.

Traversal: exact 3D DDA compiled with numba (``mapper.raycast``), rays deduplicated by end cell, one
update per cell per scan (as OctoMap's key sets); queries are vectorized (one compiled indexing pass),
with a pure-Python fast path for one-point queries.  Thread safety: every public method holds one lock,
so a worker thread may integrate while other threads query.

Config: ``mapper.config.MapperConfig``.  Bounds are a fixed box, or a rolling window of the same size
that ``recenter`` moves by whole cells (what stays inside keeps its values, what enters is unknown).
"""

from __future__ import annotations

import math
import threading
from collections import deque

import numpy as np

from mapper.clearance import ClearanceField
from mapper.config import LOGODDS_QUANTUM, MapperConfig
from mapper.raycast import flat_indices, insert_scan
from mapper.types import CellState, MapChange, MapSummary

UNKNOWN_Q = -128
_FREE, _OCC, _UNK = int(CellState.FREE), int(CellState.OCCUPIED), int(CellState.UNKNOWN)
_HISTORY = 256


class OccupancyMap:
    """Dense log-odds voxel map; see the module docstring.  All points are (N, 3) local NED metres."""

    def __init__(self, config: MapperConfig = MapperConfig(), bounds_min_ned_m=None, bounds_max_ned_m=None):
        config.validate()
        bmin = bounds_min_ned_m if bounds_min_ned_m is not None else config.bounds_min_ned_m
        bmax = bounds_max_ned_m if bounds_max_ned_m is not None else config.bounds_max_ned_m
        if bmin is None or bmax is None:
            raise ValueError("OccupancyMap needs bounds: from the config or as arguments (or use from_world)")
        bmin = np.asarray(bmin, dtype=float).reshape(3)
        bmax = np.asarray(bmax, dtype=float).reshape(3)
        if not (np.all(np.isfinite(bmin)) and np.all(np.isfinite(bmax)) and np.all(bmax > bmin)):
            raise ValueError(f"bad map bounds {bmin.tolist()} .. {bmax.tolist()}")
        self.config = config
        res = float(config.resolution_m)
        self._res = res
        self._shape = tuple(int(max(1, np.ceil((bmax[i] - bmin[i]) / res - 1e-9))) for i in range(3))
        self._bmin = bmin.copy()
        self._bmax = bmin + np.asarray(self._shape) * res
        n = int(np.prod(self._shape))
        if n > 2_000_000_000:
            raise ValueError(f"map of {self._shape} cells is too large; raise resolution_m or shrink bounds")
        self._lo = np.full(n, UNKNOWN_Q, dtype=np.int8)  # flat, C order (north, east, down)
        self._strides = np.array([self._shape[1] * self._shape[2], self._shape[2], 1], dtype=np.int64)
        self._hit = np.int16(config.hit_q)
        self._miss = np.int16(config.miss_q)
        self._cmin = np.int16(config.clamp_min_q)
        self._cmax = np.int16(config.clamp_max_q)
        self._occ = np.int16(config.occupied_q)
        self._counts = np.array([0, 0, n], dtype=np.int64)  # free, occupied, unknown
        self._version = 0
        self._history: deque[MapChange] = deque(maxlen=_HISTORY)
        self._last_change = MapChange(0, None, None)
        self._lock = threading.RLock()
        self._clear = ClearanceField(self._shape, res, config.max_clearance_m)

    @classmethod
    def from_world(cls, world, config: MapperConfig = MapperConfig()) -> "OccupancyMap":
        """An empty (all unknown) map over the world's bounds grown by one cell on every side (so the
        ground at z = 0, the usual ``max`` z of a world, lies inside it), unless the config gives bounds."""
        if config.bounds_min_ned_m is not None:
            return cls(config)
        pad = config.resolution_m
        return cls(config, np.asarray(world.bounds_min_ned_m) - pad, np.asarray(world.bounds_max_ned_m) + pad)

    # ---------------------------------------------------------------- ClearanceMap protocol
    @property
    def bounds_min_ned_m(self) -> np.ndarray:
        return self._bmin.copy()

    @property
    def bounds_max_ned_m(self) -> np.ndarray:
        return self._bmax.copy()

    @property
    def resolution_m(self) -> float:
        return self._res

    def clearance_m(self, points_ned_m: np.ndarray) -> np.ndarray:
        """Distance (m) from each point's cell to the nearest occupied cell's faces (0 in an occupied cell).

        Capped at ``max_clearance_m``; outside the map bounds 0 (nothing may be planned there).  The value is
        that of the cell holding the point (centre-to-centre EDT minus half a cell), so it is within
        ±(√3/2)·resolution of the point's own distance.
        """
        one = self._single(points_ned_m)
        if one is not None:  # the planner's one-point checks: no numpy temporaries
            with self._lock:
                flat = self._flat_of_point(*one)
                if flat < 0:
                    return np.zeros(1)
                self._refresh_clearance()
                return self._clear.lookup(np.array([flat]))
        with self._lock:  # indices under the lock too: a rolling window may move the box
            flat, inside = self._flat_index(points_ned_m)
            out = np.zeros(len(inside), dtype=float)
            self._refresh_clearance()
            out[inside] = self._clear.lookup(flat[inside])
        return out

    def unknown_mask(self, points_ned_m: np.ndarray) -> np.ndarray:
        """True where the point is in a never-observed cell or outside the map."""
        one = self._single(points_ned_m)
        if one is not None:
            with self._lock:
                flat = self._flat_of_point(*one)
                unknown = flat < 0 or int(self._lo[flat]) == UNKNOWN_Q
            return np.array([unknown])
        return self.state_at(points_ned_m) == np.int8(CellState.UNKNOWN)

    # ---------------------------------------------------------------- geometry
    @property
    def shape(self) -> tuple[int, int, int]:
        return self._shape

    @property
    def max_clearance_m(self) -> float:
        return self._clear.cap_m

    @property
    def version(self) -> int:
        return self._version

    @property
    def last_change(self) -> MapChange:
        return self._last_change

    @property
    def memory_bytes(self) -> int:
        return int(self._lo.nbytes + self._clear.nbytes)

    @staticmethod
    def _single(points_ned_m):
        """(x, y, z) floats when the input is exactly one point, else None."""
        if isinstance(points_ned_m, np.ndarray) and points_ned_m.size == 3 and points_ned_m.ndim <= 2:
            x, y, z = points_ned_m.reshape(3).tolist()
            return float(x), float(y), float(z)
        return None

    def _flat_of_point(self, x: float, y: float, z: float) -> int:
        """Flat index of one point's cell, -1 outside the map or not finite.  Caller holds the lock."""
        if not (math.isfinite(x) and math.isfinite(y) and math.isfinite(z)):
            return -1
        b, r, (nx, ny, nz) = self._bmin, self._res, self._shape
        i = math.floor((x - b[0]) / r)
        j = math.floor((y - b[1]) / r)
        k = math.floor((z - b[2]) / r)
        if not (0 <= i < nx and 0 <= j < ny and 0 <= k < nz):
            return -1
        return (i * ny + j) * nz + k

    def _cells_of(self, points_ned_m) -> tuple[np.ndarray, np.ndarray]:
        p = np.asarray(points_ned_m, dtype=float).reshape(-1, 3)
        finite = np.all(np.isfinite(p), axis=1)
        g = np.where(finite[:, None], (p - self._bmin) / self._res, -1.0)
        ijk = np.floor(np.clip(g, -1.0, 2.0 ** 40)).astype(np.int64)
        inside = finite & np.all((ijk >= 0) & (ijk < np.asarray(self._shape)), axis=1)
        return ijk, inside

    def _flat_index(self, points_ned_m) -> tuple[np.ndarray, np.ndarray]:
        p = np.asarray(points_ned_m, dtype=np.float64).reshape(-1, 3)
        if not p.flags.c_contiguous:
            p = np.ascontiguousarray(p)
        nx, ny, nz = self._shape
        flat = flat_indices(p, self._bmin, self._res, nx, ny, nz)
        inside = flat >= 0
        return np.maximum(flat, 0), inside

    def cell_centers_ned_m(self, flat: np.ndarray) -> np.ndarray:
        """Centres (K, 3) of cells given by flat index."""
        flat = np.asarray(flat, dtype=np.int64)
        ijk = np.stack(np.unravel_index(flat, self._shape), axis=1)
        return self._bmin + (ijk + 0.5) * self._res

    # ---------------------------------------------------------------- states
    def _state_of_values(self, v: np.ndarray) -> np.ndarray:
        s = np.where(v.astype(np.int16) > self._occ, np.int8(CellState.OCCUPIED), np.int8(CellState.FREE))
        s[v == UNKNOWN_Q] = CellState.UNKNOWN
        return s.astype(np.int8)

    def state_at(self, points_ned_m: np.ndarray) -> np.ndarray:
        """``CellState`` of each point's cell as int8 (UNKNOWN outside the map)."""
        one = self._single(points_ned_m)
        if one is not None:
            with self._lock:
                flat = self._flat_of_point(*one)
                if flat < 0:
                    return np.array([CellState.UNKNOWN], dtype=np.int8)
                v = int(self._lo[flat])
            s = _UNK if v == UNKNOWN_Q else (_OCC if v > self._occ else _FREE)
            return np.array([s], dtype=np.int8)
        with self._lock:
            flat, inside = self._flat_index(points_ned_m)
            out = np.full(len(inside), CellState.UNKNOWN, dtype=np.int8)
            out[inside] = self._state_of_values(self._lo[flat[inside]])
        return out

    def occupied_mask(self, points_ned_m: np.ndarray) -> np.ndarray:
        return self.state_at(points_ned_m) == CellState.OCCUPIED

    def probability_at(self, points_ned_m: np.ndarray) -> np.ndarray:
        """Occupancy probability of each point's cell (0.5 for unknown or outside)."""
        with self._lock:
            flat, inside = self._flat_index(points_ned_m)
            out = np.full(len(inside), 0.5)
            v = self._lo[flat[inside]].astype(float)
        known = v != UNKNOWN_Q
        pv = np.full(len(v), 0.5)
        pv[known] = 1.0 / (1.0 + np.exp(-v[known] * LOGODDS_QUANTUM))
        out[inside] = pv
        return out

    def counts(self) -> tuple[int, int, int]:
        """(n_occupied, n_free, n_unknown) cells."""
        with self._lock:
            free, occ, unk = (int(x) for x in self._counts)
        return occ, free, unk

    def known_fraction(self) -> float:
        occ, free, unk = self.counts()
        return (occ + free) / float(occ + free + unk)

    def summary(self) -> MapSummary:
        occ, free, unk = self.counts()
        return MapSummary(self._version, self._res, tuple(self._bmin.tolist()), tuple(self._bmax.tolist()),
                          self._shape, occ, free, unk, self.memory_bytes)

    def occupied_centers_ned_m(self) -> np.ndarray:
        """Centres (K, 3) of every occupied cell."""
        with self._lock:
            flat = np.flatnonzero(self._lo > self._occ)
        return self.cell_centers_ned_m(flat)

    def occupied_grid(self) -> np.ndarray:
        """Boolean (nx, ny, nz) occupied grid (a copy)."""
        with self._lock:
            return (self._lo > self._occ).reshape(self._shape)

    # ---------------------------------------------------------------- segment queries
    def _segment_samples(self, a, b) -> tuple[np.ndarray, np.ndarray]:
        a = np.asarray(a, dtype=float).reshape(-1, 3)
        b = np.asarray(b, dtype=float).reshape(-1, 3)
        if a.shape != b.shape:
            raise ValueError(f"segment ends differ in shape: {a.shape} vs {b.shape}")
        if not (np.all(np.isfinite(a)) and np.all(np.isfinite(b))):
            raise ValueError("segment ends must be finite")
        lengths = np.linalg.norm(b - a, axis=1)
        counts = np.maximum(2, np.ceil(lengths / (0.5 * self._res)).astype(np.int64) + 1)
        seg = np.repeat(np.arange(len(a)), counts)
        starts = np.cumsum(counts) - counts
        k = np.arange(int(counts.sum())) - np.repeat(starts, counts)
        t = k / np.repeat(counts - 1, counts)
        pts = a[seg] + (b - a)[seg] * t[:, None]
        return pts, seg

    def unknown_fraction(self, a, b) -> np.ndarray | float:
        """Fraction of each segment a→b (sampled at half a cell) lying in unknown space."""
        scalar = np.asarray(a).ndim == 1
        pts, seg = self._segment_samples(a, b)
        unk = self.unknown_mask(pts).astype(float)
        n = np.bincount(seg)
        frac = np.bincount(seg, weights=unk, minlength=len(n)) / n
        return float(frac[0]) if scalar else frac

    def segment_collides(self, a, b, radius_m: float, *, unknown_is_obstacle: bool = False) -> np.ndarray | bool:
        """True where segment a→b passes closer than ``radius_m`` to an occupied cell (or leaves the map).

        ``radius_m`` must not exceed ``max_clearance_m``.  With ``unknown_is_obstacle`` unknown cells count
        as occupied too.
        """
        if not np.isfinite(radius_m) or radius_m < 0 or radius_m > self.max_clearance_m:
            raise ValueError(f"radius_m {radius_m} must be within [0, max_clearance_m={self.max_clearance_m}]")
        scalar = np.asarray(a).ndim == 1
        pts, seg = self._segment_samples(a, b)
        bad = self.clearance_m(pts) < radius_m
        if radius_m == 0:
            bad = self.occupied_mask(pts)
            _, inside = self._cells_of(pts)
            bad |= ~inside
        if unknown_is_obstacle:
            bad |= self.unknown_mask(pts)
        hit = np.bincount(seg, weights=bad.astype(float)) > 0
        return bool(hit[0]) if scalar else hit

    # ---------------------------------------------------------------- changes
    def changes_since(self, version: int) -> MapChange:
        """Union of every change after ``version`` (a full-map change if the history no longer reaches)."""
        with self._lock:
            if version >= self._version:
                return MapChange(self._version, None, None)
            if not self._history or self._history[0].version > version + 1:
                return self._whole_map_change()
            lo = np.full(3, np.inf)
            hi = np.full(3, -np.inf)
            olo = np.full(3, np.inf)
            ohi = np.full(3, -np.inf)
            n = occ = free = 0
            for ch in self._history:
                if ch.version <= version or ch.empty:
                    continue
                lo = np.minimum(lo, ch.dirty_min_ned_m)
                hi = np.maximum(hi, ch.dirty_max_ned_m)
                if ch.occupied_min_ned_m is not None:
                    olo = np.minimum(olo, ch.occupied_min_ned_m)
                    ohi = np.maximum(ohi, ch.occupied_max_ned_m)
                n += ch.n_changed if ch.n_changed > 0 else 0
                occ += ch.n_became_occupied
                free += ch.n_became_free
            if not np.all(np.isfinite(lo)):
                return MapChange(self._version, None, None)
            has_occ = bool(np.all(np.isfinite(olo)))
            return MapChange(self._version, tuple(lo.tolist()), tuple(hi.tolist()), n, occ, free,
                             occupied_min_ned_m=tuple(olo.tolist()) if has_occ else None,
                             occupied_max_ned_m=tuple(ohi.tolist()) if has_occ else None)

    # ---------------------------------------------------------------- updates
    def _record(self, flat: np.ndarray, old: np.ndarray, n_rays: int, n_hits: int) -> MapChange:
        """Record the state changes of cells (flat, with their old values) after a write."""
        old_s = self._state_of_values(old)
        new_s = self._state_of_values(self._lo[flat])
        changed = old_s != new_s
        cflat, first = np.unique(flat[changed], return_index=True)
        return self._record_changes(cflat, old_s[changed][first], new_s[changed][first], n_rays, n_hits)

    def _record_changes(self, cflat: np.ndarray, o: np.ndarray, nw: np.ndarray, n_rays: int,
                        n_hits: int) -> MapChange:
        """Counts, dirty boxes, version and history from distinct changed cells.  Caller holds the lock."""
        self._version += 1
        if len(cflat) == 0:
            ch = MapChange(self._version, None, None, n_rays=n_rays, n_hits=n_hits)
        else:
            for s in (CellState.FREE, CellState.OCCUPIED, CellState.UNKNOWN):
                self._counts[int(s)] += int(np.count_nonzero(nw == s)) - int(np.count_nonzero(o == s))
            ijk = np.stack(np.unravel_index(cflat, self._shape), axis=1)
            i0, i1 = ijk.min(axis=0), ijk.max(axis=0)
            occ_changed = (o == CellState.OCCUPIED) != (nw == CellState.OCCUPIED)
            if np.any(occ_changed):
                oj = ijk[occ_changed]
                self._clear.mark_dirty(oj.min(axis=0), oj.max(axis=0))
            became_occ = (nw == CellState.OCCUPIED) & (o != CellState.OCCUPIED)
            occ_lo = occ_hi = None
            if np.any(became_occ):
                oj = ijk[became_occ]
                occ_lo = tuple((self._bmin + oj.min(axis=0) * self._res).tolist())
                occ_hi = tuple((self._bmin + (oj.max(axis=0) + 1) * self._res).tolist())
            ch = MapChange(self._version, tuple((self._bmin + i0 * self._res).tolist()),
                           tuple((self._bmin + (i1 + 1) * self._res).tolist()), int(len(cflat)),
                           int(np.count_nonzero(became_occ)),
                           int(np.count_nonzero((nw == CellState.FREE) & (o != CellState.FREE))),
                           n_rays, n_hits, occ_lo, occ_hi)
        self._history.append(ch)
        self._last_change = ch
        return ch

    def insert_rays(self, origin_ned_m, points_ned_m, *, max_range_m: float | None = None) -> MapChange:
        """Integrate one scan: rays from ``origin_ned_m`` to each of the (N, 3) points.

        Non-finite points are skipped; points nearer than ``min_range_m`` are ignored; rays longer than
        ``max_range_m`` carve free space up to that range and add no hit.  Returns the ``MapChange``.
        """
        o = np.asarray(origin_ned_m, dtype=np.float64).reshape(3)
        if not np.all(np.isfinite(o)):
            raise ValueError(f"ray origin must be finite, got {o.tolist()}")
        if np.any(np.abs(o - (self._bmin + self._bmax) / 2) > 1e6):
            raise ValueError(f"ray origin {o.tolist()} is more than 1000 km from the map")
        p = np.asarray(points_ned_m, dtype=np.float64)
        if p.ndim != 2 or p.shape[1] != 3:
            if not (p.ndim == 1 and p.shape == (3,)):
                raise ValueError(f"points must be an (N, 3) array of NED metres, got shape {p.shape}")
        p = np.ascontiguousarray(p.reshape(-1, 3))
        max_r = self.config.max_range_m if max_range_m is None else float(max_range_m)
        if not (np.isfinite(max_r) and max_r > 0):
            raise ValueError(f"max_range_m must be positive, got {max_r}")
        nx, ny, nz = self._shape
        with self._lock:
            flat, old_s, new_s, n_rays, n_hits = insert_scan(
                self._lo, nx, ny, nz, self._bmin, self._res, o, p, float(self.config.min_range_m), max_r,
                int(self._hit), int(self._miss), int(self._cmin), int(self._cmax), int(self._occ))
            if n_rays < 0:
                raise ValueError("scan too large for one insertion (points beyond max_range_m of the origin?)")
            return self._record_changes(flat, old_s, new_s, int(n_rays), int(n_hits))

    def set_values(self, flat: np.ndarray, logodds: float | None) -> MapChange:
        """Set cells (flat indices) to a log-odds value (None = unknown): for priors and edits."""
        flat = np.asarray(flat, dtype=np.int64).ravel()
        if len(flat) and (flat.min() < 0 or flat.max() >= self._lo.size):
            raise ValueError("cell index outside the map")
        q = UNKNOWN_Q if logodds is None else int(np.clip(round(logodds / LOGODDS_QUANTUM),
                                                          self._cmin, self._cmax))
        with self._lock:
            old = self._lo[flat].astype(np.int16)
            self._lo[flat] = np.int8(q)
            return self._record(flat, old, 0, 0)

    def fill_unknown(self, logodds: float) -> MapChange:
        """Give every still-unknown cell a log-odds value (e.g. a prior that the rest is free)."""
        with self._lock:
            flat = np.flatnonzero(self._lo == UNKNOWN_Q)
        return self.set_values(flat, logodds)

    # ---------------------------------------------------------------- rolling window
    def recenter(self, center_ned_m) -> MapChange:
        """Move the box (same size, whole cells) so that it is centred on ``center_ned_m``.

        Cells still inside keep their values; cells that enter are unknown; what leaves is forgotten.  The
        clearance field is recomputed; the change covers the whole new box.
        """
        c = np.asarray(center_ned_m, dtype=float).reshape(3)
        if not np.all(np.isfinite(c)):
            raise ValueError(f"window centre must be finite, got {c.tolist()}")
        shape = np.asarray(self._shape)
        with self._lock:
            cur = self._bmin + shape * self._res / 2.0
            shift = np.round((c - cur) / self._res).astype(np.int64)  # cells the box moves by
            if not np.any(shift):
                return MapChange(self._version, None, None)
            old = self._lo.reshape(self._shape)
            new = np.full(self._shape, UNKNOWN_Q, dtype=np.int8)
            src = tuple(slice(max(0, s), min(n, n + s)) for s, n in zip(shift, shape))
            dst = tuple(slice(max(0, -s), min(n, n - s)) for s, n in zip(shift, shape))
            if all(a.stop > a.start for a in src):
                new[dst] = old[src]
            self._lo = new.ravel()
            self._bmin = self._bmin + shift * self._res
            self._bmax = self._bmin + shape * self._res
            unk = int(np.count_nonzero(self._lo == UNKNOWN_Q))
            occ = int(np.count_nonzero(self._lo > self._occ))
            self._counts[:] = (self._lo.size - unk - occ, occ, unk)
            self._version += 1
            ch = self._whole_map_change()
            self._history.clear()  # earlier boxes are in another frame of cells
            self._history.append(ch)
            self._last_change = ch
            self._clear.mark_all_dirty()
            return ch

    # ---------------------------------------------------------------- raw access (snapshots)
    def logodds_array(self) -> np.ndarray:
        """A copy of the raw int8 grid (nx, ny, nz), quantum ``LOGODDS_QUANTUM``, -128 unknown."""
        with self._lock:
            return self._lo.reshape(self._shape).copy()

    def load_logodds_array(self, grid: np.ndarray, version: int | None = None) -> None:
        """Replace the whole grid (same shape) from ``logodds_array``'s format."""
        grid = np.asarray(grid)
        if grid.shape != self._shape or grid.dtype != np.int8:
            raise ValueError(f"grid is {grid.shape} {grid.dtype}, map needs {self._shape} int8")
        with self._lock:
            self._lo[:] = grid.ravel()
            unk = int(np.count_nonzero(self._lo == UNKNOWN_Q))
            occ = int(np.count_nonzero(self._lo > self._occ))
            self._counts[:] = (self._lo.size - unk - occ, occ, unk)
            self._version = max(self._version + 1, int(version or 0))
            ch = self._whole_map_change()
            self._history.append(ch)
            self._last_change = ch
            self._clear.mark_all_dirty()

    def _whole_map_change(self) -> MapChange:
        box = tuple(self._bmin.tolist()), tuple(self._bmax.tolist())
        return MapChange(self._version, box[0], box[1], -1, occupied_min_ned_m=box[0], occupied_max_ned_m=box[1])

    # ---------------------------------------------------------------- clearance upkeep
    def _refresh_clearance(self) -> None:
        if self._clear.dirty:
            self._clear.refresh(lambda sl: self._lo.reshape(self._shape)[sl] > self._occ)

    def refresh_clearance(self) -> None:
        """Bring the clearance field up to date now (queries do it lazily otherwise)."""
        with self._lock:
            self._refresh_clearance()



def warm_up() -> None:
    """Compile (or load from numba's cache) the map's kernels now, on a tiny map, so that the first
    real frame is not delayed by it (a first compile takes seconds)."""
    m = OccupancyMap(MapperConfig(), (0.0, 0.0, -1.0), (1.0, 1.0, 0.0))
    m.insert_rays((0.25, 0.25, -0.5), np.array([[0.75, 0.75, -0.25], [5.0, 0.5, -0.5]]))
    m.clearance_m(np.full((2, 3), 0.5))
    m.state_at(np.full((2, 3), 0.5))
