"""``asv bench fleet``: a fleet on this machine through one router, N = 1, 5, 10 (``--sizes``; 20 if it runs).

Per size: ``asv fleet``'s launcher (asv/fleet.py: ``asv router``, N kinematic sims without cameras, N companions
as the router's clients), each vehicle flying its own lane (take off, 6 m north, land; lanes ``--spacing-m``
apart in rows of ten; a second row starts 8 m further south and flies 3 m higher (its lanes end 2 m short of the
first row's starts, 6 m above them), and measured while it flies:

- messages per second through the router: every sample under ``asv/**`` that reaches a client of the router;
- latency through the router: a put from one client session to another, both behind the router (one way, the
  same clock), p50 / p95 over ``--pings`` puts while the fleet flies;
- companion CPU per vehicle: user + system time of each companion process (``/proc``) over the flight, divided
  by the wall time (100 % = one core);
- the minimum separation between any two vehicles (poses through the router) and the missions completed;
- and once (``--no-crossing`` skips it): the three crossing legs of ``configs/missions/fleet`` with the fleet's
  deconfliction and without it (``fleet.deconflict=false``): minimum separation, missions completed, holds.
"""

from __future__ import annotations

import os
import tempfile
import threading
import time
from pathlib import Path

from asv.bench.report import Figure, percentile

MISSION = """name: lane_{vid}
geofence: {{min_ned_m: [-19, -19, -11], max_ned_m: [20, 19, 0]}}
on_failure: land
constraints: {{min_clearance_m: 1.0, timeout_s: 300}}
tasks:
  - {{task: TakeOff, label: takeoff, alt_m: 3}}
  - {{task: MoveTo, label: lane, pos: [{north}, {east}, {down}]}}
  - {{task: Land, label: land}}
"""


def add_arguments(p) -> None:
    p.add_argument("--sizes", default="1,5,10", help="fleet sizes, comma-separated (default 1,5,10)")
    p.add_argument("--speed", type=float, default=2.0, help="simulation speed (default 2)")
    p.add_argument("--spacing-m", type=float, default=3.0, help="lanes this far apart (default 3)")
    p.add_argument("--pings", type=int, default=200, help="latency samples per size (default 200)")
    p.add_argument("--timeout", type=float, default=900.0, help="wall seconds allowed per size")
    p.add_argument("--no-crossing", action="store_true", help="skip the crossing legs with and without deconfliction")
    p.add_argument("--out", help="keep the fleets' report folders here (default: a temporary folder)")


def _cpu_s(pid: int) -> float | None:
    try:
        fields = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()
        return (int(fields[11]) + int(fields[12])) / os.sysconf("SC_CLK_TCK")
    except (OSError, IndexError, ValueError):
        return None


def _latency(session_a, session_b, n: int) -> list[float]:
    """One-way put latency from ``session_a`` to ``session_b`` through the router (s)."""
    got: dict[int, float] = {}
    done = threading.Event()

    def on(sample) -> None:
        k = int(sample.payload.to_bytes())
        got[k] = time.perf_counter()
        if len(got) >= n:
            done.set()

    sub = session_b.declare_subscriber("asv/bench/ping", on)
    pub = session_a.declare_publisher("asv/bench/ping")
    time.sleep(0.5)
    sent: dict[int, float] = {}
    for i in range(n):
        sent[i] = time.perf_counter()
        pub.put(str(i).encode())
        time.sleep(0.01)
    done.wait(5.0)
    sub.undeclare()
    pub.undeclare()
    return [got[i] - sent[i] for i in sorted(got)]


def _one_size(n: int, args, work: Path) -> list[Figure]:
    import zenoh

    from asv.fleet import Fleet, VehicleSpec, start_positions
    from asv_common.resources import config_path
    from companion.zenoh_iface import zenoh_config
    world = str(Path(config_path("worlds/open_field.yaml")).resolve())
    specs = []
    per_row = 10
    for i in range(n):
        row, col = divmod(i, per_row)
        east = start_positions(min(per_row, n - row * per_row), args.spacing_m)[col][1]
        pos = (-8.0 * row, east, 0.0)
        vid = f"asv{i + 1}"
        m = work / f"lane_{vid}.yaml"
        m.write_text(MISSION.format(vid=vid, north=pos[0] + 6.0, east=east, down=-3.0 - 3.0 * row))
        specs.append(VehicleSpec(vid, m, pos))
    ctx = {"vehicles": n, "speed": args.speed, "load_1min": round(os.getloadavg()[0], 1)}
    fleet = Fleet(work / "fleet", specs, world_path=world, speed=args.speed)
    count = [0]

    def on_any(_sample) -> None:
        count[0] += 1

    with fleet:
        fleet.wait_ready(timeout_s=300)
        sub = fleet.session.declare_subscriber("asv/**", on_any)
        other = zenoh.open(zenoh_config("client", connect=(fleet.router_endpoint,)))
        t0 = time.monotonic()
        cpu0 = {m.spec.vehicle_id: _cpu_s(m.companion.pid) for m in fleet.members}
        c0 = count[0]
        lat = _latency(fleet.session, other, args.pings)
        # the flight goes on: sample CPU at the end of it (the companions exit when their missions end)
        cpu1 = dict(cpu0)
        t_last, c_last = t0, c0
        deadline = t0 + args.timeout
        while time.monotonic() < deadline and any(m.companion.poll() is None for m in fleet.members):
            for m in fleet.members:
                if m.companion.poll() is None:
                    c = _cpu_s(m.companion.pid)
                    cpu1[m.spec.vehicle_id] = c if c is not None else cpu1[m.spec.vehicle_id]
            t_last, c_last = time.monotonic(), count[0]
            time.sleep(0.5)
        wall = max(1e-3, t_last - t0)
        rate = (c_last - c0) / wall
        fleet.wait(max(1.0, deadline - time.monotonic()))
        sub.undeclare()
        other.close()
    s = fleet.summary()
    cpu = [(cpu1[v] - cpu0[v]) / wall * 100.0 for v in cpu0 if cpu0[v] is not None and cpu1[v] is not None]
    out = [Figure("messages through the router", rate, "msg/s", ctx),
           Figure("router latency p50 (one way, put)", percentile(lat, 50) * 1e3, "ms", ctx),
           Figure("router latency p95 (one way, put)", percentile(lat, 95) * 1e3, "ms", ctx),
           Figure("companion CPU per vehicle (mean)", sum(cpu) / len(cpu) if cpu else float("nan"), "% core", ctx),
           Figure("companion CPU per vehicle (max)", max(cpu) if cpu else float("nan"), "% core", ctx),
           Figure("minimum separation", s["min_separation_m"] if s["min_separation_m"] is not None
                  else float("nan"), "m", ctx),
           Figure("missions completed", float(s["missions_completed"]), f"of {n}", ctx)]
    return out


def _crossing(args, work: Path) -> list[Figure]:
    import json

    from asv.fleet import Fleet, plan_fleet
    from asv_common.resources import config_path
    specs, world = plan_fleet(3, Path(config_path("missions/fleet")), None, 3.0)
    out: list[Figure] = []
    for on in (True, False):
        ctx = {"vehicles": 3, "speed": args.speed, "scenario": "crossing legs",
               "deconfliction": "on" if on else "off"}
        fleet = Fleet(work / f"crossing-{'on' if on else 'off'}", specs, world_path=world, speed=args.speed,
                      companion_set=() if on else ("fleet.deconflict=false",))
        with fleet:
            fleet.wait(args.timeout)
        s = fleet.summary()
        holds = 0
        for m in fleet.members:
            ev = m.folder / "run" / "events.jsonl"
            if ev.is_file():
                holds += sum(1 for line in ev.read_text().splitlines()
                             if json.loads(line).get("kind") == "deconfliction_hold")
        out += [Figure("minimum separation", s["min_separation_m"] if s["min_separation_m"] is not None
                       else float("nan"), "m", ctx),
                Figure("missions completed", float(s["missions_completed"]), "of 3", ctx),
                Figure("holds for the right of way", float(holds), "count", ctx)]
    return out


def run(args) -> list[Figure]:
    try:
        sizes = [int(x) for x in str(args.sizes).split(",") if x.strip()]
    except ValueError:
        raise SystemExit(f"asv bench fleet: --sizes must be integers, got {args.sizes!r}") from None
    if not sizes or any(not 1 <= n <= 20 for n in sizes):
        raise SystemExit("asv bench fleet: --sizes: each within 1 .. 20 (two rows of ten in the open field)")
    out: list[Figure] = []
    with tempfile.TemporaryDirectory(prefix="asv-bench-fleet-") as tmp:
        d = Path(args.out).resolve() if args.out else Path(tmp)
        d.mkdir(parents=True, exist_ok=True)
        for n in sizes:
            w = d / f"n{n}"
            w.mkdir(exist_ok=True)
            out += _one_size(n, args, w)
        if not args.no_crossing:
            out += _crossing(args, d)
    return out
