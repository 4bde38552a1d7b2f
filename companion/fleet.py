"""A vehicle's part in a fleet on one zenoh network, and the operator's fleet view.

What it is for: many companions share one zenoh network through routers (``asv router``); each must be found by
its ``asv/<id>/…`` keys without a list kept anywhere, and an operator must see them all at once.

- ``FleetPresence`` (a companion component): declares the liveliness token ``asv/<id>/alive`` while the companion
  runs (zenoh withdraws it by itself when the session or the process dies: a killed vehicle disappears).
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


__all__ = ["ALIVE", "FleetPresence", "alive_key", "discover", "fleet_rows", "fleet_status", "fleet_table",
           "mission_summary"]
