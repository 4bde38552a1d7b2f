"""A vehicle's part in a fleet on one zenoh network, and the operator's fleet view.

What it is for: many companions share one zenoh network through routers (``asv router``); each must be found by
its ``asv/<id>/…`` keys without a list kept anywhere, and an operator must see them all at once.

- ``FleetPresence`` (a companion component): declares the liveliness token ``asv/<id>/alive`` while the companion
  runs (zenoh withdraws it by itself when the session or the process dies: a killed vehicle disappears).
- ``FleetDeconfliction`` (a companion component): this vehicle's committed trajectory out, the others' in, the
  mission held for a vehicle with the right of way (the rule: ``companion.deconflict``).
- ``mission_summary(runtime)``: the executive's mission, status and current task, the ``telemetry/mission`` topic
  and a part of ``asv/<id>/status``.
- ``discover(session)``: the vehicle ids whose tokens are alive (a liveliness query on ``asv/*/alive``);
  ``fleet_status(session, ids)``: each vehicle's ``asv/<id>/status`` snapshot (one query per vehicle: no wildcard
  query is ever sent to a companion); ``fleet_rows`` / ``fleet_table``: what ``asv op fleet`` prints.

Consumes: a zenoh session.  Produces: the token, the rows (dicts: vehicle id, mode, armed, landed state, NED
position m, battery fraction, mission, status, current task).
"""

from __future__ import annotations

import json
import logging
from typing import Any

log = logging.getLogger("asv.companion")

ALIVE = "alive"


def alive_key(vehicle_id: str) -> str:
    return f"asv/{vehicle_id}/{ALIVE}"


class FleetPresence:
    """``asv/<id>/alive`` while the companion runs."""

    def __init__(self, session, vehicle_id: str):
        self.session = session
        self.vehicle_id = vehicle_id
        self.token = None

    async def start(self, tg) -> None:
        self.token = self.session.liveliness().declare_token(alive_key(self.vehicle_id))

    async def stop(self) -> None:
        tok, self.token = self.token, None
        if tok is not None:
            try:
                tok.undeclare()
            except Exception as exc:     # the session closed first: zenoh withdrew the token already
                log.debug("liveliness token undeclare: %s", exc)


def mission_summary(runtime) -> dict:
    """The mission, its status and the task being flown now (``telemetry/mission``)."""
    base = runtime.base
    current = base.intention(base.active) if base.active is not None else None
    done = sum(1 for i in base.intentions if i.status == "done")
    return {"mission": base.mission, "mission_status": base.mission_status, "paused": base.paused,
            "control": base.control, "task": current.label if current is not None else None,
            "tasks_done": done, "tasks_total": len(base.intentions)}


# ---------------------------------------------------------------------------------------------- deconfliction


TRAJECTORY_KEY = "executive/trajectory"


class FleetDeconfliction:
    """Publishes this vehicle's committed trajectory; holds its mission for vehicles with the right of way.

    Every ``settings.period_s`` (vehicle time): the supervisor's reference ahead (``predicted_path``) becomes a
    ``SharedTrajectory`` in wall time (``wall_s()`` now, vehicle seconds divided by ``speed``) and is published on
    ``asv/<id>/executive/trajectory``; the others' (``asv/*/executive/trajectory``, forgotten after ``stale_s``) are
    checked (``companion.deconflict``).  A predicted conflict with a vehicle that has the right of way while the
    mission flies pauses it (``deconfliction_hold``); once the rest of the interrupted trajectory, started now,
    and the hold position are clear for ``clear_checks`` checks in a row, the mission resumes
    (``deconfliction_resume``).  An operator's own pause, takeover or goto is never undone here."""

    def __init__(self, session, vehicle_id: str, *, clock, wall_s, speed: float, supervisor, runtime, settings,
                 radius_m: float, publish=None, event=None):
        self.session = session
        self.vehicle_id = vehicle_id
        self.clock = clock
        self.wall_s = wall_s
        self.speed = float(speed)
        self.supervisor = supervisor
        self.runtime = runtime
        self.s = settings
        self.radius_m = float(radius_m)
        self.publish = publish or (lambda key, obj: None)
        self.event = event or (lambda kind, **d: None)
        self.others: dict[str, tuple[float, Any]] = {}       # id -> (received at, wall s; SharedTrajectory)
        self.holding: Any = None                              # the interrupted trajectory while held
        self._clear = 0
        self.holds = 0
        self.rejected = 0
        self._sub = None
        self._task = None

    async def start(self, tg) -> None:
        import asyncio
        loop = asyncio.get_running_loop()

        def on_sample(sample) -> None:
            key = str(sample.key_expr)
            data = sample.payload.to_bytes()
            loop.call_soon_threadsafe(self._on_trajectory, key, data)

        self._sub = self.session.declare_subscriber(f"asv/*/{TRAJECTORY_KEY}", on_sample)
        self._task = tg.create_task(self._run(), name="fleet-deconfliction")

    async def stop(self) -> None:
        from mavlink_bridge.aio import cancel_and_wait
        await cancel_and_wait(self._task)
        if self._sub is not None:
            try:
                self._sub.undeclare()
            except Exception:            # the session closed first
                pass

    def _on_trajectory(self, key: str, data: bytes) -> None:
        from companion.deconflict import SharedTrajectory
        parts = key.split("/")
        if len(parts) < 2 or parts[1] == self.vehicle_id or len(data) > 256 * 1024:
            return
        try:
            traj = SharedTrajectory.from_dict(json.loads(data))
        except (ValueError, UnicodeDecodeError):
            self.rejected += 1
            return
        if traj.vehicle_id != parts[1]:          # a trajectory is only taken from its own vehicle's key
            self.rejected += 1
            return
        self.others[traj.vehicle_id] = (self.wall_s(), traj)

    def own_trajectory(self, now_wall_s: float):
        from companion.deconflict import SharedTrajectory
        path, moving = self.supervisor.predicted_path(self.s.horizon_s, self.s.step_s)
        if not path:
            return None
        return SharedTrajectory(self.vehicle_id, now_wall_s, self.s.step_s / self.speed, tuple(path),
                                self.radius_m, moving)

    def _fresh_others(self, now_wall_s: float) -> dict:
        for vid in [v for v, (t, _) in self.others.items() if now_wall_s - t > self.s.stale_s]:
            del self.others[vid]
        return {vid: traj for vid, (_, traj) in self.others.items()}

    def _mission_flying(self) -> bool:
        b = self.runtime.base
        return b.mission_status == "running" and b.control == "autonomous" and not b.paused

    def check(self, mine, others: dict, now_wall_s: float) -> list:
        from companion.deconflict import conflicts_with_right_of_way
        req = self.s.min_separation_m + self.s.margin_m
        horizon = self.s.horizon_s / self.speed
        step = self.s.step_s / self.speed
        slack = self.s.slack_s / self.speed
        return conflicts_with_right_of_way(self.vehicle_id, mine, others, required_m=req, start_s=now_wall_s,
                                           horizon_s=horizon, step_s=step, slack_s=slack)

    async def step(self) -> None:
        now = self.wall_s()
        mine = self.own_trajectory(now)
        if mine is None:
            return
        self.publish(TRAJECTORY_KEY, mine.as_dict())
        others = self._fresh_others(now)
        if self.holding is not None:
            b = self.runtime.base
            if not b.paused or b.mission_status != "running" or b.control != "autonomous":
                self.holding = None          # someone else resumed, took over or ended the mission
                return
            blocked = self.check(self.holding.retimed(now), others, now) + self.check(mine, others, now)
            self._clear = 0 if blocked else self._clear + 1
            if self._clear >= self.s.clear_checks:
                ok, reason = await self.runtime.operator("resume")
                self.event("deconfliction_resume", ok=ok, reason=reason)
                self.holding = None
            return
        if not (mine.moving and self._mission_flying()):
            return
        conflicts = self.check(mine, others, now)
        if not conflicts:
            return
        c = conflicts[0]
        ok, reason = await self.runtime.operator("pause")
        self.holds += 1
        self.event("deconfliction_hold", other=c.other, ok=ok, reason=reason,
                   in_s=round((c.t_s - now) * self.speed, 2), predicted_separation_m=round(c.separation_m, 2),
                   at_ned_m=[round(x, 2) for x in c.own_ned_m], other_ned_m=[round(x, 2) for x in c.other_ned_m])
        if ok:
            self.holding = mine
            self._clear = 0

    async def _run(self) -> None:
        while True:
            try:
                await self.step()
            except Exception as exc:      # deconfliction must never stop the companion; say it and go on
                log.warning("fleet deconfliction step failed: %s", exc)
            await self.clock.sleep(self.s.period_s)


# ---------------------------------------------------------------------------------------------- the operator's view


def discover(session, *, timeout_s: float = 2.0) -> list[str]:
    """The vehicle ids with a live ``asv/<id>/alive`` token, sorted."""
    ids: set[str] = set()
    for r in session.liveliness().get(f"asv/*/{ALIVE}", timeout=timeout_s):
        if r.ok is None:
            continue
        parts = str(r.ok.key_expr).split("/")
        if len(parts) == 3 and parts[0] == "asv" and parts[2] == ALIVE:
            ids.add(parts[1])
    return sorted(ids)


def fleet_status(session, vehicle_ids: list[str], *, timeout_s: float = 3.0) -> dict[str, dict]:
    """``{vehicle_id: status reply}``: the queries go out together, the replies are awaited in turn."""
    import zenoh
    pending = {vid: session.get(f"asv/{vid}/status", timeout=timeout_s, target=zenoh.QueryTarget.ALL)
               for vid in vehicle_ids}
    out: dict[str, dict] = {}
    for vid, replies in pending.items():
        rep: dict = {"accepted": False, "reason": f"no status within {timeout_s:g} s"}
        for r in replies:
            if r.ok is None:
                continue
            try:
                rep = json.loads(r.ok.payload.to_bytes())
            except ValueError:
                rep = {"accepted": False, "reason": "status reply is not JSON"}
            break
        out[vid] = rep
    return out


def fleet_rows(statuses: dict[str, dict]) -> list[dict]:
    rows = []
    for vid in sorted(statuses):
        s = statuses[vid]
        if not s.get("accepted"):
            rows.append({"vehicle_id": vid, "reachable": False, "reason": s.get("reason")})
            continue
        p, m = s.get("pose") or {}, s.get("mission") or {}
        rows.append({"vehicle_id": vid, "reachable": True, "mode": (s.get("mode") or {}).get("mode"),
                     "armed": (s.get("armed") or {}).get("armed"),
                     "landed_state": (s.get("landed") or {}).get("landed_state"),
                     "position_ned_m": [p.get("north_m"), p.get("east_m"), p.get("down_m")],
                     "battery_remaining": (s.get("battery") or {}).get("remaining"),
                     "mission": m.get("mission"), "mission_status": m.get("mission_status"), "task": m.get("task"),
                     "tasks_done": m.get("tasks_done"), "tasks_total": m.get("tasks_total"),
                     "holder": (s.get("autonomy") or {}).get("holder")})
    return rows


def fleet_table(rows: list[dict]) -> str:
    def f(v: Any, nd: int = 1) -> str:
        return "-" if v is None else (f"{v:.{nd}f}" if isinstance(v, float) else str(v))

    head = f"{'vehicle':<10} {'mode':<14} {'armed':<5} {'landed':<9} {'north':>7} {'east':>7} {'down':>7} " \
           f"{'batt':>5}  {'mission':<18} {'status':<10} task"
    lines = [head]
    for r in rows:
        if not r["reachable"]:
            lines.append(f"{r['vehicle_id']:<10} (alive, no status: {r.get('reason')})")
            continue
        n, e, d = r["position_ned_m"]
        done = "" if r.get("tasks_total") in (None, 0) else f" ({r['tasks_done']}/{r['tasks_total']})"
        lines.append(f"{r['vehicle_id']:<10} {f(r['mode']):<14} {f(r['armed']):<5} {f(r['landed_state'])[:9]:<9} "
                     f"{f(n):>7} {f(e):>7} {f(d):>7} {f(r['battery_remaining'], 2):>5}  "
                     f"{f(r['mission'])[:18]:<18} {f(r['mission_status']):<10} {f(r['task'])}{done}")
    lines.append(f"{len(rows)} vehicle{'s' if len(rows) != 1 else ''}")
    return "\n".join(lines)


__all__ = ["ALIVE", "FleetDeconfliction", "FleetPresence", "TRAJECTORY_KEY", "alive_key", "discover", "fleet_rows",
           "fleet_status", "fleet_table",
           "mission_summary"]
