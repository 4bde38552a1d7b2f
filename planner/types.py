"""Planner messages and the map protocol the planner plans against.  Local NED metres, radians.

Contract: anything with the ``ClearanceMap`` methods can be planned on (the mapper's occupancy map, or a
world's exact geometry in tests).  The planner imports nothing else of ours.
"""

from __future__ import annotations

import enum as _enum
import math as _math
from dataclasses import dataclass as _dataclass, field as _field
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


# --------------------------------------------------------------------------------------------------
# Planner results (issue 5).  Poses and paths are local NED metres; yaw is about NED down, radians.
# --------------------------------------------------------------------------------------------------


@_dataclass(frozen=True, slots=True)
class Pose4D:
    """A planner state: position in local NED (m) and heading (rad, about NED down, 0 = north)."""

    north_m: float
    east_m: float
    down_m: float
    yaw_rad: float = 0.0

    @property
    def pos_ned_m(self) -> tuple[float, float, float]:
        return (self.north_m, self.east_m, self.down_m)

    def is_finite(self) -> bool:
        return all(_math.isfinite(v) for v in (self.north_m, self.east_m, self.down_m, self.yaw_rad))

    def distance_m(self, other: "Pose4D") -> float:
        return _math.dist(self.pos_ned_m, other.pos_ned_m)


class PlanStatus(_enum.Enum):
    """Outcome of a planning call (the only ones with a usable path are SOLVED and APPROXIMATE)."""

    SOLVED = "solved"                # a valid path to the goal, refined until threshold/timeout/stop
    APPROXIMATE = "approximate"      # a valid path that ends short of the goal (closest reachable)
    TIMEOUT = "timeout"              # no path within the time budget
    START_INVALID = "start_invalid"  # start out of bounds, within the clearance or in forbidden unknown space
                                     # (``PlanResult.escape``: the way out, when there is one)
    GOAL_INVALID = "goal_invalid"    # goal out of bounds, in an obstacle, or in forbidden unknown space
    NO_PATH = "no_path"              # the planner proved or concluded there is no path
    PREEMPTED = "preempted"          # the caller's stop condition fired before any path was found
    INVALID_INPUT = "invalid_input"  # NaN, a non-positive timeout, nonsensical weights or threshold

    @property
    def has_path(self) -> bool:
        return self in (PlanStatus.SOLVED, PlanStatus.APPROXIMATE)


@_dataclass(frozen=True, slots=True)
class SegmentConstraints:
    """Constraints of one path segment (path[i] → path[i+1]) for the control manager.

    Derived from the clearance along the segment (from the vehicle's body, as ``min_clearance_m`` in the
    config): tighter near obstacles, so a finer controller profile
    (the seed's Cont.1/2/3 e_max 0.25 / 0.15 / 0.1 m) is chosen near surfaces.
    """

    max_speed_m_s: float       # cruise speed bound along the segment
    min_clearance_m: float     # smallest obstacle distance from the vehicle's body along the segment (dense)
    e_max_m: float             # position error tolerance the controller must guarantee
    in_unknown_m: float = 0.0  # length of the segment that crosses never-observed space


@_dataclass(frozen=True, slots=True)
class CostBreakdown:
    """c(path) = p_lng·length + p_ang·angular + p_way·waypoints + p_obs·obstacle + p_unk·unknown.

    Raw terms carry their units; ``total`` is the weighted sum the planner minimises.
    """

    length_m: float = 0.0
    angular_rad: float = 0.0      # sum of |yaw changes| and of heading turns between segments
    waypoints: int = 0            # intermediate waypoints (start and goal not counted)
    obstacle_m: float = 0.0       # ∫ max(0, 1 - clearance/obstacle_range) ds: metres "near" obstacles
    unknown_m: float = 0.0        # length flown through never-observed space
    total: float = _math.inf

    def as_dict(self) -> dict[str, float]:
        return {"length_m": self.length_m, "angular_rad": self.angular_rad, "waypoints": self.waypoints,
                "obstacle_m": self.obstacle_m, "unknown_m": self.unknown_m, "total": self.total}


@_dataclass(frozen=True, slots=True)
class PlanResult:
    """What ``RefineRRT.plan`` returns.  ``path`` is empty unless ``status.has_path``."""

    status: PlanStatus
    path: tuple[Pose4D, ...] = ()
    segments: tuple[SegmentConstraints, ...] = ()
    cost: CostBreakdown = _field(default_factory=CostBreakdown)
    iterations: int = 0                    # RRT solves run
    time_to_first_s: float = _math.nan     # clock time from the call to the first valid path
    elapsed_s: float = 0.0                 # clock time of the whole call
    min_clearance_m: float = _math.nan     # smallest clearance from the body on the dense re-check of ``path``
    cost_history: tuple[float, ...] = ()   # best total cost after each improvement (non-increasing)
    message: str = ""                      # why, in words (for logs and the operator)
    escape: tuple["Pose4D", ...] = ()      # START_INVALID: the seed's Escape, waypoints from the start out of
                                           # the clearance margin (planner.escape); empty if none was found
    horizon_m: float = 0.0                 # braking horizon within which unknown space was an obstacle (m)

    @property
    def ok(self) -> bool:
        return self.status.has_path
