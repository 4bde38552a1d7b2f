"""Every COMMAND_LONG gets its COMMAND_ACK (issue 11), as on PX4.

Reported: in about 1 of 4 runs of a plain pymavlink script against a fresh ``asv sim`` (arm, take off,
stream SET_POSITION_TARGET_LOCAL_NED, then DO_SET_MODE OFFBOARD) the mode change got no ACK within 3 s,
although the sim had switched to OFFBOARD.  The cause: such a script does not read its socket while it
sleeps and streams, so its receive buffer is full of telemetry (the kernel counts the drops), and the sim
answered in its receive path, within microseconds of the command - before the script had begun reading
again - so the ACK was one of the datagrams dropped.  PX4 answers from its commander's next cycle,
4-18 ms later (measured on the SITL), by which time the client is draining its buffer; ``asv sim`` now
does the same (``sim_autopilot.mavlink_server.COMMAND_MIN_LATENCY_S`` 5 ms, ``process_commands``).

The script is run here as written, several times with a fresh sim each; each run checks that the client's
buffer did overflow (the condition that lost the ACK) and that the ACK arrived all the same.  The server's
command path is also tested without sockets: answered in the commander's cycle, never sooner than the
minimum latency, and with an ACK (FAILED) even when acting on the command raises.
"""

from __future__ import annotations

import os
import socket
import time

import pytest

from tests.simproc import start_sim

CMD_ARM, CMD_TAKEOFF, CMD_SET_MODE, CMD_REQUEST_MESSAGE = 400, 22, 176, 512
NAN = float("nan")


def _udp_drops(port: int) -> int:
    """The kernel's drop counter of the UDP socket bound to 127.0.0.1:port (/proc/net/udp)."""
    for line in open("/proc/net/udp").read().splitlines()[1:]:
        f = line.split()
        if f[1].endswith(":%04X" % port):
            return int(f[-1])
    return -1


def _plain_script(api_port: int) -> tuple[object, object, object, float, int]:
    """What a user writes with pymavlink: no reading between the steps, a blocking wait for each ACK."""
    os.environ["MAVLINK20"] = "1"
    from pymavlink import mavutil
    c = mavutil.mavlink_connection(f"udpin:127.0.0.1:{api_port}", source_system=255, source_component=0)
    try:
        c.wait_heartbeat(timeout=20)
        c.mav.command_long_send(1, 1, CMD_ARM, 0, 1, 0, 0, 0, 0, 0, 0)
        arm = c.recv_match(type="COMMAND_ACK", blocking=True, timeout=3)
        c.mav.command_long_send(1, 1, CMD_TAKEOFF, 0, 0, 0, 0, NAN, NAN, NAN, NAN)
        takeoff = c.recv_match(type="COMMAND_ACK", blocking=True, timeout=3)
        time.sleep(4.0)
        for _ in range(20):
            c.mav.set_position_target_local_ned_send(0, 1, 1, 1, 0b110111111000, 0, 0, -2.5, 0, 0, 0, 0, 0, 0, 0, 0)
            time.sleep(0.05)
        drops = _udp_drops(api_port)
        t0 = time.monotonic()
        c.mav.command_long_send(1, 1, CMD_SET_MODE, 0, 1, 6, 0, 0, 0, 0, 0)
        mode = c.recv_match(type="COMMAND_ACK", blocking=True, timeout=3)
        return arm, takeoff, mode, time.monotonic() - t0, drops
    finally:
        c.close()


def test_a_plain_pymavlink_script_gets_every_ack_from_a_fresh_sim(tmp_path):
    for i in range(4):
        with start_sim(tmp_path / f"run{i}", speed=1.0) as sim:
            arm, takeoff, mode, dt, drops = _plain_script(sim.api_port)
            assert arm is not None and (arm.command, arm.result) == (CMD_ARM, 0), f"run {i}: arm {arm}"
            assert takeoff is not None and (takeoff.command, takeoff.result) == (CMD_TAKEOFF, 0), f"run {i}"
            assert drops > 0, f"run {i}: the script's buffer never overflowed, the case is not exercised"
            assert mode is not None, f"run {i}: no ACK for DO_SET_MODE within 3 s ({drops} datagrams dropped)"
            assert (mode.command, mode.result) == (CMD_SET_MODE, 0), f"run {i}: {mode}"
            assert dt < 1.0


# ---- the command path without sockets (a fake clock) ------------------------------------------------------

class _Harness:
    def __init__(self):
        from asv_common.world import load_world
        from sim_autopilot.mav_commander import Commander
        from sim_autopilot.mav_telemetry import ONBOARD_RATES_HZ
        from sim_autopilot.mavlink_server import Link, MavlinkServer
        from sim_autopilot.params import ParamStore
        from tests.conftest import CONFIGS
        world = load_world(CONFIGS / "worlds" / "plant.yaml")
        self.client = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.client.bind(("127.0.0.1", 0))
        self.client.settimeout(0.5)
        self.commander = Commander(ParamStore(), world)
        self.link = Link("api", self.client.getsockname()[1], ONBOARD_RATES_HZ, 0.0)
        self.server = MavlinkServer(world, self.commander.params, self.commander, [self.link])
        from pymavlink.dialects.v20 import common as mavlink
        self.mavlink = mavlink
        self.mav = mavlink.MAVLink(None, srcSystem=245, srcComponent=190)
        self.parser = mavlink.MAVLink(None)
        from sim_autopilot.vehicle import SimVehicle
        from asv_common.profiles import load_profiles
        self.vehicle = SimVehicle(world, load_profiles().default)

    def send(self, msg, now_s: float) -> None:
        self.client.sendto(msg.pack(self.mav), ("127.0.0.1", self.link.local_port))
        n0 = self.server.pending_commands()
        deadline = time.monotonic() + 2.0
        while self.server.pending_commands() == n0 and time.monotonic() < deadline:
            self.server.receive(now_s)

    def acks(self) -> list:
        out = []
        self.client.settimeout(0.05)
        while True:
            try:
                data = self.client.recv(65536)
            except (socket.timeout, BlockingIOError):
                return out
            out += [m for m in self.parser.parse_buffer(data) or [] if m.get_type() == "COMMAND_ACK"]

    def close(self) -> None:
        self.server.close()
        self.client.close()


@pytest.fixture
def harness():
    h = _Harness()
    yield h
    h.close()


def test_commands_are_answered_in_the_commanders_cycle_not_in_the_receive_path(harness):
    h = harness
    st = h.vehicle.state
    h.server.control(0.0, st, 10.0)
    h.send(h.mavlink.MAVLink_command_long_message(1, 1, CMD_ARM, 0, 1, 0, 0, 0, 0, 0, 0), 10.0)
    assert h.acks() == [] and not h.commander.armed           # received, not yet acted on
    h.server.control(0.02, st, 10.004)                          # the next tick, 4 ms later: not yet
    assert h.acks() == [] and not h.commander.armed
    h.server.control(0.04, st, 10.0051)                         # 5.1 ms after it arrived: acted on, answered
    acks = h.acks()
    assert [(a.command, a.result) for a in acks] == [(CMD_ARM, 0)] and h.commander.armed
    # message requests are the MAVLink module's: answered in a send pass, after the same minimum latency
    h.send(h.mavlink.MAVLink_command_long_message(1, 1, CMD_REQUEST_MESSAGE, 0, 148, 0, 0, 0, 0, 0, 0), 11.0)
    h.server.observe(0.04, st)
    h.server.service(11.0005)
    assert h.acks() == []
    assert h.server.next_wake_s() <= 11.0 + 0.0021
    h.server.service(11.003)
    assert [(a.command, a.result) for a in h.acks()] == [(CMD_REQUEST_MESSAGE, 0)]


def test_a_command_whose_handling_raises_still_gets_an_ack(harness, monkeypatch):
    h = harness
    st = h.vehicle.state
    h.server.control(0.0, st, 20.0)

    def boom(*_a, **_k):
        raise RuntimeError("a bug in the mode logic")

    monkeypatch.setattr(h.commander, "request_mode", boom)
    h.send(h.mavlink.MAVLink_command_long_message(1, 1, CMD_SET_MODE, 0, 1, 4, 3, 0, 0, 0, 0), 20.0)
    h.send(h.mavlink.MAVLink_set_mode_message(1, 1, (4 << 16) | (3 << 24)), 20.0)
    h.server.control(0.02, st, 20.01)
    got = [(a.command, a.result) for a in h.acks()]
    assert got == [(CMD_SET_MODE, 4), (CMD_SET_MODE, 4)]        # MAV_RESULT_FAILED, once each
    assert h.server.pending_commands() == 0
