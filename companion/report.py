"""The run report: a summary (JSON + markdown) and plots of a mission run.

What it is for: any companion run folder (the daemon's, the demo's) gets, next to the .tlog, the events and
the final map, a report a person reads: what was done, how far and how long it flew, how many replans, the
minimum clearance to the plant geometry, and top and side views of the map with the planned and the
flown paths.  ``asv report RUN_DIR`` is ``report_run_dir``.

Consumes: a run folder (``companion/run_record.py`` lists what the companion writes there) or a
``RunRecord``.  Produces in the folder: ``summary.json``, ``summary.md``, ``top_view.png``,
``side_view.png`` (matplotlib, Agg backend: no display needed).  Local NED metres inside; the plots show
north/east and height (up).
"""

from __future__ import annotations

import json
import math
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from asv_common.world import World


@dataclass(frozen=True, slots=True)
class RunRecord:
    mission: str
    status: str                                   # succeeded | failed | ...
    track_t_s: np.ndarray                         # (N,) vehicle seconds
    track_ned_m: np.ndarray                       # (N, 3)
    planned_paths: tuple = ()                     # ((label, (M, 3) array), ...)
    tasks: tuple = ()                             # ({"label", "status", "reason"}, ...)
    events: tuple = ()                            # event dicts (executive and others)
    world: World | None = None
    map_points_ned_m: np.ndarray | None = None    # occupied cell centres of the final map
    extra: dict = field(default_factory=dict)     # more figures (name -> value)


def _distance(track: np.ndarray) -> float:
    if len(track) < 2:
        return 0.0
    return float(np.sum(np.linalg.norm(np.diff(track, axis=0), axis=1)))


def summarize(rec: RunRecord) -> dict:
    tr = np.asarray(rec.track_ned_m, dtype=float).reshape(-1, 3)
    t = np.asarray(rec.track_t_s, dtype=float).reshape(-1)
    airborne = tr[:, 2] < -0.3 if len(tr) else np.zeros(0, bool)
    min_clear = None
    if rec.world is not None and airborne.any():
        d = rec.world.signed_distance_m(tr[airborne], include_ground=False)
        min_clear = float(np.min(d)) if len(d) else None
    replans = sum(1 for e in rec.events if "replan" in str(e.get("kind", "")))
    alternatives = sum(1 for e in rec.events if e.get("kind") == "plan_failed")
    done = [x for x in rec.tasks if x.get("status") == "done"]
    return {
        "mission": rec.mission,
        "status": rec.status,
        "succeeded": rec.status == "succeeded",
        "tasks_total": len(rec.tasks),
        "tasks_done": len(done),
        "tasks": list(rec.tasks),
        "distance_flown_m": round(_distance(tr), 2),
        "mission_time_s": round(float(t[-1] - t[0]), 1) if len(t) > 1 else 0.0,
        "airborne_time_s": round(float(np.sum(np.diff(t)[airborne[1:]])), 1) if len(t) > 1 else 0.0,
        "max_height_m": round(float(-tr[:, 2].min()), 2) if len(tr) else 0.0,
        "replans": replans,
        "plan_failures": alternatives,
        # in a mission that succeeded every failed plan was made good by an alternative
        "plan_failures_recovered_by_alternatives": alternatives if rec.status == "succeeded" else None,
        "min_clearance_m": None if min_clear is None else round(min_clear, 2),
        "track_samples": int(len(tr)),
        **rec.extra,
    }


def _draw_world(ax, world: World, view: str) -> None:
    import matplotlib.patches as mp
    for o in world.objects:
        style = dict(fc="0.75" if o.known else "none", ec="0.35", hatch=None if o.known else "//", lw=0.8)
        c = o.center_ned_m
        if view == "top":
            if o.type == "box":
                w, h = o.size_m[1], o.size_m[0]
                rect = mp.Rectangle((c[1] - w / 2, c[0] - h / 2), w, h, angle=0.0, **style)
                if abs(o.yaw_rad) > 1e-6:
                    import matplotlib.transforms as mt
                    rect.set_transform(mt.Affine2D().rotate_deg_around(c[1], c[0], -math.degrees(o.yaw_rad))
                                       + ax.transData)
                ax.add_patch(rect)
            elif o.type == "cylinder":
                ax.add_patch(mp.Circle((c[1], c[0]), o.radius_m, **style))
            else:
                continue
            ax.annotate(o.name, (c[1], c[0]), fontsize=6, ha="center", va="center")
        else:  # side: east vs height
            lo, hi = o.aabb_ned_m()
            if not np.all(np.isfinite(lo)):
                continue
            ax.add_patch(mp.Rectangle((lo[1], -hi[2]), hi[1] - lo[1], hi[2] - lo[2], **style))


def plot(rec: RunRecord, out_dir: Path) -> list[str]:
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    files = []
    tr = np.asarray(rec.track_ned_m, dtype=float).reshape(-1, 3)
    for view in ("top", "side"):
        fig, ax = plt.subplots(figsize=(8, 6), dpi=110)
        if rec.world is not None:
            _draw_world(ax, rec.world, view)
        if rec.map_points_ned_m is not None and len(rec.map_points_ned_m):
            mp_ = np.asarray(rec.map_points_ned_m).reshape(-1, 3)
            mp_ = mp_[mp_[:, 2] < -0.25]                      # the ground would cover the top view
            if len(mp_) > 60000:
                mp_ = mp_[:: len(mp_) // 60000 + 1]
            xy = (mp_[:, 1], mp_[:, 0]) if view == "top" else (mp_[:, 1], -mp_[:, 2])
            ax.scatter(*xy, s=0.3, c="tab:olive", alpha=0.35, label="map (occupied)", rasterized=True)
        for k, (label, path) in enumerate(rec.planned_paths):
            p = np.asarray(path, dtype=float).reshape(-1, 3)
            if len(p) < 2:
                continue
            xy = (p[:, 1], p[:, 0]) if view == "top" else (p[:, 1], -p[:, 2])
            ax.plot(*xy, "--", lw=0.9, color="tab:blue", alpha=0.8, label="planned" if k == 0 else None)
        if len(tr):
            xy = (tr[:, 1], tr[:, 0]) if view == "top" else (tr[:, 1], -tr[:, 2])
            ax.plot(*xy, "-", lw=1.3, color="tab:red", label="flown")
            ax.plot(xy[0][0], xy[1][0], "go", ms=5, label="start")
        if view == "top":
            ax.set_xlabel("east (m)")
            ax.set_ylabel("north (m)")
            ax.set_aspect("equal", adjustable="datalim")
        else:
            ax.set_xlabel("east (m)")
            ax.set_ylabel("height above ground (m)")
            ax.set_ylim(bottom=0.0)
        ax.set_title(f"{rec.mission}: {view} view ({rec.status})")
        ax.grid(True, lw=0.3)
        ax.legend(loc="best", fontsize=7)
        name = f"{view}_view.png"
        fig.tight_layout()
        fig.savefig(out_dir / name)
        plt.close(fig)
        files.append(name)
    return files


def write_report(out_dir: str | Path, rec: RunRecord) -> dict:
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    s = summarize(rec)
    s["plots"] = plot(rec, out)
    (out / "summary.json").write_text(json.dumps(s, indent=2, default=_jsonable))
    lines = [f"# Run report: {rec.mission}", "", f"**Result: {rec.status}**", "",
             "| figure | value |", "|---|---|"]
    for k in ("tasks_done", "tasks_total", "distance_flown_m", "mission_time_s", "airborne_time_s",
              "max_height_m", "replans", "plan_failures", "plan_failures_recovered_by_alternatives",
              "min_clearance_m"):
        lines.append(f"| {k} | {s.get(k)} |")
    for k, v in rec.extra.items():
        lines.append(f"| {k} | {v} |")
    lines += ["", "## Tasks", "", "| task | status | reason |", "|---|---|---|"]
    for x in rec.tasks:
        lines.append(f"| {x.get('label')} | {x.get('status')} | {x.get('reason', '')} |")
    lines += ["", "## Plots", ""] + [f"![{p}]({p})" for p in s["plots"]]
    (out / "summary.md").write_text("\n".join(lines) + "\n")
    return s


def _jsonable(o):
    if hasattr(o, "tolist"):
        return o.tolist()
    return str(o)


class RunFolderError(ValueError):
    """The folder is not a companion run folder (or a file in it is unreadable)."""


def _json_lines(path: Path) -> list[dict]:
    out: list[dict] = []
    if not path.is_file():
        return out
    for line in path.read_text(errors="replace").splitlines():
        try:
            v = json.loads(line)
        except ValueError:
            continue
        if isinstance(v, dict):
            out.append(v)
    return out


def load_run(run_dir: str | Path) -> RunRecord:
    """A ``RunRecord`` from a companion run folder (``RunFolderError`` if it is not one)."""
    from asv_common.world import load_world
    from asv_common.yamlio import ConfigError
    d = Path(run_dir)
    if not (d / "run.json").is_file():
        raise RunFolderError(f"{d}: no run.json (not a companion run folder, or the companion is still running)")
    try:
        run = json.loads((d / "run.json").read_text())
    except ValueError as exc:
        raise RunFolderError(f"{d / 'run.json'}: not JSON: {exc}") from None
    world = None
    if (d / "world.yaml").is_file():
        try:
            world = load_world(d / "world.yaml")
        except ConfigError as exc:
            raise RunFolderError(str(exc)) from None
    track = np.zeros((0, 4))
    if (d / "track.csv").is_file():
        try:
            track = np.loadtxt(d / "track.csv", delimiter=",", skiprows=1, ndmin=2).reshape(-1, 4)
        except ValueError as exc:
            raise RunFolderError(f"{d / 'track.csv'}: {exc}") from None
    paths: tuple = ()
    if (d / "planned_paths.json").is_file():
        paths = tuple((label, np.asarray(p, dtype=float).reshape(-1, 3))
                      for label, p in json.loads((d / "planned_paths.json").read_text()))
    events = tuple(_json_lines(d / "executive_events.jsonl") + _json_lines(d / "events.jsonl"))
    map_pts = None
    if (d / "map.npz").is_file():
        from mapper.snapshot import load_npz
        map_pts = load_npz(d / "map.npz").occupied_centers_ned_m()
    status = run.get("mission_status") or ("failed" if run.get("failed") else "no mission")
    extra = dict(run.get("figures") or {})
    extra["speed_factor"] = run.get("speed")
    return RunRecord(run.get("mission") or "(no mission)", status, track[:, 0], track[:, 1:], paths,
                     tuple(run.get("tasks") or ()), events, world, map_pts, extra)


def report_run_dir(run_dir: str | Path) -> dict:
    """Write the report of a companion run folder into it; the summary."""
    return write_report(run_dir, load_run(run_dir))


__all__ = ["RunFolderError", "RunRecord", "load_run", "report_run_dir", "summarize", "write_report"]
