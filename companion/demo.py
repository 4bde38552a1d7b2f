"""``asv demo``: fly the default inspection mission in simulation and write a report folder.

What it is for: the project's main job in one command.  It validates the mission (before anything
starts), starts ``asv sim`` as a child process (free ports, ``--speed``, camera on), opens an in-process
zenoh peer (connected to the sim's sensor publisher, listening for operators), connects the companion
(``CompanionApp`` with the mapping component and the BDI executive; the low level is the seed's Primitive
Supervisor with the Control Manager, or with ``--flight direct`` the executive's own jerk-limited streaming),
flies the mission while printing its progress, and writes the report folder:

    mavlink.tlog             every MAVLink packet, both ways
    events.jsonl             companion events; executive_events.jsonl: the executive's progress
    companion.log            the companion's structured log (JSON lines)
    executive_intentions.jsonl, executive_checkpoint.json
    map.ply                  the final occupancy map (occupied cells), when the mapper ran
    track.csv                the flown track (vehicle time, local NED)
    summary.json, summary.md, top_view.png, side_view.png   (companion/report.py)
    sim.stderr               the simulator's log

Exit code 0 only when the mission succeeded; 1 when it failed; 2 on bad arguments or a bad mission.
Operators can join while it runs: ``asv op --connect tcp/127.0.0.1:PORT status`` (printed at start).
"""

from __future__ import annotations

import argparse
import asyncio
import json
import logging
import os
import signal
import socket
import subprocess
import sys
import time
from pathlib import Path
from mavlink_bridge.aio import cancel_and_wait

ROOT = Path(__file__).resolve().parent.parent


def _free_port(kind: int) -> int:
    with socket.socket(socket.AF_INET, kind) as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def _parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="asv demo", description="fly the default inspection mission in simulation")
    p.add_argument("--speed", type=float, default=4.0, help="simulation speed, x real time (default 4)")
    p.add_argument("--out", help="report folder (default: runs/demo-<time>)")
    p.add_argument("--mission", help="mission file (default: configs/missions/inspection.yaml)")
    p.add_argument("--world", help="world file (default: the mission's world)")
    p.add_argument("--flight", choices=("supervisor", "direct"), default="supervisor",
                   help="low level: the Primitive Supervisor with the Control Manager (supervisor, default) or "
                        "the executive's own jerk-limited streaming (direct)")
    p.add_argument("--no-camera", action="store_true", help="no stereo camera and no mapping (faster)")
    p.add_argument("--camera-rate", type=float, default=None,
                   help="camera rate, Hz of vehicle time (default: 10/speed, at least 1: the mapper keeps up)")
    p.add_argument("--timeout", type=float, default=1800.0, help="give up after this many wall seconds")
    p.add_argument("--vehicle-id", default="asv1")
    p.add_argument("--zenoh-listen", metavar="ENDPOINT", help="where operators connect (default: a free tcp port)")
    p.add_argument("--quiet", action="store_true", help="no progress lines on stdout")
    return p


class _Progress:
    """Terminal progress: one line per task / plan event."""

    KINDS = ("mission_started", "task_started", "plan_failed", "action_failed", "task_done", "task_failed",
             "mission_failing", "paused", "resumed", "takeover", "handback", "mission_succeeded", "mission_failed",
             "mission_resumed")

    def __init__(self, quiet: bool, clock):
        self.quiet = quiet
        self.clock = clock
        self.t0 = time.monotonic()

    def __call__(self, n) -> None:
        if self.quiet or n.kind not in self.KINDS:
            return
        d = n.data
        what = d.get("label") or d.get("mission") or ""
        extra = d.get("reason") or d.get("plan") or ""
        print(f"[{time.monotonic() - self.t0:6.1f} s | vehicle {self.clock.now_s():6.1f} s] {n.kind:<18} {what}"
              + (f"  ({extra})" if extra else ""), flush=True)


def _start_sim(out: Path, args, world_path: str, api_port: int, gcs_port: int, zenoh_ep: str) -> subprocess.Popen:
    cmd = [sys.executable, "-m", "asv", "sim", "--api-port", str(api_port), "--gcs-port", str(gcs_port),
           "--speed", repr(float(args.speed)), "--world", world_path, "--zenoh-listen", zenoh_ep,
           "--state-dir", str(out / "sim_state"), "--vehicle-id", args.vehicle_id,
           "--no-camera" if args.no_camera else "--camera"]
    if not args.no_camera:
        rate = args.camera_rate if args.camera_rate is not None else max(1.0, 10.0 / args.speed)
        cmd += ["--camera-rate", repr(float(rate))]
    env = dict(os.environ, MAVLINK20="1", PYTHONUNBUFFERED="1")
    env["PYTHONPATH"] = str(ROOT) + (os.pathsep + env["PYTHONPATH"] if env.get("PYTHONPATH") else "")
    err = open(out / "sim.stderr", "wb")
    try:
        return subprocess.Popen(cmd, cwd=str(ROOT), stdin=subprocess.DEVNULL, stdout=err, stderr=err, env=env)
    finally:
        err.close()


def _wait_ready(proc: subprocess.Popen, log_path: Path, timeout_s: float = 60.0) -> None:
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        if proc.poll() is not None:
            raise RuntimeError(f"asv sim exited with {proc.returncode}: "
                               f"{log_path.read_text(errors='replace')[-2000:]}")
        if "asv sim: ready" in log_path.read_text(errors="replace"):
            return
        time.sleep(0.05)
    raise RuntimeError("asv sim was not ready within 60 s")


def _stop_sim(proc: subprocess.Popen) -> int:
    if proc.poll() is None:
        proc.send_signal(signal.SIGTERM)
        try:
            proc.wait(timeout=15)
        except subprocess.TimeoutExpired:
            proc.kill()
            proc.wait(timeout=5)
    return proc.returncode


class _Track:
    """Samples the vehicle's position at a fixed vehicle-time period (for the report)."""

    def __init__(self, system, clock, period_s: float = 0.2):
        self.system, self.clock, self.period_s = system, clock, period_s
        self.rows: list[tuple[float, float, float, float]] = []
        self._task = None

    async def start(self, tg) -> None:
        self._task = tg.create_task(self._run(), name="track")

    async def stop(self) -> None:
        await cancel_and_wait(self._task)

    async def _run(self) -> None:
        while True:
            p = self.system.state.position_ned_m
            if p is not None:
                self.rows.append((self.clock.now_s(), float(p[0]), float(p[1]), float(p[2])))
            await self.clock.sleep(self.period_s)


def main(argv: list[str]) -> int:
    args = _parser().parse_args(argv)
    if not (0 < args.speed <= 50):
        print(f"asv demo: --speed must be in (0, 50], got {args.speed}", file=sys.stderr)
        return 2
    from companion.executive.missions import default_mission_path, load_mission
    from companion.executive.plan_library import default_plan_library_path, load_plan_library
    from asv_common.world import load_world
    from asv_common.yamlio import ConfigError
    mission_path = Path(args.mission) if args.mission else default_mission_path()
    try:
        library = load_plan_library(default_plan_library_path())
        world = load_world(args.world) if args.world else None
        mission = load_mission(mission_path, library, world)
        if world is None:
            world = load_world(mission.world_path)
    except ConfigError as exc:
        print(f"asv demo: {exc}", file=sys.stderr)
        return 2
    world_path = str(Path(args.world).resolve()) if args.world else str(Path(mission.world_path).resolve())
    out = Path(args.out) if args.out else ROOT / "runs" / time.strftime("demo-%Y%m%d-%H%M%S")
    out.mkdir(parents=True, exist_ok=True)
    os.environ.setdefault("MAVLINK20", "1")
    api_port, gcs_port = _free_port(socket.SOCK_DGRAM), _free_port(socket.SOCK_DGRAM)
    while gcs_port == api_port:
        gcs_port = _free_port(socket.SOCK_DGRAM)
    sim_ep = f"tcp/127.0.0.1:{_free_port(socket.SOCK_STREAM)}"
    op_ep = args.zenoh_listen or f"tcp/127.0.0.1:{_free_port(socket.SOCK_STREAM)}"
    if not args.quiet:
        print(f"asv demo: mission {mission.name!r} ({len(mission.tasks)} tasks) in world {world.name!r} at "
              f"{args.speed:g}x; report in {out}", flush=True)
        print(f"asv demo: operators: asv op --connect {op_ep} --vehicle-id {args.vehicle_id} status", flush=True)
    proc = _start_sim(out, args, world_path, api_port, gcs_port, sim_ep)
    try:
        _wait_ready(proc, out / "sim.stderr")
        result = asyncio.run(_fly(args, out, mission, world, library, api_port, sim_ep, op_ep))
    except RuntimeError as exc:
        print(f"asv demo: {exc}", file=sys.stderr)
        return 1
    except KeyboardInterrupt:
        print("asv demo: interrupted", file=sys.stderr)
        return 130
    finally:
        _stop_sim(proc)
    if not args.quiet:
        s = result
        print(f"asv demo: mission {s['status']}: {s['tasks_done']}/{s['tasks_total']} tasks, "
              f"{s['distance_flown_m']} m flown in {s['mission_time_s']} s (vehicle time), "
              f"{s['replans']} replans, min clearance {s['min_clearance_m']} m; report: {out / 'summary.md'}",
              flush=True)
    return 0 if result.get("succeeded") else 1


async def _fly(args, out: Path, mission, world, library, api_port: int, sim_ep: str, op_ep: str) -> dict:
    import numpy as np

    from companion.app import CompanionApp
    from companion.clock import ScaledClock
    from companion.config import load_config
    from companion.executive.component import install_executive
    from companion.report import RunRecord, write_report
    from companion.zenoh_iface import zenoh_config
    from mavlink_bridge import System
    from mavlink_bridge.tlog import TlogWriter
    import zenoh

    # the companion's structured log goes to the run folder (the terminal shows the mission's progress)
    from companion.cli import _JsonFormatter
    handler = logging.FileHandler(out / "companion.log")
    handler.setFormatter(_JsonFormatter())
    root = logging.getLogger("asv")
    root.handlers[:] = [handler]
    root.setLevel(logging.INFO)
    root.propagate = False
    clock = ScaledClock(args.speed)
    cfg = load_config(None)
    cfg = cfg.replace("companion", speed=args.speed, vehicle_id=args.vehicle_id)
    tlog = TlogWriter(out / "mavlink.tlog")
    try:
        # vehicle-time dead-man scaled with the speed: a wall-time hiccup of the companion (the GIL under a
        # busy mapper) is --speed times longer in vehicle time
        system = await System.connect(f"udpin://0.0.0.0:{api_port}", clock=clock, tlog=tlog, timeout_s=30.0,
                                      deadman_s=max(0.5, 1.0 * args.speed))
    except Exception as exc:
        tlog.close()
        raise RuntimeError(f"no autopilot: {exc}") from None
    await system.wait_for(lambda s: s.position_ned_m is not None and s.link_ok, 30.0)
    # the same reasoning for the autopilot's offboard-loss failsafe (PX4 default 1.0 s at 1x)
    try:
        await system.params.set("COM_OF_LOSS_T", float(max(1.0, 1.25 * args.speed)))
    except Exception as exc:
        print(f"asv demo: could not set COM_OF_LOSS_T: {exc}", file=sys.stderr)
    session = zenoh.open(zenoh_config("peer", listen=(op_ep,), connect=(sim_ep,)))
    app = CompanionApp(cfg, clock, system, session, run_dir=out)
    occupancy = None
    mapping = None
    if not args.no_camera:
        try:
            from companion.mapping import MappingComponent
            from mapper.occupancy import OccupancyMap
            from mapper.prior import rasterize_prior
            occupancy = OccupancyMap.from_world(world)
            rasterize_prior(occupancy, world.known_only())
            mapping = app.add(MappingComponent(session, args.vehicle_id, occupancy, clock))
        except ImportError as exc:
            print(f"asv demo: mapping not available ({exc}); flying on the prior map", file=sys.stderr)
            occupancy = None
    progress = _Progress(args.quiet, clock)
    comp = install_executive(app, world, library=library, flight=args.flight, occupancy=occupancy,
                             mission=mission, on_notify=progress)
    track = app.add(_Track(system, clock))
    runner = asyncio.ensure_future(app.run())
    status = "failed"
    try:
        done = asyncio.ensure_future(comp.runtime.wait_finished())
        finished, _ = await asyncio.wait({done, runner}, timeout=args.timeout, return_when=asyncio.FIRST_COMPLETED)
        if done in finished:
            status = done.result()
        else:
            done.cancel()
            status = "timeout" if not finished else "companion stopped"
        rows = np.asarray(track.rows, dtype=float).reshape(-1, 4)
        if occupancy is not None:
            try:
                from mapper.snapshot import save_npz, save_ply
                save_ply(occupancy, out / "map.ply")
                save_npz(occupancy, out / "map.npz")
            except Exception as exc:
                print(f"asv demo: map snapshot failed: {exc}", file=sys.stderr)
        map_pts = occupancy.occupied_centers_ned_m() if occupancy is not None else None
    finally:
        app.request_stop("demo finished")
        try:
            await asyncio.wait_for(runner, 60)
        except Exception:
            pass
        try:
            session.close()
        except Exception:
            pass
    np.savetxt(out / "track.csv", rows, delimiter=",", header="time_s,north_m,east_m,down_m", comments="",
               fmt="%.3f")
    events = []
    for name in ("executive_events.jsonl", "events.jsonl"):
        f = out / name
        if f.is_file():
            for line in f.read_text().splitlines():
                try:
                    events.append(json.loads(line))
                except ValueError:
                    pass
    base = comp.runtime.base
    tasks = tuple({"label": i.label, "task": i.task, "status": i.status, "reason": i.reason} for i in base.intentions)
    extra = {"speed_factor": args.speed, "flight": args.flight,
             "planner_calls": len(comp.executor.plan_stats),
             "max_tracking_error_m": round(float(getattr(comp.flight, "max_tracking_error_m", 0.0)), 3)}
    if mapping is not None:
        try:
            st = mapping.stats()
            extra["map_frames_integrated"] = st.get("frames_integrated")
            extra["map_frames_received"] = st.get("frames_received")
        except Exception:
            pass
    (out / "planner_calls.json").write_text(json.dumps(comp.executor.plan_stats, indent=1))
    rec = RunRecord(mission.name, status, rows[:, 0], rows[:, 1:], tuple(comp.executor.planned_paths), tasks,
                    tuple(events), world, map_pts, extra)
    return write_report(out, rec)


__all__ = ["main"]
