"""Checkpoints of mission progress and intentions, so a restarted companion resumes where it was.

What it is for: after every engine step that changed the intention base, the runtime writes
``<run_dir>/executive_checkpoint.json`` (atomically: a temporary file and ``os.replace``).  A companion
started with the same run folder (or ``--resume DIR``) reads it back: the mission, the intention
stacks (which task, which plan instance, which step, which alternatives already failed) and the
mental beliefs (what was scanned, inspected, …).  A primitive that was running when the companion
died is re-issued from the vehicle's current position (the vehicle held meanwhile: PX4's offboard-loss
failsafe): resumption has the granularity of one motion primitive.

Consumes / produces: ``IntentionBase`` and ``Beliefs`` (types.py) and the checkpoint JSON file.
"""

from __future__ import annotations

import json
import os
from dataclasses import replace
from pathlib import Path

from companion.executive import intentions as I
from companion.executive.types import ACTIVE, PENDING, Beliefs, IntentionBase

FILENAME = "executive_checkpoint.json"
FORMAT = 1
# beliefs that telemetry refreshes at once: never restored from a checkpoint
VOLATILE = ("armed", "airborne", "landed", "mode", "link_ok", "position_ned_m", "altitude_m", "yaw_rad",
            "battery_remaining", "map_version", "map_unknown_fraction", "home_ned_m", "position_valid",
            "telemetry_fresh", "telemetry_age_s", "battery_low", "autopilot_rebooted")


def save(path: str | Path, beliefs: Beliefs, base: IntentionBase, *, mission: dict | None, now_s: float) -> None:
    path = Path(path)
    data = {"format": FORMAT, "saved_at_s": now_s, "mission": mission,
            "beliefs": {k: v for k, v in beliefs.values.items() if k not in VOLATILE},
            "intentions": I.to_json(base)}
    tmp = path.with_suffix(".tmp")
    tmp.write_text(json.dumps(data, default=_jsonable))
    os.replace(tmp, path)


def _jsonable(o):
    if hasattr(o, "tolist"):
        return o.tolist()
    if isinstance(o, (set, frozenset)):
        return sorted(o)
    raise TypeError(f"not JSON serialisable: {type(o).__name__}")


def load(path: str | Path) -> tuple[dict, IntentionBase, dict | None] | None:
    """(mental beliefs, intention base ready to resume, mission dict) or None when there is none.

    Frames that were waiting on a primitive lose that wait, so the primitive runs again."""
    path = Path(path)
    if not path.is_file():
        return None
    try:
        data = json.loads(path.read_text())
    except (OSError, json.JSONDecodeError) as exc:
        raise ValueError(f"{path}: unreadable checkpoint: {exc}") from None
    if data.get("format") != FORMAT:
        raise ValueError(f"{path}: checkpoint format {data.get('format')!r}, expected {FORMAT}")
    base = I.from_json(data["intentions"])
    return data.get("beliefs", {}), resume(base), data.get("mission")


def resume(base: IntentionBase) -> IntentionBase:
    cancelled = list(base.cancelled_actions)
    its = []
    for it in base.intentions:
        frames = []
        for f in it.stack:
            if f.waiting_action is not None:
                cancelled.append(f.waiting_action)
            frames.append(replace(f, waiting_action=None))
        # the goal that owned the vehicle is adopted again (reported as task_resumed), stack kept
        status = PENDING if it.status == ACTIVE else it.status
        its.append(replace(it, stack=tuple(frames), status=status))
    return replace(base, intentions=tuple(its), active=None, cancelled_actions=tuple(cancelled[-64:]))


__all__ = ["FILENAME", "load", "resume", "save"]
