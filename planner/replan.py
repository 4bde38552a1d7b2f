"""Replanning in flight: Algorithm 3 of the AIRobots seed, Replan(q_goal, path_old, q_obs, t_ttc).

    q_c       ← getPosition()
    t_rp      ← estimatedRepTime(q_c, q_goal, path_old, q_obs)
    wp_rp     ← selectDeviationWP(q_c, q_obs, path_old, t_rp)
    threshold ← setThreshold(wp_rp, q_goal, t_rp, t_ttc)
    path_new  ← Refine_RRT(wp_rp, q_goal, threshold, t_rp)

The deviation waypoint lies on the old path "far enough from q_c to replan from wp_rp, but not too close
to the obstacle": the vehicle keeps flying the old path while the planner works, and switches to the new
path at wp_rp.  For: the companion's path monitor (companion/monitor.py) and executive.
Consumes: a ``RefineRRT`` on the current map (keep one: its grids are cached), the old path (``Pose4D``),
the obstacle point, the time to collision, the vehicle's position and velocity (and how hard it brakes,
``planner.horizon.StartState``), recent planning times, the caller's clock and stop condition.
Produces: ``ReplanResult`` (the kept prefix of the old path, the deviation waypoint, the new plan, and
the figures used to choose them) and, when the new path arrives, ``join``: the waypoints to hand the
trajectory generator from wherever its reference is then.

Choices from the estimated replanning time t_rp (``estimated_rep_time``): the budget Refine_RRT gets; the
deviation waypoint, where the vehicle will be after t_rp + latency at its speed, plus its braking distance
(so the new path is ready before it gets there, with room to turn onto it); the cost threshold, looser as t_rp
approaches the time to collision.  t_rp is the
measured first-solution time of recent plans when there are some (``replan_time_factor`` times their p95),
else a budget that grows with the distance to go; always within [replan_time_min_s, replan_time_max_s].

The join: ``TrajectoryGenerator.set_waypoints`` recomputes from the reference's own state (position,
velocity and acceleration), so handing it the rest of the old path up to wp_rp and then the new path
switches without a stop and without a jump in position, velocity or acceleration (tests/test_planner_replan.py
checks this over random moving states).
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass
from typing import Callable, Sequence

import numpy as np

from asv_common.mathx import wrap_pi
from planner.config import PlannerConfig
from planner.horizon import StartState
from planner.motion_types import Waypoint
from planner.rrt import RefineRRT
from planner.types import PlanResult, PlanStatus, Pose4D


@dataclass(frozen=True, slots=True)
class Deviation:
    """Where to leave the old path: the waypoint, its arc position, and the old path up to it."""

    waypoint: Pose4D
    along_m: float                  # arc length from the vehicle's projection on the old path
    prefix: tuple[Pose4D, ...]      # old-path waypoints from the vehicle to (and including) the deviation wp
    feasible: bool                  # False when no point on the path is both far enough and clear enough
    reason: str = ""


@dataclass(frozen=True, slots=True)
class ReplanResult:
    status: PlanStatus
    deviation: Deviation
    plan: PlanResult
    path: tuple[Pose4D, ...]        # prefix + new plan (without repeating the deviation waypoint)
    t_rp_s: float                   # estimated replanning time (the planner's budget)
    threshold: float                # cost threshold given to Refine_RRT
    message: str = ""


def project_on_path(path: Sequence[Pose4D], p) -> tuple[int, float, np.ndarray]:
    """Closest point of the polyline to p: (segment index, parameter in [0, 1], the point)."""
    pts = np.array([q.pos_ned_m for q in path], dtype=float)
    p = np.asarray(p, dtype=float)
    if len(pts) == 1:
        return 0, 0.0, pts[0]
    best = (0, 0.0, pts[0], math.inf)
    for i, (a, b) in enumerate(zip(pts[:-1], pts[1:])):
        ab = b - a
        L2 = float(ab @ ab)
        t = 0.0 if L2 == 0 else float(np.clip((p - a) @ ab / L2, 0.0, 1.0))
        q = a + ab * t
        d = float(np.linalg.norm(p - q))
        if d < best[3] - 1e-12:
            best = (i, t, q, d)
    return best[0], best[1], best[2]


def remaining_path(path: Sequence[Pose4D], p) -> list[Pose4D]:
    """The old path from the vehicle's projection onward (projection first)."""
    i, t, q = project_on_path(path, p)
    if len(path) == 1:
        return [path[0]]
    a, b = path[i], path[i + 1]
    yaw = a.yaw_rad + wrap_pi(b.yaw_rad - a.yaw_rad) * t
    return [Pose4D(float(q[0]), float(q[1]), float(q[2]), wrap_pi(yaw))] + list(path[i + 1:])


def point_at(path: Sequence[Pose4D], s_m: float) -> tuple[Pose4D, int]:
    """The pose at arc length s along the path and the index of the segment holding it."""
    s = max(0.0, s_m)
    for i, (a, b) in enumerate(zip(path[:-1], path[1:])):
        L = a.distance_m(b)
        if s <= L or i == len(path) - 2:
            t = 1.0 if L == 0 else min(1.0, s / L)
            return Pose4D(a.north_m + (b.north_m - a.north_m) * t, a.east_m + (b.east_m - a.east_m) * t,
                          a.down_m + (b.down_m - a.down_m) * t,
                          wrap_pi(a.yaw_rad + wrap_pi(b.yaw_rad - a.yaw_rad) * t)), i
        s -= L
    return path[-1], max(0, len(path) - 2)


def path_length_m(path: Sequence[Pose4D]) -> float:
    return float(sum(a.distance_m(b) for a, b in zip(path[:-1], path[1:])))


def estimated_rep_time(q_c: Pose4D, q_goal: Pose4D, path_old: Sequence[Pose4D], q_obs,
                       config: PlannerConfig, history_s: Sequence[float] = ()) -> float:
    """estimatedRepTime, clamped to [replan_time_min_s, replan_time_max_s]: ``replan_time_factor`` × the
    p95 of ``history_s`` (recent first-solution times, ``PlanResult.time_to_first_s``, of plans with the
    planner kept for this map) when given, else a budget that grows with the distance still to go (the
    search volume)."""
    h = [float(x) for x in history_s if isinstance(x, (int, float)) and math.isfinite(x) and x >= 0]
    if h:
        t = config.replan_time_factor * float(np.percentile(h, 95))
    else:
        t = config.replan_time_min_s + config.replan_time_per_m_s * q_c.distance_m(q_goal)
    return float(min(config.replan_time_max_s, max(config.replan_time_min_s, t)))


def select_deviation_wp(q_c: Pose4D, q_obs, path_old: Sequence[Pose4D], t_rp: float, *, speed_m_s: float,
                        config: PlannerConfig, brake_distance_m: float = 0.0, clearance_fn=None) -> Deviation:
    """selectDeviationWP: the point of the old path the vehicle reaches after t_rp (+ latency) at its
    speed, plus the braking distance (the room the running trajectory needs to turn onto the new path
    there: without it the reference would overshoot the waypoint and come back) — far enough to replan
    from — but at least the braking distance plus the clearance (and an escape distance) short of the
    obstacle.  ``clearance_fn`` (the new map's clearance) rejects a
    candidate that is itself too close to something."""
    rem = remaining_path(path_old, q_c.pos_ned_m)
    total = path_length_m(rem)
    v = max(0.0, float(speed_m_s))
    s_min = v * (t_rp + config.monitor_latency_s) + max(0.0, float(brake_distance_m))
    if q_obs is not None:
        # arc position of the obstacle's nearest point on the path
        dense = _dense(rem, 0.05)
        s_arr = dense[1]
        k = int(np.argmin(np.linalg.norm(dense[0] - np.asarray(q_obs, dtype=float), axis=1)))
        s_obs = float(s_arr[k])
        s_max = s_obs - (brake_distance_m + config.min_clearance_m + config.escape_distance_m)
    else:
        s_max = total
    reason = ""
    feasible = s_min <= s_max + 1e-9
    s = min(max(s_min, 0.0), max(s_max, 0.0)) if feasible else max(0.0, min(s_min, s_max))
    if not feasible:
        reason = (f"no room: the vehicle needs {s_min:.2f} m to replan but the obstacle leaves {max(s_max, 0):.2f} m")
    wp, seg = point_at(rem, s)
    if clearance_fn is not None:
        c = float(np.asarray(clearance_fn(np.array([wp.pos_ned_m])))[0])
        if c < config.min_clearance_m:
            feasible, reason = False, f"deviation waypoint clearance {c:.2f} m < {config.min_clearance_m} m"
    prefix = tuple(rem[: seg + 1]) + (wp,)
    if len(prefix) >= 2 and prefix[-2].distance_m(wp) < 1e-9:
        prefix = prefix[:-1]
    return Deviation(waypoint=wp, along_m=float(s), prefix=prefix, feasible=feasible, reason=reason)


def set_threshold(wp_rp: Pose4D, q_goal: Pose4D, t_rp: float, t_ttc: float, config: PlannerConfig) -> float:
    """setThreshold: accept a path once its cost is within a factor of the straight-line lower bound;
    the factor relaxes as the time left (t_ttc) shrinks towards the replanning time (accept sooner)."""
    lower = config.weights.length * wp_rp.distance_m(q_goal)
    if not math.isfinite(t_ttc) or t_ttc <= 0:
        urgency = 0.0 if not math.isfinite(t_ttc) else 1.0
    else:
        urgency = min(1.0, t_rp / t_ttc)
    return float(lower * (1.2 + 2.0 * urgency))


def replan(planner: RefineRRT, q_goal: Pose4D, path_old: Sequence[Pose4D], q_obs, t_ttc: float, *,
           q_c: Pose4D, speed_m_s: float, brake_distance_m: float = 0.0,
           stop: Callable[[], bool] = lambda: False, clock: Callable[[], float] = time.monotonic,
           seed: int | None = None, start_state: StartState | None = None, history_s: Sequence[float] = (),
           config: PlannerConfig | None = None) -> ReplanResult:
    """Algorithm 3: Replan(q_goal, path_old, q_obs, t_ttc) from the vehicle's position q_c.

    ``start_state`` (the vehicle's velocity and braking): the new path keeps unknown space away within the
    braking distance of the deviation waypoint, where the vehicle will still be moving.  ``history_s``:
    recent planning times for ``estimated_rep_time``.  ``config``: for this call (else the planner's)."""
    cfg = config if config is not None else planner.config
    t_rp = estimated_rep_time(q_c, q_goal, path_old, q_obs, cfg, history_s)
    dev = select_deviation_wp(q_c, q_obs, path_old, t_rp, speed_m_s=speed_m_s, config=cfg,
                              brake_distance_m=brake_distance_m, clearance_fn=planner.map.clearance_m)
    threshold = set_threshold(dev.waypoint, q_goal, t_rp, t_ttc, cfg)
    res = planner.plan(dev.waypoint, q_goal, threshold=threshold, timeout_s=t_rp, stop=stop, clock=clock, seed=seed,
                       config=cfg, start_state=start_state)
    path = dev.prefix + res.path[1:] if res.ok else ()
    msg = res.message if dev.feasible else f"{dev.reason}; {res.message}"
    return ReplanResult(status=res.status, deviation=dev, plan=res, path=tuple(path), t_rp_s=t_rp,
                        threshold=threshold, message=msg)


@dataclass(frozen=True, slots=True)
class Join:
    """What to hand ``TrajectoryGenerator.set_waypoints`` when the new path arrives."""

    waypoints: tuple[Waypoint, ...]   # the rest of the old path up to the deviation waypoint, then the new path
    late: bool                        # the reference had already passed the deviation waypoint
    message: str = ""


def join(result: ReplanResult, reference_pos_ned_m, *, tolerance_m: float = 0.05) -> Join:
    """The waypoints that switch the running trajectory onto ``result``'s path from where the reference
    is now (see the module docstring): the prefix waypoints still ahead of it, the deviation waypoint,
    then the new path.  A reference already past the deviation waypoint (the plan took longer than
    t_rp) is ``late``: the generator then flies from where it is to the new path's next waypoint."""
    if not result.path:
        return Join((), False, f"no new path: {result.message}")
    prefix = result.deviation.prefix
    p = np.asarray(reference_pos_ned_m, dtype=float).reshape(3)
    new = list(result.path[len(prefix):])
    if len(prefix) >= 2:
        i, t, q = project_on_path(prefix, p)
        at_end = i == len(prefix) - 2 and t >= 1.0 - 1e-9
        late = at_end and float(np.linalg.norm(p - np.asarray(prefix[-1].pos_ned_m))) > tolerance_m
        ahead = [] if late else list(prefix[i + 1:])
    else:
        late, ahead = False, list(prefix)
    poses = ahead + new if (ahead + new) else [result.path[-1]]
    wps = tuple(Waypoint(q.pos_ned_m, q.yaw_rad) for q in poses)
    msg = (f"late: the reference passed the deviation waypoint; {len(wps)} waypoints" if late
           else f"{len(ahead)} old-path waypoints to the deviation waypoint, then {len(new)} new")
    return Join(wps, late, msg)


def _dense(path: Sequence[Pose4D], step: float) -> tuple[np.ndarray, np.ndarray]:
    pts = np.array([q.pos_ned_m for q in path], dtype=float)
    if len(pts) == 1:
        return pts, np.zeros(1)
    out, s_out = [pts[:1]], [np.zeros(1)]
    s0 = 0.0
    for a, b in zip(pts[:-1], pts[1:]):
        L = float(np.linalg.norm(b - a))
        n = max(1, int(math.ceil(L / step)))
        t = np.arange(1, n + 1) / n
        out.append(a + (b - a) * t[:, None])
        s_out.append(s0 + L * t)
        s0 += L
    return np.concatenate(out), np.concatenate(s_out)


def dense_path(path: Sequence[Pose4D], step_m: float = 0.05) -> tuple[np.ndarray, np.ndarray]:
    """(points (N, 3), arc length of each) along a path."""
    return _dense(path, step_m)
