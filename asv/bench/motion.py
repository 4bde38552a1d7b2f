"""``asv bench motion``: the trajectory core and the low-level supervision, in figures.

- per-cycle compute time of ``TrajectoryGenerator.update`` and the build time of a multi-waypoint
  flight, ruckig engine vs the quintic-polynomial engine (the seed's method);
- a reference course per controller profile (FlyLinearTo through waypoints, FlyCircular, FlyArc):
  time to complete, smoothness (RMS and peak jerk of the reference), largest corner deviation;
- tracking error per profile and engine on ``sim_autopilot.SimVehicle`` (the JSBSim vehicle and its
  cascaded controllers, stepped offline with the reference at 50 Hz: no MAVLink, deterministic);
- with ``--sim``: the same course flown by the Primitive Supervisor against ``asv sim`` as a process over
  MAVLink (ruckig engine; with and without acceleration feed-forward), tracking error per profile, after
  a first square from which the Control Manager learns the speed that keeps e_max.
"""

from __future__ import annotations

import argparse
import asyncio
import math
import time

import numpy as np

from asv.bench.report import Figure, percentile

PROFILES = ("cont1", "cont2", "cont3")           # flown against asv sim with --sim
OFFLINE_PROFILES = ("transit",) + PROFILES       # transit: the asv addition for free-space transit
SCALE = {"transit": 3.0, "cont1": 1.2, "cont2": 0.6, "cont3": 0.3}
DT = 0.02
ALT = 2.0


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("--sim", action="store_true", help="also fly the course against asv sim (a process)")
    p.add_argument("--speed", type=float, default=4.0, help="asv sim --speed for --sim (default 4)")
    p.add_argument("--cycles", type=int, default=20000, help="update() calls timed per engine")


def _course(k: float):
    from planner.primitives import arc_path, circle_path
    s2 = math.sqrt(0.5)
    return [
        [(k, 0, -ALT), (k, k, -ALT), (0, k, -ALT - 0.3 * k), (0, 0, -ALT)],
        [circle_path((0, 0, -ALT), (k, k, -ALT), (0, 2 * k, -ALT))],
        [arc_path((0, 0, -ALT), (2 * k, 0, -ALT), (k - k * s2, -k * s2, -ALT))],
    ]


def _limits(profile: str):
    from asv_common.profiles import load_profiles
    from companion.control_manager import ControlManager
    cm = ControlManager(load_profiles())
    return cm.select(None, profile=profile).limits


def _timing(engine: str, cycles: int) -> list[Figure]:
    from planner.motion_types import TrajectoryState
    from planner.trajectory import TrajectoryGenerator
    lim = _limits("cont1")
    rng = np.random.default_rng(0)
    wps = [tuple(rng.uniform(-5, 5, 2)) + (-ALT,) for _ in range(10)]
    builds, per = [], []
    done = 0
    while done < cycles:
        g = TrajectoryGenerator(lim, DT, start=TrajectoryState((0.0, 0.0, -ALT)), engine=engine)
        t0 = time.perf_counter()
        g.set_waypoints(wps)
        builds.append(time.perf_counter() - t0)
        while not g.done and done < cycles:
            t0 = time.perf_counter()
            g.update()
            per.append(time.perf_counter() - t0)
            done += 1
    # online recomputation: a new target every cycle (replanning from a moving state)
    g = TrajectoryGenerator(lim, DT, start=TrajectoryState((0.0, 0.0, -ALT)), engine=engine)
    g.set_waypoints([(5.0, 0.0, -ALT)])
    replans = []
    for i in range(min(300, cycles // 10)):
        g.update()
        t0 = time.perf_counter()
        g.set_waypoints([(5.0, 0.01 * i, -ALT)])
        replans.append(time.perf_counter() - t0)
    ctx = {"engine": engine}
    return [Figure("update per cycle p50", percentile(per, 50) * 1e6, "us", ctx),
            Figure("update per cycle p95", percentile(per, 95) * 1e6, "us", ctx),
            Figure("build 10-waypoint flight p50", percentile(builds, 50) * 1e3, "ms", ctx),
            Figure("replan from moving state p50", percentile(replans, 50) * 1e3, "ms", ctx)]


def _reference(engine: str, profile: str):
    from planner.motion_types import SegmentKind, TrajectoryState
    from planner.trajectory import TrajectoryGenerator
    lim = _limits(profile)
    samples = []
    g = TrajectoryGenerator(lim, DT, start=TrajectoryState((0.0, 0.0, -ALT)), engine=engine)
    for items in _course(SCALE[profile]):
        g.append(items)
        while not g.done:
            samples.append(g.update())
    A = np.array([s.acc_ned_m_s2 for s in samples])
    J = np.diff(A, axis=0) / DT
    jn = np.linalg.norm(J, axis=1)
    dev = max((i.max_path_deviation_m for i in g.segment_infos() if i.kind is SegmentKind.LINEAR), default=0.0)
    return samples, g.time_s, float(np.sqrt(np.mean(jn ** 2))), float(jn.max()), dev


def _track_offline(samples, profile: str, use_acc: bool = True) -> list[float]:
    """Tracking error of sim_autopilot.SimVehicle fed the reference at 50 Hz (offline, no MAVLink)."""
    from asv_common.profiles import load_profiles
    from sim_autopilot.types import CommandKind, FlightCommand
    from sim_autopilot.vehicle import SimVehicle
    prof = load_profiles().by_name(profile)
    v = SimVehicle(None, prof, start_pos_ned_m=(0.0, 0.0, -ALT))
    for _ in range(int(2.0 / DT)):
        v.step(DT, FlightCommand(CommandKind.TRAJECTORY, pos_ned_m=(0.0, 0.0, -ALT), yaw_rad=0.0))
    errs = []
    for s in samples:
        st = v.step(DT, FlightCommand(CommandKind.TRAJECTORY, pos_ned_m=s.pos_ned_m, vel_ned_m_s=s.vel_ned_m_s,
                                      acc_ned_m_s2=s.acc_ned_m_s2 if use_acc else None, yaw_rad=s.yaw_rad))
        errs.append(math.dist(st.pos_ned_m, s.pos_ned_m))
    return errs


def _err_figures(errs, ctx) -> list[Figure]:
    return [Figure("tracking error mean", float(np.mean(errs)), "m", ctx),
            Figure("tracking error p95", percentile(errs, 95), "m", ctx),
            Figure("tracking error max", float(np.max(errs)), "m", ctx)]


def _fly_sim(speed: float, profile: str, feed_acc: bool) -> tuple[list[float], float, str]:
    import tempfile
    from pathlib import Path

    from companion.clock import ScaledClock
    from asv_common.profiles import load_profiles
    from companion.control_manager import ControlManager
    from companion.supervisor import PrimitiveSupervisor, SupervisorConfig
    from mavlink_bridge import System
    from planner.primitives import FlyArc, FlyCircular, FlyLinearTo, TakeOff
    from asv.launchers.sim import start_sim

    k = SCALE[profile]
    s2 = math.sqrt(0.5)
    prims = [FlyLinearTo([(k, 0, -ALT), (k, k, -ALT), (0, k, -ALT - 0.3 * k), (0, 0, -ALT)]),
             FlyCircular((0, 0, -ALT), (k, k, -ALT), (0, 2 * k, -ALT)),
             FlyArc((0, 0, -ALT), (2 * k, 0, -ALT), (k - k * s2, -k * s2, -ALT))]

    async def main(sim):
        clock = ScaledClock(speed)
        s = await System.connect(sim.api_url, clock=clock, timeout_s=30, deadman_s=2.0)
        try:
            await s.wait_for(lambda st: st.health.all_ok and st.position_ned_m is not None, 30)
            cm = ControlManager(load_profiles(), s.params)
            sup = PrimitiveSupervisor(s, clock, cm, SupervisorConfig(feed_acceleration=feed_acc))
            r = await sup.execute(TakeOff(ALT), profile=profile)
            if not r.ok:
                return [], 0.0, f"takeoff {r.status.value}: {r.message}"
            # the first square teaches the Control Manager the speed at which e_max holds (observe())
            calib = await sup.execute(prims[0], profile=profile)
            scale = cm.speed_scale.get(profile, 1.0)
            total, n, t = 0.0, 0, 0.0
            status = "succeeded"
            errs = []
            p95s = []
            for p in prims:
                r = await sup.execute(p, profile=profile)
                errs.append(r.max_tracking_error_m)
                p95s.append(r.p95_tracking_error_m)
                total += r.mean_tracking_error_m * r.cycles
                n += r.cycles
                t += r.duration_s
                if not r.ok:
                    status = f"{r.primitive} {r.status.value}"
            await sup.stop()
            return [total / max(1, n), max(errs), max(p95s), calib.p95_tracking_error_m, scale], t, status
        finally:
            await s.close()

    with tempfile.TemporaryDirectory() as d:
        with start_sim(Path(d), speed=speed) as sim:
            return asyncio.run(asyncio.wait_for(main(sim), 300))


def run(args) -> list[Figure]:
    figs: list[Figure] = []
    for engine in ("ruckig", "quintic"):
        figs += _timing(engine, args.cycles if engine == "ruckig" else max(2000, args.cycles // 5))
    for profile in OFFLINE_PROFILES:
        for engine in ("ruckig", "quintic"):
            samples, t, jrms, jmax, dev = _reference(engine, profile)
            ctx = {"engine": engine, "profile": profile}
            figs += [Figure("reference course time", t, "s", ctx),
                     Figure("reference |jerk| rms", jrms, "m/s^3", ctx),
                     Figure("reference |jerk| max", jmax, "m/s^3", ctx),
                     Figure("corner deviation max", dev, "m", ctx)]
            errs = _track_offline(samples, profile)
            figs += _err_figures(errs, {**ctx, "vehicle": "SimVehicle offline", "e_max_m": _limits(profile).e_max_m})
    if args.sim:
        for profile in PROFILES:
            for acc in (True, False):
                (mean_max, t, status) = _fly_sim(args.speed, profile, acc)
                ctx = {"engine": "ruckig", "profile": profile, "vehicle": f"asv sim x{args.speed:g}",
                       "acc_ff": acc, "result": status, "e_max_m": _limits(profile).e_max_m}
                if mean_max:
                    figs += [Figure("sim first square p95 (before learning)", mean_max[3], "m", ctx),
                             Figure("sim learnt speed scale", mean_max[4], "", ctx),
                             Figure("sim tracking error mean", mean_max[0], "m", ctx),
                             Figure("sim tracking error p95 (worst primitive)", mean_max[2], "m", ctx),
                             Figure("sim tracking error max", mean_max[1], "m", ctx),
                             Figure("sim course time", t, "s", ctx)]
                else:
                    figs.append(Figure("sim tracking error max", float("nan"), "m", ctx))
    return figs
