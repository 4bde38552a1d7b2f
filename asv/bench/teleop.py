"""``asv bench teleop``: assisted teleoperation's latency and filtering cost, through the whole stack.

``asv sim`` (kinematic vehicle) and ``asv companion`` run as processes; a zenoh client takes off and streams
velocity commands (the form ``asv op teleop`` sends) at ``--rate`` Hz, alternating directions, some toward
wall_a so the 3D collision filter works.  The companion measures each command: the zenoh hop (sent -> received,
one machine's clock), received -> its first setpoint on the MAVLink wire, and the filter's cost per command.
Baseline in the same run: the same commands' hop without a filter is the zenoh hop itself; the filter's share is
``filter_ms`` of ``to_setpoint_ms``.
"""

from __future__ import annotations

import json
import tempfile
import time
from pathlib import Path

from asv.bench.report import Figure


def add_arguments(p) -> None:
    p.add_argument("--commands", type=int, default=300, help="teleop commands to send (default 300)")
    p.add_argument("--rate", type=float, default=20.0, help="commands per second (default 20)")
    p.add_argument("--speed", type=float, default=2.0, help="simulation speed (default 2)")


def run(args) -> list[Figure]:
    import zenoh

    from asv.launchers.companion import start_companion
    from asv.launchers.sim import start_sim
    from companion.op_client import OpClient
    out: list[Figure] = []
    with tempfile.TemporaryDirectory(prefix="asv-bench-teleop-") as d:
        with start_sim(Path(d), speed=args.speed, extra_args=("--vehicle", "kinematic")) as sim:
            with start_companion(Path(d), autopilot_url=sim.api_url, speed=args.speed,
                                 extra=("--set", "mapping.enabled=false")) as cp:
                c = OpClient.open((cp.zenoh_endpoint,), cp.vehicle_id, timeout_s=60.0, settle_s=0.5)
                try:
                    assert c.call("takeoff", {"alt_m": 3})["accepted"]
                    r = c.call("goto", {"north_m": 16, "east_m": 0, "down_m": -3})
                    if not r["accepted"]:
                        raise RuntimeError(f"goto refused: {r}")
                    t_end = time.monotonic() + 120
                    while abs(c.status()["pose"]["north_m"] - 16) > 0.3 and time.monotonic() < t_end:
                        time.sleep(0.2)
                    pub = c.session.declare_publisher(f"{c.prefix}/teleop",
                                                      congestion_control=zenoh.CongestionControl.DROP)
                    dirs = ([1.0, 0.0, 0.0], [0.0, 0.5, 0.0], [0.0, -0.5, 0.0], [-0.5, 0.0, 0.0])
                    period = 1.0 / args.rate
                    for k in range(args.commands):
                        v = dirs[(k // 20) % len(dirs)]
                        pub.put(json.dumps({"vel_ned_m_s": v, "yaw_rate_rad_s": 0.0, "seq": k,
                                            "t_wall": time.time()}).encode())
                        time.sleep(period)
                    st = c.call("teleop_stats")
                finally:
                    c.close()
    if not st.get("accepted"):
        raise RuntimeError(f"no teleop figures: {st}")
    ctx = {"commands": st["commands"], "rate_hz": args.rate, "speed": args.speed}
    for name, key in (("zenoh hop p50", "zenoh_hop_ms_p50"), ("zenoh hop p95", "zenoh_hop_ms_p95"),
                      ("command -> setpoint on the wire p50", "to_setpoint_ms_p50"),
                      ("command -> setpoint on the wire p95", "to_setpoint_ms_p95"),
                      ("command -> setpoint on the wire max", "to_setpoint_ms_max"),
                      ("3D filter per command p50", "filter_ms_p50"), ("3D filter per command p95", "filter_ms_p95")):
        out.append(Figure(name, float(st[key]) if st.get(key) is not None else float("nan"), "ms", ctx))
    out.append(Figure("commands slowed or stopped by the filter", float(st["limited"]), "count", ctx))
    out.append(Figure("commands refused", float(st["refused"]), "count", ctx))
    return out
