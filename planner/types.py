"""Planner messages and the map protocol the planner plans against.  Local NED metres, radians.

Contract: anything with the ``ClearanceMap`` methods can be planned on (the mapper's occupancy map, or a
world's exact geometry in tests).  The planner imports nothing else of ours.
"""

from __future__ import annotations

from typing import Protocol, runtime_checkable

import numpy as np


@runtime_checkable
class ClearanceMap(Protocol):
    """What the planner needs from a map.  All arrays are (N, 3) local NED metres."""

    @property
    def bounds_min_ned_m(self) -> np.ndarray: ...

    @property
    def bounds_max_ned_m(self) -> np.ndarray: ...

    @property
    def resolution_m(self) -> float: ...

    def clearance_m(self, points_ned_m: np.ndarray) -> np.ndarray:
        """Distance (m) from each point to the nearest occupied cell (0 inside an obstacle)."""

    def unknown_mask(self, points_ned_m: np.ndarray) -> np.ndarray:
        """True where the point lies in space that has never been observed."""
