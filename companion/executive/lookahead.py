"""Look where you go: the stereo camera faces the direction of travel on legs into space not seen free.

What it is for: the vehicle never enters space that has not been observed free within its stopping distance
(issue 13).  The camera looks along the body's x axis, so a leg flown sideways or backwards into unseen space is
flown blind.  This pure function rewrites a planned path's yaws: on every leg that crosses unknown space (the
map's ``unknown_mask``, sampled along the leg), the vehicle first turns on the spot to face the leg when the turn
is large (it looks before it moves), flies the leg facing it, and turns to the goal's yaw only at the end.  Legs
through space already seen free keep the planner's yaws.  The path monitor and the planner's braking horizon
treat what is still unknown as an obstacle; this keeps the camera on the way ahead so that little is.

Consumes: the start pose, the planned waypoints ``(north, east, down, yaw)``, ``unknown_fn(points) -> bool[]``.
Produces: the new waypoint list (positions unchanged; turn-in-place waypoints added where needed).
"""

from __future__ import annotations

import math
from typing import Callable, Sequence

import numpy as np


def _wrap(a: float) -> float:
    return math.remainder(a, 2 * math.pi)


def look_where_you_go(start_ned_m, start_yaw_rad: float, path: Sequence[Sequence[float]],
                      unknown_fn: Callable[[np.ndarray], np.ndarray], *, min_leg_m: float = 1.0,
                      sample_m: float = 0.25, turn_first_rad: float = math.radians(30)) -> list[tuple]:
    out: list[tuple] = []
    a = np.asarray(start_ned_m, dtype=float)[:3]
    yaw = float(start_yaw_rad)
    n = len(path)
    for i, q in enumerate(path):
        b = np.asarray(q[:3], dtype=float)
        want = float(q[3]) if len(q) > 3 and q[3] is not None and math.isfinite(q[3]) else yaw
        d = b - a
        horiz = float(math.hypot(d[0], d[1]))
        blind = False
        if horiz >= min_leg_m:
            k = max(2, int(math.ceil(float(np.linalg.norm(d)) / sample_m)) + 1)
            pts = a[None, :] + np.linspace(0.0, 1.0, k)[1:, None] * d[None, :]
            blind = bool(np.any(np.asarray(unknown_fn(pts), dtype=bool)))
        if blind:
            heading = math.atan2(d[1], d[0])
            if abs(_wrap(heading - yaw)) > turn_first_rad:
                out.append((float(a[0]), float(a[1]), float(a[2]), heading))      # turn to look first
            last = i == n - 1
            out.append((float(b[0]), float(b[1]), float(b[2]), heading))
            yaw = heading
            if last and abs(_wrap(want - heading)) > 1e-3:
                out.append((float(b[0]), float(b[1]), float(b[2]), want))         # then face the goal's way
                yaw = want
        else:
            out.append((float(b[0]), float(b[1]), float(b[2]), want))
            yaw = want
        a = b
    return out


__all__ = ["look_where_you_go"]
