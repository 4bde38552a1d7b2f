"""Mission files: tasks over named world objects, surfaces and poses, a geofence and per-task constraints.

What it is for: a user writes a mission (``configs/missions/*.yaml``) or uploads one over zenoh
(``asv/<id>/cmd/mission``); it is validated completely before anything flies, and becomes the
executive's goals.  Schema::

    name: plant_inspection
    world: ../worlds/plant.yaml          # relative to this file (``--world`` overrides it)
    geofence: {min_ned_m: [..], max_ned_m: [..]}   # optional; default and limit: the world's bounds
    on_failure: land                     # land | hold | continue (after a required task fails)
    constraints: {max_speed_m_s: 0.5, min_clearance_m: 1.0, profile: cont1, timeout_s: 300}
    poses: {home_hover: [0, 0, -3]}      # named poses [n, e, d] or [n, e, d, yaw_rad]
    tasks:
      - {task: TakeOff, alt_m: 3}
      - {task: Inspect, object: valve_panel, viewpoints: [[17, 4, -2], [17, 2.5, -2.5]], label: panel,
         constraints: {profile: cont2}}

Consumes: the YAML (through ``asv_common.yamlio``: every error is ``file:line: field: problem``), the plan
library (task names and parameter types) and the world (``asv_common.world``).  Produces: a ``Mission``.
Rejected: unknown keys or tasks, a task whose plans are all unavailable (Dock, UnDock, Manipulate for
now), missing or wrong-typed arguments, names that are not world objects of the right kind, poses
outside the geofence or inside a known object, a geofence outside the world, nonsense constraints.
"""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np

from companion.executive.types import Mission, MissionTask, PlanLibrary
from asv_common.resources import config_path
from asv_common.world import World, load_world
from asv_common.yamlio import ConfigError, Fields, load_yaml, load_yaml_text

CONSTRAINT_KEYS = {
    "max_speed_m_s": "upper bound on speed for this task, m/s",
    "min_clearance_m": "minimum distance from obstacles for planned paths, m",
    "profile": "controller profile name (configs/profiles.yaml), e.g. cont1",
    "timeout_s": "the task fails when not done within this time, s",
    "planner_timeout_s": "time budget of each path-planning call, s",
}
ON_FAILURE = ("land", "hold", "continue")


def _constraints(f: Fields, profiles: tuple[str, ...] | None) -> dict:
    out: dict = {}
    for k in list(f.data):
        if k not in CONSTRAINT_KEYS:
            raise f.error(k, f"unknown constraint (constraints: {sorted(CONSTRAINT_KEYS)})")
    if f.has("max_speed_m_s"):
        out["max_speed_m_s"] = f.float("max_speed_m_s", min=0.0, max=20.0, exclusive_min=True)
    if f.has("min_clearance_m"):
        out["min_clearance_m"] = f.float("min_clearance_m", min=0.0, max=10.0)
    if f.has("profile"):
        out["profile"] = f.str("profile", choices=profiles) if profiles else f.str("profile")
    if f.has("timeout_s"):
        out["timeout_s"] = f.float("timeout_s", min=0.0, exclusive_min=True)
    if f.has("planner_timeout_s"):
        out["planner_timeout_s"] = f.float("planner_timeout_s", min=0.0, max=60.0, exclusive_min=True)
    f.done()
    return out


class _Ctx:
    def __init__(self, world: World, poses: dict, fence_min, fence_max):
        self.world, self.poses = world, poses
        self.fence_min, self.fence_max = np.asarray(fence_min), np.asarray(fence_max)


def _finite(v) -> bool:
    return isinstance(v, (int, float)) and not isinstance(v, bool) and math.isfinite(v)


def _pose(f: Fields, key: str, value, ctx: _Ctx, label: str | None = None) -> list[float]:
    what = label or key
    if isinstance(value, str):
        if value not in ctx.poses:
            raise f.error(key, f"{what}: unknown pose name {value!r} (poses: {sorted(ctx.poses)})")
        return list(ctx.poses[value])
    if not isinstance(value, (list, tuple)) or len(value) not in (3, 4) or not all(_finite(x) for x in value):
        raise f.error(key, f"{what}: expected a pose [north_m, east_m, down_m] or [.., yaw_rad] "
                           f"or a pose name, got {value!r}")
    p = [float(x) for x in value]
    if len(p) == 4 and abs(p[3]) > 2 * math.pi:
        raise f.error(key, f"{what}: yaw {p[3]:.6g} rad is outside [-2 pi, 2 pi]")
    _inside_fence(f, key, p, ctx, what)
    return p


def _inside_fence(f: Fields, key: str, p, ctx: _Ctx, what: str) -> None:
    xyz = np.asarray(p[:3])
    if np.any(xyz < ctx.fence_min) or np.any(xyz > ctx.fence_max):
        raise f.error(key, f"{what}: {list(p[:3])} is outside the geofence "
                           f"(min {ctx.fence_min.tolist()}, max {ctx.fence_max.tolist()})")
    known = ctx.world.known_only()
    obj, d = known.nearest_object(xyz)
    if obj is not None and d < 0.0:
        raise f.error(key, f"{what}: {list(p[:3])} is inside the object {obj.name!r}")
    if xyz[2] > 0.0:
        raise f.error(key, f"{what}: {list(p[:3])} is below the ground (NED down must be <= 0)")


def _object(f: Fields, key: str, value, ctx: _Ctx, kind: str) -> str:
    if not isinstance(value, str):
        raise f.error(key, f"expected the name of a world object, got {value!r}")
    try:
        o = ctx.world.object(value)
    except KeyError:
        raise f.error(key, f"unknown object {value!r} in world {ctx.world.name!r} "
                           f"(objects: {sorted(ctx.world.names())})") from None
    if kind == "surface" and not o.surface:
        raise f.error(key, f"{value!r} is not a surface (world objects with surface: true: "
                           f"{sorted(x.name for x in ctx.world.objects if x.surface)})")
    if kind == "object" and not o.object:
        raise f.error(key, f"{value!r} is not an inspectable object (world objects with object: true: "
                           f"{sorted(x.name for x in ctx.world.objects if x.object)})")
    if not o.known:
        raise f.error(key, f"{value!r} is not in the prior map (known: false): a mission cannot name it")
    return value


def _value(f: Fields, key: str, ptype: str, value, ctx: _Ctx):
    if ptype == "number":
        if not _finite(value):
            raise f.error(key, f"expected a number, got {value!r}")
        return float(value)
    if ptype == "bool":
        if not isinstance(value, bool):
            raise f.error(key, f"expected true or false, got {value!r}")
        return value
    if ptype == "string":
        if not isinstance(value, str) or not value:
            raise f.error(key, f"expected a non-empty string, got {value!r}")
        return value
    if ptype == "pose":
        return _pose(f, key, value, ctx)
    if ptype == "poses":
        if not isinstance(value, list) or not value:
            raise f.error(key, f"expected a non-empty list of poses, got {value!r}")
        return [_pose(f, key, v, ctx, f"{key}[{i}]") for i, v in enumerate(value)]
    if ptype == "interval":
        if (not isinstance(value, (list, tuple)) or len(value) != 2 or not all(_finite(x) for x in value)
                or not 0 < value[0] <= value[1]):
            raise f.error(key, f"expected an interval [lo, hi] with 0 < lo <= hi, got {value!r}")
        return [float(value[0]), float(value[1])]
    if ptype in ("surface", "object"):
        return _object(f, key, value, ctx, ptype)
    # target: an object or a pose
    if isinstance(value, str) and value not in ctx.poses:
        return _object(f, key, value, ctx, "target")
    return _pose(f, key, value, ctx)


def _check_task_geometry(f: Fields, task: str, args: dict, ctx: _Ctx) -> None:
    """Cross-argument checks that a reader would expect before flight."""
    if task == "MoveCircular":
        center = args["center"]
        lo, hi = args["radius_interval_m"]
        if isinstance(center, str):
            o = ctx.world.object(center)
            if o.type == "cylinder":
                body_r = o.radius_m
            else:
                body_r = 0.5 * math.hypot(o.size_m[0], o.size_m[1])
            if lo <= body_r:
                raise f.error("radius_interval_m", f"the smallest radius {lo:g} m does not clear {center!r} "
                                                   f"(its horizontal radius is {body_r:.2f} m)")
            c = np.asarray(o.center_ned_m, dtype=float)
        else:
            c = np.asarray(center[:3], dtype=float)
        down = args.get("down_m")
        if down is not None and not (ctx.fence_min[2] <= down <= min(ctx.fence_max[2], -0.5)):
            raise f.error("down_m", f"circle height {down:g} (NED down) is outside the geofence "
                                    f"or less than 0.5 m above the ground")
        for r in (lo, hi):
            for ang in np.linspace(0, 2 * math.pi, 16, endpoint=False):
                p = [c[0] + r * math.cos(ang), c[1] + r * math.sin(ang), down if down is not None else c[2]]
                if np.any(np.asarray(p[:2]) < ctx.fence_min[:2]) or np.any(np.asarray(p[:2]) > ctx.fence_max[:2]):
                    raise f.error("radius_interval_m", f"a circle of radius {r:g} m about {center!r} leaves "
                                                       f"the geofence")
    if task == "TakeOff" and "alt_m" in args:
        alt = args["alt_m"]
        if not 0.5 <= alt <= -ctx.fence_min[2]:
            raise f.error("alt_m", f"take-off height {alt:g} m must be between 0.5 m and the geofence "
                                   f"ceiling {-ctx.fence_min[2]:g} m")
    if task == "Dock" and args.get("force_n") is not None:
        from companion.supervisor.contact import ContactConfig
        most = ContactConfig().max_force_n
        if not 0 < args["force_n"] <= most:
            raise f.error("force_n", f"force setpoint {args['force_n']:g} N: the vehicle may push at most "
                                     f"{most:g} N (and more than 0)")
    if task in ("WallSlide", "ContactScan"):
        _check_contact_motion(f, task, args, ctx)
    for k in ("standoff_m", "dwell_s", "duration_s", "spacing_m", "turns"):
        if k in args and args[k] is not None and args[k] <= 0:
            raise f.error(k, f"must be positive, got {args[k]:g}")
        if k in args and args[k] is not None and args[k] > UPPER_BOUNDS[k]:
            raise f.error(k, f"{args[k]:.6g} is more than the largest accepted, {UPPER_BOUNDS[k]:g} "
                             f"{UNITS[k]}")


#: the tip's wheels (half track and radius) and a margin: how near a slide may come to a face's edge, m
SLIDE_EDGE_M = 0.15
SLIDE_DIRECTIONS = ("right", "left", "up", "down")


def _face_extent(o, horizontal: bool) -> float:
    """The longest straight slide a surface offers: a box's longest horizontal side or its height, a
    cylinder's height (a horizontal slide leaves a curved surface at once: 0)."""
    if o.type == "box":
        return float(max(o.size_m[0], o.size_m[1]) if horizontal else o.size_m[2])
    if o.type == "cylinder":
        return 0.0 if horizontal else float(o.height_m)
    return 0.0


def _check_contact_motion(f: Fields, task: str, args: dict, ctx: _Ctx) -> None:
    """WallSlide (the surface is the one docked to: ``args['_surface']``, set by the mission's sequence)
    and ContactScan: speeds, forces and distances the contact loop and the surface allow."""
    from companion.supervisor.contact import ContactConfig
    cc = ContactConfig()
    speed = args.get("speed_m_s")
    if speed is not None and not 0 < speed <= cc.max_slide_speed_m_s:
        raise f.error("speed_m_s", f"slide speed {speed:g} m/s: the contact loop slides at most "
                                   f"{cc.max_slide_speed_m_s:g} m/s (and more than 0)")
    if task == "WallSlide":
        direction = args.get("direction") or "right"
        if direction not in SLIDE_DIRECTIONS:
            raise f.error("direction", f"{direction!r} is not one of {list(SLIDE_DIRECTIONS)}")
        dist = args["distance_m"]
        surface = args.get("_surface")
        if surface is None:
            raise f.error("task", "WallSlide needs the vehicle docked: put a Dock task before it (and no UnDock "
                                  "between)")
        o = ctx.world.object(surface)
        horizontal = direction in ("right", "left")
        most = min(cc.max_slide_m, _face_extent(o, horizontal) - 2 * SLIDE_EDGE_M)
        if horizontal and o.type != "box":
            raise f.error("direction", f"a {direction} slide on {surface!r} ({o.type}) would leave its curved "
                                       f"surface at once: only up / down")
        if not 0 < dist <= most:
            raise f.error("distance_m", f"a slide {direction} of {dist:g} m on {surface!r}: the face allows at most "
                                        f"{max(most, 0.0):.2f} m (and more than 0)")
        return
    o = ctx.world.object(args["surface"])
    if o.type != "box":
        raise f.error("surface", f"a contact scan needs a flat (box) surface; {args['surface']!r} is a {o.type}")
    rows = args.get("rows")
    if rows is not None and (rows != int(rows) or not 1 <= rows <= 50):
        raise f.error("rows", f"expected a whole number of rows 1..50, got {rows:g}")
    force = args.get("force_n")
    if force is not None and not 0 < force <= cc.max_force_n:
        raise f.error("force_n", f"force setpoint {force:g} N: the vehicle may push at most {cc.max_force_n:g} N "
                                 f"(and more than 0)")
    length = args.get("length_m")
    most = min(cc.max_slide_m, _face_extent(o, True) - 2 * SLIDE_EDGE_M)
    if length is not None and not 0 < length <= most:
        raise f.error("length_m", f"rows of {length:g} m on {args['surface']!r}: the face allows at most "
                                  f"{most:.2f} m (and more than 0)")
    spacing = args.get("spacing_m") or 1.0
    height = _face_extent(o, False) - 2 * SLIDE_EDGE_M
    if rows is not None and spacing > 0 and (rows - 1) * spacing > height:
        raise f.error("rows", f"{rows:g} rows {spacing:g} m apart span {(rows - 1) * spacing:g} m: "
                              f"the face of {args['surface']!r} is {height:.2f} m high")


#: Largest values a mission may ask for (a task's dwell or hover is minutes, a circle a few turns).
UPPER_BOUNDS = {"standoff_m": 100.0, "dwell_s": 3600.0, "duration_s": 3600.0, "spacing_m": 100.0, "turns": 100.0}
UNITS = {"standoff_m": "m", "dwell_s": "s", "duration_s": "s", "spacing_m": "m", "turns": "turns"}


def parse_mission(data, source: str, library: PlanLibrary, world: World | None = None, *,
                  base_dir: Path | None = None, profiles: tuple[str, ...] | None = None) -> Mission:
    top = Fields(data, source)
    name = top.str("name")
    world_path = ""
    if top.has("world"):
        wp = top.str("world")
        world_path = str((base_dir / wp) if base_dir is not None and not Path(wp).is_absolute() else Path(wp))
        if world is None:
            try:
                world = load_world(world_path)
            except ConfigError as exc:
                raise top.error("world", f"cannot load the world: {exc}") from None
    if world is None:
        raise top.error("world", "missing required field (or pass the world explicitly)")
    wmin, wmax = np.asarray(world.bounds_min_ned_m), np.asarray(world.bounds_max_ned_m)
    fmin, fmax = wmin, wmax
    if top.has("geofence"):
        g = top.sub("geofence")
        fmin, fmax = np.asarray(g.vec("min_ned_m", 3)), np.asarray(g.vec("max_ned_m", 3))
        if np.any(fmin >= fmax):
            raise g.error("max_ned_m", "every max must exceed its min")
        if np.any(fmin < wmin) or np.any(fmax > wmax):
            raise g.error("min_ned_m" if np.any(fmin < wmin) else "max_ned_m",
                          f"the geofence must lie inside the world bounds (min {wmin.tolist()}, max {wmax.tolist()})")
        g.done()
    on_failure = top.str("on_failure", "land", choices=ON_FAILURE)
    defaults = _constraints(top.sub("constraints", {}), profiles)
    ctx = _Ctx(world, {}, fmin, fmax)
    poses: dict = {}
    pf = top.sub("poses", {})
    for pname in list(pf.data):
        poses[pname] = _pose(pf, pname, pf.raw(pname), ctx)
    pf.done()
    ctx.poses = poses
    tasks = []
    items = top.list("tasks")
    if not items:
        raise top.error("tasks", "a mission needs at least one task")
    labels: set[str] = set()
    docked: str | None = None
    for i, item in enumerate(items):
        tf = Fields(item, source, f"tasks[{i}]")
        tname = tf.str("task")
        spec = library.task(tname)
        if spec is None:
            raise tf.error("task", f"unknown task {tname!r} (tasks: {sorted(t.name for t in library.tasks)})")
        ok, why = library.task_available(tname)
        if not ok:
            raise tf.error("task", f"task {tname} is not available yet: {why}")
        label = tf.str("label", f"{i + 1}:{tname}")
        if label in labels:
            raise tf.error("label", f"duplicate label {label!r}")
        labels.add(label)
        required = tf.bool("required", True)
        cons = {**defaults, **_constraints(tf.sub("constraints", {}), profiles)}
        args: dict = {}
        for p in spec.params:
            if not tf.has(p.name) or tf.data[p.name] is None:
                tf.raw(p.name, None)
                if p.required and p.default is None:
                    raise tf.error(p.name, f"missing required argument of {tname} ({p.type}"
                                           f"{': ' + p.doc if p.doc else ''})")
                args[p.name] = p.default
                continue
            args[p.name] = _value(tf, p.name, p.type, tf.raw(p.name), ctx)
        extra = [k for k in tf.data if k not in {p.name for p in spec.params} | {"task", "label", "required",
                                                                                  "constraints"}]
        if extra:
            raise tf.error(extra[0], f"{tname} has no argument {extra[0]!r} "
                                     f"(arguments: {sorted(p.name for p in spec.params)})")
        if tname == "WallSlide":
            args["_surface"] = docked
        _check_task_geometry(tf, tname, args, ctx)
        args.pop("_surface", None)
        # the vehicle's contact state along the sequence: docked to a surface after Dock, free after UnDock
        if tname == "Dock":
            docked = args.get("target")
        elif tname != "WallSlide":
            docked = None
        tasks.append(MissionTask(tname, args, cons, label, required, getattr(item, "line", None)))
    top.done()
    return Mission(name, tuple(tasks), tuple(float(x) for x in fmin), tuple(float(x) for x in fmax),
                   world_path, on_failure, defaults, source)


def load_mission(path: str | Path, library: PlanLibrary, world: World | None = None, *,
                 profiles: tuple[str, ...] | None = None) -> Mission:
    """Load and validate a mission file; ``ConfigError`` names the file, the line and the field."""
    path = Path(path)
    return parse_mission(load_yaml(path), str(path), library, world, base_dir=path.parent, profiles=profiles)


def load_mission_text(text: str, library: PlanLibrary, world: World | None = None, *,
                      source: str = "<mission>", base_dir: Path | None = None,
                      profiles: tuple[str, ...] | None = None) -> Mission:
    return parse_mission(load_yaml_text(text, source), source, library, world, base_dir=base_dir,
                         profiles=profiles)


def mission_to_dict(m: Mission) -> dict:
    return {"name": m.name, "on_failure": m.on_failure, "world": m.world_path,
            "geofence": {"min_ned_m": list(m.geofence_min_ned_m), "max_ned_m": list(m.geofence_max_ned_m)},
            "tasks": [{"task": t.task, "label": t.label, "args": t.args, "constraints": t.constraints,
                       "required": t.required} for t in m.tasks]}


def mission_from_dict(d: dict) -> Mission:
    """Inverse of ``mission_to_dict`` (checkpoints: the mission was validated when it was loaded)."""
    g = d["geofence"]
    return Mission(d["name"], tuple(MissionTask(t["task"], t["args"], t["constraints"], t["label"],
                                                t.get("required", True)) for t in d["tasks"]),
                   tuple(g["min_ned_m"]), tuple(g["max_ned_m"]), d.get("world", ""), d.get("on_failure", "land"))


def default_mission_path() -> Path:
    return config_path("missions", "inspection.yaml")


__all__ = ["CONSTRAINT_KEYS", "default_mission_path", "load_mission", "load_mission_text", "mission_from_dict",
           "mission_to_dict", "parse_mission"]
