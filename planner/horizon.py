"""Unknown space within the braking horizon: an obstacle there, only a cost (the seed's c_unk) beyond it.

For: ``planner.rrt.RefineRRT.plan(..., start_state=...)``.  A vehicle moving at speed v needs the stopping
distance v²/2a + v·a/2j + v·latency (the active profile's deceleration a and jerk j) to stop: within it,
space the camera has not seen may hold anything, and the vehicle could not stop short of it.  So within
that distance of the start, path points keep the same distance from unknown space as from obstacles (the
body radius plus ``min_clearance_m``); beyond it unknown space is only penalised (``weights.unknown``).
The distance is taken as a radius around the start (a point within that path length of the start is
within that radius): simpler, and on the safe side.

Consumes: the planner's lookup grid (for the cell layout), any ``ClearanceMap`` (its ``unknown_mask``), the
start position, the horizon radius and the clearance.  Produces: ``Horizon``: per fine cell near the
start, a lower bound on the distance from the cell's centre to unknown space, which the compiled checks
(``planner.fastcheck``), the guide (``planner.guide``) and the dense re-check (``planner.cost.verify_path``)
all apply the same way: a point p in cell c is valid when bound(c) − |p − c| ≥ ``need_m``.

How: the map's unknown query on a lattice of the map's resolution around the start (each unknown sample
stands for a cube of that size), minus the samples inside the vehicle's body at the start (it is there,
so that space is not unknown in any way that matters), then an exact Euclidean distance transform
(scipy).  A vehicle that is already closer to unknown space than the clearance (it flew to the edge of
what it has seen) is not stuck: ``need_m`` is then what it has now less one fine cell, so within the
horizon it may not get any closer.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from scipy.ndimage import distance_transform_edt

from planner.segments import stopping_distance_m


@dataclass(frozen=True, slots=True)
class StartState:
    """The vehicle's motion at the start of a plan, and how hard it can brake (the active profile)."""

    vel_ned_m_s: tuple[float, float, float]
    max_decel_m_s2: float                 # braking deceleration of the active profile (its max acceleration)
    max_jerk_m_s3: float = math.inf       # its jerk limit (inf: none)
    latency_s: float = 0.2                # detection + command latency

    def problems(self) -> str:
        """Why this state cannot be used ('' when it can)."""
        v = self.vel_ned_m_s
        if len(v) != 3 or not all(isinstance(x, (int, float)) and math.isfinite(x) for x in v):
            return f"vel_ned_m_s must be 3 finite numbers, got {v!r}"
        for name, lo in (("max_decel_m_s2", 0.0), ("max_jerk_m_s3", 0.0)):
            x = getattr(self, name)
            if not isinstance(x, (int, float)) or math.isnan(x) or x <= lo:
                return f"{name} must be > 0, got {x!r}"
        if not math.isfinite(self.max_decel_m_s2):
            return f"max_decel_m_s2 must be finite, got {self.max_decel_m_s2!r}"
        if not (isinstance(self.latency_s, (int, float)) and math.isfinite(self.latency_s) and self.latency_s >= 0):
            return f"latency_s must be a finite number >= 0, got {self.latency_s!r}"
        return ""

    @property
    def speed_m_s(self) -> float:
        return math.sqrt(sum(x * x for x in self.vel_ned_m_s))

    @property
    def braking_distance_m(self) -> float:
        """v²/2a + v·a/2j (jerk-limited) + v·latency."""
        return stopping_distance_m(self.speed_m_s, self.max_decel_m_s2, self.max_jerk_m_s3, self.latency_s)


@dataclass(frozen=True)
class Horizon:
    """Unknown space as an obstacle within ``radius_m`` of ``start_ned_m`` (see the module docstring)."""

    start_ned_m: tuple[float, float, float]
    radius_m: float                       # the braking distance
    need_m: float                         # distance from unknown space a point within the horizon needs
    origin: tuple[int, int, int]          # first fine cell (i, j, k) of ``mask``
    mask: np.ndarray                      # float32 (ni, nj, nk): bound on the centre's distance to unknown
    grid_lo: np.ndarray
    res_m: float

    def points_ok(self, pts: np.ndarray) -> np.ndarray:
        """The compiled checks' rule, vectorised: True where a point keeps ``need_m`` (or is outside)."""
        p = np.asarray(pts, dtype=float).reshape(-1, 3)
        ijk = np.floor((p - self.grid_lo) / self.res_m).astype(np.int64)
        m = ijk - np.asarray(self.origin)
        inside = np.all((m >= 0) & (m < np.asarray(self.mask.shape)), axis=1)
        out = np.ones(len(p), dtype=bool)
        if inside.any():
            mi = m[inside]
            d = self.mask[mi[:, 0], mi[:, 1], mi[:, 2]].astype(float)
            c = self.grid_lo + (ijk[inside] + 0.5) * self.res_m
            out[inside] = d - np.linalg.norm(p[inside] - c, axis=1) >= self.need_m
        return out


def build_horizon(grid, cmap, start_ned_m, radius_m: float, need_m: float, body_radius_m: float) -> Horizon | None:
    """The horizon around the start, or None when there is nothing to keep away from (no unknown space
    within reach, a map without unknown space, or a vehicle at rest)."""
    if not (radius_m > 0 and math.isfinite(radius_m)) or not getattr(cmap, "has_unknown", True):
        return None
    start = np.asarray(start_ned_m, dtype=float).reshape(3)
    res = float(grid.res)
    lo = np.asarray(grid.lo, dtype=float)
    shape = np.array([grid.nx, grid.ny, grid.nz])
    reach = radius_m + grid.half_diag
    c0 = np.clip(np.floor((start - reach - lo) / res).astype(int), 0, shape)
    c1 = np.clip(np.ceil((start + reach - lo) / res).astype(int), 0, shape)
    if np.any(c1 <= c0):
        return None
    s = min(float(cmap.resolution_m), res)
    # the lattice around the mask's cells, far enough out to see unknown space within need_m of them
    span_lo = lo + c0 * res - need_m - 2 * s
    span_hi = lo + c1 * res + need_m + 2 * s
    l0 = np.floor((span_lo - lo) / s).astype(int)
    l1 = np.ceil((span_hi - lo) / s).astype(int)
    axes = [lo[i] + (np.arange(l0[i], l1[i]) + 0.5) * s for i in range(3)]
    pts = np.stack(np.meshgrid(*axes, indexing="ij"), -1).reshape(-1, 3)
    unk = np.asarray(cmap.unknown_mask(pts), dtype=bool)
    unk &= np.linalg.norm(pts - start, axis=1) > body_radius_m      # the vehicle's own volume
    if not unk.any():
        return None
    lshape = tuple(int(v) for v in l1 - l0)
    edt = distance_transform_edt(~unk.reshape(lshape), sampling=s)
    # fine cell centres of the mask, their nearest lattice point, and the bound at the centre
    cax = [lo[i] + (np.arange(c0[i], c1[i]) + 0.5) * res for i in range(3)]
    cc = np.stack(np.meshgrid(*cax, indexing="ij"), -1)
    li = np.clip(np.floor((cc - lo) / s).astype(int) - l0, 0, np.array(lshape) - 1)
    lp = lo + (li + l0 + 0.5) * s
    bound = edt[li[..., 0], li[..., 1], li[..., 2]] - np.linalg.norm(cc - lp, axis=-1) - s * math.sqrt(3.0) / 2.0
    far = np.linalg.norm(cc - start, axis=-1) > reach
    mask = np.where(far, np.inf, bound).astype(np.float32)
    hz = Horizon(tuple(float(v) for v in start), float(radius_m), float(need_m), tuple(int(v) for v in c0), mask,
                 lo.copy(), res)
    at_start = _bound_at(hz, start)
    if at_start < need_m:
        # already nearer than the clearance: no nearer than now (less one cell) within the horizon
        hz = Horizon(hz.start_ned_m, hz.radius_m, float(at_start - grid.half_diag), hz.origin, mask, hz.grid_lo, res)
    return hz


def _bound_at(hz: Horizon, p: np.ndarray) -> float:
    ijk = np.floor((p - hz.grid_lo) / hz.res_m).astype(int)
    m = ijk - np.asarray(hz.origin)
    if np.any(m < 0) or np.any(m >= np.asarray(hz.mask.shape)):
        return math.inf
    c = hz.grid_lo + (ijk + 0.5) * hz.res_m
    return float(hz.mask[m[0], m[1], m[2]]) - float(np.linalg.norm(p - c))
