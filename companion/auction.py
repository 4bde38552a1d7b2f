"""Sharing a fleet mission's tasks among vehicles: a sequential single-item auction with distance bids.

What it is for: a fleet mission is a set of inspection tasks over one world, not one vehicle's list.  Each round,
every vehicle bids for every task still unassigned the length of its whole route with the task added at the end
(from its position through the places of the tasks it already has; straight lines); the lowest bid over all
pairs wins, the task goes to that vehicle, and the next round starts — the sequential single-item auction with
MiniMax bids of Lagoudakis, Koenig, Tovey et al. ("Auction-based multi-robot routing", RSS 2005): it keeps the
longest route short, so the work is shared rather than chained onto the nearest vehicle (MiniSum bids, the
extra distance alone, would give one vehicle everything on its way).  When a vehicle fails or lands, its tasks
not done are auctioned again among the others (``reassign``).  Pure and deterministic (ties: the vehicle and the
task that sort first).

Consumes: task places (``task_place``: a task's position in local NED from its own fields and the world's
objects), the vehicles' positions.  Produces: ``{vehicle_id: [task index, ...]}`` in flying order.
"""

from __future__ import annotations

import math
from typing import Sequence

from companion.deconflict import priority_key

Point = tuple[float, float, float]


def task_place(task: dict, world=None) -> Point | None:
    """Where a task is flown (local NED, m): ``pos``; an Inspect's first viewpoint; else the centre of the world
    object it names (``target``, ``surface``, ``object``, ``center``).  None for tasks without a place."""
    pos = task.get("pos")
    if isinstance(pos, (list, tuple)) and len(pos) == 3:
        return tuple(float(x) for x in pos)
    vps = task.get("viewpoints")
    if isinstance(vps, (list, tuple)) and vps and isinstance(vps[0], (list, tuple)) and len(vps[0]) == 3:
        return tuple(float(x) for x in vps[0])
    if world is not None:
        for key in ("target", "surface", "object", "center"):
            name = task.get(key)
            if isinstance(name, str):
                for obj in world.objects:
                    if obj.name == name and getattr(obj, "center_ned_m", None) is not None:
                        return tuple(float(x) for x in obj.center_ned_m)
    return None


def route_length(start: Point, places: Sequence[Point]) -> float:
    """From ``start`` through ``places`` in order, straight lines (m)."""
    total, here = 0.0, tuple(start)
    for p in places:
        total += math.dist(here, p)
        here = p
    return total


def auction(places: Sequence[Point], vehicles: dict[str, Point], *,
            already: dict[str, list[int]] | None = None, tasks: Sequence[int] | None = None) -> dict[str, list[int]]:
    """Assign the task indices ``tasks`` (default: all of ``places``) to ``vehicles`` (id -> where each starts);
    ``already``: what each vehicle keeps flying first (its bids start from the last of those)."""
    if not vehicles:
        raise ValueError("an auction needs at least one vehicle")
    out = {v: list((already or {}).get(v, [])) for v in vehicles}
    tail = {v: (places[out[v][-1]] if out[v] else tuple(vehicles[v])) for v in vehicles}
    length = {v: route_length(vehicles[v], [places[t] for t in out[v]]) for v in vehicles}
    left = sorted(range(len(places)) if tasks is None else set(tasks))
    order = sorted(vehicles, key=priority_key)
    while left:
        best = None
        for v in order:
            for t in left:
                bid = length[v] + math.dist(tail[v], places[t])
                if best is None or bid < best[0] - 1e-12:
                    best = (bid, v, t)
        _, v, t = best
        out[v].append(t)
        length[v] = best[0]
        tail[v] = places[t]
        left.remove(t)
    return out


def reassign(assignment: dict[str, list[int]], done: set[int], lost: str, positions: dict[str, Point],
             places: Sequence[Point]) -> dict[str, list[int]]:
    """Vehicle ``lost`` failed or landed: its tasks not in ``done`` are auctioned among the others (each keeps the
    tasks it has not done yet, first); ``positions``: where the others are now.  ``ValueError`` if nobody is
    left."""
    others = {v: p for v, p in positions.items() if v != lost}
    if not others:
        raise ValueError(f"no vehicle left to take {lost}'s tasks")
    orphans = [t for t in assignment.get(lost, []) if t not in done]
    keep = {v: [t for t in assignment.get(v, []) if t not in done] for v in others}
    return auction(places, others, already=keep, tasks=orphans)


__all__ = ["auction", "reassign", "route_length", "task_place"]
