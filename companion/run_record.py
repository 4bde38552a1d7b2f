"""The run folder's record of a flight: what ``asv report RUN_DIR`` needs, written by the companion itself.

What it is for: any companion run — the daemon flying a mission, an operator's session, the demo — leaves a
folder from which the same report is made.  Beside ``mavlink.tlog``, ``events.jsonl`` and the executive's
files (written by their own components), this component writes:

    world.yaml            the world the companion flew in (a copy: the folder stands on its own)
    track.csv             the flown track (vehicle time, local NED), sampled every ``period_s``
    planned_paths.json    every path the executor planned or flew ([label, [[n, e, d], ...]])
    planner_calls.json    one record per planner call (label, status, elapsed time, waypoints)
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


class RunRecorder:
    def __init__(self, app, *, world, occupancy=None, mapping=None, executor=None, flight=None, supervisor=None,
                 executive=None, period_s: float = 0.2):
        self.app = app
        self.world = world
        self.occupancy = occupancy
        self.mapping = mapping
        self.executor = executor
        self.flight = flight
        self.supervisor = supervisor
        self.executive = executive
        self.period_s = period_s
        self.run_dir: Path | None = Path(app.run_dir) if app.run_dir is not None else None
        self._task = None
        self._track = None

    async def start(self, tg) -> None:
        if self.run_dir is None:
            return
        self.run_dir.mkdir(parents=True, exist_ok=True)
        src = Path(self.world.source) if getattr(self.world, "source", "") else None
        if src is not None and src.is_file():
            shutil.copyfile(src, self.run_dir / "world.yaml")
        new = not (self.run_dir / "track.csv").exists()
        self._track = open(self.run_dir / "track.csv", "a", encoding="utf-8")
        if new:
            self._track.write(TRACK_HEADER + "\n")
        self._task = tg.create_task(self._sample(), name="run-track")

    async def _sample(self) -> None:
        system, clock = self.app.system, self.app.clock
        while True:
            p = system.state.position_ned_m
            if p is not None and self._track is not None:
                self._track.write(f"{clock.now_s():.3f},{p[0]:.3f},{p[1]:.3f},{p[2]:.3f}\n")
                self._track.flush()
            await clock.sleep(self.period_s)

    async def stop(self) -> None:
        await cancel_and_wait(self._task)
        self._task = None
        if self._track is not None:
            self._track.close()
            self._track = None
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
            (d / "planner_calls.json").write_text(json.dumps(self.executor.plan_stats, indent=1))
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


__all__ = ["RunRecorder", "TRACK_HEADER"]
