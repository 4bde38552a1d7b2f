"""The link proxy (asv/launchers/linkproxy.py): spec parsing, its statistics against its spec over
thousands of datagrams (the pure model and real UDP), and the companion flying ``asv sim`` through a
20 %-loss, jittery link: take off and land."""

from __future__ import annotations

import json
import socket
import statistics
import time

import pytest

from asv.launchers.linkproxy import LinkModel, LinkProxy, LinkSpecError, parse_link_spec
from tests.conftest import free_udp_port


def test_spec_parses_and_bad_specs_are_refused_clearly():
    s = parse_link_spec("loss=0.2, jitter_ms=100,seed=7")
    assert (s.loss, s.jitter_ms, s.seed, s.dup) == (0.2, 100.0, 7, 0.0)
    assert parse_link_spec(str(s)) == s
    for bad, word in [("", "empty"), ("loss", "KEY=VALUE"), ("los=0.2", "unknown key 'los'"),
                      ("loss=abc", "not a number"), ("loss=1.5", "within 0 .. 1"), ("loss=nan", "within"),
                      ("jitter_ms=-1", "within"), ("loss=0.1,loss=0.2", "twice"), ("seed=1.5", "integer"),
                      ("loss=1", "lets nothing through"), ("burst_len=0", "within 1 .. 10000")]:
        with pytest.raises(LinkSpecError, match=word):
            parse_link_spec(bad)


def test_model_statistics_match_the_spec():
    spec = parse_link_spec("loss=0.2,dup=0.1,reorder=0.05,delay_ms=20,jitter_ms=100,seed=3")
    m = LinkModel(spec, spec.seed)
    n = 5000
    delays = [d for i in range(n) for d in m.fate(i * 0.01)]
    st = m.stats
    assert st.received == n
    assert abs(st.lost_random / n - 0.2) < 0.025
    kept = n - st.lost
    assert abs(st.duplicated / kept - 0.1) < 0.02 and abs(st.reordered / kept - 0.05) < 0.015
    assert st.delivered == kept + st.duplicated == len(delays)
    plain = [d for d in delays if d < 0.120 + 1e-9]
    assert min(delays) >= 0.020 and max(delays) <= 0.150 + 1e-9
    assert abs(statistics.mean(plain) - 0.070) < 0.005              # 20 ms + uniform(0, 100 ms)
    # bursts and blackouts
    b = LinkModel(parse_link_spec("burst=0.01,burst_len=20"), 1)
    lost = [not b.fate(i * 0.01) for i in range(n)]
    runs = [len(r) for r in "".join("x" if x else "." for x in lost).split(".") if r]
    assert statistics.mean(runs) >= 15 and abs(sum(lost) / n - 0.01 * 20 / (1 + 0.01 * 19)) < 0.06
    bo = LinkModel(parse_link_spec("blackout_at_s=10,blackout_s=2,blackout_every_s=20"), 1)
    fates = [(t / 10, bool(bo.fate(t / 10))) for t in range(0, 600)]
    assert all(not ok for t, ok in fates if 10 <= t < 12 or 30 <= t < 32 or 50 <= t < 52)
    assert all(ok for t, ok in fates if not (10 <= t < 12 or 30 <= t < 32 or 50 <= t < 52))
    assert bo.stats.lost_blackout == 60


def test_udp_proxy_counts_what_it_forwards():
    listen, to = free_udp_port(), free_udp_port()
    sink = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    sink.bind(("127.0.0.1", to))
    sink.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, 1 << 22)
    sink.settimeout(0.5)
    src = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    src.bind(("127.0.0.1", 0))
    src.settimeout(0.5)
    n = 3000
    with LinkProxy(parse_link_spec("loss=0.2,dup=0.05,jitter_ms=5,seed=11"), listen, to) as proxy:
        for i in range(n):
            src.sendto(i.to_bytes(4, "big"), ("127.0.0.1", listen))
            if i % 200 == 0:
                time.sleep(0.005)
        got = []
        try:
            while True:
                data, addr = sink.recvfrom(64)
                got.append(int.from_bytes(data, "big"))
        except socket.timeout:
            pass
        sink.sendto(b"back", addr)                     # the reply goes to the sender of the traffic
        back = src.recvfrom(64)[0]
        up = proxy.up.stats
    sink.close()
    src.close()
    assert up.received == n and len(got) == up.delivered
    assert abs(up.lost_random / n - 0.2) < 0.03 and len(set(got)) == n - up.lost
    assert len(got) - len(set(got)) == up.duplicated > 0
    assert got != sorted(got)                           # 5 ms of jitter reorders at this rate
    assert back == b"back"


def test_companion_takes_off_and_lands_the_sim_through_a_lossy_link(tmp_path):
    from tests.simproc import start_sim
    from tests.test_companion_process import operator_session, start_companion, wait_until
    from tests.test_companion_sim import op

    speed = 2.0
    with start_sim(tmp_path, speed=speed, extra_args=("--vehicle", "kinematic", "--param",
                                                      f"COM_OF_LOSS_T={1.25 * speed:g}")) as sim:
        cport = free_udp_port()
        with LinkProxy(parse_link_spec("loss=0.2,jitter_ms=100,seed=5"), sim.api_port, cport) as proxy:
            with start_companion(tmp_path, f"udpin://127.0.0.1:{cport}", speed=speed,
                                 extra=("--set", "bridge.deadman_min_wall_s=1.0")) as cp:
                with operator_session(cp.zenoh_endpoint) as s:
                    tel: dict[str, dict] = {}
                    s.declare_subscriber(f"asv/{cp.vehicle_id}/telemetry/*", lambda smp: tel.__setitem__(
                        str(smp.key_expr).rsplit("/", 1)[-1], json.loads(smp.payload.to_bytes())))
                    wait_until(lambda: tel.get("landed", {}).get("landed_state") == "ON_GROUND", 30, "on ground")
                    rep = op(cp, "takeoff", "2")
                    assert rep["accepted"] is True, rep
                    wait_until(lambda: (tel.get("pose", {}).get("down_m") or 0) < -1.7, 40, "takeoff altitude")
                    rep = op(cp, "land")
                    assert rep["accepted"] is True, rep
                    wait_until(lambda: tel.get("landed", {}).get("landed_state") == "ON_GROUND"
                               and tel.get("armed", {}).get("armed") is False, 40, "landed and disarmed")
                    loss = tel["link"].get("loss_fraction")
            stats = proxy.stats()
    up = stats["autopilot_to_companion"]
    assert up["received"] > 200 and 0.15 < up["lost"] / up["received"] < 0.25
    assert loss is None or loss > 0.05              # the companion saw the loss in the sequence numbers


def test_demo_refuses_a_bad_link_spec_before_anything_starts(tmp_path):
    import os
    import subprocess
    import sys
    from tests.conftest import ROOT
    r = subprocess.run([sys.executable, "-m", "asv", "demo", "--link", "loss=2", "--out", str(tmp_path / "d")],
                       cwd=ROOT, capture_output=True, text=True, timeout=50, env=dict(os.environ))
    assert r.returncode == 2 and "--link: link spec: loss=2 must be within 0 .. 1" in r.stderr, r.stderr
    assert "Traceback" not in r.stderr and not (tmp_path / "d").exists()


def test_a_blackout_longer_than_the_failsafe_time_ends_in_the_failsafe_and_the_companion_recovers(tmp_path):
    """Flying offboard through the proxy, the link is cut for 5 s (COM_OF_LOSS_T is 1 s, the companion's
    link timeout 3 s): the sim leaves OFFBOARD for its failsafe (COM_OBL_RC_ACT 0: POSCTL, seen on the
    sim's own GCS link), the companion reports link_lost, then link_regained when the link returns, and
    lands the vehicle on the operator's word."""
    from pymavlink import mavutil
    from tests.simproc import MavClient, start_sim
    from tests.test_companion_process import operator_session, start_companion, wait_until
    from tests.test_companion_sim import op

    speed = 2.0
    with start_sim(tmp_path, speed=speed, extra_args=("--vehicle", "kinematic")) as sim:
        gcs = MavClient(sim.gcs_port, sysid=250)
        cport = free_udp_port()
        try:
            with LinkProxy(parse_link_spec("loss=0.02,seed=9"), sim.api_port, cport) as proxy:
                with start_companion(tmp_path, f"udpin://127.0.0.1:{cport}", speed=speed) as cp:
                    with operator_session(cp.zenoh_endpoint) as s:
                        tel: dict[str, dict] = {}
                        s.declare_subscriber(f"asv/{cp.vehicle_id}/telemetry/*", lambda smp: tel.__setitem__(
                            str(smp.key_expr).rsplit("/", 1)[-1], json.loads(smp.payload.to_bytes())))
                        wait_until(lambda: tel.get("landed", {}).get("landed_state") == "ON_GROUND", 30, "ground")
                        assert op(cp, "takeoff", "2")["accepted"] is True
                        wait_until(lambda: (tel.get("pose", {}).get("down_m") or 0) < -1.7, 40, "takeoff")
                        assert op(cp, "goto", "1", "0", "-2")["accepted"] is True
                        wait_until(lambda: tel.get("mode", {}).get("mode") == "OFFBOARD", 20, "offboard")
                        gcs.pump()
                        proxy.blackout(5.0)
                        t_cut = time.monotonic()
                        modes = set()
                        while time.monotonic() - t_cut < 4.5:
                            gcs.pump(0.2)
                            hb = gcs.last.get("HEARTBEAT")
                            if hb is not None:
                                modes.add(mavutil.mode_string_v10(hb))
                        assert "POSCTL" in modes, modes
                        wait_until(lambda: tel.get("link", {}).get("ok") is True and time.monotonic() - t_cut > 5,
                                   20, "link back")
                        assert op(cp, "land")["accepted"] is True
                        wait_until(lambda: tel.get("landed", {}).get("landed_state") == "ON_GROUND", 40, "landed")
                events = [json.loads(x) for x in (cp.run_dir / "events.jsonl").read_text().splitlines()]
        finally:
            gcs.close()
    kinds = [e["kind"] for e in events]
    assert "link_lost" in kinds and "link_regained" in kinds
    assert kinds.index("link_lost") < kinds.index("link_regained")
    assert proxy.up.stats.lost_blackout > 50 and proxy.down.stats.lost_blackout > 50
