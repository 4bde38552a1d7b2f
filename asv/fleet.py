"""``asv fleet``: N simulated vehicles and their companions through one zenoh router on this machine.

What it is for: a fleet in one command, and only a launcher (as ``asv demo`` is for one vehicle).  It validates
every mission first, then starts

- ``asv router`` (the shipped loopback config, on a free port),
- per vehicle ``asv<i>``: ``asv sim`` (the kinematic stand-in by default, no camera; its own free ports, its own
  start position in a row ``--spacing-m`` apart so no two share a spot; its zenoh session a peer of the router)
  and ``asv companion`` (a zenoh *client* of the router: ``zenoh.mode: client``, no listening endpoint of its own,
  the mission given to it, ``--on-mission-end exit``),
- an observer (a client of the router): every vehicle's ``telemetry/pose`` with the wall time it arrived; from
  these the fleet's minimum separation (pairs of fresh poses) and the message rate through the router.

Missions: the ``*.yaml`` files of ``--missions DIR`` in name order; vehicle i flies file i mod count.

The report folder (``--out``): one folder per vehicle (``asv1/`` ... : the companion's run folder with its report,
``sim.stderr``, ``companion.log``), ``router.stderr``, and the fleet summary ``summary.json`` / ``summary.md``
(per vehicle: mission, status, tasks, distance, time; fleet: missions completed, minimum separation and the pair,
messages through the router).  Exit code 0 only when every mission succeeded; 2 on bad arguments.

``Fleet`` (the class) is what the tests and ``asv bench fleet`` use.
"""

from __future__ import annotations

import argparse
import json
import math
import signal
import subprocess
import sys
import threading
import time
from dataclasses import dataclass, field
from pathlib import Path

from asv.launchers.ports import free_tcp_port
from asv.launchers.sim import LaunchError, SimProcess, child_env, start_sim


@dataclass(frozen=True, slots=True)
class VehicleSpec:
    vehicle_id: str
    mission_path: Path | None             # None: the companion flies nothing until an operator or a mission asks
    start_ned_m: tuple[float, float, float]


def start_positions(n: int, spacing_m: float) -> list[tuple[float, float, float]]:
    """A row along east, centred on the world's origin, ``spacing_m`` apart (vehicle i at east (i - (n-1)/2) s)."""
    return [(0.0, round((i - (n - 1) / 2.0) * spacing_m, 3), 0.0) for i in range(n)]


# ---------------------------------------------------------------------------------------------- observer


class Observer:
    """Every vehicle's pose through the router, stamped with its arrival time (wall clock, this process)."""

    def __init__(self, session, *, freshness_s: float = 0.3):
        self.session = session
        self.freshness_s = freshness_s
        self.lock = threading.Lock()
        self.latest: dict[str, tuple[float, tuple[float, float, float]]] = {}
        self.count = 0
        self.first_wall_s: float | None = None
        self.last_wall_s: float | None = None
        self.min_separation_m = math.inf
        self.min_pair: tuple[str, str] | None = None
        self.min_at_wall_s: float | None = None
        self.separation_samples = 0
        self._sub = session.declare_subscriber("asv/*/telemetry/pose", self._on_pose)

    def _on_pose(self, sample) -> None:
        now = time.monotonic()
        try:
            d = json.loads(sample.payload.to_bytes())
            pos = (float(d["north_m"]), float(d["east_m"]), float(d["down_m"]))
        except (ValueError, KeyError, TypeError):
            return
        vid = str(sample.key_expr).split("/")[1]
        with self.lock:
            self.count += 1
            self.first_wall_s = self.first_wall_s or now
            self.last_wall_s = now
            self.latest[vid] = (now, pos)
            for other, (t, p) in self.latest.items():
                if other == vid or now - t > self.freshness_s:
                    continue
                sep = math.dist(pos, p)
                self.separation_samples += 1
                if sep < self.min_separation_m:
                    self.min_separation_m = sep
                    self.min_pair = tuple(sorted((vid, other)))
                    self.min_at_wall_s = now

    def positions(self) -> dict[str, tuple[float, float, float]]:
        """Each vehicle's last pose (NED m)."""
        with self.lock:
            return {vid: pos for vid, (_, pos) in self.latest.items()}

    def rate_hz(self) -> float:
        with self.lock:
            if self.first_wall_s is None or self.last_wall_s is None or self.last_wall_s <= self.first_wall_s:
                return 0.0
            return self.count / (self.last_wall_s - self.first_wall_s)

    def figures(self) -> dict:
        with self.lock:
            finite = math.isfinite(self.min_separation_m)
            return {"pose_messages": self.count, "min_separation_m": round(self.min_separation_m, 3) if finite
                    else None, "min_separation_pair": list(self.min_pair) if self.min_pair else None,
                    "separation_samples": self.separation_samples}

    def close(self) -> None:
        try:
            self._sub.undeclare()
        except Exception:           # the session closed first
            pass


# ---------------------------------------------------------------------------------------------- the fleet


def _stop_proc(proc: subprocess.Popen, timeout_s: float = 30.0) -> int:
    if proc.poll() is None:
        proc.send_signal(signal.SIGTERM)
        try:
            proc.wait(timeout=timeout_s)
        except subprocess.TimeoutExpired:
            proc.kill()
            proc.wait(timeout=5)
    return proc.returncode


def start_router(out: Path, *, config: str | None = None, listen: str | None = None,
                 ready_timeout_s: float = 30.0) -> tuple[subprocess.Popen, str]:
    """``asv router`` on a free loopback port (or ``listen``); (process, endpoint) once it is ready."""
    from asv.router import READY_MARK
    ep = listen or f"tcp/127.0.0.1:{free_tcp_port()}"
    cmd = [sys.executable, "-m", "asv", "router", "--listen", ep] + (["--config", config] if config else [])
    err_path = out / "router.stderr"
    with open(err_path, "wb") as err:
        proc = subprocess.Popen(cmd, cwd=str(out), stdin=subprocess.DEVNULL, stdout=err, stderr=err, env=child_env())
    t0 = time.monotonic()
    while True:
        text = err_path.read_text(errors="replace")
        if READY_MARK in text:
            return proc, ep
        if proc.poll() is not None:
            raise LaunchError(f"asv router exited with {proc.returncode}:\n{text[-2000:]}")
        if time.monotonic() - t0 > ready_timeout_s:
            _stop_proc(proc)
            raise LaunchError(f"asv router not ready within {ready_timeout_s:g} s:\n{text[-2000:]}")
        time.sleep(0.05)


def _sim_config(path: Path, start_ned_m, world_path: str) -> Path:
    """The shipped sim config with this vehicle's start position (its relative paths made absolute)."""
    import yaml

    from asv_common.resources import config_path
    shipped = config_path("sim.yaml")
    data = yaml.safe_load(Path(shipped).read_text()) or {}
    base = Path(shipped).parent
    for key in ("profiles", "vehicle_config"):
        if key in data and not Path(data[key]).is_absolute():
            data[key] = str((base / data[key]).resolve())
    data["world"] = world_path
    data.setdefault("start", {})["pos_ned_m"] = [float(x) for x in start_ned_m]
    path.write_text(yaml.safe_dump(data, sort_keys=False))
    return path


@dataclass
class Member:
    spec: VehicleSpec
    folder: Path
    sim: SimProcess | None = None
    companion: subprocess.Popen | None = None
    returncode: int | None = None
    killed: bool = False


@dataclass
class Fleet:
    """``with Fleet(out, specs, world_path=..., speed=...) as fleet: fleet.wait(timeout_s)``."""

    out: Path
    specs: list[VehicleSpec]
    world_path: str
    speed: float = 4.0
    camera: bool = False
    vehicle: str = "kinematic"
    force_sensor: bool = False
    companion_set: tuple[str, ...] = ()
    router_config: str | None = None
    members: list[Member] = field(default_factory=list)
    router: subprocess.Popen | None = None
    router_endpoint: str = ""
    session: object = None
    observer: Observer | None = None

    def __enter__(self) -> "Fleet":
        try:
            self.start()
        except BaseException:
            self.stop()
            raise
        return self

    def __exit__(self, *exc) -> None:
        self.stop()

    def start(self) -> None:
        self.out.mkdir(parents=True, exist_ok=True)
        self.router, self.router_endpoint = start_router(self.out, config=self.router_config)
        import zenoh

        from companion.zenoh_iface import zenoh_config
        self.session = zenoh.open(zenoh_config("client", connect=(self.router_endpoint,)))
        self.observer = Observer(self.session)
        for spec in self.specs:
            folder = self.out / spec.vehicle_id
            folder.mkdir(parents=True, exist_ok=True)
            m = Member(spec, folder)
            self.members.append(m)
            sim_cfg = _sim_config(folder / "sim.yaml", spec.start_ned_m, self.world_path)
            args = ["--vehicle-id", spec.vehicle_id, "--config", str(sim_cfg), "--vehicle", self.vehicle,
                    "--zenoh-connect", self.router_endpoint,
                    "--param", f"COM_OF_LOSS_T={max(1.0, 1.25 * self.speed):g}"]
            args += [] if self.force_sensor else ["--no-force-sensor"]
            m.sim = start_sim(folder, speed=self.speed, world=self.world_path, camera=self.camera, extra_args=args,
                              stderr_name="sim.stderr", check_exit=False, ready_timeout_s=180.0)
        for m in self.members:
            m.companion = self._start_companion(m)

    def _start_companion(self, m: Member) -> subprocess.Popen:
        run_dir = m.folder / "run"
        cmd = [sys.executable, "-m", "asv", "companion", "--autopilot", f"udpin://127.0.0.1:{m.sim.api_port}",
               "--speed", repr(float(self.speed)), "--run-dir", str(run_dir), "--vehicle-id", m.spec.vehicle_id,
               "--zenoh-connect", self.router_endpoint, "--set", "zenoh.mode=client", "--set", "zenoh.listen=[]",
               "--world", self.world_path, "--set", "bridge.deadman_min_wall_s=1.0",
               # N sims and N companions starting at once on one machine: a sim may take more than the default
               # 0.5 s to acknowledge (10 vehicles: half the arm commands had no answer after 4 tries of 0.5 s)
               "--set", "bridge.command_timeout_s=1.5"]
        if m.spec.mission_path is not None:
            cmd += ["--mission", str(m.spec.mission_path.resolve()), "--on-mission-end", "exit"]
        if not self.camera:
            cmd += ["--set", "mapping.enabled=false"]
        for item in self.companion_set:
            cmd += ["--set", item]
        with open(m.folder / "companion.log", "wb") as log:
            return subprocess.Popen(cmd, cwd=str(m.folder), stdin=subprocess.DEVNULL, stdout=log, stderr=log,
                                    env=child_env())

    def wait_ready(self, timeout_s: float = 120.0) -> None:
        """Until every companion has printed its ready line (``LaunchError`` if one exits or is late)."""
        from asv.launchers.companion import READY_MARK
        deadline = time.monotonic() + timeout_s
        for m in self.members:
            log = m.folder / "companion.log"
            while READY_MARK not in log.read_text(errors="replace"):
                if m.companion.poll() is not None:
                    raise LaunchError(f"{m.spec.vehicle_id}'s companion exited with {m.companion.returncode}:\n"
                                      f"{log.read_text(errors='replace')[-2000:]}")
                if time.monotonic() > deadline:
                    raise LaunchError(f"{m.spec.vehicle_id}'s companion not ready within {timeout_s:g} s")
                time.sleep(0.1)

    def member(self, vehicle_id: str) -> Member:
        for m in self.members:
            if m.spec.vehicle_id == vehicle_id:
                return m
        raise KeyError(vehicle_id)

    def kill(self, vehicle_id: str) -> None:
        """A vehicle fails: its companion is killed (SIGKILL: no safe ending) and its sim stopped."""
        m = self.member(vehicle_id)
        m.killed = True
        if m.companion is not None and m.companion.poll() is None:
            m.companion.kill()
            m.companion.wait(timeout=10)
        if m.sim is not None:
            m.sim.stop()

    def wait(self, timeout_s: float) -> dict[str, int | None]:
        """Wait until every companion has ended (or the time is up: the rest are stopped); exit codes."""
        deadline = time.monotonic() + timeout_s
        for m in self.members:
            if m.companion is None:
                continue
            try:
                m.returncode = m.companion.wait(timeout=max(0.1, deadline - time.monotonic()))
            except subprocess.TimeoutExpired:
                m.returncode = _stop_proc(m.companion)
        return {m.spec.vehicle_id: m.returncode for m in self.members}

    def stop(self) -> None:
        for m in self.members:
            if m.companion is not None and m.companion.poll() is None:
                m.returncode = _stop_proc(m.companion)
        for m in self.members:
            if m.sim is not None:
                try:
                    m.sim.stop()
                except LaunchError:
                    pass
        if self.observer is not None:
            self.observer.close()
        if self.session is not None:
            try:
                self.session.close()
            except Exception:       # closing at exit
                pass
            self.session = None
        if self.router is not None:
            _stop_proc(self.router)
            self.router = None

    def summary(self) -> dict:
        """Each vehicle's report (``asv report`` of its run folder) and the fleet's figures."""
        from companion.report import RunFolderError, report_run_dir
        vehicles = []
        for m in self.members:
            row = {"vehicle_id": m.spec.vehicle_id,
                   "mission_file": m.spec.mission_path.name if m.spec.mission_path else None,
                   "start_ned_m": list(m.spec.start_ned_m), "companion_exit_code": m.returncode, "killed": m.killed}
            try:
                s = report_run_dir(m.folder / "run")
                row.update({k: s.get(k) for k in ("mission", "status", "succeeded", "tasks_done", "tasks_total",
                                                  "distance_flown_m", "mission_time_s", "min_clearance_m",
                                                  "replans")})
            except RunFolderError as exc:
                row.update({"status": "no report", "succeeded": False, "reason": str(exc)[:200]})
            vehicles.append(row)
        obs = self.observer.figures() if self.observer is not None else {}
        done = sum(1 for v in vehicles if v.get("succeeded"))
        return {"vehicles": vehicles, "missions_completed": done, "missions_total": len(vehicles),
                "router": self.router_endpoint, "speed": self.speed, "world": self.world_path, **obs}


def write_summary(out: Path, s: dict) -> None:
    (out / "summary.json").write_text(json.dumps(s, indent=1, default=str))
    lines = [f"# Fleet: {s['missions_completed']}/{s['missions_total']} missions completed", "",
             f"World `{s['world']}`, {s['speed']:g}x, router `{s['router']}`; minimum separation "
             f"{s.get('min_separation_m')} m ({' / '.join(s.get('min_separation_pair') or []) or '-'}) over "
             f"{s.get('separation_samples', 0)} pose pairs; {s.get('pose_messages', 0)} poses through the router.", "",
             "| vehicle | mission | status | tasks | distance m | time s | min clearance m | replans |",
             "|---|---|---|---|---|---|---|---|"]
    for v in s["vehicles"]:
        lines.append(f"| {v['vehicle_id']} | {v.get('mission') or v['mission_file']} | {v.get('status')}"
                     f"{' (killed)' if v.get('killed') else ''} | {v.get('tasks_done')}/{v.get('tasks_total')} | "
                     f"{v.get('distance_flown_m')} | {v.get('mission_time_s')} | {v.get('min_clearance_m')} | "
                     f"{v.get('replans')} |")
    (out / "summary.md").write_text("\n".join(lines) + "\n")


# ---------------------------------------------------------------------------------------------- command line


def _parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="asv fleet", description="N simulated vehicles and their companions through "
                                "one zenoh router on this machine, each flying a mission")
    p.add_argument("--vehicles", type=int, required=True, help="how many vehicles (1 .. 30)")
    p.add_argument("--world", help="world file (default: the first mission's)")
    what = p.add_mutually_exclusive_group(required=True)
    what.add_argument("--missions", metavar="DIR",
                      help="folder of mission files (*.yaml, name order): vehicle i flies file i mod count")
    what.add_argument("--fleet-mission", metavar="FILE",
                      help="one set of tasks for the whole fleet (configs/fleet_missions/): auctioned among the "
                           "vehicles, a lost vehicle's tasks auctioned again among the others (asv/coordinator.py)")
    p.add_argument("--speed", type=float, default=4.0, help="simulation speed, x real time (default 4)")
    p.add_argument("--out", help="report folder (default: runs/fleet-<time>)")
    p.add_argument("--spacing-m", type=float, default=3.0, help="start positions: a row along east this far apart")
    p.add_argument("--vehicle", choices=("kinematic", "jsbsim"), default="kinematic",
                   help="the sims' vehicle model (default: the kinematic stand-in, light enough for many)")
    p.add_argument("--camera", action="store_true", help="stereo cameras and mapping (heavy: a core per few)")
    p.add_argument("--force-sensor", action="store_true", help="the sims publish their probes' force sensors")
    p.add_argument("--timeout", type=float, default=1800.0, help="give up after this many wall seconds")
    p.add_argument("--set", action="append", default=[], metavar="SECTION.FIELD=VALUE",
                   help="a setting of every companion (asv companion --set), repeatable")
    p.add_argument("--quiet", action="store_true")
    return p


def plan_fleet(n: int, missions_dir: Path, world: str | None, spacing_m: float):
    """Validate the missions and the world; ``(specs, world_path)``; ``ConfigError`` / ``ValueError`` if bad."""
    from asv_common.profiles import load_profiles
    from asv_common.resources import config_path
    from asv_common.world import load_world
    from companion.executive.missions import load_mission
    from companion.executive.plan_library import load_plan_library
    files = sorted(p for p in missions_dir.glob("*.yaml") if p.is_file())
    if not files:
        raise ValueError(f"no mission files (*.yaml) in {missions_dir}")
    library = load_plan_library(config_path("plan_library.yaml"))
    profiles = tuple(load_profiles(config_path("profiles.yaml")).names)
    w = load_world(world) if world else None
    missions = [load_mission(f, library, w, profiles=profiles) for f in files]
    world_path = str(Path(world).resolve()) if world else str(Path(missions[0].world_path).resolve())
    specs = [VehicleSpec(v.vehicle_id, files[i % len(files)], v.start_ned_m)
             for i, v in enumerate(plan_vehicles(n, world_path, spacing_m))]
    for i, spec in enumerate(specs):
        m = missions[i % len(files)]
        if not all(lo <= x <= hi for lo, x, hi in zip(m.geofence_min_ned_m[:2], spec.start_ned_m[:2],
                                                        m.geofence_max_ned_m[:2])):
            raise ValueError(f"{spec.vehicle_id} would start at {list(spec.start_ned_m)}, outside the geofence of its "
                             f"mission {spec.mission_path.name}: fewer vehicles, a smaller --spacing-m or missions "
                             "of their own")
    return specs, world_path


def main(argv: list[str]) -> int:
    args = _parser().parse_args(argv)
    from asv_common.yamlio import ConfigError
    if not 1 <= args.vehicles <= 30:
        print(f"asv fleet: --vehicles must be within 1 .. 30, got {args.vehicles}", file=sys.stderr)
        return 2
    if not (0 < args.speed <= 50) or not (0.5 <= args.spacing_m <= 50):
        print("asv fleet: --speed must be in (0, 50] and --spacing-m in [0.5, 50]", file=sys.stderr)
        return 2
    fleet_mission = None
    try:
        if args.fleet_mission:
            from asv.coordinator import load_fleet_mission
            if not Path(args.fleet_mission).is_file():
                raise ValueError(f"--fleet-mission {args.fleet_mission}: no such file")
            fleet_mission, world_path = load_fleet_mission(args.fleet_mission, args.world)
            specs = plan_vehicles(args.vehicles, world_path, args.spacing_m)
        else:
            missions_dir = Path(args.missions)
            if not missions_dir.is_dir():
                raise ValueError(f"--missions {args.missions}: not a folder")
            specs, world_path = plan_fleet(args.vehicles, missions_dir, args.world, args.spacing_m)
    except (ConfigError, ValueError) as exc:
        print(f"asv fleet: {exc}", file=sys.stderr)
        return 2
    out = Path(args.out) if args.out else Path("runs") / time.strftime("fleet-%Y%m%d-%H%M%S")
    out.mkdir(parents=True, exist_ok=True)
    out = out.resolve()
    say = (lambda text: None) if args.quiet else (lambda text: print(f"asv fleet: {text}", flush=True))
    say(f"{args.vehicles} vehicles in {Path(world_path).name} at {args.speed:g}x; report in {out}")
    fleet = Fleet(out, specs, world_path=world_path, speed=args.speed, camera=args.camera, vehicle=args.vehicle,
                  force_sensor=args.force_sensor, companion_set=tuple(args.set))
    coordination = None
    try:
        with fleet:
            say(f"operators: asv op --connect {fleet.router_endpoint} fleet")
            if fleet_mission is None:
                fleet.wait(args.timeout)
            else:
                coordination = run_coordinated(fleet, fleet_mission, args.timeout, say)
    except LaunchError as exc:
        print(f"asv fleet: {exc}", file=sys.stderr)
        return 1
    except KeyboardInterrupt:
        print("asv fleet: interrupted", file=sys.stderr)
        return 130
    s = fleet.summary()
    if coordination is not None:
        s["fleet_mission"] = coordination.as_dict()
    write_summary(out, s)
    if coordination is not None:
        say(f"fleet mission: {len(coordination.done_by)}/{len(fleet_mission.tasks)} tasks done; lost "
            f"{coordination.lost or 'none'}; minimum separation {s.get('min_separation_m')} m; "
            f"summary: {out / 'summary.md'}")
        return 0 if coordination.all_done else 1
    say(f"{s['missions_completed']}/{s['missions_total']} missions completed, minimum separation "
        f"{s.get('min_separation_m')} m; summary: {out / 'summary.md'}")
    return 0 if s["missions_completed"] == s["missions_total"] else 1


def plan_vehicles(n: int, world_path: str, spacing_m: float) -> list[VehicleSpec]:
    """Vehicles without missions of their own (a fleet mission gives them theirs), in a row in the world."""
    from asv_common.world import load_world
    w = load_world(world_path)
    starts = start_positions(n, spacing_m)
    for i, pos in enumerate(starts):
        if not all(lo <= x <= hi for lo, x, hi in zip(w.bounds_min_ned_m, pos, w.bounds_max_ned_m)):
            raise ValueError(f"vehicle {i + 1}'s start position {list(pos)} is outside the world's bounds: fewer "
                             "vehicles or a smaller --spacing-m")
    return [VehicleSpec(f"asv{i + 1}", None, starts[i]) for i in range(n)]


def run_coordinated(fleet: "Fleet", mission, timeout_s: float, say=None, *, on_start=None):
    """A fleet mission over a started fleet: wait until every companion is up, auction, upload, watch (the
    coordinator runs in this thread; ``on_start(coordinator)`` lets a test act while it runs)."""
    from asv.coordinator import Coordinator
    fleet.wait_ready()
    coord = Coordinator(fleet.session, mission, {m.spec.vehicle_id: m.spec.start_ned_m for m in fleet.members},
                        positions=fleet.observer.positions, log=say)
    if on_start is not None:
        on_start(coord)
    return coord.run(timeout_s)


__all__ = ["Fleet", "Observer", "VehicleSpec", "main", "plan_fleet", "plan_vehicles", "run_coordinated",
           "start_positions", "start_router", "write_summary"]
