"""The seed's Escape for a start inside the clearance margin: the shortest move out, as waypoints.

For: ``planner.rrt.RefineRRT.plan`` (a ``START_INVALID`` result carries it in ``PlanResult.escape``) and the
executive, which flies the Escape primitive (``planner.primitives.Escape``) and then plans again from its
end.  A vehicle that came too close to something (a surprise obstacle, a gust) is not a planner failure.
Consumes: a ``ClearanceMap``, the start ``Pose4D`` and the ``PlannerConfig`` (body radius + minimum
clearance, unknown-space mode).  Produces: ``EscapeResult`` (waypoints after the start, the clearance
reached, the distance, and why when there is none).  Pure: no clock, no randomness.

How: two candidates, the shorter valid one wins.  (1) Up the clearance gradient (central differences at
the map's resolution) in small steps, which for one obstacle is the straight line away from its nearest
point, and bends round the next one; the polyline is then thinned where it is straight.  (2) Straight
lines in 162 directions (a geodesic sphere), each to where the clearance first suffices.  A candidate is
valid when it stays in the map bounds, out of forbidden unknown space, never gets closer to an obstacle
than the start already is, and ends where the planner accepts a start (clearance + ``check_step_m``).
The yaw is held.

Paper: AIRobots (seed), "Path Replanning": Escape moves the vehicle away from an obstacle it is too close
to, then the path is replanned.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from planner.config import PlannerConfig
from planner.types import ClearanceMap, Pose4D


@dataclass(frozen=True, slots=True)
class EscapeResult:
    waypoints: tuple[Pose4D, ...]     # after the start; empty when no escape was found
    distance_m: float = math.nan      # length of the move
    clearance_m: float = math.nan     # clearance from the body at its end
    message: str = ""

    @property
    def ok(self) -> bool:
        return bool(self.waypoints)


def _directions() -> np.ndarray:
    """162 unit vectors: an icosahedron subdivided twice (evenly spread)."""
    t = (1.0 + math.sqrt(5.0)) / 2.0
    v = [(-1, t, 0), (1, t, 0), (-1, -t, 0), (1, -t, 0), (0, -1, t), (0, 1, t), (0, -1, -t), (0, 1, -t),
         (t, 0, -1), (t, 0, 1), (-t, 0, -1), (-t, 0, 1)]
    f = [(0, 11, 5), (0, 5, 1), (0, 1, 7), (0, 7, 10), (0, 10, 11), (1, 5, 9), (5, 11, 4), (11, 10, 2),
         (10, 7, 6), (7, 1, 8), (3, 9, 4), (3, 4, 2), (3, 2, 6), (3, 6, 8), (3, 8, 9), (4, 9, 5), (2, 4, 11),
         (6, 2, 10), (8, 6, 7), (9, 8, 1)]
    verts = [np.array(p, dtype=float) / np.linalg.norm(p) for p in v]
    for _ in range(2):
        cache: dict = {}
        nf = []

        def mid(a: int, b: int, cache: dict = cache) -> int:
            k = (min(a, b), max(a, b))
            if k not in cache:
                m = verts[a] + verts[b]
                verts.append(m / np.linalg.norm(m))
                cache[k] = len(verts) - 1
            return cache[k]
        for a, b, c in f:
            ab, bc, ca = mid(a, b), mid(b, c), mid(c, a)
            nf += [(a, ab, ca), (b, bc, ab), (c, ca, bc), (ab, bc, ca)]
        f = nf
    return np.array(verts)


_DIRS = _directions()


def escape_from(cmap: ClearanceMap, start: Pose4D, config: PlannerConfig, *, max_distance_m: float = 3.0,
                step_m: float | None = None) -> EscapeResult:
    """The shortest move from ``start`` to a pose the planner accepts as a start (see the module docstring)."""
    if not isinstance(start, Pose4D) or not start.is_finite():
        return EscapeResult((), message="start is not a finite Pose4D")
    lo = np.asarray(cmap.bounds_min_ned_m, dtype=float)
    hi = np.asarray(cmap.bounds_max_ned_m, dtype=float)
    p0 = np.array(start.pos_ned_m, dtype=float)
    if not np.all((p0 >= lo) & (p0 <= hi)):
        return EscapeResult((), message="start is outside the map bounds: no escape inside it")
    res = float(cmap.resolution_m)
    step = float(step_m) if step_m is not None else max(0.02, min(0.05, res / 2.0))
    target = config.centre_clearance_m + config.check_step_m + 0.01   # what a start needs, with a margin
    forbid = config.unknown == "forbid"
    c0 = float(cmap.clearance_m(p0[None])[0])
    if c0 >= target and not (forbid and bool(cmap.unknown_mask(p0[None])[0])):
        return EscapeResult((), 0.0, c0 - config.body_radius_m, "the start needs no escape")
    floor = c0 - 1e-6                                  # never closer to an obstacle than now

    def valid_run(pts: np.ndarray) -> tuple[bool, np.ndarray]:
        inside = np.all((pts >= lo - 1e-9) & (pts <= hi + 1e-9), axis=1)
        clr = np.asarray(cmap.clearance_m(np.clip(pts, lo, hi)), dtype=float)
        ok = inside & (clr >= floor)
        if forbid:
            ok &= ~np.asarray(cmap.unknown_mask(np.clip(pts, lo, hi)), dtype=bool)
        return bool(ok.all()), clr

    cands: list[tuple[float, np.ndarray, float]] = []    # (length, polyline incl. start, end clearance)
    # (2) straight lines: every direction at once, sampled every step
    n = int(math.ceil(max_distance_m / step))
    s = np.arange(1, n + 1) * step
    pts = p0[None, None, :] + _DIRS[:, None, :] * s[None, :, None]            # (D, n, 3)
    flat = pts.reshape(-1, 3)
    inside = np.all((flat >= lo) & (flat <= hi), axis=1).reshape(len(_DIRS), n)
    clr = np.asarray(cmap.clearance_m(np.clip(flat, lo, hi)), dtype=float).reshape(len(_DIRS), n)
    good = inside & (clr >= floor)
    if forbid:
        good &= ~np.asarray(cmap.unknown_mask(np.clip(flat, lo, hi)), dtype=bool).reshape(len(_DIRS), n)
    for d in range(len(_DIRS)):
        reach = np.flatnonzero(clr[d] >= target)
        if len(reach) == 0:
            continue
        k = int(reach[0])
        if good[d, :k + 1].all():
            cands.append((float(s[k]), np.stack([p0, pts[d, k]]), float(clr[d, k])))
            # directions are tried all; the shortest is kept below
    # (1) up the gradient
    h = max(res, 0.05)
    poly = [p0]
    p = p0.copy()
    length = 0.0
    c = c0
    while length < max_distance_m and c < target:
        probe = p[None, :] + np.vstack([np.eye(3) * h, -np.eye(3) * h])
        cp = np.asarray(cmap.clearance_m(np.clip(probe, lo, hi)), dtype=float)
        grad = (cp[:3] - cp[3:]) / (2 * h)
        gn = float(np.linalg.norm(grad))
        if gn < 1e-6:
            break                                      # a ridge or a flat spot: no direction to follow
        q = p + grad / gn * step
        if not np.all((q >= lo) & (q <= hi)):
            break
        cq = float(cmap.clearance_m(q[None])[0])
        if cq < c - 1e-9:                             # the estimate points the wrong way here: stop
            break
        p, c = q, cq
        poly.append(p.copy())
        length += step
    if c >= target and len(poly) > 1:
        line = _thin(np.array(poly), cmap, floor, valid_run)
        ok, _ = valid_run(_dense(line, step))
        if ok:
            cands.append((float(np.sum(np.linalg.norm(np.diff(line, axis=0), axis=1))), line, c))
    if not cands:
        return EscapeResult((), message=(f"no move of at most {max_distance_m:.1f} m reaches clearance "
                                         f"{config.min_clearance_m} m from the body without getting closer to an "
                                         f"obstacle{' or entering unknown space' if forbid else ''}"))
    L, line, c_end = min(cands, key=lambda t: t[0])
    wps = tuple(Pose4D(float(q[0]), float(q[1]), float(q[2]), start.yaw_rad) for q in line[1:])
    return EscapeResult(wps, L, c_end - config.body_radius_m,
                        f"{L:.2f} m to clearance {c_end - config.body_radius_m:.2f} m from the body "
                        f"({len(wps)} waypoint{'s' if len(wps) != 1 else ''})")


def _dense(line: np.ndarray, step: float) -> np.ndarray:
    out = [line[:1]]
    for a, b in zip(line[:-1], line[1:]):
        m = max(1, int(math.ceil(np.linalg.norm(b - a) / step)))
        out.append(a + (b - a) * (np.arange(1, m + 1) / m)[:, None])
    return np.concatenate(out)


def _thin(poly: np.ndarray, cmap, floor: float, valid_run) -> np.ndarray:
    """Keep the fewest points whose straight joins stay valid (greedy, from the start)."""
    out = [poly[0]]
    i = 0
    while i < len(poly) - 1:
        j = len(poly) - 1
        while j > i + 1:
            ok, _ = valid_run(_dense(np.stack([poly[i], poly[j]]), 0.05))
            if ok:
                break
            j -= 1
        out.append(poly[j])
        i = j
    return np.array(out)
