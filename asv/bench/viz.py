"""``asv bench viz``: what the Foxglove view costs the setpoint stream, with and without it, in the same run.

Setup: ``asv sim`` (kinematic vehicle, stereo camera on so the map and image channels carry data) and
``asv companion`` as processes; an operator takes off and flies a goto out and back while the companion streams
setpoints at 50 Hz of vehicle time.  Three conditions, interleaved (``--repeats`` rounds of each, in turn, so
the machine's load drifts across all of them alike):

    without      ``foxglove.record_mcap=false`` (no Foxglove view at all): the baseline
    mcap         the default: the run's MCAP recording
    mcap+live    the recording and the live WebSocket server, with one client subscribed to every channel
                 (``asv.foxglove_client``), reading as fast as it can

Context: ``streamed_s`` (wall seconds of setpoint stream measured), ``faults`` (dead-man, link-lost and
component-failed events in the companion's events.jsonl: a flight that went wrong).
Figures from the companion's own ``mavlink.tlog`` (every packet it sent, stamped at the send): the interval
between consecutive SET_POSITION_TARGET_LOCAL_NED while the stream runs, against the nominal period (20 ms / speed
of wall time): p50 and p99 of the interval and the p99 of the tick's lateness (interval - period, the setpoint
stream's tick delay).  Also what the live client received (messages/s, MB/s) and the size of run.mcap.
"""

from __future__ import annotations

import os
import tempfile
import threading
import time
from pathlib import Path

from asv.bench.report import Figure, percentile, progress

CONDITIONS = ("without", "mcap", "mcap+live")
SHOWS_PROGRESS = True


def add_arguments(p) -> None:
    p.add_argument("--repeats", type=int, default=2, help="rounds of the three conditions (default 2)")
    p.add_argument("--speed", type=float, default=2.0, help="simulation speed (default 2)")
    p.add_argument("--camera-rate", type=float, default=5.0, help="camera rate, Hz of vehicle time (default 5)")


def _setpoint_intervals(tlog: Path, sysid: int = 245) -> list[float]:
    """Wall seconds between consecutive setpoints the companion sent (gaps > 1 s: the stream was off)."""
    from mavlink_bridge.tlog import read_tlog
    ts = [r.timestamp_us * 1e-6 for r in read_tlog(tlog)
          if r.msg.get_type() == "SET_POSITION_TARGET_LOCAL_NED" and r.msg.get_srcSystem() == sysid]
    return [b - a for a, b in zip(ts, ts[1:]) if 0 < b - a < 1.0]


def _client(url: str, stop: threading.Event, out: dict) -> None:
    from asv.foxglove_client import FoxgloveClient
    try:
        with FoxgloveClient(url) as c:
            topics = sorted({ch["topic"] for ch in c.wait_for_topics(["/vehicle/pose", "/map/occupied"]).values()}
                            | {ch["topic"] for ch in c.channels.values()})
            c.subscribe(topics)
            t0 = time.monotonic()
            n = 0
            while not stop.is_set():
                for _ in c.messages(0.5):
                    n += 1
            out.update(messages=n, bytes=c.bytes_received, seconds=time.monotonic() - t0)
    except Exception as exc:           # a bench figure, not a test: report it as a missing figure
        out["error"] = f"{type(exc).__name__}: {exc}"


def _one(work: Path, cond: str, speed: float, camera_rate: float) -> dict:
    from asv.launchers.companion import start_companion
    from asv.launchers.ports import free_tcp_port
    from asv.launchers.sim import start_sim
    from companion.op_client import OpClient
    port = free_tcp_port()
    extra = ["--set", f"foxglove.record_mcap={'false' if cond == 'without' else 'true'}"]
    if cond == "mcap+live":
        extra += ["--set", "foxglove.enabled=true", "--set", f"foxglove.port={port}"]
    got: dict = {}
    with start_sim(work, speed=speed, camera=True,
                   extra_args=("--vehicle", "kinematic", "--camera-rate", repr(camera_rate))) as sim:
        with start_companion(work, autopilot_url=sim.api_url, speed=speed,
                             extra=["--zenoh-connect", sim.zenoh_endpoint, *extra]) as cp:
            stop = threading.Event()
            th = None
            if cond == "mcap+live":
                th = threading.Thread(target=_client, args=(f"ws://127.0.0.1:{port}", stop, got), daemon=True)
                th.start()
            c = OpClient.open((cp.zenoh_endpoint,), cp.vehicle_id, timeout_s=60.0, settle_s=0.5)

            def call(verb: str, args: dict) -> None:
                for _ in range(3):          # a loaded machine may miss a decision deadline: ask again
                    r = c.call(verb, args)
                    if r["accepted"]:
                        return
                raise RuntimeError(f"{verb} refused: {r}")
            try:
                call("takeoff", {"alt_m": 3})
                t_up = time.monotonic() + 60              # the answer may come while it still climbs
                while c.status()["pose"]["down_m"] > -2.7 and time.monotonic() < t_up:
                    time.sleep(0.2)
                for goal in ((14.0, -3.0), (0.0, 0.0)):
                    call("goto", {"north_m": goal[0], "east_m": goal[1], "down_m": -3})
                    t_end = time.monotonic() + 120
                    while time.monotonic() < t_end:
                        p = c.status()["pose"]
                        if abs(p["north_m"] - goal[0]) < 0.3 and abs(p["east_m"] - goal[1]) < 0.3:
                            break
                        time.sleep(0.2)
            except RuntimeError as exc:     # the round still measured the stream it had; say it went wrong
                got["failed"] = str(exc)
            finally:
                c.close()
                stop.set()
                if th is not None:
                    th.join(15)
            run_dir = cp.run_dir
    got["intervals"] = _setpoint_intervals(run_dir / "mavlink.tlog")
    import json
    kinds = [json.loads(x).get("kind") for x in (run_dir / "events.jsonl").read_text().splitlines() if x.strip()]
    got["faults"] = sum(1 for k in kinds if k in ("deadman", "link_lost", "component_failed"))
    mc = sorted(run_dir.glob("run*.mcap"))
    got["mcap_bytes"] = mc[0].stat().st_size if mc else 0
    return got


def run(args) -> list[Figure]:
    period_ms = 20.0 / args.speed
    res: dict[str, list[dict]] = {c: [] for c in CONDITIONS}
    with tempfile.TemporaryDirectory(prefix="asv-bench-viz-") as d:
        with progress(args.repeats * len(CONDITIONS), "flights") as bar:
            for k in range(args.repeats):
                for cond in CONDITIONS:
                    bar.describe(f"round {k + 1}: {cond}")
                    res[cond].append(_one(Path(d) / f"{cond}-{k}", cond, args.speed, args.camera_rate))
                    bar.advance()
    figs: list[Figure] = []
    for cond in CONDITIONS:
        iv = [x * 1e3 for r in res[cond] for x in r["intervals"]]
        late = [max(0.0, x - period_ms) for x in iv]
        ctx = {"condition": cond, "speed": args.speed, "period_ms": round(period_ms, 2), "samples": len(iv),
               "streamed_s": round(sum(iv) / 1e3, 1), "faults": sum(r["faults"] for r in res[cond]),
               "rounds_failed": sum(1 for r in res[cond] if "failed" in r),
               "loadavg_1m": round(os.getloadavg()[0], 2)}
        figs += [Figure("setpoint interval p50", percentile(iv, 50), "ms", ctx),
                 Figure("setpoint interval p99", percentile(iv, 99), "ms", ctx),
                 Figure("setpoint tick delay p99", percentile(late, 99), "ms", ctx),
                 Figure("setpoint tick delay max", max(late) if late else float("nan"), "ms", ctx)]
        if cond != "without":
            mb = [r["mcap_bytes"] / 1e6 for r in res[cond]]
            figs.append(Figure("run.mcap size", sum(mb) / len(mb), "MB", ctx))
        if cond == "mcap+live":
            live = [r for r in res[cond] if "messages" in r and r.get("seconds")]
            if live:
                secs = sum(r["seconds"] for r in live)
                figs += [Figure("live client messages", sum(r["messages"] for r in live) / secs, "1/s", ctx),
                         Figure("live client data", sum(r["bytes"] for r in live) / secs / 1e6, "MB/s", ctx)]
            for r in res[cond]:
                if "error" in r:
                    figs.append(Figure("live client failed", float("nan"), "", {**ctx, "error": r["error"]}))
    return figs
