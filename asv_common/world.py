"""World files: the plant geometry the simulator flies in and the companion's prior map comes from.

Consumes: a world YAML (schema in docs/DESIGN-notes.md and ../shared/DESIGN.md: ``name``, ``origin``,
``bounds_ned_m``, ``objects`` of type box / cylinder / plane, with ``surface``, ``object`` and ``known``
flags).  Produces: a frozen ``World`` and vectorized geometry queries on it (signed distance to every
object, outward normals), all in local NED metres.  The ground is implicit at z = 0 (NED, z down).

Unknown keys, bad types, non-finite numbers, duplicate names, objects wholly outside the world's bounds
and objects that reach underground are errors naming the file, the line and the field.

Scripted objects (surprises, issue 13): a box or cylinder may be scripted in time.  The script clock is the
simulated vehicle's seconds since its first flight command (the take-off; 0 before it), so that a surprise
happens at the same point of a mission however long the companion took to start:

    appears_at_s: T          absent before T (a pop-up), present from then on
    velocity_ned_m_s: [n, e, d], moves_at_s: T0 (default appears_at_s), moves_for_s: D
                             rests at center_ned_m until T0, moves at that velocity for D s, then rests
    path: [{t_s: T1, center_ned_m: [...]}, ...]
                             moves linearly from center_ned_m (its place at time 0) to each waypoint in turn,
                             reaching it at its t_s (increasing; repeat a place to wait), then rests at the last
    falls_at_s: T            drops from center_ned_m under gravity at T until it rests on the ground

At most one of velocity_ned_m_s / path / falls_at_s.  Every place the object passes must be inside the bounds
(not wholly outside them) and above the ground, like a static object.  A scripted object is unknown to the
prior map by definition: ``known`` defaults to false for it and ``known: true`` is an error.  Planes cannot
be scripted.  ``World.at(t_s)`` is the world at one instant (what the sim's contact model and camera use).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Iterable

import numpy as np

from asv_common.yamlio import ConfigError, Fields, load_yaml, load_yaml_text

OBJECT_TYPES = ("box", "cylinder", "plane")


@dataclass(frozen=True, slots=True)
class GeoOrigin:
    """Where local NED (0, 0, 0) is on the Earth (WGS84, AMSL altitude)."""

    lat_deg: float
    lon_deg: float
    alt_m: float


@dataclass(frozen=True, slots=True)
class WorldObject:
    """One piece of plant geometry, local NED metres.

    box: ``center_ned_m``, ``size_m`` (extent along its own x, y, z), ``yaw_rad`` about NED down.
    cylinder: vertical, ``center_ned_m`` (centre of the cylinder), ``radius_m``, ``height_m``.
    plane: ``center_ned_m`` is a point on it, ``normal_ned`` its unit normal (the free side).
    """

    name: str
    type: str
    center_ned_m: tuple[float, float, float]
    size_m: tuple[float, float, float] = (0.0, 0.0, 0.0)
    yaw_rad: float = 0.0
    radius_m: float = 0.0
    height_m: float = 0.0
    normal_ned: tuple[float, float, float] = (0.0, 0.0, -1.0)
    surface: bool = False
    object: bool = False
    known: bool = True
    appears_at_s: float = 0.0
    #: scripted motion: (t_s, center_ned_m) waypoints after time 0 (center_ned_m is the place at time 0)
    path: tuple[tuple[float, tuple[float, float, float]], ...] = ()

    @property
    def scripted(self) -> bool:
        """True when the object appears or moves at scripted times."""
        return self.appears_at_s > 0.0 or bool(self.path)

    def center_at(self, t_s: float) -> tuple[float, float, float] | None:
        """Where the object's centre is at vehicle time ``t_s``; None while it has not appeared."""
        if t_s < self.appears_at_s:
            return None
        if not self.path:
            return self.center_ned_m
        t0, c0 = 0.0, self.center_ned_m
        for t1, c1 in self.path:
            if t_s < t1:
                a = (t_s - t0) / (t1 - t0) if t1 > t0 else 1.0
                a = min(1.0, max(0.0, a))
                return (c0[0] + a * (c1[0] - c0[0]), c0[1] + a * (c1[1] - c0[1]), c0[2] + a * (c1[2] - c0[2]))
            t0, c0 = t1, c1
        return c0

    def velocity_at(self, t_s: float) -> tuple[float, float, float]:
        """The object's velocity (m/s, NED) at ``t_s`` (zero for a static one)."""
        if t_s < self.appears_at_s or not self.path:
            return (0.0, 0.0, 0.0)
        t0, c0 = 0.0, self.center_ned_m
        for t1, c1 in self.path:
            if t_s < t1:
                dt = t1 - t0
                return tuple((c1[i] - c0[i]) / dt for i in range(3)) if dt > 0 else (0.0, 0.0, 0.0)  # type: ignore
            t0, c0 = t1, c1
        return (0.0, 0.0, 0.0)

    def at(self, t_s: float) -> "WorldObject | None":
        """This object as it is at vehicle time ``t_s`` (itself when not scripted), None while absent."""
        if not self.scripted:
            return self
        c = self.center_at(t_s)
        if c is None:
            return None
        return self if c == self.center_ned_m else replace(self, center_ned_m=c)

    def places(self) -> list[tuple[float, float, float]]:
        """Every centre the object passes through at a waypoint (its motion is linear between them)."""
        return [self.center_ned_m] + [c for _, c in self.path]

    def signed_distance_m(self, points_ned_m: np.ndarray) -> np.ndarray:
        """Signed distance (m) from each of the (N, 3) points to this object: negative inside."""
        p = np.asarray(points_ned_m, dtype=float).reshape(-1, 3) - np.asarray(self.center_ned_m)
        if self.type == "box":
            c, s = math.cos(self.yaw_rad), math.sin(self.yaw_rad)
            # into the box frame: rotate by -yaw about z
            local = np.stack([c * p[:, 0] + s * p[:, 1], -s * p[:, 0] + c * p[:, 1], p[:, 2]], axis=1)
            q = np.abs(local) - np.asarray(self.size_m) / 2.0
            outside = np.linalg.norm(np.maximum(q, 0.0), axis=1)
            inside = np.minimum(np.max(q, axis=1), 0.0)
            return outside + inside
        if self.type == "cylinder":
            dr = np.hypot(p[:, 0], p[:, 1]) - self.radius_m
            dz = np.abs(p[:, 2]) - self.height_m / 2.0
            q = np.stack([dr, dz], axis=1)
            return np.linalg.norm(np.maximum(q, 0.0), axis=1) + np.minimum(np.max(q, axis=1), 0.0)
        # plane
        return p @ np.asarray(self.normal_ned)

    def aabb_ned_m(self) -> tuple[np.ndarray, np.ndarray]:
        """Axis-aligned bounds (min, max) of the object; planes are unbounded (+-inf)."""
        c = np.asarray(self.center_ned_m)
        if self.type == "box":
            hx, hy, hz = np.asarray(self.size_m) / 2.0
            cy, sy = abs(math.cos(self.yaw_rad)), abs(math.sin(self.yaw_rad))
            h = np.array([cy * hx + sy * hy, sy * hx + cy * hy, hz])
            return c - h, c + h
        if self.type == "cylinder":
            h = np.array([self.radius_m, self.radius_m, self.height_m / 2.0])
            return c - h, c + h
        return np.full(3, -np.inf), np.full(3, np.inf)


@dataclass(frozen=True, slots=True)
class World:
    name: str
    origin: GeoOrigin
    bounds_min_ned_m: tuple[float, float, float]
    bounds_max_ned_m: tuple[float, float, float]
    objects: tuple[WorldObject, ...] = field(default_factory=tuple)
    source: str = ""

    def object(self, name: str) -> WorldObject:
        for o in self.objects:
            if o.name == name:
                return o
        raise KeyError(f"world {self.name!r} has no object named {name!r}")

    def names(self) -> set[str]:
        return {o.name for o in self.objects}

    def known_only(self) -> "World":
        """The prior map handed to the companion: objects with ``known: true`` (never a scripted one)."""
        return replace(self, objects=tuple(o for o in self.objects if o.known and not o.scripted))

    @property
    def scripted(self) -> bool:
        """True when some object appears or moves at scripted times (``at`` then differs from time to time)."""
        return any(o.scripted for o in self.objects)

    def at(self, t_s: float) -> "World":
        """The world at vehicle time ``t_s``: scripted objects where they are then, absent ones left out."""
        if not self.scripted:
            return self
        objs = tuple(x for x in (o.at(t_s) for o in self.objects) if x is not None)
        return replace(self, objects=objs)

    def without(self, names: Iterable[str]) -> "World":
        drop = set(names)
        return replace(self, objects=tuple(o for o in self.objects if o.name not in drop))

    def signed_distance_m(self, points_ned_m: np.ndarray, include_ground: bool = True) -> np.ndarray:
        """Distance (m) from each point to the nearest object (and the ground at z = 0); < 0 inside."""
        p = np.asarray(points_ned_m, dtype=float).reshape(-1, 3)
        d = -p[:, 2] if include_ground else np.full(len(p), np.inf)  # NED: ground at z = 0, up is -z
        for o in self.objects:
            d = np.minimum(d, o.signed_distance_m(p))
        return d

    def nearest_object(self, point_ned_m) -> tuple[WorldObject | None, float]:
        p = np.asarray(point_ned_m, dtype=float).reshape(1, 3)
        best, best_d = None, -float(p[0, 2])
        for o in self.objects:
            d = float(o.signed_distance_m(p)[0])
            if d < best_d:
                best, best_d = o, d
        return best, best_d

    def normal_at(self, point_ned_m, eps_m: float = 1e-3) -> np.ndarray:
        """Outward unit normal of the nearest surface at a point (finite differences of the SDF)."""
        p = np.asarray(point_ned_m, dtype=float).reshape(3)
        offs = np.eye(3) * eps_m
        pts = np.concatenate([p + offs, p - offs])
        d = self.signed_distance_m(pts)
        g = (d[:3] - d[3:]) / (2 * eps_m)
        n = np.linalg.norm(g)
        return g / n if n > 0 else np.array([0.0, 0.0, -1.0])

    def in_bounds(self, points_ned_m: np.ndarray) -> np.ndarray:
        p = np.asarray(points_ned_m, dtype=float).reshape(-1, 3)
        return np.all((p >= self.bounds_min_ned_m) & (p <= self.bounds_max_ned_m), axis=1)


def _parse_object(item, source: str, idx: int) -> WorldObject:
    f = Fields(item, source, f"objects[{idx}]")
    name = f.str("name")
    typ = f.str("type", choices=OBJECT_TYPES)
    kw: dict = dict(name=name, type=typ)
    if typ == "box":
        kw["center_ned_m"] = f.vec("center_ned_m", 3)
        kw["size_m"] = f.vec("size_m", 3, min=0.0, exclusive_min=True)
        kw["yaw_rad"] = f.float("yaw_rad", 0.0)
    elif typ == "cylinder":
        kw["center_ned_m"] = f.vec("center_ned_m", 3)
        kw["radius_m"] = f.float("radius_m", min=0.0, exclusive_min=True)
        kw["height_m"] = f.float("height_m", min=0.0, exclusive_min=True)
    else:
        kw["center_ned_m"] = f.vec("point_ned_m", 3)
        n = np.asarray(f.vec("normal_ned", 3))
        norm = float(np.linalg.norm(n))
        if norm < 1e-9:
            raise f.error("normal_ned", "normal must not be zero")
        kw["normal_ned"] = tuple(float(x) for x in n / norm)
    kw["surface"] = f.bool("surface", False)
    kw["object"] = f.bool("object", False)
    script = [k for k in SCRIPT_KEYS if f.has(k)]
    if script and typ == "plane":
        raise f.error(script[0], "a plane cannot be scripted (only a box or a cylinder appears or moves)")
    if script:
        _parse_script(f, kw)
        if f.has("known") and f.bool("known"):
            raise f.error("known", "a scripted object (appears_at_s / velocity_ned_m_s / path / falls_at_s) is "
                                   "unknown to the prior map by definition: set known: false or leave it out")
        kw["known"] = False
    else:
        kw["known"] = f.bool("known", True)
    f.done()
    return WorldObject(**kw)


#: The world-file keys that script an object in time.
SCRIPT_KEYS = ("appears_at_s", "velocity_ned_m_s", "moves_at_s", "moves_for_s", "path", "falls_at_s")
GRAVITY_M_S2 = 9.80665
FALL_STEP_S = 0.05          # a fall is sampled as waypoints this far apart (linear between them)


def _parse_script(f: Fields, kw: dict) -> None:
    """appears_at_s and at most one motion (velocity / path / falls_at_s) into ``appears_at_s`` and ``path``."""
    appears = f.float("appears_at_s", 0.0, min=0.0, max=1e6)
    kw["appears_at_s"] = appears
    motions = [k for k in ("velocity_ned_m_s", "path", "falls_at_s") if f.has(k)]
    if len(motions) > 1:
        raise f.error(motions[1], f"an object moves one way only: {motions[0]} and {motions[1]} both given")
    for k in ("moves_at_s", "moves_for_s"):
        if f.has(k) and motions != ["velocity_ned_m_s"]:
            raise f.error(k, f"{k} belongs with velocity_ned_m_s")
    c = kw["center_ned_m"]
    path: list[tuple[float, tuple[float, float, float]]] = []
    if motions == ["velocity_ned_m_s"]:
        v = f.vec("velocity_ned_m_s", 3)
        t0 = f.float("moves_at_s", appears, min=0.0, max=1e6)
        if not f.has("moves_for_s"):
            raise f.error("velocity_ned_m_s", "a moving object needs moves_for_s (how long it moves, s), "
                                              "or it would leave the world")
        dur = f.float("moves_for_s", min=0.0, max=1e6, exclusive_min=True)
        if t0 > 0:
            path.append((t0, c))
        path.append((t0 + dur, (c[0] + v[0] * dur, c[1] + v[1] * dur, c[2] + v[2] * dur)))
    elif motions == ["path"]:
        items = f.list("path")
        if not items:
            raise f.error("path", "a path needs at least one waypoint ({t_s, center_ned_m})")
        last = 0.0
        for j, item in enumerate(items):
            w = Fields(item, f.source, f"{f.path}.path[{j}]")
            t = w.float("t_s", min=0.0, max=1e6)
            if t <= last:
                raise w.error("t_s", f"waypoint times must increase from 0 ({t:g} s after {last:g} s)")
            path.append((t, w.vec("center_ned_m", 3)))
            w.done()
            last = t
    elif motions == ["falls_at_s"]:
        t0 = f.float("falls_at_s", min=0.0, max=1e6)
        half_h = kw["size_m"][2] / 2.0 if kw["type"] == "box" else kw["height_m"] / 2.0
        drop = -(c[2] + half_h)                       # from its bottom to the ground (NED: z = 0)
        if drop > 0:
            t_fall = math.sqrt(2.0 * drop / GRAVITY_M_S2)
            n = max(2, math.ceil(t_fall / FALL_STEP_S))
            if t0 > 0:
                path.append((t0, c))
            for i in range(1, n + 1):
                tau = t_fall * i / n
                path.append((t0 + tau, (c[0], c[1], min(c[2] + 0.5 * GRAVITY_M_S2 * tau * tau, -half_h))))
    kw["path"] = tuple(path)


#: Slack on the placement checks (m): values computed from decimal YAML numbers.
PLACEMENT_TOLERANCE_M = 1e-6


def _check_placement(obj: WorldObject, bmin, bmax, f: Fields) -> None:
    """An object must reach into the world's bounds and must not reach below the ground (z = 0).

    An object may stick out of the bounds (a wall that continues past the plant's fence); one that
    lies wholly outside them, or any part of which is underground, is a mistake in the file.
    """
    key = "point_ned_m" if obj.type == "plane" else "center_ned_m"
    if obj.type == "plane":
        lo = hi = np.asarray(obj.center_ned_m, dtype=float)
    else:
        lo, hi = obj.aabb_ned_m()
    tol = PLACEMENT_TOLERANCE_M
    if hi[2] > tol:
        raise f.error(key, f"object {obj.name!r} reaches {hi[2]:g} m below the ground "
                           "(NED: z = 0 is the ground, z > 0 is underground)")
    if np.any(hi < np.asarray(bmin) - tol) or np.any(lo > np.asarray(bmax) + tol):
        raise f.error(key, f"object {obj.name!r} (from {[round(float(v), 3) for v in lo]} to "
                           f"{[round(float(v), 3) for v in hi]}) lies wholly outside bounds_ned_m "
                           f"(min {list(bmin)}, max {list(bmax)})")


def _check_script_placement(obj: WorldObject, item, bmin, bmax, source: str, idx: int) -> None:
    """Every place a scripted object passes through (its waypoints) must be placed as a static object."""
    f = Fields(item, source, f"objects[{idx}]")
    for j, (t, c) in enumerate(obj.path):
        if "path" in item:
            where, key = Fields(item["path"][j], source, f"objects[{idx}].path[{j}]"), "center_ned_m"
        else:
            where, key = f, "velocity_ned_m_s" if "velocity_ned_m_s" in item else "falls_at_s"
        try:
            _check_placement(replace(obj, center_ned_m=c), bmin, bmax, where)
        except ConfigError as exc:
            raise where.error(key, f"at t = {t:g} s: {exc.problem}") from None


def parse_world(data, source: str = "<world>") -> World:
    f = Fields(data, source)
    name = f.str("name")
    o = f.sub("origin")
    origin = GeoOrigin(o.float("lat_deg", min=-90, max=90), o.float("lon_deg", min=-180, max=180),
                       o.float("alt_m", min=-500, max=9000))
    o.done()
    b = f.sub("bounds_ned_m")
    bmin, bmax = b.vec("min", 3), b.vec("max", 3)
    if any(lo >= hi for lo, hi in zip(bmin, bmax)):
        raise b.error("max", f"every max must exceed its min (min {list(bmin)}, max {list(bmax)})")
    b.done()
    objects = []
    seen: set[str] = set()
    for i, item in enumerate(f.list("objects", [])):
        obj = _parse_object(item, source, i)
        if obj.name in seen:
            raise Fields(item, source, f"objects[{i}]").error("name", f"duplicate object name {obj.name!r}")
        _check_placement(obj, bmin, bmax, Fields(item, source, f"objects[{i}]"))
        _check_script_placement(obj, item, bmin, bmax, source, i)
        seen.add(obj.name)
        objects.append(obj)
    f.done()
    return World(name, origin, bmin, bmax, tuple(objects), source)


def load_world(path: str | Path) -> World:
    """Load and validate a world file; raises ``ConfigError`` naming the file, line and field."""
    return parse_world(load_yaml(path), str(path))


def load_world_text(text: str, source: str = "<world>") -> World:
    return parse_world(load_yaml_text(text, source), source)


def ned_to_geodetic(origin: GeoOrigin, north_m: float, east_m: float, down_m: float) -> tuple[float, float, float]:
    """Local NED → (lat_deg, lon_deg, alt_m AMSL), flat-earth about the origin (fine within a plant)."""
    r_earth = 6378137.0
    lat = origin.lat_deg + math.degrees(north_m / r_earth)
    lon = origin.lon_deg + math.degrees(east_m / (r_earth * math.cos(math.radians(origin.lat_deg))))
    return lat, lon, origin.alt_m - down_m


def geodetic_to_ned(origin: GeoOrigin, lat_deg: float, lon_deg: float, alt_m: float) -> tuple[float, float, float]:
    r_earth = 6378137.0
    north = math.radians(lat_deg - origin.lat_deg) * r_earth
    east = math.radians(lon_deg - origin.lon_deg) * r_earth * math.cos(math.radians(origin.lat_deg))
    return north, east, origin.alt_m - alt_m


__all__ = ["ConfigError", "GeoOrigin", "World", "WorldObject", "load_world", "load_world_text",
           "parse_world", "ned_to_geodetic", "geodetic_to_ned"]
