"""Fuzzing the MAVLink paths that take network bytes (issue 16), with hypothesis: the simulated
autopilot's packet handling (``sim_autopilot.mavlink_server`` over a real UDP socket, stepped with the
kinematic vehicle) and the bridge's receive path (``MavConnection``: parse, lock, dispatch to the
telemetry and command plugins).  Random bytes, mutated valid packets with a correct CRC
(``asv.bench.fuzz.FuzzPackets``), extreme field values and wrong ids: no exception escapes, a
disarmed vehicle stays disarmed, the bridge stays with its autopilot and passes nobody else's packets on."""

from __future__ import annotations

import asyncio
import math
import os
import socket

os.environ.setdefault("MAVLINK20", "1")

import pytest  # noqa: E402
from hypothesis import HealthCheck, given, settings, strategies as st  # noqa: E402
from pymavlink.dialects.v20 import common as mavlink  # noqa: E402

from asv.bench.fuzz import FuzzPackets, would_arm  # noqa: E402
from asv_common.profiles import load_profiles  # noqa: E402
from asv_common.world import load_world  # noqa: E402
from tests.conftest import CONFIGS, free_udp_port  # noqa: E402

PLANT = load_world(CONFIGS / "worlds" / "plant.yaml")
PROFILES = load_profiles(CONFIGS / "profiles.yaml")
FUZZ = settings(max_examples=150, derandomize=True, deadline=None,
                suppress_health_check=[HealthCheck.function_scoped_fixture, HealthCheck.too_slow])

floats = st.floats(allow_nan=True, allow_infinity=True, width=32)


class SimHarness:
    """``asv sim``'s MAVLink server and commander with a kinematic vehicle, fed over real UDP."""

    def __init__(self):
        from sim_autopilot.mav_commander import Commander
        from sim_autopilot.mav_standin import KinematicVehicle
        from sim_autopilot.mav_telemetry import ONBOARD_RATES_HZ
        from sim_autopilot.mavlink_server import Link, MavlinkServer
        from sim_autopilot.params import ParamStore
        from sim_autopilot.runner import Runner
        self.params = ParamStore()
        self.commander = Commander(self.params, PLANT)
        self.link = Link("api", free_udp_port(), ONBOARD_RATES_HZ, 0.0)
        self.server = MavlinkServer(PLANT, self.params, self.commander, [self.link])
        self.vehicle = KinematicVehicle(PLANT, PROFILES.by_name("transit"))
        self.runner = Runner(self.vehicle, self.server, control_rate_hz=50.0)
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.sock.bind(("127.0.0.1", 0))
        self.now = 0.0
        self.start = self.vehicle.state.pos_ned_m
        self.step(5)

    def step(self, ticks: int = 1) -> None:
        for _ in range(ticks):
            self.now += 0.02
            self.runner._io(self.now)
            self.runner.tick()

    def feed(self, packets) -> None:
        for data in packets:
            self.sock.sendto(data, ("127.0.0.1", self.link.local_port))
        self.step(3)

    def close(self) -> None:
        self.sock.close()
        self.server.close()


@pytest.fixture(scope="module")
def sim():
    h = SimHarness()
    yield h
    h.close()


def _check_still(sim) -> None:
    assert sim.commander.armed is False
    assert math.dist(sim.vehicle.state.pos_ned_m, sim.start) < 1e-6
    assert sim.runner.stats.server_errors == 0 and sim.runner.stats.vehicle_errors == 0


def test_a_real_arm_command_arms_through_the_same_path():
    """The harness is not vacuous: the one packet the fuzzers never send does arm the vehicle."""
    h = SimHarness()
    try:
        h.step(25)
        mav = mavlink.MAVLink(None, srcSystem=245, srcComponent=190)
        h.feed([mavlink.MAVLink_command_long_message(1, 1, 400, 0, 1, 0, 0, 0, 0, 0, 0).pack(mav)])
        assert h.commander.armed is True
    finally:
        h.close()


@FUZZ
@given(st.lists(st.binary(max_size=300), max_size=20))
def test_sim_random_bytes(sim, datagrams):
    sim.feed(datagrams)
    _check_still(sim)


@FUZZ
@given(st.integers(0, 2**32 - 1))
def test_sim_mutated_valid_packets_extreme_values_wrong_ids_replays(sim, seed):
    g = FuzzPackets(seed)
    sim.feed([g.next()[1] for _ in range(40)])
    _check_still(sim)


@FUZZ
@given(command=st.sampled_from([400, 176, 22, 21, 20, 192, 300, 224, 246, 511, 512, 520, 183, 0, 65535]),
       params=st.lists(floats, min_size=7, max_size=7), target=st.integers(0, 255),
       component=st.integers(0, 255), as_int=st.booleans())
def test_sim_commands_with_extreme_params_never_arm(sim, command, params, target, component, as_int):
    mav = mavlink.MAVLink(None, srcSystem=245, srcComponent=190)
    if as_int:
        msg = mavlink.MAVLink_command_int_message(target, component, 0, command, 0, 0, params[0], params[1],
                                                  params[2], params[3], 0, 0, params[6])
    else:
        msg = mavlink.MAVLink_command_long_message(target, component, command, 0, *params)
    if would_arm(msg):
        msg.param1 = 0.0
    sim.feed([msg.pack(mav)])
    _check_still(sim)


@FUZZ
@given(vals=st.lists(floats, min_size=11, max_size=11), mask=st.integers(0, 65535), frame=st.integers(0, 255))
def test_sim_setpoints_with_extreme_values_never_move_a_disarmed_vehicle(sim, vals, mask, frame):
    mav = mavlink.MAVLink(None, srcSystem=245, srcComponent=190)
    sp = mavlink.MAVLink_set_position_target_local_ned_message(0, 1, 1, frame, mask, *vals)
    att = mavlink.MAVLink_set_attitude_target_message(0, 1, 1, mask & 0xFF, vals[:4], vals[4], vals[5],
                                                      vals[6], vals[7])
    sim.feed([sp.pack(mav), att.pack(mav)])
    _check_still(sim)


# ---- the bridge's receive path --------------------------------------------------------------------------


class _FakeLink:
    """A datagram link without a socket: records what would be sent; ``source`` as UdpLink sets it."""

    from mavlink_bridge.links import LinkUrl
    url = LinkUrl("udpin", "", 1)

    def __init__(self):
        self.sent: list[bytes] = []
        self.source = ("127.0.0.1", 5000)
        self.locked = None
        self.on_foreign = None
        self.foreign_datagrams = 0
        self.allowed_peers = frozenset()

    async def open(self, on_bytes) -> None:
        self.on_bytes = on_bytes

    def lock(self, addr) -> None:
        self.locked = addr

    def candidate(self, addr) -> None:
        pass

    @property
    def can_send(self) -> bool:
        return True

    thread_safe_send = False

    def send(self, data: bytes) -> None:
        self.sent.append(data)

    async def close(self) -> None:
        pass


@pytest.fixture(scope="module")
def bridge():
    from mavlink_bridge.connection import MavConnection
    from mavlink_bridge.system import System
    loop = asyncio.new_event_loop()
    link = _FakeLink()
    conn = MavConnection(link, send_heartbeats=False)
    system = System(conn)
    seen: list[int] = []
    conn.subscribe(None, lambda m: seen.append(m.get_srcSystem()))
    ap = mavlink.MAVLink(None, srcSystem=1, srcComponent=1)

    async def setup():
        await conn.open()
        conn._on_bytes(ap.heartbeat_encode(mavlink.MAV_TYPE_QUADROTOR, mavlink.MAV_AUTOPILOT_PX4, 0, 0, 3).pack(ap))
        system.telemetry.start()

    loop.run_until_complete(setup())
    yield system, seen, loop
    loop.run_until_complete(system.close())
    loop.close()


def _bridge_feed(bridge, datagrams) -> None:
    system, seen, loop = bridge
    conn = system.conn
    for d in datagrams:
        conn._on_bytes(d)                              # what the link's datagram callback calls
        conn._on_foreign(d, ("10.0.0.9", 14550))       # the same bytes from a stranger's address
    loop.run_until_complete(asyncio.sleep(0))
    assert conn.target_system == 1 and conn.target_component == 1
    assert set(seen) <= {1}, "a foreign system's packet reached the subscribers"
    assert conn.link.locked == ("127.0.0.1", 5000)


@FUZZ
@given(st.lists(st.binary(max_size=300), max_size=20))
def test_bridge_random_bytes(bridge, datagrams):
    _bridge_feed(bridge, datagrams)


@FUZZ
@given(st.integers(0, 2**32 - 1))
def test_bridge_mutated_valid_packets_and_wrong_ids(bridge, seed):
    _bridge_feed(bridge, [FuzzPackets(seed).next()[1] for _ in range(40)])
    assert bridge[0].conn.foreign_packets > 0


@FUZZ
@given(vals=st.lists(floats, min_size=12, max_size=12), ints=st.lists(st.integers(-2**31, 2**31 - 1), min_size=3,
                                                                        max_size=3))
def test_bridge_autopilot_telemetry_with_extreme_values(bridge, vals, ints):
    ap = mavlink.MAVLink(None, srcSystem=1, srcComponent=1)
    pkts = [mavlink.MAVLink_local_position_ned_message(abs(ints[0]), *vals[:6]).pack(ap),
            mavlink.MAVLink_attitude_message(abs(ints[1]), *vals[6:12]).pack(ap),
            mavlink.MAVLink_global_position_int_message(abs(ints[2]), ints[0], ints[1], ints[2], ints[0],
                                                        0, 0, 0, 65535).pack(ap)]
    _bridge_feed(bridge, pkts)
    st_ = bridge[0].state
    assert st_ is not None


def test_bench_fuzz_against_a_live_sim_reports_no_crash_and_no_motion():
    import json
    import subprocess
    import sys
    from tests.conftest import ROOT
    r = subprocess.run([sys.executable, "-m", "asv", "bench", "fuzz", "--packets", "3000", "--seed", "4", "--json"],
                       cwd=ROOT, capture_output=True, text=True, timeout=55, env=dict(os.environ, MAVLINK20="1"))
    assert r.returncode == 0, r.stderr[-2000:]
    figs = {d["name"]: d for d in map(json.loads, r.stdout.splitlines())}
    assert figs["packets_sent"]["value"] == 3000 and sum(figs["packets_sent"]["by_kind"].values()) == 3000
    assert figs["sim_crashes"]["value"] == 0 and figs["unintended_arm"]["value"] == 0
    assert figs["unintended_motion"]["value"] == 0.0 and figs["anomalies_counted"]["value"] > 0
    assert figs["unintended_arm"]["heartbeats_seen"] >= 1         # the monitor did watch the vehicle


def test_bench_fuzz_at_a_live_companions_autopilot_port_gets_no_answer():
    import json
    import subprocess
    import sys
    from tests.conftest import ROOT
    r = subprocess.run([sys.executable, "-m", "asv", "bench", "fuzz", "--packets", "5000", "--seed", "5",
                        "--target", "companion", "--json"],
                       cwd=ROOT, capture_output=True, text=True, timeout=58, env=dict(os.environ, MAVLINK20="1"))
    assert r.returncode == 0, r.stderr[-2000:]
    figs = {d["name"]: d["value"] for d in map(json.loads, r.stdout.splitlines())}
    assert figs["companion_crashes"] == 0 and figs["sim_crashes"] == 0 and figs["link_lost"] == 0
    assert figs["answers_to_stranger"] == 0 and figs["anomalies_counted"] >= 1000
    assert figs["unintended_arm"] == 0 and figs["unintended_motion"] == 0.0


def test_flying_kinds_never_hold_a_valid_request_to_the_vehicle():
    """What ``asv bench fuzz --flying`` sends: parsed as the sim parses, no packet is a valid message
    addressed to system 1 (or broadcast) that carries a target."""
    from asv.bench.fuzz import FLYING_KINDS
    g = FuzzPackets(8, kinds=FLYING_KINDS)
    for _ in range(3000):
        _kind, data = g.next()
        rx = mavlink.MAVLink(None, srcSystem=1, srcComponent=1)
        rx.robust_parsing = True
        for m in rx.parse_buffer(data) or []:
            if m.get_type() == "BAD_DATA" or m.get_type().startswith("UNKNOWN"):
                continue
            assert hasattr(m, "target_system"), m
            ours = m.target_system in (0, 1) and getattr(m, "target_component", 1) in (0, 1)
            assert not ours, m
    assert g.counts["fields"] == 0 and g.counts["extreme"] == 0


def test_bench_fuzz_flying_vehicle_keeps_its_hover():
    import json
    import subprocess
    import sys
    from tests.conftest import ROOT
    r = subprocess.run([sys.executable, "-m", "asv", "bench", "fuzz", "--packets", "8000", "--seed", "6",
                        "--flying", "--json"],
                       cwd=ROOT, capture_output=True, text=True, timeout=58, env=dict(os.environ, MAVLINK20="1"))
    assert r.returncode == 0, r.stderr[-2000:]
    figs = {d["name"]: d for d in map(json.loads, r.stdout.splitlines())}
    assert figs["sim_crashes"]["value"] == 0 and figs["unintended_disarm"]["value"] == 0
    assert figs["unintended_disarm"]["modes"] == "AUTO.LOITER" and figs["unintended_disarm"]["heartbeats_seen"] >= 1
    assert figs["unintended_motion"]["value"] < 0.05
