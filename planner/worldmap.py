"""``SdfMap``: a ClearanceMap over any signed-distance callable (e.g. a world's exact geometry).

For: planning on a known world (tests, benchmarks, the companion's prior map) without an occupancy grid.
Consumes: ``sdf(points (N, 3) local NED m) -> (N,) signed distance m`` (negative inside), bounds, a
nominal resolution, and optionally ``unknown(points) -> (N,) bool`` for never-observed space.
Produces: the ``planner.types.ClearanceMap`` protocol.  The planner never imports the mapper: the caller
passes ``asv_common.world.World.signed_distance_m`` (or anything else) as the callable.
"""

from __future__ import annotations

from typing import Callable

import numpy as np

Sdf = Callable[[np.ndarray], np.ndarray]
UnknownFn = Callable[[np.ndarray], np.ndarray]


class SdfMap:
    """Exact clearance from a signed-distance function, inside an axis-aligned box."""

    __slots__ = ("_sdf", "_unknown", "_lo", "_hi", "_res", "version")

    def __init__(self, sdf: Sdf, bounds_min_ned_m, bounds_max_ned_m, resolution_m: float = 0.1,
                 unknown: UnknownFn | None = None, version: int = 0):
        lo = np.asarray(bounds_min_ned_m, dtype=float).reshape(3)
        hi = np.asarray(bounds_max_ned_m, dtype=float).reshape(3)
        if not (np.all(np.isfinite(lo)) and np.all(np.isfinite(hi)) and np.all(hi > lo)):
            raise ValueError(f"SdfMap: bounds must be finite with max > min, got {lo} .. {hi}")
        if not (np.isfinite(resolution_m) and resolution_m > 0):
            raise ValueError(f"SdfMap: resolution_m must be > 0, got {resolution_m}")
        if not callable(sdf):
            raise TypeError("SdfMap: sdf must be callable(points) -> distances")
        self._sdf, self._unknown, self._lo, self._hi = sdf, unknown, lo, hi
        self._res = float(resolution_m)
        self.version = int(version)

    @property
    def bounds_min_ned_m(self) -> np.ndarray:
        return self._lo.copy()

    @property
    def bounds_max_ned_m(self) -> np.ndarray:
        return self._hi.copy()

    @property
    def resolution_m(self) -> float:
        return self._res

    def clearance_m(self, points_ned_m: np.ndarray) -> np.ndarray:
        p = np.asarray(points_ned_m, dtype=float).reshape(-1, 3)
        if len(p) == 0:
            return np.zeros(0)
        d = np.asarray(self._sdf(p), dtype=float).reshape(-1)
        d = np.where(np.isfinite(d), d, 0.0)   # a NaN distance is treated as "in an obstacle"
        return np.maximum(d, 0.0)

    @property
    def has_unknown(self) -> bool:
        """False when no ``unknown`` callable was given: everything is observed."""
        return self._unknown is not None

    def unknown_mask(self, points_ned_m: np.ndarray) -> np.ndarray:
        p = np.asarray(points_ned_m, dtype=float).reshape(-1, 3)
        if self._unknown is None:
            return np.zeros(len(p), dtype=bool)
        return np.asarray(self._unknown(p), dtype=bool).reshape(-1)


def box_unknown(min_ned_m, max_ned_m) -> UnknownFn:
    """An ``unknown`` callable: everything inside the axis-aligned box is unobserved (tests, benchmarks)."""
    lo = np.asarray(min_ned_m, dtype=float)
    hi = np.asarray(max_ned_m, dtype=float)

    def unknown(p: np.ndarray) -> np.ndarray:
        return np.all((p >= lo) & (p <= hi), axis=1)

    return unknown
