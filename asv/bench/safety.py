"""``asv bench safety --worlds N --seed S``: random worlds flown through the whole stack (issue 13).

Each world is ``asv_common.worldgen.generate_world(S + i)`` (pillars, slabs, boxes, walls with a window, a third
of them unknown to the prior map, pop-ups that appear at scripted times), flown as a user flies it: ``asv demo
--speed X --world W --mission M`` (asv sim with its stereo camera, the companion with the mapper, the planner and
the path monitor), the mission TakeOff -> MoveTo a goal 35 m away -> Land.  Per world it reads the run's report
(``summary.json``: result, collisions and body touches the sim announced, minimum clearance to the world's objects
where they were at each instant, replans, tracking per segment) and the events (the monitor's brakes and escapes).

Figures: success rate, collisions and touches, the smallest clearance against the mission's ``min_clearance_m``,
replans / brakes / escapes, the largest tracking error against the e_max of its segment, and the failure causes.
A failed world (not succeeded, or any collision or touch) keeps its folder (``world.yaml``, ``mission.yaml``, the
run with its report) under ``--out``; a world that passed keeps only its world, mission and summary.
The issue's targets: 0 collisions and >= 98 % success over 100 worlds.
"""

from __future__ import annotations

import argparse
import json
import re
import shutil
import subprocess
import sys
import time
from pathlib import Path

from asv.bench.report import Figure, progress

SHOWS_PROGRESS = True
MIN_CLEARANCE_M = 0.6


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("--worlds", type=int, default=10, help="how many random worlds (default 10)")
    p.add_argument("--seed", type=int, default=0, help="seed of the first world; world i has seed S + i")
    p.add_argument("--speed", type=float, default=4.0, help="simulation speed, x real time (default 4)")
    p.add_argument("--out", help="folder for the worlds and the failed runs (default runs/bench-safety-<time>)")
    p.add_argument("--timeout", type=float, default=900.0, help="wall seconds per flight before giving up")
    p.add_argument("--keep-all", action="store_true", help="keep every run folder, not only the failed ones")


def _events(run: Path) -> list[dict]:
    out = []
    for name in ("events.jsonl", "executive_events.jsonl"):
        f = run / name
        if f.is_file():
            for line in f.read_text(errors="replace").splitlines():
                try:
                    out.append(json.loads(line))
                except ValueError:
                    pass
    return out


def _sim_dropped_s(path: Path) -> float | None:
    """Simulated seconds ``asv sim`` dropped because the machine could not run it at ``--speed`` (its stop line):
    a flight where this is large was flown on a vehicle whose clock jumped, which says more about the machine's
    load than about the stack."""
    if not path.is_file():
        return None
    m = re.search(r"([0-9.]+) s dropped", path.read_text(errors="replace"))
    return float(m.group(1)) if m else None


def fly_world(seed: int, folder: Path, *, speed: float, timeout_s: float) -> dict:
    """Generate, fly and judge one world; the result dict is also written as ``result.json`` in ``folder``."""
    from asv_common.worldgen import generate_world, mission_yaml
    gw = generate_world(seed)
    folder.mkdir(parents=True, exist_ok=True)
    (folder / "world.yaml").write_text(gw.yaml_text)
    (folder / "mission.yaml").write_text(mission_yaml(gw, "world.yaml", min_clearance_m=MIN_CLEARANCE_M))
    run = folder / "run"
    t0 = time.monotonic()
    try:
        p = subprocess.run([sys.executable, "-m", "asv", "demo", "--speed", repr(speed), "--quiet",
                            "--world", str(folder / "world.yaml"), "--mission", str(folder / "mission.yaml"),
                            "--out", str(run), "--timeout", repr(timeout_s)],
                           capture_output=True, text=True, timeout=timeout_s + 120)
        rc, tail = p.returncode, (p.stdout + p.stderr)[-2000:]
    except subprocess.TimeoutExpired:
        rc, tail = -1, "asv demo did not end"
    res: dict = {"seed": seed, "kinds": list(gw.kinds), "rc": rc, "wall_s": round(time.monotonic() - t0, 1)}
    sf = run / "summary.json"
    if not sf.is_file():
        res.update(succeeded=False, cause=f"no report (asv demo exit {rc}): {tail.strip().splitlines()[-1:]}")
    else:
        s = json.loads(sf.read_text())
        ev = _events(run)
        seg = s.get("segments") or []
        worst = max(seg, key=lambda r: (r["max_error_m"] / r["e_max_m"]) if r.get("e_max_m") else 0.0,
                    default=None)
        failed = [t for t in s.get("tasks", []) if t.get("status") not in ("done",)]
        res.update(succeeded=bool(s.get("succeeded")) and rc == 0, status=s.get("status"),
                   collisions=int(s.get("collisions") or 0), touches=int(s.get("touches") or 0),
                   min_clearance_m=s.get("min_clearance_m"), replans=int(s.get("replans") or 0),
                   brakes=sum(1 for e in ev if e.get("kind") == "monitor_brake"),
                   escapes=sum(1 for e in ev if e.get("kind") in ("monitor_escape", "escape")),
                   max_tracking_error_m=s.get("max_tracking_error_m"),
                   worst_segment=None if worst is None else {k: worst.get(k) for k in
                                                              ("primitive", "profile", "max_error_m", "e_max_m")},
                   cause="" if s.get("succeeded") else
                   "; ".join(f"{t.get('label')}: {t.get('reason') or t.get('status')}" for t in failed)
                   or str(s.get("status")))
        if res["collisions"] or res["touches"]:
            res["cause"] = (res["cause"] + "; " if res["cause"] else "") + \
                f"{res['collisions']} collisions, {res['touches']} touches"
    res["sim_dropped_s"] = _sim_dropped_s(run / "sim.stderr")
    res["passed"] = bool(res.get("succeeded")) and not res.get("collisions") and not res.get("touches")
    (folder / "result.json").write_text(json.dumps(res, indent=1))
    return res


def failure_kind(r: dict) -> str:
    """One word for why a world did not pass: collision / touch, or the failed task's reason as the executor
    gives it (tracking_error, obstacle (replans used up), goal_invalid, start_invalid, no_path, timeout...)."""
    if r.get("collisions"):
        return "collision"
    if r.get("touches"):
        return "touch"
    c = str(r.get("cause") or "")
    m = re.search(r"last failure: \S+ failed: ([A-Za-z_]+)", c) or re.search(r"^[^:]+: ([A-Za-z_]+)", c)
    return m.group(1) if m else (c[:40] or "unknown")


def run(args) -> list[Figure]:
    if args.worlds < 1 or not (0 < args.speed <= 50):
        print("asv bench safety: --worlds must be >= 1 and --speed in (0, 50]", file=sys.stderr)
        raise SystemExit(2)
    out = (Path(args.out) if args.out else Path("runs") / time.strftime("bench-safety-%Y%m%d-%H%M%S")).resolve()
    results = []
    with progress(args.worlds, "worlds") as bar:
        for i in range(args.worlds):
            seed = args.seed + i
            bar.describe(f"world seed {seed}")
            folder = out / f"world-{seed:04d}"
            r = fly_world(seed, folder, speed=args.speed, timeout_s=args.timeout)
            results.append(r)
            if r["passed"] and not args.keep_all and (folder / "run").is_dir():
                keep = folder / "run" / "summary.json"
                if keep.is_file():
                    shutil.copyfile(keep, folder / "summary.json")
                shutil.rmtree(folder / "run", ignore_errors=True)
            print(f"asv bench safety: seed {seed}: {'passed' if r['passed'] else 'FAILED'} "
                  f"({r.get('status')}, {r.get('collisions')} collisions, {r.get('touches')} touches, "
                  f"min clearance {r.get('min_clearance_m')} m, {r.get('replans')} replans, {r.get('wall_s')} s, "
                  f"sim dropped {r.get('sim_dropped_s')} s)"
                  + (f": {r['cause']}" if r.get("cause") else ""), file=sys.stderr, flush=True)
            bar.advance()
    (out / "results.json").write_text(json.dumps(results, indent=1))
    return figures(results, out)


def figures(results: list[dict], out: Path) -> list[Figure]:
    n = len(results)
    ctx = {"worlds": n, "out": str(out)}
    ok = sum(1 for r in results if r.get("succeeded"))
    clear = [r["min_clearance_m"] for r in results if r.get("min_clearance_m") is not None]
    err = [(r["worst_segment"]["max_error_m"] / r["worst_segment"]["e_max_m"], r) for r in results
           if r.get("worst_segment") and r["worst_segment"].get("e_max_m")]
    worst = max(err, key=lambda x: x[0], default=None)
    figs = [Figure("success_rate", 100.0 * ok / n, "%", {**ctx, "target": ">= 98 % over 100 worlds"}),
            Figure("passed", float(sum(1 for r in results if r.get("passed"))), "worlds",
                   {**ctx, "meaning": "succeeded with 0 collisions and 0 touches"}),
            Figure("collisions", float(sum(r.get("collisions") or 0 for r in results)), "", {**ctx, "target": 0}),
            Figure("touches", float(sum(r.get("touches") or 0 for r in results)), "",
                   {**ctx, "meaning": "body contacts at any speed", "target": 0}),
            Figure("min_clearance", min(clear) if clear else float("nan"), "m",
                   {**ctx, "mission_min_clearance_m": MIN_CLEARANCE_M,
                    "worlds_below": sum(1 for c in clear if c < MIN_CLEARANCE_M)}),
            Figure("replans", float(sum(r.get("replans") or 0 for r in results)), "", ctx),
            Figure("brakes", float(sum(r.get("brakes") or 0 for r in results)), "", ctx),
            Figure("escapes", float(sum(r.get("escapes") or 0 for r in results)), "", ctx),
            Figure("sim_dropped", float(sum(r.get("sim_dropped_s") or 0.0 for r in results)), "s",
                   {**ctx, "meaning": "simulated time asv sim dropped (machine too slow for --speed)",
                    "worlds_affected": sum(1 for r in results if (r.get("sim_dropped_s") or 0.0) > 1.0)})]
    if worst is not None:
        seg = worst[1]["worst_segment"]
        figs.append(Figure("max_tracking_error", float(seg["max_error_m"]), "m",
                           {**ctx, "e_max_m": seg["e_max_m"], "profile": seg["profile"], "primitive": seg["primitive"],
                            "seed": worst[1]["seed"],
                            "worlds_over_e_max": sum(1 for x, _ in err if x > 1.0)}))
    causes: dict[str, int] = {}
    for r in results:
        if not r.get("passed"):
            key = failure_kind(r)
            causes[key] = causes.get(key, 0) + 1
    for c, k in sorted(causes.items(), key=lambda x: -x[1]):
        figs.append(Figure("failures", float(k), "worlds", {**ctx, "cause": c}))
    return figs


__all__ = ["add_arguments", "failure_kind", "figures", "fly_world", "run"]
