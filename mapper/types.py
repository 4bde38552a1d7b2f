"""Messages of the occupancy mapper: cell states, what an update changed, map summaries, planes, drops.

Consumed by the planner (through ``planner.types.ClearanceMap``, which ``OccupancyMap`` satisfies), the
path monitor (``MapChange``: a version and the region that changed, so it re-checks only affected
paths), the companion's mapping component (``MapSummary``, ``IntegrateResult``) and inspection tasks
(``Plane``).  All positions local NED metres (z down); frozen, slotted dataclasses.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from enum import Enum, IntEnum


class CellState(IntEnum):
    """What the map believes about a cell (``OccupancyMap.state_at`` returns these as int8)."""

    FREE = 0
    OCCUPIED = 1
    UNKNOWN = 2  # never observed, or outside the map's bounds


class PriorFreeSpace(str, Enum):
    """What the prior does with cells that the known world geometry does not occupy."""

    UNKNOWN = "unknown"
    FREE = "free"


class DropReason(str, Enum):
    """Why the pipeline refused a frame (counted per reason; the map is untouched)."""

    INVALID = "invalid"            # FrameError: wrong sizes, missing calibration, bad encoding …
    NAN_POSE = "nan_pose"          # non-finite position or quaternion
    OUT_OF_ORDER = "out_of_order"  # timestamp not after the last integrated frame's
    STALE = "stale"                # older than max_frame_age_s against the caller's clock
    EMPTY = "empty"                # no valid disparity / no points
    BEHIND = "behind"              # the component was busy and kept only the latest frame


@dataclass(frozen=True, slots=True)
class MapChange:
    """What one update (or a run of updates) changed.

    ``version`` is the map version after the change; ``dirty_min_ned_m``/``dirty_max_ned_m`` bound
    (cell faces, metres) every cell whose state changed; ``empty`` when nothing changed state.
    ``occupied_min_ned_m``/``occupied_max_ned_m`` bound only the cells that became occupied (new
    obstacles: what a path monitor must re-check paths against), None when none did.
    """

    version: int
    dirty_min_ned_m: tuple[float, float, float] | None
    dirty_max_ned_m: tuple[float, float, float] | None
    n_changed: int = 0
    n_became_occupied: int = 0
    n_became_free: int = 0
    n_rays: int = 0
    n_hits: int = 0
    occupied_min_ned_m: tuple[float, float, float] | None = None
    occupied_max_ned_m: tuple[float, float, float] | None = None

    @property
    def empty(self) -> bool:
        return self.dirty_min_ned_m is None

    def touches(self, min_ned_m, max_ned_m, margin_m: float = 0.0, *, new_obstacles_only: bool = False) -> bool:
        """True when the changed region (or, with ``new_obstacles_only``, the box of cells that became
        occupied) overlaps the box [min, max] grown by ``margin_m``."""
        a, b = ((self.occupied_min_ned_m, self.occupied_max_ned_m) if new_obstacles_only
                else (self.dirty_min_ned_m, self.dirty_max_ned_m))
        if a is None:
            return False
        return all(lo - margin_m <= dmax and dmin <= hi + margin_m
                   for lo, hi, dmin, dmax in zip(min_ned_m, max_ned_m, a, b))


@dataclass(frozen=True, slots=True)
class MapSummary:
    """A map at a glance: what the companion publishes on ``asv/<id>/map/summary`` (as JSON)."""

    version: int
    resolution_m: float
    bounds_min_ned_m: tuple[float, float, float]
    bounds_max_ned_m: tuple[float, float, float]
    shape: tuple[int, int, int]
    n_occupied: int
    n_free: int
    n_unknown: int
    memory_bytes: int

    def as_dict(self) -> dict:
        return {"version": self.version, "resolution_m": self.resolution_m,
                "bounds_min_ned_m": list(self.bounds_min_ned_m), "bounds_max_ned_m": list(self.bounds_max_ned_m),
                "shape": list(self.shape), "n_occupied": self.n_occupied, "n_free": self.n_free,
                "n_unknown": self.n_unknown, "memory_bytes": self.memory_bytes}


@dataclass(frozen=True, slots=True)
class IntegrateResult:
    """Outcome of ``MapUpdater.integrate``: either ``change`` (accepted) or ``dropped`` with a reason."""

    accepted: bool
    change: MapChange | None = None
    dropped: DropReason | None = None
    reason: str = ""
    n_points: int = 0


@dataclass(frozen=True, slots=True)
class Plane:
    """A planar surface found in the map (e.g. a wall to scan or dock to).

    ``normal_ned`` is a unit normal pointing towards the viewpoint that was given (the free side);
    ``offset_m`` is d in n·p + d = 0; ``extent_m`` the (length, width) of the inliers along the plane's
    two principal in-plane axes ``axis_u_ned``/``axis_v_ned``; ``distance_m`` the distance from the
    viewpoint to the plane (infinite plane), and ``n_inliers`` how many cells/points support it.
    """

    normal_ned: tuple[float, float, float]
    offset_m: float
    centroid_ned_m: tuple[float, float, float]
    axis_u_ned: tuple[float, float, float]
    axis_v_ned: tuple[float, float, float]
    extent_m: tuple[float, float]
    distance_m: float
    n_inliers: int
    rms_m: float = 0.0


@dataclass(frozen=True, slots=True)
class DropCounts:
    """Frames dropped so far, by reason, and frames accepted."""

    accepted: int = 0
    by_reason: dict = field(default_factory=dict)

    @property
    def dropped(self) -> int:
        return sum(self.by_reason.values())
