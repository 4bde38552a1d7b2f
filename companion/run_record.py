"""The run folder's record of a flight: what ``asv report RUN_DIR`` needs, written by the companion itself.

What it is for: any companion run — the daemon flying a mission, an operator's session, the demo — leaves a
folder from which the same report is made.  Beside ``mavlink.tlog``, ``events.jsonl`` and the executive's
files (written by their own components), this component writes:

    world.yaml            the world the companion flew in (a copy: the folder stands on its own)
    track.csv             the flown track (vehicle time, local NED), sampled every ``period_s``
    motion.csv            the attitude and velocity at the same instants (roll, pitch, yaw; velocity NED): where
                          the camera looked, for the report's inspection coverage, and the speed as the autopilot
                          estimated it (a file of its own: track.csv keeps its four columns)
    control.csv           the Primitive Supervisor's tracking every ``control_period_s``: the running primitive,
                          the active profile and its e_max, and the largest tracking error of the cycles in the
                          interval (a feed listener sees every 50 Hz cycle, so peaks are not lost to sampling)
    planned_paths.json    every path the executor planned or flew ([label, [[n, e, d], ...]])
    planner_calls.json    one record per planner call (label, status, elapsed time, waypoints, t_s: the vehicle
                          time the result was seen, within ``control_period_s``)
    primitives.json       one record per primitive the supervisor flew (status, profile, tracking errors)
    map.npz, map.ply      the final occupancy map (when the mapper ran)
    run.json              mission, its status, and the run's figures (max tracking error, replans, frames)

The track is appended while flying (a killed companion still leaves it); the rest is written at stop.
Consumes: the app, the world, the executor, flight adapter, supervisor, executive and mapping components.
"""

from __future__ import annotations

import json
import logging
import shutil
from dataclasses import asdict, is_dataclass
from pathlib import Path

from mavlink_bridge.aio import cancel_and_wait

log = logging.getLogger("asv.companion")

TRACK_HEADER = "time_s,north_m,east_m,down_m"
MOTION_HEADER = "time_s,roll_rad,pitch_rad,yaw_rad,vel_north_m_s,vel_east_m_s,vel_down_m_s"
CONTROL_HEADER = "time_s,primitive,profile,e_max_m,tracking_error_max_m"


class RunRecorder:
    def __init__(self, app, *, world, occupancy=None, mapping=None, executor=None, flight=None, supervisor=None,
                 executive=None, period_s: float = 0.2, control_period_s: float = 0.1):
        self.app = app
        self.world = world
        self.occupancy = occupancy
        self.mapping = mapping
        self.executor = executor
        self.flight = flight
        self.supervisor = supervisor
        self.executive = executive
        self.period_s = period_s
        self.control_period_s = control_period_s
        self.run_dir: Path | None = Path(app.run_dir) if app.run_dir is not None else None
        self._task = None
        self._track = None
        self._motion = None
        self._err_prim = ""
        self._control = None
        self._err_max: float | None = None
        self._call_times: list[float] = []

    def _on_feed(self) -> None:
        """Every setpoint the supervisor feeds (50 Hz): keep the interval's largest tracking error."""
        sup = self.supervisor
        if sup.running is None:
            return
        e = float(sup.last_error_m)
        if self._err_max is None or e > self._err_max:
            self._err_max = e
            self._err_prim = sup.running

    async def start(self, tg) -> None:
        if self.run_dir is None:
            return
        self.run_dir.mkdir(parents=True, exist_ok=True)
        src = Path(self.world.source) if getattr(self.world, "source", "") else None
        if src is not None and src.is_file():
            shutil.copyfile(src, self.run_dir / "world.yaml")
        self._track = self._open_csv("track.csv", TRACK_HEADER)
        self._motion = self._open_csv("motion.csv", MOTION_HEADER)
        if self.supervisor is not None:
            self._control = self._open_csv("control.csv", CONTROL_HEADER)
            self.supervisor.feed_listeners.append(self._on_feed)
        self._task = tg.create_task(self._sample(), name="run-track")

    def _open_csv(self, name: str, header: str):
        path = self.run_dir / name
        new = not path.exists()
        f = open(path, "a", encoding="utf-8")
        if new:
            f.write(header + "\n")
        return f

    async def _sample(self) -> None:
        system, clock = self.app.system, self.app.clock
        every = max(1, int(round(self.period_s / self.control_period_s)))
        k = 0
        while True:
            now = clock.now_s()
            st = system.state
            p = st.position_ned_m
            if k % every == 0 and p is not None and self._track is not None:
                self._track.write(f"{now:.3f},{p[0]:.3f},{p[1]:.3f},{p[2]:.3f}\n")
                self._track.flush()
                a, v = st.attitude, st.velocity_ned_m_s
                if a is not None and v is not None:
                    self._motion.write(f"{now:.3f},{a.roll_rad:.4f},{a.pitch_rad:.4f},{a.yaw_rad:.4f},"
                                       f"{v[0]:.3f},{v[1]:.3f},{v[2]:.3f}\n")
                    self._motion.flush()
            if self._control is not None:
                self._control_row(now)
            if self.executor is not None:
                self._call_times += [round(now, 3)] * (len(self.executor.plan_stats) - len(self._call_times))
            k += 1
            await clock.sleep(self.control_period_s)

    def _control_row(self, now: float) -> None:
        sup = self.supervisor
        err, self._err_max = self._err_max, None
        if err is None:
            return                              # between primitives: nothing is tracked
        prof = sup.control.active
        self._control.write(f"{now:.3f},{self._err_prim or ''},{prof.name if prof else ''},"
                            f"{'' if prof is None else f'{prof.e_max_m:.4f}'},"
                            f"{'' if err is None else f'{err:.4f}'}\n")
        self._control.flush()

    async def stop(self) -> None:
        await cancel_and_wait(self._task)
        self._task = None
        if self.supervisor is not None and self._on_feed in self.supervisor.feed_listeners:
            self.supervisor.feed_listeners.remove(self._on_feed)
        for f in (self._track, self._motion, self._control):
            if f is not None:
                f.close()
        self._track = self._motion = self._control = None
        if self.run_dir is None:
            return
        try:
            import asyncio
            await asyncio.to_thread(self.write)     # the map snapshot takes a while: not on the event loop
        except OSError as exc:
            log.error("run record not written: %s", exc)

    def figures(self) -> dict:
        out: dict = {}
        if self.flight is not None:
            out["max_tracking_error_m"] = round(float(getattr(self.flight, "max_tracking_error_m", 0.0)), 3)
        if self.executor is not None:
            out["planner_calls"] = len(self.executor.plan_stats)
            out["replans"] = int(self.executor.replans)
            out["monitor_decisions"] = len(self.executor.monitor_decisions)
        if self.mapping is not None:
            st = self.mapping.stats()
            out["map_frames_integrated"] = st.get("frames_integrated")
            out["map_frames_received"] = st.get("frames_received")
        if self.supervisor is not None:
            cm = self.supervisor.control
            out["profile_switches"] = len(cm.switches)
            out["speed_scale"] = {k: round(v, 3) for k, v in cm.speed_scale.items()}
        return out

    def write(self) -> None:
        d = self.run_dir
        assert d is not None
        if self.executor is not None:
            paths = [[label, [list(map(float, q[:3])) for q in path]] for label, path in self.executor.planned_paths]
            (d / "planned_paths.json").write_text(json.dumps(paths))
            calls = [{**c, "t_s": self._call_times[i] if i < len(self._call_times) else None}
                     for i, c in enumerate(self.executor.plan_stats)]
            (d / "planner_calls.json").write_text(json.dumps(calls, indent=1))
        if self.flight is not None:
            prims = [_plain(r) for r in getattr(self.flight, "results", [])]
            (d / "primitives.json").write_text(json.dumps(prims, indent=1, default=str))
        if self.occupancy is not None:
            from mapper.snapshot import save_npz, save_ply
            try:
                save_ply(self.occupancy, d / "map.ply")
                save_npz(self.occupancy, d / "map.npz")
            except (OSError, ValueError) as exc:
                log.error("map snapshot not written: %s", exc)
        run = {"vehicle_id": self.app.vehicle_id, "speed": self.app.config.companion.speed,
               "world": self.world.name, "stop_reason": self.app.stop_reason, "failed": self.app.failed}
        if self.executive is not None:
            rt = self.executive.runtime
            base = rt.base
            run.update({"mission": base.mission, "mission_status": base.mission_status,
                        "mission_reason": base.mission_reason,
                        "tasks": [{"label": i.label, "task": i.task, "status": i.status, "reason": i.reason}
                                  for i in base.intentions]})
        run["figures"] = self.figures()
        (d / "run.json").write_text(json.dumps(run, indent=1, default=str))


def _plain(o):
    if is_dataclass(o):
        return {k: (v.value if hasattr(v, "value") and hasattr(v, "name") else v) for k, v in asdict(o).items()}
    return o


__all__ = ["CONTROL_HEADER", "MOTION_HEADER", "RunRecorder", "TRACK_HEADER"]
