"""Task geometry: named world objects → the points, normals and headings motion primitives need.

What it is for: the executor (executor.py) turns the plan library's symbolic arguments (``target:
wall_a``, ``center: tank``, ``face: valve_panel``) into local NED geometry before it asks the path
planner and the Primitive Supervisor to fly: the surface point of an object nearest to the vehicle and
the outward normal of that face (Approach(p, d)), the coverage rows of a surface at a stand-off
(Scan → FlyLinearTo(ps)), the three points of a circle about an object (MoveCircular →
FlyCircular(p1, p2, p3)), the heading that faces an object (Inspect).

Consumes: a ``asv_common.world.World`` (the known part) and positions in local NED metres.  Produces:
plain tuples in local NED metres and radians.  Pure; ``GeometryError`` for names or shapes it cannot use.
"""

from __future__ import annotations

import math

import numpy as np

from asv_common.world import World, WorldObject


class GeometryError(ValueError):
    pass


def _obj(world: World, name: str) -> WorldObject:
    try:
        return world.object(name)
    except KeyError:
        raise GeometryError(f"unknown object {name!r}") from None


def _box_frame(o: WorldObject):
    c, s = math.cos(o.yaw_rad), math.sin(o.yaw_rad)
    rot = np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])   # box frame -> NED
    return rot, np.asarray(o.size_m, dtype=float) / 2.0


def surface_point(world: World, name: str, from_ned_m) -> tuple[np.ndarray, np.ndarray]:
    """(point on the object's surface nearest to ``from_ned_m``, outward unit normal of that face).

    Boxes: the face the point looks at (the largest outside offset along the box axes), horizontal
    normals only for vertical faces; cylinders: the radial normal at that bearing."""
    o = _obj(world, name)
    p = np.asarray(from_ned_m, dtype=float)[:3]
    c = np.asarray(o.center_ned_m, dtype=float)
    if o.type == "box":
        rot, h = _box_frame(o)
        local = rot.T @ (p - c)
        ratio = np.abs(local[:2]) / np.maximum(h[:2], 1e-6)
        axis = int(np.argmax(ratio))                      # vertical faces only (inspection walls)
        n_local = np.zeros(3)
        n_local[axis] = 1.0 if local[axis] >= 0 else -1.0
        q = np.clip(local, -h, h)
        q[axis] = n_local[axis] * h[axis]
        return c + rot @ q, rot @ n_local
    if o.type == "cylinder":
        d = p[:2] - c[:2]
        r = float(np.hypot(*d))
        u = d / r if r > 1e-9 else np.array([1.0, 0.0])
        z = float(np.clip(p[2], c[2] - o.height_m / 2, c[2] + o.height_m / 2))
        return np.array([c[0] + u[0] * o.radius_m, c[1] + u[1] * o.radius_m, z]), np.array([u[0], u[1], 0.0])
    n = np.asarray(o.normal_ned, dtype=float)
    return p - float((p - c) @ n) * n, n


def yaw_facing(from_ned_m, to_ned_m) -> float:
    d = np.asarray(to_ned_m, dtype=float)[:2] - np.asarray(from_ned_m, dtype=float)[:2]
    return float(math.atan2(d[1], d[0])) if np.hypot(*d) > 1e-6 else 0.0


def approach_pose(world: World, name: str, from_ned_m,
                  standoff_m: float) -> tuple[np.ndarray, float, np.ndarray, np.ndarray]:
    """(hover point at ``standoff_m`` off the face, yaw facing it, the wall point, the normal)."""
    if not standoff_m > 0:
        raise GeometryError(f"standoff_m must be > 0, got {standoff_m}")
    wp, n = surface_point(world, name, from_ned_m)
    hover = wp + n * standoff_m
    return hover, yaw_facing(hover, wp), wp, n


def scan_rows(world: World, name: str, from_ned_m, standoff_m: float, spacing_m: float, *,
              margin_m: float = 1.0, min_alt_m: float = 1.5, max_alt_m: float | None = None,
              rows: int | None = None) -> list[tuple[float, float, float, float]]:
    """Lawnmower coverage of the face of box ``name`` seen from ``from_ned_m``: horizontal rows at
    ``standoff_m`` from it, ``spacing_m`` apart vertically, from the row nearest the vehicle's height,
    alternating direction, each pose facing the wall.  Returns (north, east, down, yaw) poses."""
    o = _obj(world, name)
    if o.type != "box":
        raise GeometryError(f"scan coverage is defined for box surfaces; {name!r} is a {o.type}")
    if not (standoff_m > 0 and spacing_m > 0):
        raise GeometryError("standoff_m and spacing_m must be > 0")
    wp, n = surface_point(world, name, from_ned_m)
    rot, h = _box_frame(o)
    c = np.asarray(o.center_ned_m, dtype=float)
    t = np.array([-n[1], n[0], 0.0])                       # horizontal tangent of the face
    half_w = float(np.abs(rot.T @ t) @ h)
    half_w = max(half_w - margin_m, 0.0)
    top_alt = -(c[2] - h[2]) - margin_m                    # top edge (NED up is -down) minus margin
    if max_alt_m is not None:
        top_alt = min(top_alt, max_alt_m)
    bottom_alt = max(-(c[2] + h[2]) + margin_m, min_alt_m)
    if top_alt < bottom_alt:
        top_alt = bottom_alt
    alts = list(np.arange(bottom_alt, top_alt + 1e-6, spacing_m))
    if rows is not None and rows > 0:
        alts = alts[:rows]
    p0 = np.asarray(from_ned_m, dtype=float)[:3]
    if abs(-p0[2] - alts[-1]) < abs(-p0[2] - alts[0]):
        alts = alts[::-1]                                  # start at the row nearest the vehicle
    face_c = c + n * float(np.abs(rot.T @ n) @ h)          # centre of the face
    base = face_c + n * standoff_m
    yaw = yaw_facing(base, face_c)
    # start at the end nearest the vehicle
    s_sign = 1.0 if float((p0 - base) @ t) >= 0 else -1.0
    out = []
    for i, alt in enumerate(alts):
        a, b = (s_sign * half_w, -s_sign * half_w) if i % 2 == 0 else (-s_sign * half_w, s_sign * half_w)
        for s in (a, b):
            q = base + t * s
            out.append((float(q[0]), float(q[1]), float(-alt), yaw))
    return out


def circle_points(center_ned_m, radius_m: float, down_m: float, from_ned_m) -> tuple[tuple, tuple, tuple]:
    """Three points of the horizontal circle, the first the one nearest ``from_ned_m``, counter-clockwise
    seen from above (north → east is clockwise in NED; we go north → west → south)."""
    if not radius_m > 0:
        raise GeometryError(f"radius_m must be > 0, got {radius_m}")
    c = np.asarray(center_ned_m, dtype=float)
    p = np.asarray(from_ned_m, dtype=float)
    a0 = math.atan2(p[1] - c[1], p[0] - c[0]) if np.hypot(p[0] - c[0], p[1] - c[1]) > 1e-6 else 0.0
    pts = []
    for k in range(3):
        a = a0 + k * 2.0 * math.pi / 3.0
        pts.append((float(c[0] + radius_m * math.cos(a)), float(c[1] + radius_m * math.sin(a)), float(down_m)))
    return pts[0], pts[1], pts[2]


def center_of(world: World, target) -> np.ndarray:
    """A world object's centre, or a pose's position."""
    if isinstance(target, str):
        return np.asarray(_obj(world, target).center_ned_m, dtype=float)
    return np.asarray(target, dtype=float)[:3]


def face_point(world: World, target, from_ned_m) -> np.ndarray:
    if isinstance(target, str):
        o = _obj(world, target)
        if o.type == "box" and max(o.size_m) < 2.0:
            return np.asarray(o.center_ned_m, dtype=float)    # small objects: look at their centre
        return surface_point(world, target, from_ned_m)[0]
    return np.asarray(target, dtype=float)[:3]


__all__ = ["GeometryError", "approach_pose", "center_of", "circle_points", "face_point", "scan_rows",
           "surface_point", "yaw_facing"]
