"""Messages of the Primitive Supervisor: results, statuses, progress reports and its configuration.

Consumed by the executive (through the flight adapter) and by tests; produced by the supervisor's pure core
(core.py) and its asyncio shell (shell.py).  Frozen, slotted; times in the vehicle clock's seconds.
"""

from __future__ import annotations

import enum
import math
from dataclasses import dataclass, field

import numpy as np

from planner.motion_types import TrajectorySample


class PrimitiveStatus(enum.Enum):
    SUCCEEDED = "succeeded"
    BAD_INPUT = "bad_input"              # refused before anything moved
    DENIED = "denied"                    # the autopilot refused (arming, mode, parameters)
    TRACKING_ERROR = "tracking_error"    # the vehicle left the e_max tube for too long / did not settle
    OFFBOARD_LOST = "offboard_lost"      # the autopilot left OFFBOARD (failsafe, operator, RC)
    PREEMPTED = "preempted"              # brake, replan, a newer primitive, or the operator
    TIMEOUT = "timeout"
    INTERNAL_ERROR = "internal_error"    # a fault in the companion: the reference is held where it was
    ABORTED = "aborted"                  # a contact safety abort (force spike, lost or no contact): retreated


class Preemption(enum.Enum):
    BRAKE = "brake"
    REPLAN = "replan"
    SUPERSEDED = "superseded"
    OPERATOR = "operator"


@dataclass(frozen=True, slots=True)
class Progress:
    primitive: str
    time_s: float                 # clock time
    fraction: float               # 0..1 of the planned duration
    tracking_error_m: float
    profile: str


@dataclass(frozen=True, slots=True)
class PrimitiveResult:
    status: PrimitiveStatus
    primitive: str
    message: str = ""
    profile: str = ""
    duration_s: float = 0.0
    max_tracking_error_m: float = 0.0
    mean_tracking_error_m: float = 0.0
    e_max_m: float = 0.0
    cycles: int = 0
    preemption: Preemption | None = None
    final_pos_ned_m: tuple[float, float, float] | None = None
    p95_tracking_error_m: float = 0.0
    max_yaw_error_rad: float = 0.0

    @property
    def ok(self) -> bool:
        return self.status is PrimitiveStatus.SUCCEEDED


@dataclass(frozen=True, slots=True)
class SupervisorConfig:
    """Supervisor settings (all times in the clock's seconds = the vehicle's seconds)."""
    dt_s: float = 0.02                  # control cycle = setpoint rate (50 Hz)
    error_fail_factor: float = 2.0      # failure when the error exceeds factor * e_max ...
    error_grace_s: float = 1.0          # ... for longer than this
    settle_timeout_s: float = 10.0      # after the reference stops: time to come within e_max
    timeout_factor: float = 2.0         # primitive timeout = factor * planned duration + settle timeout
    continue_radius_m: float = 1.0      # continue from the last reference when the vehicle is this close
    takeoff_timeout_s: float = 60.0
    land_timeout_s: float = 120.0
    max_catch_up_cycles: int = 5        # a late loop steps the reference up to this many cycles at once
    geofence_ned_m: tuple | None = None  # ((min n, e, d), (max n, e, d)) or None
    feed_acceleration: bool = True      # send the reference's acceleration as feed-forward
    learn_speed: bool = True            # tell the Control Manager each primitive's tracking (it slows a
                                        # profile whose controller does not keep e_max at the table's speed)

    def __post_init__(self) -> None:
        for k in ("dt_s", "error_fail_factor", "error_grace_s", "settle_timeout_s", "timeout_factor",
                  "continue_radius_m", "takeoff_timeout_s", "land_timeout_s"):
            v = getattr(self, k)
            if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v) or v <= 0:
                raise ValueError(f"supervisor.{k}: must be a finite number > 0, got {v!r}")


@dataclass(frozen=True, slots=True)
class StepOutput:
    sample: TrajectorySample
    tracking_error_m: float
    result: PrimitiveResult | None = None


@dataclass(slots=True)
class _Stats:
    n: int = 0
    total: float = 0.0
    worst: float = 0.0
    values: list = field(default_factory=list)

    def add(self, e: float) -> None:
        self.n += 1
        self.total += e
        self.worst = max(self.worst, e)
        self.values.append(e)

    def p95(self) -> float:
        if not self.values:
            return 0.0
        return float(np.percentile(self.values, 95))

