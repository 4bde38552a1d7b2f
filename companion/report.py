"""The run report: a summary (JSON, markdown, HTML) and the plots of an inspection flight.

What it is for: any companion run folder (the daemon's, the demo's) gets, next to the .tlog, the events and
the final map, a report a person reads: what was done, how far and how long it flew, how many replans, the
minimum clearance to the plant geometry (scripted objects where they were at each instant), the collisions and
body touches the simulator announced, and the plots people expect from an inspection flight:

    top_view.png, side_view.png   the map with the planned and the flown paths
    timeline.png                  height and speed against time, with the planner's calls (by result), the
                                  replans and the path monitor's decisions on the same time axis
    tracking.png                  the tracking error against the active profile's e_max, the profile shaded;
                                  the per-segment figures are a table (a segment = one primitive flown)
    coverage.png                  per scanned surface (world objects with ``surface: true``), unrolled: where the
                                  camera saw it at the required resolution, coarser, or not at all

and the inspection coverage table: % of each surface seen at the required ground sampling distance
(``required_gsd_mm_px``, 10 mm/px by default; ``asv report --gsd-mm-px``), from the flown track and attitude,
the camera's intrinsics and mount (``camera.json``, written from the stereo frames by the companion, or else
the simulator's camera section of ``configs/sim.yaml``) and the world (``companion/coverage.py``).
``asv report RUN_DIR`` is ``report_run_dir``.

Consumes: a run folder (``companion/run_record.py`` lists what the companion writes there: track.csv and
motion.csv (attitude and velocity), control.csv for the tracking error, planner_calls.json with the time of
each call, events) or a ``RunRecord``.  Produces in the folder: ``summary.json``, ``summary.md``,
``report.html`` and the plots (matplotlib, Agg backend: no display needed).  Local NED metres inside; the
plots show north/east and height (up).  A folder without the newer files (an older run) still gets the plots
it has data for.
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
    motion: np.ndarray | None = None              # (N, 7): time_s, roll, pitch, yaw (rad), velocity NED (m/s)
    control: tuple = ()                           # ((time_s, primitive, profile, e_max_m, error_max_m), ...)
    planner_calls: tuple = ()                     # ({"label", "status", "elapsed_s", "waypoints", "t_s"}, ...)
    camera: object = None                         # companion.coverage.CameraModel, or None
    required_gsd_mm_px: float = 10.0


def _distance(track: np.ndarray) -> float:
    if len(track) < 2:
        return 0.0
    return float(np.sum(np.linalg.norm(np.diff(track, axis=0), axis=1)))


def script_times_s(t_s: np.ndarray, track_ned_m: np.ndarray) -> np.ndarray:
    """The world's script clock (asv_common/world.py: from the vehicle's first flight command) at each track time,
    estimated from the track: it starts at the last sample on the ground before the first lift-off (within a
    sampling period and the motors' spool-up of the simulator's own clock)."""
    t = np.asarray(t_s, dtype=float)
    up = np.nonzero(np.asarray(track_ned_m)[:, 2] < -0.05)[0]
    t0 = t[max(0, int(up[0]) - 1)] if len(up) else (t[0] if len(t) else 0.0)
    return np.maximum(0.0, t - t0)


def clearances_m(world: World, script_t_s: np.ndarray, track_ned_m: np.ndarray) -> np.ndarray:
    """Distance (m) from each track point to the world's objects (not the ground); scripted objects where they
    were at that script time (``script_times_s``), pop-ups only once they had appeared."""
    if not world.scripted:
        return world.signed_distance_m(track_ned_m, include_ground=False)
    return np.array([world.at(float(ti)).signed_distance_m(p.reshape(1, 3), include_ground=False)[0]
                     for ti, p in zip(script_t_s, track_ned_m)])


def contacts_announced(events) -> tuple[int, int]:
    """(collisions, touches) the autopilot announced by STATUSTEXT during the run (``asv sim``: "Collision with
    <object>", "Touch #n: body touched <object> ..."; a real PX4 announces neither)."""
    texts = [str(e.get("text", "")) for e in events if e.get("kind") == "status_text"]
    return (sum(1 for t in texts if t.startswith("Collision with")),
            sum(1 for t in texts if t.startswith("Touch #")))


def summarize(rec: RunRecord) -> dict:
    tr = np.asarray(rec.track_ned_m, dtype=float).reshape(-1, 3)
    t = np.asarray(rec.track_t_s, dtype=float).reshape(-1)
    airborne = tr[:, 2] < -0.3 if len(tr) else np.zeros(0, bool)
    min_clear = None
    if rec.world is not None and airborne.any():
        d = clearances_m(rec.world, script_times_s(t, tr)[airborne], tr[airborne])
        min_clear = float(np.min(d)) if len(d) else None
    replans = sum(1 for e in rec.events if "replan" in str(e.get("kind", "")))
    collisions, touches = contacts_announced(rec.events)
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
        "collisions": collisions,
        "touches": touches,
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
        for k, (_label, path) in enumerate(rec.planned_paths):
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


# ---------------------------------------------------------------------------------------------- time series


def _speed(t: np.ndarray, tr: np.ndarray) -> np.ndarray:
    """Ground-truth-free speed from the sampled track (central differences, m/s)."""
    if len(t) < 3:
        return np.zeros(len(t))
    return np.linalg.norm(np.gradient(tr, t, axis=0), axis=1)


def _event_times(rec: RunRecord) -> dict[str, list[float]]:
    """Times (vehicle s) of replans, the monitor's decisions and failed plans, from the events."""
    out: dict[str, list[float]] = {"replan": [], "monitor": [], "plan_failed": []}
    seen: set = set()
    for e in rec.events:
        k = str(e.get("kind", ""))
        t = e.get("time_s", e.get("t_s"))
        if not isinstance(t, (int, float)):
            continue
        key = "replan" if "replan" in k else "monitor" if k.startswith("monitor_") else k
        if key in out and (key, round(float(t), 1)) not in seen:   # the same replan in both event files
            seen.add((key, round(float(t), 1)))
            out[key].append(float(t))
    return out


def segments(rec: RunRecord, gap_s: float = 0.5) -> list[dict]:
    """The tracking per segment (one primitive flown: consecutive control rows of the same primitive)."""
    out: list[dict] = []
    cur = None
    for t, prim, prof, emax, err in rec.control:
        if not prim and cur is not None and t - cur["end_s"] <= gap_s:
            prim = cur["primitive"]           # the interval in which a primitive ended: still that primitive's
        if cur is None or prim != cur["primitive"] or t - cur["end_s"] > gap_s:
            cur = {"primitive": prim, "start_s": t, "end_s": t, "profiles": {}, "e_max_m": emax,
                   "max_error_m": err if err is not None else 0.0}
            out.append(cur)
        cur["end_s"] = t
        if prof:
            cur["profiles"][prof] = cur["profiles"].get(prof, 0) + 1
        if err is not None and err > cur["max_error_m"]:
            cur["max_error_m"] = err
        if emax is not None:
            cur["e_max_m"] = emax if cur["e_max_m"] is None else min(cur["e_max_m"], emax)
    rows = []
    for c in out:
        prof = max(c["profiles"], key=c["profiles"].get) if c["profiles"] else ""
        emax = c["e_max_m"]
        rows.append({"primitive": c["primitive"], "profile": prof, "start_s": round(c["start_s"], 1),
                     "duration_s": round(c["end_s"] - c["start_s"], 1), "max_error_m": round(c["max_error_m"], 3),
                     "e_max_m": emax, "within_e_max": None if emax is None else bool(c["max_error_m"] <= emax)})
    return rows


def _gaps(t: np.ndarray, y: np.ndarray, gap_s: float = 1.0) -> tuple[np.ndarray, np.ndarray]:
    """(t, y) with a NaN in every gap longer than ``gap_s``: a plot line breaks there instead of bridging it."""
    t = np.asarray(t, dtype=float)
    y = np.asarray(y, dtype=float)
    cut = np.flatnonzero(np.diff(t) > gap_s) + 1
    return np.insert(t, cut, np.nan), np.insert(y, cut, np.nan)


_PROFILE_COLORS = ("#cfe3f7", "#fde3c4", "#d5efd0", "#f4d3e8", "#e6e0f5", "#f5f0c8")


def plot_timeline(rec: RunRecord, out_dir: Path) -> list[str]:
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    t = np.asarray(rec.track_t_s, dtype=float).reshape(-1)
    tr = np.asarray(rec.track_ned_m, dtype=float).reshape(-1, 3)
    if len(t) < 2:
        return []
    files = []
    ev = _event_times(rec)
    calls = [c for c in rec.planner_calls if isinstance(c.get("t_s"), (int, float))]
    fig, axes = plt.subplots(3, 1, figsize=(9, 7), dpi=110, sharex=True,
                             gridspec_kw={"height_ratios": [3, 3, 1.4]})
    axes[0].plot(*_gaps(t, -tr[:, 2]), color="tab:red", lw=1.1)
    axes[0].set_ylabel("height (m)")
    if rec.motion is not None and len(rec.motion):
        mo = np.asarray(rec.motion, dtype=float).reshape(-1, 7)
        axes[1].plot(*_gaps(mo[:, 0], np.linalg.norm(mo[:, 4:7], axis=1)), color="tab:blue", lw=1.0)
        axes[1].set_ylabel("speed (m/s, autopilot)")
    else:                                   # an older run folder: differences of the sampled track
        axes[1].plot(*_gaps(t, _speed(t, tr)), color="tab:blue", lw=1.0)
        axes[1].set_ylabel("speed (m/s, from the track)")
    ax = axes[2]
    ok = [c["t_s"] for c in calls if c.get("status") == "solved"]
    bad = [c["t_s"] for c in calls if c.get("status") != "solved"]
    ax.eventplot([ok, bad, ev["replan"], ev["monitor"]], lineoffsets=[3, 2, 1, 0], linelengths=0.7,
                 colors=["tab:green", "tab:red", "tab:orange", "tab:purple"])
    ax.set_yticks([3, 2, 1, 0])
    ax.set_yticklabels([f"plans ({len(ok)})", f"no plan ({len(bad)})", f"replans ({len(ev['replan'])})",
                        f"monitor ({len(ev['monitor'])})"], fontsize=7)
    ax.set_xlabel("vehicle time (s)")
    for a in axes:
        a.grid(True, lw=0.3)
    axes[0].set_title(f"{rec.mission}: height, speed, planner and monitor on the timeline")
    fig.tight_layout()
    fig.savefig(out_dir / "timeline.png")
    plt.close(fig)
    files.append("timeline.png")
    if rec.control:
        c = rec.control
        ct = np.array([r[0] for r in c], dtype=float)
        err = np.array([np.nan if r[4] is None else r[4] for r in c], dtype=float)
        emax = np.array([np.nan if r[3] is None else r[3] for r in c], dtype=float)
        fig, ax = plt.subplots(figsize=(9, 4), dpi=110)
        profiles: dict[str, str] = {}
        labelled: set[str] = set()
        start = 0
        for k in range(1, len(c) + 1):               # shade each run of one profile
            if k == len(c) or c[k][2] != c[start][2] or ct[k] - ct[k - 1] > 0.5:
                name = c[start][2] or "?"
                col = profiles.setdefault(name, _PROFILE_COLORS[len(profiles) % len(_PROFILE_COLORS)])
                ax.axvspan(ct[start], ct[k - 1] + 0.1, color=col, lw=0,
                           label=None if name in labelled else f"profile {name}")
                labelled.add(name)
                start = k
        ax.plot(*_gaps(ct, err), color="tab:red", lw=0.9, label="tracking error (max of each 0.1 s)")
        ax.step(ct, emax, where="post", color="k", lw=1.0, ls="--", label="e_max of the active profile")
        for tc in ok:
            ax.axvline(tc, color="tab:green", lw=0.5, alpha=0.5)
        for tc in ev["replan"]:
            ax.axvline(tc, color="tab:orange", lw=0.8)
        ax.set_xlabel("vehicle time (s)")
        ax.set_ylabel("m")
        ax.set_ylim(bottom=0.0)
        ax.set_title(f"{rec.mission}: tracking error against e_max (planner calls green, replans orange)")
        ax.grid(True, lw=0.3)
        ax.legend(loc="upper right", fontsize=7)
        fig.tight_layout()
        fig.savefig(out_dir / "tracking.png")
        plt.close(fig)
        files.append("tracking.png")
    return files


# ---------------------------------------------------------------------------------------------- coverage


def _quats(rec: RunRecord) -> np.ndarray | None:
    """Body -> NED quaternions at the track's times (nearest attitude sample), None without attitude."""
    from asv_common.mathx import quat_from_euler
    mo = rec.motion
    if mo is None or not len(mo) or not len(rec.track_t_s):
        return None
    mo = np.asarray(mo, dtype=float).reshape(-1, 7)
    idx = np.clip(np.searchsorted(mo[:, 0], np.asarray(rec.track_t_s)), 0, len(mo) - 1)
    return np.array([quat_from_euler(*mo[i, 1:4]) for i in idx])


def inspection_coverage(rec: RunRecord):
    """``companion.coverage.coverage`` of the run, or None (no world, no camera, no attitude)."""
    if rec.world is None or rec.camera is None:
        return None
    q = _quats(rec)
    if q is None:
        return None
    from companion.coverage import coverage
    return coverage(rec.world, rec.camera, rec.track_ned_m, q, required_gsd_m=rec.required_gsd_mm_px * 1e-3)


def plot_coverage(rec: RunRecord, cov, out_dir: Path) -> list[str]:
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from matplotlib.patches import Patch
    if not cov:
        return []
    fig, axes = plt.subplots(len(cov), 1, figsize=(9, 2.6 * len(cov) + 0.6), dpi=110, squeeze=False)
    req = rec.required_gsd_mm_px * 1e-3
    for ax, sc in zip(axes[:, 0], cov):
        for f, best in zip(sc.samples, sc.best_gsd_m):
            if f.name == "top":
                continue                      # the table has the tops; the strip is the sides, unrolled
            col = np.where(best <= req, 0, np.where(np.isfinite(best), 1, 2))
            colors = np.array(["#2ca02c", "#ffbf00", "#d9d9d9"])[col]
            ax.scatter(f.uv_m[:, 0], f.uv_m[:, 1], c=colors, s=4, marker="s", lw=0, rasterized=True)
            ax.annotate(f.name.replace("side facing ", "→"), (float(np.mean(f.uv_m[:, 0])),
                                                                float(f.uv_m[:, 1].max()) + 0.2),
                        fontsize=6, ha="center", va="bottom")
        ax.set_title(f"{sc.surface}: {sc.covered_pct:.1f} % at <= {rec.required_gsd_mm_px:g} mm/px, "
                     f"{sc.seen_pct:.1f} % seen", fontsize=9)
        ax.set_xlabel("along the surface (m, unrolled)", fontsize=7)
        ax.set_ylabel("height (m)", fontsize=7)
        ax.set_aspect("equal", adjustable="datalim")
        ax.tick_params(labelsize=6)
    fig.legend(handles=[Patch(color="#2ca02c", label=f"seen at <= {rec.required_gsd_mm_px:g} mm/px"),
                        Patch(color="#ffbf00", label="seen, coarser"), Patch(color="#d9d9d9", label="not seen")],
               loc="lower center", ncol=3, fontsize=7)
    fig.tight_layout(rect=(0, 0.05, 1, 1))
    fig.savefig(out_dir / "coverage.png")
    plt.close(fig)
    return ["coverage.png"]


def _coverage_dict(cov) -> list[dict]:
    out = []
    for sc in cov or ():
        out.append({"surface": sc.surface, "area_m2": sc.area_m2, "seen_pct": round(sc.seen_pct, 1),
                    "covered_pct": round(sc.covered_pct, 1),
                    "best_gsd_mm_px": None if sc.best_gsd_mm_px is None else round(sc.best_gsd_mm_px, 2),
                    "faces": [{"face": f.name, "area_m2": f.area_m2, "seen_pct": round(f.seen_pct, 1),
                               "covered_pct": round(f.covered_pct, 1),
                               "best_gsd_mm_px": None if f.best_gsd_mm_px is None else round(f.best_gsd_mm_px, 2)}
                              for f in sc.faces]})
    return out


# ---------------------------------------------------------------------------------------------- writing

_FIGURE_KEYS = ("tasks_done", "tasks_total", "distance_flown_m", "mission_time_s", "airborne_time_s",
                "max_height_m", "replans", "plan_failures", "plan_failures_recovered_by_alternatives",
                "min_clearance_m", "collisions", "touches")


def _md_table(head: list[str], rows: list[list]) -> list[str]:
    return ["| " + " | ".join(head) + " |", "|" + "---|" * len(head)] + \
        ["| " + " | ".join("" if v is None else str(v) for v in r) + " |" for r in rows]


def _sections(rec: RunRecord, s: dict) -> list[tuple[str, str, list[str], list[list]]]:
    """(kind, title, head, rows) of every table: the markdown and the HTML pages are written from these."""
    out = [("table", "Figures", ["figure", "value"],
            [[k, s.get(k)] for k in _FIGURE_KEYS] + [[k, v] for k, v in rec.extra.items()])]
    out.append(("table", "Tasks", ["task", "status", "reason"],
                [[x.get("label"), x.get("status"), x.get("reason", "")] for x in rec.tasks]))
    cam = s.get("camera") or {}
    cov = s.get("coverage")
    if cov:
        out.append(("table", f"Inspection coverage (required resolution {rec.required_gsd_mm_px:g} mm/px; camera "
                             f"{cam.get('width_px')}x{cam.get('height_px')} px, fx {cam.get('fx_px')} px, "
                             f"from {cam.get('source')})",
                    ["surface", "face", "area m²", "seen %", f"at ≤ {rec.required_gsd_mm_px:g} mm/px %",
                     "best mm/px"],
                    [[c["surface"], "(all)", c["area_m2"], c["seen_pct"], c["covered_pct"], c["best_gsd_mm_px"]]
                     for c in cov] +
                    [[c["surface"], f["face"], f["area_m2"], f["seen_pct"], f["covered_pct"], f["best_gsd_mm_px"]]
                     for c in cov for f in c["faces"]]))
    else:
        out.append(("text", "Inspection coverage", [s.get("coverage_note") or "not computed"], []))
    seg = s.get("segments") or []
    if seg:
        out.append(("table", "Tracking per segment (one primitive flown)",
                    ["primitive", "profile", "start s", "duration s", "max error m", "e_max m", "within e_max"],
                    [[r["primitive"], r["profile"], r["start_s"], r["duration_s"], r["max_error_m"], r["e_max_m"],
                      r["within_e_max"]] for r in seg]))
    return out


def write_report(out_dir: str | Path, rec: RunRecord) -> dict:
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    s = summarize(rec)
    s["plots"] = plot(rec, out)
    s["plots"] += plot_timeline(rec, out)
    s["segments"] = segments(rec)
    if s["segments"]:
        s["segments_within_e_max"] = sum(1 for r in s["segments"] if r["within_e_max"])
    cov = inspection_coverage(rec)
    s["required_gsd_mm_px"] = rec.required_gsd_mm_px
    if rec.camera is not None:
        c = rec.camera
        s["camera"] = {"width_px": c.width_px, "height_px": c.height_px, "fx_px": round(c.fx_px, 1),
                       "source": c.source}
    if cov is not None:
        s["coverage"] = _coverage_dict(cov)
        s["plots"] += plot_coverage(rec, cov, out)
    else:
        s["coverage_note"] = ("not computed: " + ("no world" if rec.world is None else "no camera model"
                              if rec.camera is None else "no attitude recorded (motion.csv)"))
    (out / "summary.json").write_text(json.dumps(s, indent=2, default=_jsonable))
    sections = _sections(rec, s)
    lines = [f"# Run report: {rec.mission}", "", f"**Result: {rec.status}**", ""]
    for kind, title, head, rows in sections:
        lines += [f"## {title}", ""]
        lines += _md_table(head, rows) if kind == "table" else head
        lines.append("")
    lines += ["## Plots", ""] + [f"![{p}]({p})" for p in s["plots"]]
    (out / "summary.md").write_text("\n".join(lines) + "\n")
    (out / "report.html").write_text(_html(rec, s, sections))
    return s


def _html(rec: RunRecord, s: dict, sections) -> str:
    from html import escape

    def cell(v) -> str:
        return "" if v is None else escape(str(v))
    parts = ["<!doctype html><html><head><meta charset='utf-8'>",
             f"<title>Run report: {escape(rec.mission)}</title>",
             "<style>body{font-family:sans-serif;max-width:1000px;margin:2em auto;color:#222}"
             "table{border-collapse:collapse;margin:0.5em 0 1.5em}td,th{border:1px solid #ccc;padding:3px 8px;"
             "font-size:13px;text-align:left}th{background:#f0f0f0}img{max-width:100%;margin:0.5em 0}"
             ".ok{color:#2a7a2a}.bad{color:#b22}</style></head><body>",
             f"<h1>Run report: {escape(rec.mission)}</h1>",
             f"<p><b class='{'ok' if s.get('succeeded') else 'bad'}'>Result: {escape(rec.status)}</b></p>"]
    for kind, title, head, rows in sections:
        parts.append(f"<h2>{escape(title)}</h2>")
        if kind == "table":
            parts.append("<table><tr>" + "".join(f"<th>{escape(h)}</th>" for h in head) + "</tr>")
            parts += ["<tr>" + "".join(f"<td>{cell(v)}</td>" for v in r) + "</tr>" for r in rows]
            parts.append("</table>")
        else:
            parts += [f"<p>{escape(x)}</p>" for x in head]
    parts.append("<h2>Plots</h2>")
    parts += [f"<p><img src='{escape(p)}' alt='{escape(p)}'></p>" for p in s["plots"]]
    parts.append("</body></html>")
    return "\n".join(parts) + "\n"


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


def load_run(run_dir: str | Path, *, required_gsd_mm_px: float = 10.0) -> RunRecord:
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
    motion = _csv(d / "motion.csv", 7)
    control = _control_rows(d / "control.csv")
    calls: tuple = ()
    if (d / "planner_calls.json").is_file():
        try:
            v = json.loads((d / "planner_calls.json").read_text())
            calls = tuple(c for c in v if isinstance(c, dict)) if isinstance(v, list) else ()
        except ValueError as exc:
            raise RunFolderError(f"{d / 'planner_calls.json'}: not JSON: {exc}") from None
    return RunRecord(run.get("mission") or "(no mission)", status, track[:, 0], track[:, 1:], paths,
                     tuple(run.get("tasks") or ()), events, world, map_pts, extra, motion=motion,
                     control=control, planner_calls=calls, camera=_camera(d),
                     required_gsd_mm_px=float(required_gsd_mm_px))


def _csv(path: Path, cols: int) -> np.ndarray | None:
    if not path.is_file():
        return None
    try:
        return np.loadtxt(path, delimiter=",", skiprows=1, ndmin=2).reshape(-1, cols)
    except ValueError as exc:
        raise RunFolderError(f"{path}: {exc}") from None


def _control_rows(path: Path) -> tuple:
    if not path.is_file():
        return ()
    rows = []
    with open(path, encoding="utf-8", errors="replace") as f:
        f.readline()
        for n, line in enumerate(f, 2):
            parts = line.rstrip("\n").split(",")
            if len(parts) != 5:
                continue                      # a line cut short by a killed companion
            try:
                rows.append((float(parts[0]), parts[1], parts[2], float(parts[3]) if parts[3] else None,
                             float(parts[4]) if parts[4] else None))
            except ValueError:
                raise RunFolderError(f"{path}:{n}: not a control row: {line.strip()[:80]!r}") from None
    return tuple(rows)


def _camera(d: Path):
    """The camera model: the run's camera.json (from the stereo frames), else the simulator's configs/sim.yaml."""
    from companion.coverage import CameraModel
    from mapper.frames import CameraMount
    if (d / "camera.json").is_file():
        try:
            c = json.loads((d / "camera.json").read_text())
            m = c.get("mount") or {}
            mount = CameraMount(tuple(float(v) for v in m.get("t_body_m", CameraMount.t_body_m)),
                                tuple(tuple(float(x) for x in r) for r in m.get("r_body_cam", CameraMount.r_body_cam)))
            return CameraModel(int(c["width_px"]), int(c["height_px"]), float(c["fx_px"]), float(c["fy_px"]),
                               float(c["cx_px"]), float(c["cy_px"]), mount, "camera.json (the stereo frames)")
        except (ValueError, KeyError, TypeError) as exc:
            raise RunFolderError(f"{d / 'camera.json'}: {exc}") from None
    try:
        from asv_common.resources import config_path
        from asv_common.yamlio import ConfigError, load_yaml
        cam = (load_yaml(config_path("sim.yaml")) or {}).get("camera") or {}
        return CameraModel.from_hfov(int(cam["width_px"]), int(cam["height_px"]), float(cam["hfov_deg"]),
                                     source="configs/sim.yaml's camera (no camera.json in the run folder)")
    except (ConfigError, KeyError, TypeError, ValueError, OSError):
        return None


def report_run_dir(run_dir: str | Path, *, required_gsd_mm_px: float = 10.0) -> dict:
    """Write the report of a companion run folder into it; the summary."""
    return write_report(run_dir, load_run(run_dir, required_gsd_mm_px=required_gsd_mm_px))


__all__ = ["RunFolderError", "RunRecord", "inspection_coverage", "load_run", "report_run_dir", "segments",
           "summarize", "write_report"]
