"""``asv bench soak``: a long patrol through the whole stack, and what the processes grow by meanwhile.

What it measures: ``asv sim`` (the JSBSim vehicle; the stereo camera unless ``--no-camera``) and ``asv
companion`` (the whole service: bridge, executive, planner, supervisor, monitor, mapper, telemetry, zenoh)
as processes, for ``--minutes`` of wall time at ``--speed``.  The companion flies a patrol: a lap is a
mission (TakeOff - on the ground after a safe ending it takes off again, in the air it only goes to 3 m -,
four legs round the open yard, a short hover) uploaded over zenoh as an operator would (``cmd/mission``),
the next lap as soon as one ends, so the executive, the planner and the supervisor keep starting and ending
work.  Every ``--sample-s`` it records, per process: resident memory
(RSS, /proc/PID/status), open files (/proc/PID/fd), threads; the companion's event-loop lag (its watchdog's
``loop_health`` events: p99 and max per period); the size of the companion's run folder and logs.

Figures: for RSS, open files and threads, the value after the warm-up (``--warmup-min``; median of the
first three samples after it) and at the end (median of the last three), and the growth between them in
percent (target <= 5 %, in the context); the loop lag's p99 (median and worst window) and max; the logs'
growth rate (MB per wall minute: the run folder grows by design, with the flight's records); laps flown,
laps failed, whether both processes were alive at the end.  The samples go to ``soak.json`` and
``soak.csv`` in ``--out`` (default: a new folder under the system's temporary folder, kept).  The sim's
pack is made to last the run (``capacity_mah`` 1e6): the soak measures growth, not endurance.
"""

from __future__ import annotations

import argparse
import csv
import json
import math
import os
import statistics
import tempfile
import time
from pathlib import Path

from asv.bench.report import Figure, progress

LAP = """name: patrol_lap_{n}
on_failure: hold
tasks:
  - {{task: TakeOff, alt_m: 3}}
  - {{task: MoveTo, label: leg1, pos: [6, 0, -3]}}
  - {{task: MoveTo, label: leg2, pos: [6, 6, -3.5]}}
  - {{task: MoveTo, label: leg3, pos: [0, 6, -3]}}
  - {{task: MoveTo, label: leg4, pos: [0, 0, -3.5]}}
  - {{task: Hover, label: watch, duration_s: 2}}
"""


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("--minutes", type=float, default=60.0, help="wall minutes of patrol (default 60)")
    p.add_argument("--speed", type=float, default=4.0, help="simulation speed (default 4)")
    p.add_argument("--sample-s", type=float, default=10.0, help="wall seconds between samples (default 10)")
    p.add_argument("--warmup-min", type=float, default=None,
                   help="wall minutes of warm-up before growth is counted (default: 20 %% of --minutes, at most 10)")
    p.add_argument("--no-camera", dest="camera", action="store_false", default=True,
                   help="no stereo camera (and so no mapping): lighter, not the whole stack")
    p.add_argument("--out", default=None, help="folder for the processes' files and soak.json / soak.csv")


def _proc_stats(pid: int) -> dict:
    out = {"rss_mb": math.nan, "fds": math.nan, "threads": math.nan}
    try:
        for line in Path(f"/proc/{pid}/status").read_text().splitlines():
            if line.startswith("VmRSS:"):
                out["rss_mb"] = int(line.split()[1]) / 1024.0
            elif line.startswith("Threads:"):
                out["threads"] = int(line.split()[1])
        out["fds"] = len(os.listdir(f"/proc/{pid}/fd"))
    except (OSError, ValueError):
        pass
    return out


def _tree_mb(*paths: Path) -> float:
    total = 0
    for p in paths:
        if p.is_file():
            total += p.stat().st_size
        elif p.is_dir():
            for f in p.rglob("*"):
                try:
                    if f.is_file():
                        total += f.stat().st_size
                except OSError:
                    pass
    return total / 1e6


class _Tail:
    """New JSON lines of a growing file."""

    def __init__(self, path: Path):
        self.path = path
        self.offset = 0

    def read(self) -> list[dict]:
        try:
            with open(self.path, "rb") as fh:
                fh.seek(self.offset)
                data = fh.read()
        except OSError:
            return []
        end = data.rfind(b"\n")
        if end < 0:
            return []
        self.offset += end + 1
        out = []
        for line in data[: end + 1].splitlines():
            try:
                out.append(json.loads(line))
            except ValueError:
                pass
        return out


def growth(samples: list[dict], key: str, t_warm_s: float) -> tuple[float, float, float]:
    """(value after the warm-up, value at the end, growth in percent): medians of three samples each."""
    vals = [(s["t_s"], s[key]) for s in samples if isinstance(s.get(key), (int, float)) and math.isfinite(s[key])]
    after = [v for t, v in vals if t >= t_warm_s]
    if len(after) < 2:
        return math.nan, math.nan, math.nan
    k = min(3, max(1, len(after) // 3))
    base = statistics.median(after[:k])
    end = statistics.median(after[-k:])
    return base, end, (end - base) / base * 100.0 if base else math.nan


def _sim_config(work: Path) -> Path:
    """The shipped sim config with a pack that lasts the run (the soak is about what the processes grow by,
    not endurance: an empty battery would end the patrol with the battery reactions, tested elsewhere)."""
    from asv_common.resources import config_path
    d = work / "soak_configs"
    d.mkdir(parents=True, exist_ok=True)
    veh = config_path("vehicle.yaml").read_text()
    if "capacity_mah: 5000.0" in veh:
        veh = veh.replace("capacity_mah: 5000.0", "capacity_mah: 1000000.0")
    (d / "vehicle.yaml").write_text(veh)
    sim = config_path("sim.yaml").read_text()
    sim = sim.replace("world: worlds/plant.yaml", f"world: {config_path('worlds', 'plant.yaml')}")
    sim = sim.replace("profiles: profiles.yaml", f"profiles: {config_path('profiles.yaml')}")
    (d / "sim.yaml").write_text(sim)
    return d / "sim.yaml"


def run(args) -> list[Figure]:
    from asv.launchers.companion import start_companion
    from asv.launchers.sim import start_sim
    from companion.zenoh_iface import query_json, zenoh_config
    import zenoh

    if not (math.isfinite(args.minutes) and args.minutes > 0):
        raise SystemExit("asv bench soak: --minutes must be > 0")
    if not (math.isfinite(args.speed) and 0.1 <= args.speed <= 20):
        raise SystemExit("asv bench soak: --speed must be within 0.1..20")
    if not (math.isfinite(args.sample_s) and args.sample_s >= 0.5):
        raise SystemExit("asv bench soak: --sample-s must be >= 0.5")
    warm_min = args.warmup_min if args.warmup_min is not None else min(10.0, 0.2 * args.minutes)
    work = Path(args.out) if args.out else Path(tempfile.mkdtemp(prefix="asv-soak-"))
    work.mkdir(parents=True, exist_ok=True)
    samples: list[dict] = []
    lags: list[dict] = []
    laps = failed = 0
    reasons: dict[str, int] = {}
    alive = {"sim": False, "companion": False}
    duration_s = args.minutes * 60.0
    extra = ["--set", f"watchdog.report_period_s={max(1.0, args.sample_s):g}"]
    if not args.camera:
        extra += ["--set", "mapping.enabled=false"]
    with start_sim(work / "sim", speed=args.speed, camera=args.camera,
                   extra_args=["--config", str(_sim_config(work))]) as sim:
        extra += ["--zenoh-connect", sim.zenoh_endpoint]
        with start_companion(work, autopilot_url=sim.api_url, speed=args.speed, extra=extra) as cp:
            session = zenoh.open(zenoh_config("peer", connect=(cp.zenoh_endpoint,)))
            try:
                ex_tail = _Tail(cp.run_dir / "executive_events.jsonl")
                ev_tail = _Tail(cp.run_dir / "events.jsonl")
                time.sleep(1.0)

                def upload(n: int) -> bool:
                    text = LAP.format(n=n)
                    rep = query_json(session, f"asv/{cp.vehicle_id}/cmd/mission", {"yaml": text}, timeout_s=30)
                    return bool(rep.get("accepted"))

                t0 = time.monotonic()
                lap = 1
                running = upload(lap)
                next_sample = t0
                steps = max(1, int(duration_s / args.sample_s))
                with progress(steps, "samples") as bar:
                    while time.monotonic() - t0 < duration_s:
                        for e in ex_tail.read():
                            if e.get("kind") in ("mission_succeeded", "mission_failed"):
                                laps += 1
                                if e["kind"] == "mission_failed":
                                    failed += 1
                                    why = str(e.get("reason", ""))[:80]
                                    reasons[why] = reasons.get(why, 0) + 1
                                running = False
                        for e in ev_tail.read():
                            if e.get("kind") == "loop_health":
                                lags.append(e)
                        if not running and cp.proc.poll() is None:
                            lap += 1
                            running = upload(lap)
                        now = time.monotonic()
                        if now >= next_sample:
                            next_sample += args.sample_s
                            s = {"t_s": round(now - t0, 1), "laps": laps}
                            for name, pid in (("companion", cp.proc.pid), ("sim", sim.proc.pid)):
                                for k, v in _proc_stats(pid).items():
                                    s[f"{name}_{k}"] = v
                            s["logs_mb"] = _tree_mb(cp.run_dir, cp.stderr_path)
                            s["loop_lag_p99_s"] = lags[-1]["lag_p99_s"] if lags else math.nan
                            samples.append(s)
                            bar.describe(f"lap {lap}, companion {s['companion_rss_mb']:.0f} MB")
                            bar.advance()
                        if cp.proc.poll() is not None or sim.proc.poll() is not None:
                            break
                        time.sleep(0.2)
                alive = {"sim": sim.proc.poll() is None, "companion": cp.proc.poll() is None}
            finally:
                session.close()
    _write(work, samples)
    t_warm = warm_min * 60.0
    ctx = {"minutes": args.minutes, "speed": args.speed, "camera": args.camera, "warmup_min": round(warm_min, 2),
           "samples": len(samples), "out": str(work)}
    figs: list[Figure] = []
    for who in ("companion", "sim"):
        for key, unit in (("rss_mb", "MB"), ("fds", "files"), ("threads", "threads")):
            base, end, pct = growth(samples, f"{who}_{key}", t_warm)
            figs.append(Figure(f"{who} {key.split('_')[0]} after warm-up", base, unit, ctx))
            figs.append(Figure(f"{who} {key.split('_')[0]} at end", end, unit, ctx))
            figs.append(Figure(f"{who} {key.split('_')[0]} growth after warm-up", pct, "%",
                               {**ctx, "target_pct": 5.0, "within_target": bool(pct <= 5.0) if math.isfinite(pct)
                                else None}))
    p99 = [e["lag_p99_s"] for e in lags if isinstance(e.get("lag_p99_s"), (int, float))]
    figs.append(Figure("event-loop lag p99, median window", statistics.median(p99) * 1e3 if p99 else math.nan,
                       "ms", ctx))
    figs.append(Figure("event-loop lag p99, worst window", max(p99) * 1e3 if p99 else math.nan, "ms", ctx))
    mx = [e["lag_max_s"] for e in lags if isinstance(e.get("lag_max_s"), (int, float))]
    figs.append(Figure("event-loop lag max", max(mx) * 1e3 if mx else math.nan, "ms", ctx))
    stalls = max((e.get("stalls", 0) for e in lags), default=0)
    figs.append(Figure("event-loop stalls (watchdog)", stalls, "stalls", ctx))
    logs = [(s["t_s"], s["logs_mb"]) for s in samples if s["t_s"] >= t_warm]
    rate = (logs[-1][1] - logs[0][1]) / ((logs[-1][0] - logs[0][0]) / 60.0) if len(logs) >= 2 and \
        logs[-1][0] > logs[0][0] else math.nan
    figs.append(Figure("logs growth after warm-up", rate, "MB/min", ctx))
    figs.append(Figure("logs at end", samples[-1]["logs_mb"] if samples else math.nan, "MB", ctx))
    figs.append(Figure("laps flown", laps, "laps", ctx))
    top = max(reasons.items(), key=lambda kv: kv[1])[0] if reasons else ""
    figs.append(Figure("laps failed", failed, "laps", {**ctx, "most_common_reason": top}))
    figs.append(Figure("processes alive at end", int(alive["sim"]) + int(alive["companion"]), "of 2", ctx))
    return figs


def _write(work: Path, samples: list[dict]) -> None:
    (work / "soak.json").write_text(json.dumps(samples, indent=1, default=lambda o: None))
    if samples:
        keys = list(samples[0])
        with open(work / "soak.csv", "w", newline="") as fh:
            w = csv.DictWriter(fh, fieldnames=keys, extrasaction="ignore")
            w.writeheader()
            w.writerows(samples)
