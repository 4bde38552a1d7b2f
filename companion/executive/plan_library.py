"""Plan library loader and validator (``configs/plan_library.yaml``).

What it is for: the seed's "Task Decomposition": each task primitive (TakeOff(C, Pos), Land(C, Pos),
Hover(C, Pos), MoveTo(C, Pos), MoveCircular(C, Pos, I), Scan(C, Srf), Inspect(C, Obj, P), Brake(C),
Approach(C, P), Dock(C, P), UnDock(C), Manipulate(C, Obj, P)) is declared with typed parameters, and
one or more plans say how it decomposes into sub-tasks and motion primitives (FlyLinearTo, FlyCircular,
FlyArc, Brake, Approach, …) that the runtime executes through the path planner and the Primitive
Supervisor.  The C (constraints) of a task is inherited by everything it decomposes into.

Consumes: the YAML file (read with ``asv_common.yamlio`` so every error names ``file:line: field``).
Produces: a ``PlanLibrary``.  Rejected at load: unknown keys, unknown tasks or motion primitives,
missing or unknown arguments, names in expressions that are neither parameters, ``for_each`` variables
nor beliefs, expression syntax outside the safe language (expr.py), tasks without plans, and cycles in
the decomposition (a task that, through its plans, achieves itself).

Plans that use a motion primitive that is not implemented yet (Manipulate) are
loaded but marked unavailable, with the reason; a mission that needs such a task is refused by the
mission validator.
"""

from __future__ import annotations

from pathlib import Path

from companion.executive.beliefs import BELIEFS
from companion.executive.expr import ExprError, parse_expr
from companion.executive.types import ParamSpec, Plan, PlanLibrary, PrimitiveSpec, Reaction, Step, TaskSpec
from asv_common.resources import config_path
from asv_common.yamlio import ConfigError, Fields, excerpt, load_yaml, load_yaml_text

PARAM_TYPES = ("number", "bool", "string", "pose", "poses", "interval", "surface", "object", "target")

# Motion primitives the runtime (runtime.py) executes.  Geometry (object names → points, normals,
# coverage patterns) is resolved there, through the world model and the path planner.
PRIMITIVES: dict[str, PrimitiveSpec] = {p.name: p for p in (
    PrimitiveSpec("TakeOff", ("alt_m",), (), doc="arm, take off and hover at alt_m above home"),
    PrimitiveSpec("Land", (), (), doc="land from the current position"),
    PrimitiveSpec("FlyLinearTo", ("to",), ("yaw_rad", "face"),
                  doc="plan a path (Refine_RRT) from the current pose to `to` and fly it as linear segments"),
    PrimitiveSpec("FlyCircular", ("center", "radius_m"), ("down_m", "turns", "face_center"),
                  doc="fly the circle of radius_m about `center` (a world object or a point)"),
    PrimitiveSpec("FlyArc", ("center", "radius_m", "from_rad", "to_rad"), ("down_m",),
                  doc="fly the arc of the circle about `center` between two bearings"),
    PrimitiveSpec("ScanPass", ("surface", "standoff_m"), ("spacing_m", "rows", "margin_m"),
                  doc="FlyLinearTo through the coverage waypoints of a surface (lawnmower at a stand-off, facing it)"),
    PrimitiveSpec("Approach", ("target", "standoff_m"), (),
                  doc="approach the surface of `target` and hover at standoff_m from it, facing it"),
    PrimitiveSpec("Hover", ("duration_s",), ("face",), doc="hold the current position for duration_s"),
    PrimitiveSpec("Brake", (), (), doc="hard brake to a stop within the active profile's limits"),
    PrimitiveSpec("Docking", ("target",), ("force_n", "dwell_s"),
                  doc="close in on the surface of `target` along its normal below the contact speed, detect the "
                      "contact from the force sensor and regulate the normal force force_n for dwell_s (it stays "
                      "docked, regulating, until UnDocking)"),
    PrimitiveSpec("UnDocking", (), (), doc="ramp the contact force down and retreat to the stand-off"),
    PrimitiveSpec("WallSlide", ("distance_m",), ("direction", "speed_m_s"),
                  doc="while docked: slide the probe's tip distance_m along the surface (right, left, up or down "
                      "as the vehicle faces it) at speed_m_s, the normal force still regulated; it stays docked"),
    PrimitiveSpec("ContactScanPass", ("surface", "length_m"), ("rows", "spacing_m", "force_n", "dwell_s", "speed_m_s"),
                  doc="contact-scan a box surface: rows of length_m, spacing_m apart, each docked, slid and undocked"),
    PrimitiveSpec("Manipulate", ("object",), ("action",), available=False,
                  doc="manipulate an object in contact (contact issue)"),
)}

STEP_KINDS = ("do", "achieve", "check", "believe", "wait")


def _expr(f: Fields, key: str, value, known: set[str]):
    try:
        e = parse_expr(value)
    except ExprError as exc:
        raise f.error(key, str(exc)) from None
    unknown = sorted(n for n in e.names if n not in known and n.split(".")[0] not in known)
    if unknown:
        raise f.error(key, f"unknown name(s) {unknown} in {e.source!r}: not a parameter, a for_each "
                           f"variable or a belief (beliefs: {sorted(BELIEFS)})")
    return e


def _parse_task(name: str, data, source: str, line: int | None) -> TaskSpec:
    f = Fields(data if data is not None else {}, source, f"tasks.{name}", line=line)
    doc = f.str("doc", "")
    params = []
    pf = f.sub("params", {})
    for pname in list(pf.data):
        p = pf.sub(pname)
        ptype = p.str("type", choices=PARAM_TYPES)
        has_default = p.has("default")
        default = p.raw("default", None)
        required = p.bool("required", not has_default)
        params.append(ParamSpec(pname, ptype, required, default, p.str("doc", "")))
        p.done()
        pf._read.add(pname)
    f.done()
    return TaskSpec(name, tuple(params), doc, line)


def _parse_step(item, source: str, path: str, task: TaskSpec, tasks: dict[str, TaskSpec],
                known: set[str]) -> Step:
    f = Fields(item, source, path)
    kinds = [k for k in STEP_KINDS if f.has(k)]
    if len(kinds) != 1:
        raise f.error(kinds[1] if len(kinds) > 1 else "do",
                      f"a step needs exactly one of {list(STEP_KINDS)}" + (f", got {kinds}" if kinds else ""))
    kind = kinds[0]
    optional = f.bool("optional", False)
    line = getattr(item, "line", None)
    if kind in ("check", "wait"):
        e = _expr(f, kind, f.raw(kind), known)
        f.done()
        return Step(kind, expr=e, optional=optional, line=line)
    if kind == "believe":
        bf = f.sub("believe")
        args = []
        for bname in list(bf.data):
            if bname not in BELIEFS:
                raise bf.error(bname, f"unknown belief {bname!r} (beliefs: {sorted(BELIEFS)})")
            args.append((bname, _expr(bf, bname, bf.raw(bname), known)))
        bf.done()
        f.done()
        return Step(kind, args=tuple(args), optional=optional, line=line)
    target = f.str(kind)
    af = f.sub("args", {})
    args = []
    if kind == "do":
        spec = PRIMITIVES.get(target)
        if spec is None:
            raise f.error("do", f"unknown motion primitive {target!r} (known: {sorted(PRIMITIVES)})")
        allowed, required = set(spec.required) | set(spec.optional), set(spec.required)
    else:
        t = tasks.get(target)
        if t is None:
            raise f.error("achieve", f"unknown task {target!r} (declared tasks: {sorted(tasks)})")
        allowed = {p.name for p in t.params}
        required = {p.name for p in t.params if p.required and p.default is None}
    for aname in list(af.data):
        if aname not in allowed:
            raise af.error(aname, f"{target} has no argument {aname!r} (arguments: {sorted(allowed)})")
        args.append((aname, _expr(af, aname, af.raw(aname), known)))
    missing = sorted(required - {a for a, _ in args})
    if missing:
        raise f.error("args", f"{target} needs argument(s) {missing}")
    af.done()
    f.done()
    return Step(kind, target, tuple(args), optional=optional, line=line)


def parse_plan_library(data, source: str = "<plan library>") -> PlanLibrary:
    top = Fields(data, source)
    tf = top.sub("tasks")
    tasks: dict[str, TaskSpec] = {}
    for tname in list(tf.data):
        if not isinstance(tname, str) or not tname[:1].isupper():
            raise tf.error(tname, "task names start with a capital letter (e.g. TakeOff)")
        tasks[tname] = _parse_task(tname, tf.data[tname], source, tf.data.line_of(tname)
                                   if hasattr(tf.data, "line_of") else None)
        tf._read.add(tname)
    tf.done()
    plans: list[Plan] = []
    names: set[str] = set()
    for i, item in enumerate(top.list("plans")):
        path = f"plans[{i}]"
        pf = Fields(item, source, path)
        name = pf.str("name")
        if name in names:
            raise pf.error("name", f"duplicate plan name {name!r}")
        names.add(name)
        tname = pf.str("task")
        task = tasks.get(tname)
        if task is None:
            raise pf.error("task", f"unknown task {tname!r} (declared tasks: {sorted(tasks)})")
        known = {p.name for p in task.params} | set(BELIEFS)
        for_each = None
        if pf.has("for_each"):
            ff = pf.sub("for_each")
            var = ff.str("var")
            for_each = (var, _expr(ff, "in", ff.raw("in"), known))
            ff.done()
            known = known | {var}
        raw_ctx = pf.raw("context", "true")
        if not isinstance(raw_ctx, (str, bool)):
            raise pf.error("context", f"expected a condition (an expression string, or true/false), "
                                      f"got {excerpt(raw_ctx)}")
        context = _expr(pf, "context", raw_ctx, known)
        body_items = pf.list("body")
        if not body_items:
            raise pf.error("body", "a plan needs at least one step")
        body = tuple(_parse_step(s, source, f"{path}.body[{j}]", task, tasks, known)
                     for j, s in enumerate(body_items))
        unavailable = sorted({s.name for s in body if s.kind == "do" and not PRIMITIVES[s.name].available})
        reason = (f"motion primitive(s) {unavailable} not implemented yet" if unavailable else "")
        plans.append(Plan(name, tname, context, body, for_each, not unavailable, reason,
                          pf.str("doc", ""), getattr(item, "line", None)))
        pf.done()
    reactions = _parse_reactions(top, source, tasks)
    top.done()
    # every task has a plan
    for t in tasks.values():
        if not any(p.task == t.name for p in plans):
            raise ConfigError(f"task {t.name} has no plan", source=source, line=t.line, field=f"tasks.{t.name}")
    lib = PlanLibrary(tuple(tasks.values()), tuple(plans), source, reactions)
    # a plan is also unavailable when every plan of a task it needs is
    changed = True
    while changed:
        changed = False
        new = []
        for p in lib.plans:
            if p.available:
                dead = sorted({s.name for s in p.body if s.kind == "achieve" and not s.optional
                               and not lib.task_available(s.name)[0]})
                if dead:
                    p = Plan(p.name, p.task, p.context, p.body, p.for_each, False,
                             f"needs unavailable task(s) {dead}", p.doc, p.line)
                    changed = True
            new.append(p)
        lib = PlanLibrary(lib.tasks, tuple(new), source, reactions)
    _check_cycles(lib, source)
    for i, r in enumerate(reactions):
        ok, why = lib.task_available(r.task)
        if not ok:
            raise ConfigError(f"reaction task {r.task} is not available: {why}", source=source, line=r.line,
                              field=f"reactions[{i}].task")
    return lib


REACTION_POLICIES = ("end", "suspend")


def _parse_reactions(top: Fields, source: str, tasks: dict[str, TaskSpec]) -> tuple[Reaction, ...]:
    """``reactions:`` - conditions over the beliefs that preempt the mission with a goal (types.Reaction)."""
    out: list[Reaction] = []
    names: set[str] = set()
    for i, item in enumerate(top.list("reactions", [])):
        path = f"reactions[{i}]"
        rf = Fields(item, source, path)
        name = rf.str("name")
        if name in names:
            raise rf.error("name", f"duplicate reaction name {name!r}")
        names.add(name)
        raw = rf.raw("when")
        if not isinstance(raw, str):
            raise rf.error("when", f"expected a condition over the beliefs, got {excerpt(raw)}")
        when = _expr(rf, "when", raw, set(BELIEFS))
        tname = rf.str("task")
        task = tasks.get(tname)
        if task is None:
            raise rf.error("task", f"unknown task {tname!r} (declared tasks: {sorted(tasks)})")
        af = rf.sub("args", {})
        allowed = {p.name for p in task.params}
        args = []
        for aname in list(af.data):
            if aname not in allowed:
                raise af.error(aname, f"{tname} has no argument {aname!r} (arguments: {sorted(allowed)})")
            args.append((aname, _expr(af, aname, af.raw(aname), set(BELIEFS))))
        af.done()
        missing = sorted({p.name for p in task.params if p.required and p.default is None} - {a for a, _ in args})
        if missing:
            raise rf.error("args", f"{tname} needs argument(s) {missing}")
        reason = rf.str("reason", name)
        policy = rf.str("mission", "end", choices=REACTION_POLICIES)
        out.append(Reaction(name, when, tname, tuple(args), reason, policy, rf.str("doc", ""),
                            getattr(item, "line", None)))
        rf.done()
    return tuple(out)


def _check_cycles(lib: PlanLibrary, source: str) -> None:
    """Depth-first search of task → sub-task edges; a back edge is a cycle (naming the closing step)."""
    edges: dict[str, list[tuple[str, Plan, int, Step]]] = {t.name: [] for t in lib.tasks}
    for p in lib.plans:
        for j, s in enumerate(p.body):
            if s.kind == "achieve":
                edges[p.task].append((s.name, p, j, s))
    state: dict[str, int] = {}
    trail: list[str] = []

    def visit(t: str) -> None:
        state[t] = 1
        trail.append(t)
        for sub, plan, j, step in edges[t]:
            if state.get(sub) == 1:
                cyc = trail[trail.index(sub):] + [sub]
                idx = lib.plans.index(plan)
                raise ConfigError(f"cycle in the task decomposition: {' -> '.join(cyc)}", source=source,
                                  line=step.line, field=f"plans[{idx}].body[{j}].achieve")
            if state.get(sub) is None:
                visit(sub)
        trail.pop()
        state[t] = 2

    for t in edges:
        if state.get(t) is None:
            visit(t)


def load_plan_library(path: str | Path) -> PlanLibrary:
    """Load and validate a plan library file; ``ConfigError`` names the file, the line and the field."""
    return parse_plan_library(load_yaml(path), str(path))


def load_plan_library_text(text: str, source: str = "<plan library>") -> PlanLibrary:
    return parse_plan_library(load_yaml_text(text, source), source)


def default_plan_library_path() -> Path:
    return config_path("plan_library.yaml")


__all__ = ["PARAM_TYPES", "PRIMITIVES", "default_plan_library_path", "load_plan_library",
           "load_plan_library_text", "parse_plan_library"]
