"""The bridge flying ``asv sim`` (a separate process) over real UDP: take off, goto in offboard, the
dead-man making PX4's offboard-loss failsafe fire, land; link loss through a UDP proxy that is cut for a
few seconds; a .tlog of the flight read back with pymavlink."""

from __future__ import annotations

import asyncio
import collections
import socket
import threading

import pytest

from companion.clock import ScaledClock
from asv_common.setpoint import TrajectorySetpoint
from mavlink_bridge import CommandError, System
from mavlink_bridge.offboard import StreamState
from mavlink_bridge.types import EventKind, LandedState
from tests.conftest import free_udp_port
from tests.simproc import start_sim

SPEED = 4.0


def run(coro, timeout_s=150):
    return asyncio.run(asyncio.wait_for(coro, timeout_s))


class UdpProxy:
    """sim -> [listen_port] proxy -> bridge_port, and back; ``cut = True`` drops both directions."""

    def __init__(self, listen_port: int, bridge_port: int):
        self.a = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.a.bind(("127.0.0.1", listen_port))
        self.b = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.b.bind(("127.0.0.1", 0))
        self.bridge = ("127.0.0.1", bridge_port)
        self.sim_addr = None
        self.cut = False
        self.dropped = 0
        self._stop = threading.Event()
        for s in (self.a, self.b):
            s.settimeout(0.05)
        self.threads = [threading.Thread(target=self._pump, args=(self.a, True), daemon=True),
                        threading.Thread(target=self._pump, args=(self.b, False), daemon=True)]

    def _pump(self, sock, from_sim: bool) -> None:
        while not self._stop.is_set():
            try:
                data, addr = sock.recvfrom(65536)
            except (socket.timeout, OSError):
                continue
            if from_sim:
                self.sim_addr = addr
            if self.cut:
                self.dropped += 1
                continue
            try:
                if from_sim:
                    self.b.sendto(data, self.bridge)
                elif self.sim_addr is not None:
                    self.a.sendto(data, self.sim_addr)
            except OSError:
                pass

    def __enter__(self):
        for t in self.threads:
            t.start()
        return self

    def __exit__(self, *exc):
        self._stop.set()
        for t in self.threads:
            t.join(2)
        self.a.close()
        self.b.close()


async def _hover(s: System, alt_m: float = 3.0) -> None:
    await s.wait_for(lambda st: st.health.all_ok and st.position_ned_m is not None, 30)
    await s.action.arm()
    await s.action.takeoff(alt_m)
    await s.wait_for(lambda st: st.position_ned_m is not None and st.position_ned_m[2] < -(alt_m - 0.4), 60)


async def _land(s: System) -> None:
    await s.action.land()
    await s.wait_for(lambda st: st.landed_state == LandedState.ON_GROUND and not st.armed, 90)


@pytest.mark.scenario
def test_fly_takeoff_goto_deadman_failsafe_land_and_tlog(tmp_path):
    from pymavlink import mavutil

    tlog_path = tmp_path / "flight.tlog"

    async def main(sim):
        clock = ScaledClock(SPEED)
        events = []
        s = await System.connect(sim.api_url, clock=clock, tlog=str(tlog_path), timeout_s=30, deadman_s=0.5,
                                 on_event=events.append)
        try:
            assert s.state.link_ok
            with pytest.raises(ValueError):                                   # an infinite goto: nothing sent
                s.offboard.feed(TrajectorySetpoint(0.0, position_ned_m=(3, float("inf"), -3)))
            await _hover(s)
            assert s.state.armed and s.state.in_air
            target = TrajectorySetpoint(clock.now_s(), position_ned_m=(3.0, 1.0, -3.0), yaw_rad=0.3)
            s.offboard.feed(target)

            async def producer():
                while True:
                    s.offboard.feed(target)
                    await clock.sleep(0.05)

            prod = asyncio.ensure_future(producer())      # feeding while start() waits for the mode change
            await s.offboard.start()
            await s.wait_for(lambda st: st.mode == "OFFBOARD" and st.position_ned_m is not None
                             and abs(st.position_ned_m[0] - 3) < 0.3 and abs(st.position_ned_m[1] - 1) < 0.3
                             and abs(st.position_ned_m[2] + 3) < 0.3, 60)
            # the producer stalls: the dead-man stops the stream, PX4's failsafe takes the vehicle out of OFFBOARD
            prod.cancel()
            await s.wait_for(lambda st: st.mode != "OFFBOARD", 30)
            assert s.offboard.state == StreamState.DEADMAN
            assert any(e.kind == EventKind.DEADMAN for e in events)
            await s.wait_for(lambda st: any("offboard" in t.text.lower() for t in st.status_texts), 10)
            assert s.state.in_air                       # the failsafe holds/lands, it does not drop
            await _land(s)
        finally:
            await s.close()
        return s.conn.sent, s.conn.received

    with start_sim(tmp_path, speed=SPEED) as sim:
        sent, received = run(main(sim))
    m = mavutil.mavlink_connection(str(tlog_path))
    got = collections.Counter()
    while (msg := m.recv_msg()) is not None:
        got[msg.get_type()] += 1
    assert got["BAD_DATA"] == 0
    assert sum(got.values()) == sent + received
    for t in ("HEARTBEAT", "LOCAL_POSITION_NED", "COMMAND_LONG", "COMMAND_ACK", "SET_POSITION_TARGET_LOCAL_NED",
              "EXTENDED_SYS_STATE", "STATUSTEXT", "PARAM_SET", "PARAM_VALUE"):
        assert got[t] > 0, t
    # asv log info's figures for our own flight
    from mavlink_bridge.tlog import summarize

    summ = summarize(tlog_path)
    assert summ.autopilot == "PX4" and summ.bad_packets == 0
    assert {"AUTO.TAKEOFF", "OFFBOARD", "AUTO.LAND"} <= set(summ.modes)
    assert summ.armed_s > 3 and summ.distance_m > 3 + 2.5      # climbed 3 m, flew ~3.2 m, descended


@pytest.mark.scenario
def test_link_loss_reported_then_reconnected_and_flight_carries_on(tmp_path):
    bridge_port = free_udp_port()

    async def main(proxy):
        events = []
        s = await System.connect(f"udpin://127.0.0.1:{bridge_port}", clock=ScaledClock(SPEED), timeout_s=30,
                                 link_timeout_s=1.0, on_event=events.append)
        try:
            await _hover(s, 1.5)
            await s.action.hold()
            await s.wait_for(lambda st: st.mode == "AUTO.LOITER", 10)
            proxy.cut = True
            await s.wait_for(lambda st: not st.link_ok, 10)
            assert s.state.armed and s.state.mode == "AUTO.LOITER"      # last known state kept
            await asyncio.sleep(1.0)
            proxy.cut = False
            await s.wait_for(lambda st: st.link_ok, 10)
            kinds = [e.kind for e in events]
            assert kinds.count(EventKind.LINK_LOST) == 1 and EventKind.LINK_REGAINED in kinds
            assert s.link_health.losses == 1 and proxy.dropped > 0
            # carries on: fresh telemetry and commands work over the restored link
            t_regained = s.clock.now_s()
            await s.wait_for(lambda st: st.position_time_s is not None and st.position_time_s > t_regained, 10)
            await _land(s)
        finally:
            await s.close()

    # the sim sends to 127.0.0.1:api_port (nobody listens there yet): the proxy takes that port
    with start_sim(tmp_path, speed=SPEED, extra_args=("--vehicle", "kinematic")) as sim:
        with UdpProxy(sim.api_port, bridge_port) as proxy:
            run(main(proxy))


@pytest.mark.scenario
def test_refusals_params_and_mission_against_sim(tmp_path):
    from mavlink_bridge import MissionItem, ParamError

    async def main(sim):
        s = await System.connect(sim.api_url, clock=ScaledClock(SPEED), timeout_s=30)
        try:
            await s.wait_for(lambda st: st.position_ned_m is not None, 30)
            # OFFBOARD without a setpoint stream, armed: PX4 refuses the mode change, typed (disarmed PX4 takes it)
            await s.action.arm()
            with pytest.raises(CommandError) as ei:
                await s.action.set_mode("OFFBOARD")
            assert ei.value.result_name in ("DENIED", "TEMPORARILY_REJECTED", "FAILED")
            assert s.state.mode != "OFFBOARD"
            await s.action.disarm()
            assert await s.params.get("SYS_AUTOSTART") == 10040                 # INT32, PX4 bytewise (SIH airframe)
            assert await s.params.set("COM_OBL_RC_ACT", 1) == 1
            assert await s.params.get("COM_OBL_RC_ACT") == 1
            assert await s.params.set("NAV_ACC_RAD", 0.75) == pytest.approx(0.75)
            # PX4 does not check its ranges on PARAM_SET (measured on the SITL): stored and echoed, as there
            assert await s.params.set("MPC_XY_VEL_MAX", 25.0) == pytest.approx(25.0)       # PX4's max is 20
            assert await s.params.set("MPC_XY_VEL_MAX", 12.0) == pytest.approx(12.0)
            with pytest.raises(ParamError, match="reports"):
                await s.params.set("ASV_CTRL_PROF", 100)                       # the sim's own: checked
            assert await s.params.get("ASV_CTRL_PROF") == -1
            home = await s.wait_for(lambda st: st.home is not None, 20)
            lat, lon = home.home.lat_deg, home.home.lon_deg
            items = [MissionItem.waypoint(i, lat + i * 1e-5, lon, 3.0) for i in range(4)]
            await s.mission.upload(items)
            back = await s.mission.download()
            assert [(b.x, b.y, round(b.z, 3)) for b in back] == [(i.x, i.y, 3.0) for i in items]
            await s.mission.clear()
            assert await s.mission.download() == []
        finally:
            await s.close()

    with start_sim(tmp_path, speed=SPEED, extra_args=("--vehicle", "kinematic")) as sim:
        run(main(sim))


@pytest.mark.scenario
def test_autopilot_restart_is_a_link_loss_then_reconnect(tmp_path):
    """The vehicle process dies and comes back on the same port (a reboot): the bridge reports the
    loss, picks up the new process (new source port) and commands work again."""
    import os
    import subprocess
    import time

    from tests.conftest import ROOT, free_tcp_port
    from tests.simproc import READY_MARK, sim_command

    api_port, gcs_port = free_udp_port(), free_udp_port()

    def launch(n):
        err = tmp_path / f"sim{n}.stderr"
        cmd = sim_command(api_port=api_port, gcs_port=gcs_port, zenoh_endpoint=f"tcp/127.0.0.1:{free_tcp_port()}",
                          state_dir=tmp_path / "state", speed=SPEED, extra_args=("--vehicle", "kinematic"))
        with open(err, "wb") as f:
            p = subprocess.Popen(cmd, cwd=ROOT, stdout=f, stderr=f, env=dict(os.environ, MAVLINK20="1"))
        t0 = time.monotonic()
        while READY_MARK not in err.read_text(errors="replace"):
            assert p.poll() is None and time.monotonic() - t0 < 60, err.read_text()
            time.sleep(0.05)
        return p

    async def main():
        events = []
        first = launch(1)
        try:
            s = await System.connect(f"udpin://127.0.0.1:{api_port}", clock=ScaledClock(SPEED), timeout_s=30,
                                     link_timeout_s=1.0, on_event=events.append)
            first.terminate()
            first.wait(20)
            await s.wait_for(lambda st: not st.link_ok, 10)
            second = launch(2)
            try:
                await s.wait_for(lambda st: st.link_ok, 20)
                t_back = s.clock.now_s()
                # the state kept from before the loss is stale: wait for the new process's own reports
                await s.wait_for(lambda st: st.health.all_ok and (st.landed_state_time_s or 0) > t_back
                                 and st.landed_state == LandedState.ON_GROUND, 20)
                for _ in range(40):                      # a freshly booted vehicle may not be armable yet
                    try:
                        await s.action.arm()
                        break
                    except CommandError as exc:
                        assert exc.result_name == "TEMPORARILY_REJECTED", exc
                        await asyncio.sleep(0.5)
                await s.wait_for(lambda st: st.armed, 10)
                await s.action.disarm()
                kinds = [e.kind for e in events]
                assert EventKind.LINK_LOST in kinds and EventKind.LINK_REGAINED in kinds
            finally:
                await s.close()
                second.terminate()
                second.wait(20)
        finally:
            if first.poll() is None:
                first.kill()

    run(main())
