"""Path monitor: Brake / Escape / Replan by time to collision (AIRobots seed, "Path Replanning").

For: the executive and the primitive supervisor, which call ``assess`` whenever the map changes (a new
map version) or the vehicle moves on, and act on the decision.
Consumes: the path being flown (``planner.types.Pose4D`` sequence), the vehicle state (anything with
``position_ned_m`` and ``velocity_ned_m_s``, e.g. ``mavlink_bridge``'s ``VehicleStateView``), the current
map (a ``planner.types.ClearanceMap``, e.g. the mapper's ``OccupancyMap`` with the new occupied cells), and
``MonitorLimits`` (braking deceleration from the active controller profile, latency, clearance).
Produces: ``MonitorDecision``: CONTINUE, BRAKE, ESCAPE(waypoints) or REPLAN(deviation waypoint), with the
times it compared.

The seed's rule, with t_c the time to collision along the remaining path at the current speed:
  t_c < t_b → Brake;  t_c < t_e → Escape;  otherwise Replan.
Here t_b = v / (2 a) + latency (the time the stopping distance v²/2a + v·latency takes at speed v, so
t_c < t_b ⟺ the obstacle is inside the stopping distance), and t_e = t_b + max(escape time, estimated
replanning time): below it there is time to stop and back away, not to plan a new path and still be able
to stop.  A vehicle off its path by more than ``max_deviation_m`` is a deviation: REPLAN from where it is.
The decision is pure (no I/O, no clock): ``assess`` can be tested and replayed.
"""

from __future__ import annotations

import enum
import math
from dataclasses import dataclass, field
from typing import Sequence

import numpy as np

from planner.config import PlannerConfig
from planner.replan import Deviation, dense_path, estimated_rep_time, remaining_path, select_deviation_wp
from planner.types import ClearanceMap, Pose4D


class MonitorAction(enum.Enum):
    CONTINUE = "continue"
    BRAKE = "brake"
    ESCAPE = "escape"
    REPLAN = "replan"


@dataclass(frozen=True, slots=True)
class MonitorLimits:
    """What the decision needs to know about the vehicle and the path's constraints."""

    max_decel_m_s2: float            # braking deceleration of the active controller profile (its max acc)
    latency_s: float = 0.2           # detection + command latency
    max_jerk_m_s3: float = math.inf  # jerk of the active profile: the deceleration builds up at this rate
    min_clearance_m: float = 0.5     # a path point closer than this to an obstacle is a collision
    escape_distance_m: float = 1.5   # how far an escape retreats
    escape_speed_m_s: float = 0.5    # speed of the retreat
    max_deviation_m: float = 1.0     # off the path by more than this → replan from here
    min_speed_m_s: float = 0.05      # below this the vehicle counts as hovering (t_c uses this speed)
    check_step_m: float = 0.05       # sampling of the remaining path

    def __post_init__(self) -> None:
        for name in ("max_decel_m_s2", "escape_distance_m", "escape_speed_m_s", "max_deviation_m",
                     "min_speed_m_s", "check_step_m"):
            v = getattr(self, name)
            if not (isinstance(v, (int, float)) and math.isfinite(v) and v > 0):
                raise ValueError(f"MonitorLimits.{name} must be a finite number > 0, got {v!r}")
        if not (isinstance(self.max_jerk_m_s3, (int, float)) and self.max_jerk_m_s3 > 0):
            raise ValueError(f"MonitorLimits.max_jerk_m_s3 must be > 0, got {self.max_jerk_m_s3!r}")
        for name in ("latency_s", "min_clearance_m"):
            v = getattr(self, name)
            if not (isinstance(v, (int, float)) and math.isfinite(v) and v >= 0):
                raise ValueError(f"MonitorLimits.{name} must be a finite number >= 0, got {v!r}")

    @classmethod
    def from_config(cls, config: PlannerConfig, max_decel_m_s2: float, **kw) -> "MonitorLimits":
        return cls(max_decel_m_s2=max_decel_m_s2, latency_s=config.monitor_latency_s,
                   min_clearance_m=config.min_clearance_m, escape_distance_m=config.escape_distance_m,
                   escape_speed_m_s=config.escape_speed_m_s, **kw)


@dataclass(frozen=True, slots=True)
class MonitorDecision:
    action: MonitorAction
    reason: str
    t_c_s: float = math.inf                  # time to collision along the remaining path
    t_b_s: float = math.nan                  # time to brake
    t_e_s: float = math.nan                  # time to escape
    collision_ned_m: tuple[float, float, float] | None = None   # first path point that is no longer clear
    collision_along_m: float = math.inf      # its arc length from the vehicle
    brake_distance_m: float = math.nan
    escape_waypoints: tuple[Pose4D, ...] = ()
    deviation: Deviation | None = None       # REPLAN: where to leave the old path
    replan_time_s: float = math.nan          # REPLAN: the budget estimatedRepTime gave
    extra: dict = field(default_factory=dict)


def _vec(v, name: str) -> np.ndarray:
    a = np.asarray(v, dtype=float).reshape(-1)
    if a.shape != (3,) or not np.all(np.isfinite(a)):
        raise ValueError(f"{name} must be 3 finite numbers, got {v!r}")
    return a


def assess(path: Sequence[Pose4D], vehicle_state, cmap: ClearanceMap, limits: MonitorLimits,
           config: PlannerConfig | None = None, goal: Pose4D | None = None,
           unknown_fn=None) -> MonitorDecision:
    """One decision of the path monitor (pure).  ``goal`` defaults to the path's last pose.  ``unknown_fn``
    (the mapper's never-observed space): within the braking distance unknown space is an obstacle — the
    vehicle never moves into space it has not seen free — and beyond it the planner's cost."""
    cfg = config if config is not None else PlannerConfig()
    try:
        p = _vec(vehicle_state.position_ned_m, "position_ned_m")
        v = _vec(vehicle_state.velocity_ned_m_s, "velocity_ned_m_s")
    except (AttributeError, TypeError, ValueError) as exc:
        # no trustworthy state: stopping is the only safe answer
        return MonitorDecision(MonitorAction.BRAKE, f"vehicle state unusable: {exc}")
    if not path or not all(isinstance(q, Pose4D) and q.is_finite() for q in path):
        return MonitorDecision(MonitorAction.BRAKE, "no valid path to monitor")
    goal = goal if goal is not None else path[-1]
    speed = float(np.linalg.norm(v))
    d_b = braking_distance_m(speed, limits)
    v_eff = max(speed, limits.min_speed_m_s)
    t_b = d_b / v_eff
    yaw = getattr(vehicle_state, "yaw_rad", None)
    here = Pose4D(float(p[0]), float(p[1]), float(p[2]), float(yaw) if isinstance(yaw, (int, float)) and
                  math.isfinite(yaw) else path[0].yaw_rad)
    t_rp = estimated_rep_time(here, goal, path, None, cfg)
    t_e = t_b + max(limits.escape_distance_m / limits.escape_speed_m_s, t_rp)

    rem = remaining_path(path, p)
    pts, s = dense_path(rem, limits.check_step_m)
    deviation_m = float(np.linalg.norm(pts[0] - p))
    clr = np.asarray(cmap.clearance_m(pts), dtype=float)
    blocked = clr < limits.min_clearance_m
    if unknown_fn is not None:
        near = s <= d_b + limits.min_clearance_m
        near[0] = False                          # where the vehicle is, it is
        if near.any():
            unk = np.zeros(len(pts), dtype=bool)
            unk[near] = np.asarray(unknown_fn(pts[near]), dtype=bool)
            blocked = blocked | unk
    base = dict(t_b_s=t_b, t_e_s=t_e, brake_distance_m=d_b)
    if not blocked.any():
        if deviation_m > limits.max_deviation_m:
            dev = Deviation(waypoint=here, along_m=0.0, prefix=(here,), feasible=True,
                            reason=f"off the path by {deviation_m:.2f} m")
            return MonitorDecision(MonitorAction.REPLAN, dev.reason, deviation=dev, replan_time_s=t_rp, **base)
        return MonitorDecision(MonitorAction.CONTINUE, "remaining path clear", **base)
    k = int(np.argmax(blocked))
    s_c = float(s[k])
    t_c = s_c / v_eff
    q_obs = tuple(float(x) for x in pts[k])
    common = dict(t_c_s=t_c, collision_ned_m=q_obs, collision_along_m=s_c, **base)
    if t_c < t_b:
        return MonitorDecision(MonitorAction.BRAKE, f"obstacle {s_c:.2f} m ahead, inside the stopping distance "
                                                    f"{d_b:.2f} m (t_c {t_c:.2f} s < t_b {t_b:.2f} s)", **common)
    if t_c < t_e:
        wps = escape_waypoints(here, v, np.asarray(q_obs), cmap, limits)
        if not wps:
            return MonitorDecision(MonitorAction.BRAKE, "escape needed but no free retreat direction", **common)
        return MonitorDecision(MonitorAction.ESCAPE, f"obstacle {s_c:.2f} m ahead: time to stop and retreat, not to "
                                                     f"replan (t_c {t_c:.2f} s < t_e {t_e:.2f} s)",
                               escape_waypoints=wps, **common)
    dev = select_deviation_wp(here, q_obs, path, t_rp, speed_m_s=speed, config=cfg, brake_distance_m=d_b,
                              clearance_fn=cmap.clearance_m)
    return MonitorDecision(MonitorAction.REPLAN, f"obstacle {s_c:.2f} m ahead: replan from "
                                                 f"{dev.along_m:.2f} m on (t_c {t_c:.2f} s >= t_e {t_e:.2f} s)",
                           deviation=dev, replan_time_s=t_rp, **common)


def braking_distance_m(speed_m_s: float, limits: MonitorLimits) -> float:
    """Distance to stop from ``speed_m_s``: the latency at speed, the deceleration's jerk-limited ramp-up
    (v·a/2j) and the constant-deceleration part v²/2a."""
    a, j = limits.max_decel_m_s2, limits.max_jerk_m_s3
    ramp = speed_m_s * a / (2 * j) if math.isfinite(j) else 0.0
    return speed_m_s * speed_m_s / (2 * a) + ramp + speed_m_s * limits.latency_s


def escape_waypoints(here: Pose4D, vel_ned_m_s: np.ndarray, q_obs: np.ndarray, cmap: ClearanceMap,
                     limits: MonitorLimits, n_points: int = 3) -> tuple[Pose4D, ...]:
    """A short retreat away from the obstacle through free space: the first candidate direction (away
    from the obstacle, against the velocity, then sideways and up) whose straight retreat keeps the
    clearance.  The first waypoint is where the vehicle stops braking; the heading is held."""
    p = np.array(here.pos_ned_m)
    speed = float(np.linalg.norm(vel_ned_m_s))
    stop = p.copy()
    if speed > 1e-6:
        d_b = braking_distance_m(speed, limits)
        stop = p + vel_ned_m_s / speed * d_b
        # keep the stop point only if the braking run there is clear, else retreat from here
        run = p + (stop - p) * np.linspace(0.0, 1.0, max(2, int(d_b / limits.check_step_m) + 2))[:, None]
        if float(np.min(cmap.clearance_m(run))) < limits.min_clearance_m:
            stop = p
    away = stop - q_obs
    cands = []
    if np.linalg.norm(away) > 1e-6:
        cands.append(away / np.linalg.norm(away))
    if speed > 1e-6:
        cands.append(-vel_ned_m_s / speed)
    base = cands[0] if cands else np.array([-1.0, 0.0, 0.0])
    side = np.array([-base[1], base[0], 0.0])
    if np.linalg.norm(side) < 1e-6:
        side = np.array([0.0, 1.0, 0.0])
    side /= np.linalg.norm(side)
    cands += [side, -side, np.array([0.0, 0.0, -1.0]),
              (base + side) / np.linalg.norm(base + side + 1e-12), (base - side) / np.linalg.norm(base - side + 1e-12)]
    lo = np.asarray(cmap.bounds_min_ned_m, dtype=float)
    hi = np.asarray(cmap.bounds_max_ned_m, dtype=float)
    for d in cands:
        n = max(2, int(math.ceil(limits.escape_distance_m / limits.check_step_m)) + 1)
        seg = stop + d * np.linspace(0.0, limits.escape_distance_m, n)[:, None]
        if not np.all((seg >= lo) & (seg <= hi)):
            continue
        if float(np.min(cmap.clearance_m(seg))) < limits.min_clearance_m:
            continue
        pts = [stop] if np.linalg.norm(stop - p) > 1e-6 else []
        pts += [stop + d * limits.escape_distance_m * (i / n_points) for i in range(1, n_points + 1)]
        return tuple(Pose4D(float(q[0]), float(q[1]), float(q[2]), here.yaw_rad) for q in pts)
    return ()


class PathMonitor:
    """Thin asyncio shell around ``assess``: re-assesses the active path every ``period_s`` of the
    injected clock (and at once when ``poke()`` is called, e.g. on a new map version) and hands every
    non-CONTINUE decision to ``on_decision`` (sync or async).  Component lifecycle: ``await start(tg)``,
    ``await stop()``.  ``set_path(path)`` / ``clear_path()`` say what is being flown.

    The sources are callables so that the shell knows nothing of the bridge or the mapper:
    ``state_source() -> vehicle state``, ``map_source() -> ClearanceMap``,
    ``limits_source() -> MonitorLimits`` (it follows the active controller profile).
    """

    def __init__(self, *, state_source, map_source, limits_source, on_decision, clock,
                 config: PlannerConfig | None = None, period_s: float = 0.1):
        if not (isinstance(period_s, (int, float)) and math.isfinite(period_s) and period_s > 0):
            raise ValueError(f"PathMonitor.period_s must be > 0, got {period_s!r}")
        self.state_source, self.map_source, self.limits_source = state_source, map_source, limits_source
        self.on_decision, self.clock, self.config, self.period_s = on_decision, clock, config, period_s
        self._path: tuple[Pose4D, ...] = ()
        self._goal: Pose4D | None = None
        self._task = None
        self._wake = None
        self.last: MonitorDecision | None = None
        self.assessments = 0

    def set_path(self, path: Sequence[Pose4D], goal: Pose4D | None = None) -> None:
        self._path, self._goal = tuple(path), goal
        self.poke()

    def clear_path(self) -> None:
        self._path, self._goal = (), None

    def poke(self) -> None:
        if self._wake is not None:
            self._wake.set()

    def assess_now(self) -> MonitorDecision | None:
        if not self._path:
            return None
        d = assess(self._path, self.state_source(), self.map_source(), self.limits_source(), self.config,
                   goal=self._goal)
        self.last = d
        self.assessments += 1
        return d

    async def start(self, tg) -> None:
        import asyncio

        self._wake = asyncio.Event()
        self._task = tg.create_task(self._loop(), name="path-monitor")

    async def stop(self) -> None:
        import asyncio

        if self._task is not None:
            self._task.cancel()
            try:
                await self._task
            except asyncio.CancelledError:
                pass
            self._task = None

    async def _loop(self) -> None:
        import asyncio
        import inspect

        while True:
            sleeper = asyncio.ensure_future(self.clock.sleep(self.period_s))
            waker = asyncio.ensure_future(self._wake.wait())
            try:
                await asyncio.wait({sleeper, waker}, return_when=asyncio.FIRST_COMPLETED)
            finally:
                for f in (sleeper, waker):
                    f.cancel()
            self._wake.clear()
            d = self.assess_now()
            if d is not None and d.action is not MonitorAction.CONTINUE:
                r = self.on_decision(d)
                if inspect.isawaitable(r):
                    await r
