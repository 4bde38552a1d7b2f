"""Deconfliction of a fleet: committed trajectories shared between vehicles, checked against each other in time.

What it is for: two companions on one network would otherwise plan straight through each other.  Each vehicle
publishes the trajectory it has committed to (``asv/<id>/executive/trajectory``: time-stamped positions ahead, its
clearance radius, whether it is moving); every other vehicle takes those as time-varying obstacles.

The rule (pure, synchronous, here): **priority** — the vehicle whose id sorts first (natural order: asv2 before
asv10) has the right of way; a vehicle checks its own committed trajectory against those of every vehicle with the
right of way over it and, on a predicted separation below ``min_separation_m + margin_m`` within the horizon,
**holds** (the caller pauses the mission: the vehicle brakes and hovers).  It resumes when the rest of its
interrupted trajectory, started again now, and its hold position are both clear of every such vehicle's for a
few checks in a row.  Timing is uncertain (tracking, the link, the other's replans): positions are compared
across a window of ``± slack_s`` around each instant, so a late or early vehicle still counts.

Times are wall-clock seconds (UNIX time: what vehicles on different machines share); positions local NED metres
in the fleet's common frame (one world file).  Consumes: ``SharedTrajectory`` values.  Produces: ``Conflict``.
The component that publishes, listens and holds is ``companion.fleet.FleetDeconfliction``.
"""

from __future__ import annotations

import math
import re
from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True, slots=True)
class SharedTrajectory:
    """One vehicle's committed trajectory: ``samples_ned_m[k]`` at wall time ``t0_s + k * dt_s``; before the
    first sample the vehicle is at the first, after the last at the last (it holds there)."""

    vehicle_id: str
    t0_s: float
    dt_s: float
    samples_ned_m: tuple[tuple[float, float, float], ...]
    radius_m: float
    moving: bool

    def __post_init__(self) -> None:
        if not self.samples_ned_m:
            raise ValueError("a trajectory needs at least one sample")
        if not (math.isfinite(self.t0_s) and math.isfinite(self.dt_s) and self.dt_s > 0):
            raise ValueError(f"t0_s and dt_s must be finite, dt_s > 0 (got {self.t0_s!r}, {self.dt_s!r})")
        if not (math.isfinite(self.radius_m) and self.radius_m >= 0):
            raise ValueError(f"radius_m must be finite and >= 0, got {self.radius_m!r}")

    @property
    def end_s(self) -> float:
        return self.t0_s + (len(self.samples_ned_m) - 1) * self.dt_s

    def positions_at(self, t_s: np.ndarray) -> np.ndarray:
        """Positions (n, 3) at the wall times ``t_s`` (linear between samples, held outside)."""
        pts = np.asarray(self.samples_ned_m, dtype=float)
        if len(pts) == 1:
            return np.repeat(pts, len(t_s), axis=0)
        u = np.clip((np.asarray(t_s, dtype=float) - self.t0_s) / self.dt_s, 0.0, len(pts) - 1.0)
        i = np.minimum(np.floor(u).astype(int), len(pts) - 2)
        f = (u - i)[:, None]
        return pts[i] * (1.0 - f) + pts[i + 1] * f

    def retimed(self, t0_s: float) -> "SharedTrajectory":
        """The same path started again at ``t0_s`` (an interrupted trajectory, resumed now)."""
        return SharedTrajectory(self.vehicle_id, t0_s, self.dt_s, self.samples_ned_m, self.radius_m, self.moving)

    def as_dict(self) -> dict:
        return {"vehicle_id": self.vehicle_id, "t0_unix_s": round(self.t0_s, 3), "dt_s": round(self.dt_s, 4),
                "samples_ned_m": [[round(x, 3) for x in p] for p in self.samples_ned_m],
                "radius_m": self.radius_m, "moving": self.moving}

    @classmethod
    def from_dict(cls, d: dict, *, max_samples: int = 1000) -> "SharedTrajectory":
        """From another vehicle's message; ``ValueError`` (short) when malformed."""
        if not isinstance(d, dict):
            raise ValueError("a trajectory is a JSON object")
        pts = d.get("samples_ned_m")
        if not isinstance(pts, list) or not 0 < len(pts) <= max_samples:
            raise ValueError(f"samples_ned_m: 1 .. {max_samples} positions expected")
        samples = []
        for p in pts:
            if not (isinstance(p, list) and len(p) == 3 and all(isinstance(x, (int, float)) for x in p)
                    and all(math.isfinite(x) for x in p)):
                raise ValueError("samples_ned_m: each position is [north, east, down], finite metres")
            samples.append((float(p[0]), float(p[1]), float(p[2])))
        vid = d.get("vehicle_id")
        if not isinstance(vid, str) or not vid:
            raise ValueError("vehicle_id: a name expected")
        try:
            return cls(vid, float(d["t0_unix_s"]), float(d["dt_s"]), tuple(samples), float(d.get("radius_m", 0.0)),
                       bool(d.get("moving", True)))
        except (KeyError, TypeError) as exc:
            raise ValueError(f"missing or bad field: {exc}") from None


def priority_key(vehicle_id: str) -> tuple:
    """Natural order of vehicle ids: ``asv2`` before ``asv10``; the first has the right of way."""
    return tuple((0, int(t), "") if t.isdigit() else (1, 0, t) for t in re.findall(r"\d+|\D+", vehicle_id))


def has_right_of_way(a: str, b: str) -> bool:
    """Whether vehicle ``a`` has the right of way over vehicle ``b``."""
    return priority_key(a) < priority_key(b)


@dataclass(frozen=True, slots=True)
class Conflict:
    other: str
    t_s: float                       # wall time of the predicted violation (own trajectory's instant)
    separation_m: float              # the predicted distance between the centres
    own_ned_m: tuple[float, float, float]
    other_ned_m: tuple[float, float, float]


def first_conflict(mine: SharedTrajectory, other: SharedTrajectory, *, required_m: float, start_s: float,
                   horizon_s: float, step_s: float, slack_s: float = 0.0) -> Conflict | None:
    """The first instant in ``[start_s, start_s + horizon_s]`` at which ``mine`` comes closer than ``required_m``
    to ``other`` at any time within ``± slack_s`` of it; None if never."""
    if horizon_s <= 0 or step_s <= 0:
        raise ValueError("horizon_s and step_s must be > 0")
    t = start_s + np.arange(0.0, horizon_s + 1e-9, step_s)
    own = mine.positions_at(t)
    k = int(math.ceil(slack_s / step_s)) if slack_s > 0 else 0
    offsets = np.linspace(-slack_s, slack_s, 2 * k + 1) if k else np.zeros(1)
    best = np.full(len(t), np.inf)
    where = np.zeros((len(t), 3))
    for off in offsets:
        q = other.positions_at(t + off)
        d = np.linalg.norm(own - q, axis=1)
        closer = d < best
        best[closer] = d[closer]
        where[closer] = q[closer]
    bad = np.nonzero(best < required_m)[0]
    if len(bad) == 0:
        return None
    i = int(bad[0])
    return Conflict(other.vehicle_id, float(t[i]), float(best[i]), tuple(float(x) for x in own[i]),
                    tuple(float(x) for x in where[i]))


def conflicts_with_right_of_way(me: str, mine: SharedTrajectory, others: dict[str, SharedTrajectory], *,
                                required_m: float, start_s: float, horizon_s: float, step_s: float,
                                slack_s: float) -> list[Conflict]:
    """Every predicted conflict of ``mine`` with a vehicle that has the right of way over ``me``, earliest first."""
    out = []
    for vid, traj in sorted(others.items()):
        if vid == me or not has_right_of_way(vid, me):
            continue
        c = first_conflict(mine, traj, required_m=required_m, start_s=start_s, horizon_s=horizon_s,
                           step_s=step_s, slack_s=slack_s)
        if c is not None:
            out.append(c)
    return sorted(out, key=lambda c: c.t_s)


__all__ = ["Conflict", "SharedTrajectory", "conflicts_with_right_of_way", "first_conflict", "has_right_of_way",
           "priority_key"]
