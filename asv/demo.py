"""``asv demo``: fly the default inspection mission in simulation and write the run's report.

What it is for: the project's main job in one command, and only a launcher, as on a vehicle: it validates the
mission (before anything starts), starts ``asv sim`` (free ports, ``--speed``, camera on) and ``asv companion``
(the deployed daemon, the whole system: mapper, planner, path monitor, Control Manager, Primitive Supervisor,
BDI executive) as child processes, shows the mission's progress from the companion's zenoh events, and when the
companion has ended writes the report of its run folder (``asv report RUN_DIR`` writes the same for any run).

The report folder (``--out``) is the companion's run folder:

    mavlink.tlog             every MAVLink packet, both ways
    events.jsonl             companion events; executive_events.jsonl: the executive's progress
    companion.log            the companion's structured log (JSON lines)
    executive_intentions.jsonl, executive_checkpoint.json
    world.yaml, track.csv, planned_paths.json, planner_calls.json, primitives.json, run.json
    map.ply, map.npz         the final occupancy map
    run.mcap                 the run's Foxglove channels (companion/foxglove_view.py; configs/foxglove/layout.json)
    attitude.csv, control.csv, camera.json, viz.json
    summary.json, summary.md, report.html, top_view.png, side_view.png, timeline.png, tracking.png,
    coverage.png             (companion/report.py)
    sim.stderr               the simulator's log
    link_proxy.json          with --link SPEC: the bad link's statistics per direction (asv/launchers/linkproxy.py)

Exit code 0 only when the mission succeeded; 1 when it failed; 2 on bad arguments or a bad mission.
Operators can join while it runs: ``asv op --connect tcp/127.0.0.1:PORT status`` (printed at start).
"""

from __future__ import annotations

import argparse
import json
import signal
import subprocess
import sys
import threading
import time
from pathlib import Path

from asv.launchers.ports import free_tcp_port
from asv.launchers.sim import LaunchError, child_env, start_sim

PROGRESS_KINDS = ("mission_started", "task_started", "plan_failed", "action_failed", "task_done", "task_failed",
                  "mission_failing", "paused", "resumed", "takeover", "handback", "mission_succeeded",
                  "mission_failed", "mission_resumed", "replan", "brake", "escape")


def _parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="asv demo", description="fly the default inspection mission in simulation")
    p.add_argument("--speed", type=float, default=4.0, help="simulation speed, x real time (default 4)")
    p.add_argument("--out", help="report folder (default: runs/demo-<time>)")
    p.add_argument("--mission", help="mission file (default: configs/missions/inspection.yaml)")
    p.add_argument("--world", help="world file (default: the mission's world)")
    p.add_argument("--no-camera", action="store_true", help="no stereo camera and no mapping (faster)")
    p.add_argument("--camera-rate", type=float, default=None,
                   help="camera rate, Hz of vehicle time (default: 10/speed, at least 1: the mapper keeps up)")
    p.add_argument("--timeout", type=float, default=1800.0, help="give up after this many wall seconds")
    p.add_argument("--vehicle-id", default="asv1")
    p.add_argument("--zenoh-listen", metavar="ENDPOINT", help="where operators connect (default: a free tcp port)")
    p.add_argument("--set", action="append", default=[], metavar="SECTION.FIELD=VALUE",
                   help="a companion setting (asv companion --set), repeatable")
    p.add_argument("--quiet", action="store_true", help="no progress lines on stdout")
    p.add_argument("--link", metavar="SPEC", help="a bad link between the sim and the companion "
                   "(asv/launchers/linkproxy.py), e.g. loss=0.2,jitter_ms=100; its statistics go to link_proxy.json")
    return p


class _Progress:
    """Terminal progress from the companion's events on zenoh: a progress bar (rich) with the current task, tasks
    done of the mission's, elapsed time and an ETA (from the pace of the tasks done so far: tasks differ in
    length, so it firms up as the mission goes), and one line per task / plan event above it.  Without a terminal
    (a pipe, a log file) only the lines are printed."""

    def __init__(self, quiet: bool, total_tasks: int):
        from rich.console import Console
        from rich.progress import BarColumn, MofNCompleteColumn, Progress, TextColumn, TimeElapsedColumn

        from asv.bench.report import MeanPaceEta
        self.quiet = quiet
        self.t0 = time.monotonic()
        self.lock = threading.Lock()
        self.console = Console(highlight=False, soft_wrap=True)
        self.bar = Progress(TextColumn("{task.description:<28.28}"), BarColumn(bar_width=30), MofNCompleteColumn(),
                            TextColumn("tasks"), TimeElapsedColumn(), MeanPaceEta(),
                            console=self.console, disable=quiet or not self.console.is_terminal)
        self.task = self.bar.add_task("starting", total=max(1, total_tasks))

    def __enter__(self) -> "_Progress":
        self.bar.start()
        return self

    def __exit__(self, *exc) -> None:
        self.bar.stop()

    def __call__(self, sample) -> None:
        if self.quiet:
            return
        try:
            e = json.loads(sample.payload.to_bytes())
        except ValueError:
            return
        kind = e.get("kind")
        if kind not in PROGRESS_KINDS:
            return
        what = e.get("label") or e.get("mission") or ""
        extra = e.get("reason") or e.get("plan") or e.get("strategy") or ""
        t_v = e.get("t_s", e.get("time_s"))
        tv = f"{t_v:6.1f}" if isinstance(t_v, (int, float)) else "     -"
        with self.lock:
            if kind == "task_started":
                self.bar.update(self.task, description=str(what))
            elif kind in ("task_done", "task_failed"):
                self.bar.advance(self.task, 1)
            elif kind in ("mission_succeeded", "mission_failed"):
                self.bar.update(self.task, description=kind.replace("_", " "))
            self.bar.console.print(f"[{time.monotonic() - self.t0:6.1f} s | vehicle {tv} s] {kind:<18} {what}"
                                   + (f"  ({extra})" if extra else ""), markup=False, highlight=False)


def _stop(proc: subprocess.Popen, timeout_s: float = 30.0) -> int:
    if proc.poll() is None:
        proc.send_signal(signal.SIGTERM)
        try:
            proc.wait(timeout=timeout_s)
        except subprocess.TimeoutExpired:
            proc.kill()
            proc.wait(timeout=5)
    return proc.returncode


def main(argv: list[str]) -> int:
    args = _parser().parse_args(argv)
    if not (0 < args.speed <= 50):
        print(f"asv demo: --speed must be in (0, 50], got {args.speed}", file=sys.stderr)
        return 2
    link_spec = None
    if args.link is not None:
        from asv.launchers.linkproxy import LinkSpecError, parse_link_spec
        try:
            link_spec = parse_link_spec(args.link)
        except LinkSpecError as exc:
            print(f"asv demo: --link: {exc}", file=sys.stderr)
            return 2
    from asv_common.resources import config_path
    from companion.executive.missions import load_mission
    from companion.executive.plan_library import load_plan_library
    from asv_common.world import load_world
    from asv_common.yamlio import ConfigError
    mission_path = Path(args.mission) if args.mission else config_path("missions/inspection.yaml")
    from asv_common.profiles import load_profiles
    try:
        library = load_plan_library(config_path("plan_library.yaml"))
        profiles = tuple(load_profiles(config_path("profiles.yaml")).names)
        world = load_world(args.world) if args.world else None
        mission = load_mission(mission_path, library, world, profiles=profiles)
        if world is None:
            world = load_world(mission.world_path)
    except ConfigError as exc:
        print(f"asv demo: {exc}", file=sys.stderr)
        return 2
    world_path = str(Path(args.world).resolve()) if args.world else str(Path(mission.world_path).resolve())
    out = Path(args.out) if args.out else Path("runs") / time.strftime("demo-%Y%m%d-%H%M%S")
    try:
        out.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        print(f"asv demo: cannot make the report folder {out}: {exc.strerror or exc}", file=sys.stderr)
        return 2
    out = out.resolve()
    op_ep = args.zenoh_listen or f"tcp/127.0.0.1:{free_tcp_port()}"
    if not args.quiet:
        print(f"asv demo: mission {mission.name!r} ({len(mission.tasks)} tasks) in world {world.name!r} at "
              f"{args.speed:g}x; report in {out}", flush=True)
        print(f"asv demo: operators: asv op --connect {op_ep} --vehicle-id {args.vehicle_id} status", flush=True)
    sim_args = ["--vehicle-id", args.vehicle_id,
                # the offboard-loss failsafe (PX4 default 1.0 s) counts vehicle seconds: at --speed X a
                # wall-time hiccup of the companion is X times longer; give it about 1.25 s of wall time
                "--param", f"COM_OF_LOSS_T={max(1.0, 1.25 * args.speed):g}"]
    if not args.no_camera:
        rate = args.camera_rate if args.camera_rate is not None else max(1.0, 10.0 / args.speed)
        sim_args += ["--camera-rate", repr(float(rate))]
    try:
        sim = start_sim(out, speed=args.speed, world=world_path, camera=not args.no_camera, extra_args=sim_args,
                        stderr_name="sim.stderr", check_exit=False)
    except LaunchError as exc:
        print(f"asv demo: {exc}", file=sys.stderr)
        return 1
    autopilot_port = sim.api_port
    proxy = None
    if link_spec is not None:
        from asv.launchers.linkproxy import LinkProxy
        from asv.launchers.ports import free_udp_port
        autopilot_port = free_udp_port()
        try:
            proxy = LinkProxy(link_spec, sim.api_port, autopilot_port).start()
        except OSError as exc:
            sim.stop()
            print(f"asv demo: --link: cannot bind the sim's port {sim.api_port}: {exc.strerror or exc}",
                  file=sys.stderr)
            return 1
        if not args.quiet:
            print(f"asv demo: link {link_spec} between the sim and the companion", flush=True)
    cmd = [sys.executable, "-m", "asv", "companion", "--autopilot", f"udpin://127.0.0.1:{autopilot_port}",
           "--speed", repr(float(args.speed)), "--run-dir", str(out), "--vehicle-id", args.vehicle_id,
           "--zenoh-listen", op_ep, "--zenoh-connect", sim.zenoh_endpoint, "--mission", str(mission_path.resolve()),
           "--on-mission-end", "exit",
           # the companion's own dead-man: at least 1 s of wall time (a loaded machine at --speed X)
           "--set", "bridge.deadman_min_wall_s=1.0"]
    if args.world:
        cmd += ["--world", world_path]
    if args.no_camera:
        cmd += ["--set", "mapping.enabled=false"]
    for item in args.set:
        cmd += ["--set", item]
    session = None
    comp = None
    rc_companion = None
    try:
        log = open(out / "companion.log", "wb")
        try:
            comp = subprocess.Popen(cmd, cwd=str(out), stdin=subprocess.DEVNULL, stdout=log, stderr=log,
                                    env=child_env())
        finally:
            log.close()
        progress = _Progress(args.quiet, len(mission.tasks))
        try:
            import zenoh

            from companion.zenoh_iface import zenoh_config
            session = zenoh.open(zenoh_config("peer", connect=(op_ep,)))
            session.declare_subscriber(f"asv/{args.vehicle_id}/events", progress)
        except Exception as exc:         # progress is a courtesy: the flight does not depend on it
            print(f"asv demo: no progress display ({exc})", file=sys.stderr)
        with progress:
            try:
                rc_companion = comp.wait(timeout=args.timeout)
            except subprocess.TimeoutExpired:
                print(f"asv demo: the mission did not end within {args.timeout:g} s; stopping", file=sys.stderr)
                rc_companion = _stop(comp)
    except KeyboardInterrupt:
        print("asv demo: interrupted", file=sys.stderr)
        if comp is not None:
            _stop(comp)
        sim.stop()
        if proxy is not None:
            proxy.stop()
        return 130
    finally:
        if session is not None:
            try:
                session.close()
            except Exception as exc:  # closing at exit: say it, nothing else to do
                print(f"asv demo: zenoh close: {exc}", file=sys.stderr)
        if comp is not None and comp.poll() is None:
            _stop(comp)
        sim.stop()
        if proxy is not None:
            proxy.stop()
            (out / "link_proxy.json").write_text(json.dumps(proxy.stats(), indent=1))
            if not args.quiet:
                up, down = proxy.up.stats, proxy.down.stats
                print(f"asv demo: link: sim->companion {up.lost}/{up.received} lost, companion->sim "
                      f"{down.lost}/{down.received} lost (link_proxy.json)", flush=True)
    from companion.report import RunFolderError, report_run_dir
    try:
        s = report_run_dir(out)
    except RunFolderError as exc:
        tail = (out / "companion.log").read_text(errors="replace")[-3000:] if (out / "companion.log").is_file() else ""
        print(f"asv demo: no report: {exc} (companion exit code {rc_companion})\n{tail}", file=sys.stderr)
        return 1
    if not args.quiet:
        print(f"asv demo: mission {s['status']}: {s['tasks_done']}/{s['tasks_total']} tasks, "
              f"{s['distance_flown_m']} m flown in {s['mission_time_s']} s (vehicle time), "
              f"{s['replans']} replans, {s['collisions']} collisions, {s['touches']} touches, "
              f"min clearance {s['min_clearance_m']} m, max tracking error "
              f"{s.get('max_tracking_error_m')} m; report: {out / 'summary.md'}", flush=True)
    return 0 if s.get("succeeded") and rc_companion == 0 else 1


__all__ = ["main"]


if __name__ == "__main__":
    raise SystemExit(main(sys.argv[1:]))
