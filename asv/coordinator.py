"""A fleet mission shared among vehicles: auctioned, uploaded, watched, and re-auctioned when a vehicle is lost.

What it is for: ``asv fleet --fleet-mission FILE`` flies one set of tasks over one world with N vehicles.  The
coordinator is a client of the router, like an operator station (it commands through the companions' own
``cmd/mission`` verb and watches their ``events`` and ``alive`` tokens; it never talks MAVLink):

1. the fleet mission's tasks are validated (as one mission: nothing flies when one is bad) and split by the
   sequential auction of ``companion.auction`` (distance bids from each vehicle's start);
2. each vehicle with tasks gets a mission of its own: take off, its tasks in auction order, land;
3. every ``task_done`` seen on ``asv/<id>/events`` marks that task done (labels are unique in a fleet mission);
4. a vehicle whose ``asv/<id>/alive`` token disappears (its companion died) or whose mission failed is lost: its
   tasks not done are auctioned among the others, from where they are now (their last pose), and each gets
   them as a new mission once its current one has ended;
5. it ends when every task is done and no mission is running (or nobody is left, or the time is up).

Fleet mission file (YAML, ``configs/fleet_missions/``): ``name``, ``world``, ``geofence``, ``on_failure``,
``constraints`` and ``tasks`` as in a mission file, and ``takeoff_alt_m``; the tasks have unique labels and no
TakeOff / Land (each vehicle's mission adds them).  Consumes: a zenoh session; produces: ``CoordinatorReport``.
"""

from __future__ import annotations

import json
import threading
import time
from dataclasses import dataclass, field
from pathlib import Path

import yaml

from asv_common.yamlio import ConfigError, Fields, load_yaml


@dataclass
class FleetMission:
    name: str
    header: dict                          # world, geofence, on_failure, constraints: copied into every mission
    takeoff_alt_m: float
    tasks: list[dict]
    places: list[tuple[float, float, float]]
    source: str = ""

    def mission_yaml(self, vehicle_id: str, indices: list[int], round_no: int) -> str:
        tasks = [{"task": "TakeOff", "label": f"takeoff ({vehicle_id})", "alt_m": self.takeoff_alt_m}]
        tasks += [self.tasks[i] for i in indices]
        tasks.append({"task": "Land", "label": f"land ({vehicle_id})"})
        doc = {"name": f"{self.name}_{vehicle_id}_{round_no}", **self.header, "tasks": tasks}
        return yaml.safe_dump(doc, sort_keys=False)


def load_fleet_mission(path: str | Path, world_path: str | None = None) -> tuple[FleetMission, str]:
    """Validate a fleet mission file; ``(mission, world_path)``; ``ConfigError`` naming file:line: field."""
    from asv_common.profiles import load_profiles
    from asv_common.resources import config_path
    from asv_common.world import load_world
    from companion.auction import task_place
    from companion.executive.missions import load_mission_text
    from companion.executive.plan_library import load_plan_library
    path = Path(path)
    data = load_yaml(path)
    top = Fields(data if data is not None else {}, str(path))
    name = top.str("name")
    alt = top.float("takeoff_alt_m", 3.0, min=0.5, max=50)
    wp = top.str("world", "")
    plain = json.loads(json.dumps(data))          # the loader's line-tracking mappings, as plain data
    header = {k: plain[k] for k in ("geofence", "on_failure", "constraints") if k in plain}
    for k in ("geofence", "on_failure", "constraints"):     # checked below, as each vehicle's mission
        if top.has(k):
            top.raw(k)
    if not top.has("tasks"):
        raise top.error("tasks", "missing required field")
    tasks = top.list("tasks")
    top.done()
    world_file = world_path or (str((path.parent / wp).resolve()) if wp else "")
    if not world_file:
        raise ConfigError("no world: give the fleet mission a world or asv fleet --world", source=str(path))
    world = load_world(world_file)
    labels: set[str] = set()
    places = []
    for i, t in enumerate(tasks):
        if not isinstance(t, dict) or not isinstance(t.get("label"), str):
            raise ConfigError("each task needs a label", source=str(path), field=f"tasks[{i}]")
        if t.get("task") in ("TakeOff", "Land"):
            raise ConfigError("a fleet mission's tasks have no TakeOff or Land: each vehicle's mission adds them",
                              source=str(path), field=f"tasks[{i}]")
        if t["label"] in labels:
            raise ConfigError(f"label {t['label']!r} used twice (labels name the tasks across the fleet)",
                              source=str(path), field=f"tasks[{i}].label")
        labels.add(t["label"])
        p = task_place(t, world)
        if p is None:
            raise ConfigError("the task has no place to bid on (pos, viewpoints, or a world object's name)",
                              source=str(path), field=f"tasks[{i}]")
        places.append(p)
    fm = FleetMission(name, header, alt, list(plain["tasks"]), places, str(path))
    # every task as a vehicle will fly it: all of them in one mission, validated completely now
    library = load_plan_library(config_path("plan_library.yaml"))
    profiles = tuple(load_profiles(config_path("profiles.yaml")).names)
    load_mission_text(fm.mission_yaml("check", list(range(len(tasks))), 0), library, world,
                      source=str(path), profiles=profiles)
    return fm, world_file


@dataclass
class CoordinatorReport:
    assignment: dict                       # the first auction: vehicle -> task labels
    done_by: dict                          # task label -> the vehicles that reported it done
    lost: list                             # vehicles lost, in order
    reassigned: dict                       # vehicle lost -> {label: the vehicle it went to}
    uploads: list                          # (vehicle, mission name, accepted, reason)
    all_done: bool
    elapsed_s: float

    def as_dict(self) -> dict:
        return {"assignment": self.assignment, "done_by": self.done_by, "lost": self.lost,
                "reassigned": self.reassigned, "uploads": self.uploads, "all_done": self.all_done,
                "elapsed_s": round(self.elapsed_s, 1)}


@dataclass
class Coordinator:
    session: object
    mission: FleetMission
    starts: dict                            # vehicle id -> start position (NED m)
    positions: object = None                # () -> {vehicle id: NED m now} (the observer's latest poses)
    lock: threading.Lock = field(default_factory=threading.Lock)
    done: dict = field(default_factory=dict)            # task index -> [vehicle ids]
    running: dict = field(default_factory=dict)         # vehicle id -> mission name running, or None
    failed: set = field(default_factory=set)
    log: object = None

    def _on_event(self, sample) -> None:
        try:
            e = json.loads(sample.payload.to_bytes())
        except ValueError:
            return
        vid = str(sample.key_expr).split("/")[1]
        kind = e.get("kind")
        with self.lock:
            if kind == "task_done":
                label = e.get("label")
                for i, t in enumerate(self.mission.tasks):
                    if t["label"] == label:
                        self.done.setdefault(i, []).append(vid)
            elif kind in ("mission_succeeded", "mission_failed", "mission_aborted"):
                if self.running.get(vid):
                    self.running[vid] = None
                if kind != "mission_succeeded":
                    self.failed.add(vid)

    def _say(self, text: str) -> None:
        if self.log is not None:
            self.log(text)

    def _upload(self, vid: str, indices: list[int], round_no: int, uploads: list) -> bool:
        from companion.zenoh_iface import query_json
        text = self.mission.mission_yaml(vid, indices, round_no)
        rep = query_json(self.session, f"asv/{vid}/cmd/mission", {"yaml": text}, timeout_s=20.0)
        name = f"{self.mission.name}_{vid}_{round_no}"
        uploads.append([vid, name, bool(rep.get("accepted")), str(rep.get("reason", ""))[:200]])
        if rep.get("accepted"):
            with self.lock:
                self.running[vid] = name
            self._say(f"{vid}: {name} ({', '.join(self.mission.tasks[i]['label'] for i in indices)})")
        return bool(rep.get("accepted"))

    def run(self, timeout_s: float, *, missing_polls: int = 3) -> CoordinatorReport:
        """Until every task is done and no mission runs, or nobody is left, or ``timeout_s`` (wall) is up.  A
        vehicle is lost when its token is missing from ``missing_polls`` polls in a row, or its mission failed."""
        from companion.auction import auction, reassign
        from companion.fleet import discover
        t0 = time.monotonic()
        sub = self.session.declare_subscriber("asv/*/events", self._on_event)
        labels = [t["label"] for t in self.mission.tasks]
        first = auction(self.mission.places, self.starts)
        assignment = {v: list(ts) for v, ts in first.items()}
        pending = {v: list(ts) for v, ts in first.items() if ts}     # tasks not uploaded yet
        uploads: list = []
        lost: list[str] = []
        reassigned: dict = {}
        round_no = {v: 0 for v in self.starts}
        missing = {v: 0 for v in self.starts}
        try:
            while time.monotonic() - t0 < timeout_s:
                alive = set(discover(self.session, timeout_s=1.0))
                for v in missing:
                    missing[v] = 0 if v in alive else missing[v] + 1
                with self.lock:
                    done = set(self.done)
                    failed = set(self.failed)
                    running = dict(self.running)
                for v in [u for u in assignment if u not in lost and (missing[u] >= missing_polls or u in failed)]:
                    lost.append(v)
                    orphans = [i for i in assignment[v] if i not in done]
                    left = {u: p for u, p in self._positions().items()
                            if u not in lost and u not in failed and missing[u] == 0}
                    if orphans and left:
                        new = reassign(assignment, done, v, left, self.mission.places)
                        reassigned[v] = {}
                        for u, ts in new.items():
                            extra = [i for i in ts if i in orphans]
                            reassigned[v].update({labels[i]: u for i in extra})
                            if extra:
                                pending[u] = pending.get(u, []) + extra
                            assignment[u] = ts
                    self._say(f"{v} lost ({'mission failed' if v in failed else 'gone'}): "
                              f"{[labels[i] for i in orphans]} -> {reassigned.get(v, {})}")
                    assignment[v] = [i for i in assignment[v] if i in done]
                    pending.pop(v, None)
                for v, ts in list(pending.items()):
                    ts = [i for i in ts if i not in done]
                    if not ts:
                        pending.pop(v)
                    elif v in alive and v not in lost and running.get(v) is None:
                        round_no[v] += 1
                        if self._upload(v, ts, round_no[v], uploads):
                            pending.pop(v)
                if len(done) == len(labels) and not pending and not any(running.get(v) for v in alive):
                    break
                if all(v in lost for v in self.starts):
                    break
                time.sleep(0.5)
        finally:
            sub.undeclare()
        with self.lock:
            done_by = {labels[i]: list(vs) for i, vs in sorted(self.done.items())}
        return CoordinatorReport({v: [labels[i] for i in ts] for v, ts in first.items()}, done_by, lost, reassigned,
                                 uploads, len(done_by) == len(labels), time.monotonic() - t0)

    def _positions(self) -> dict:
        got = dict(self.positions() if self.positions is not None else {})
        return {v: tuple(got.get(v, self.starts[v])) for v in self.starts}


__all__ = ["Coordinator", "CoordinatorReport", "FleetMission", "load_fleet_mission"]
