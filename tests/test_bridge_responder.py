"""The bridge against an in-test PX4-like responder over real UDP (mavlink_bridge.responder: a test
double used where asv sim cannot isolate a behaviour: NACKs, silence, IN_PROGRESS, garbage)."""

from __future__ import annotations

import asyncio
import math

import pytest

from mavlink_bridge import (CommandError, CommandTimeout, ConnectTimeout, LinkUrlError, MissionItem, OffboardError,
                            ParamError, System, TrajectorySetpoint)
from mavlink_bridge.links import parse_link_url
from mavlink_bridge.offboard import StreamState
from mavlink_bridge.responder import DENY, IN_PROGRESS, SILENT, TEMP_REJECT, Responder
from asv_common.mavlink import mavlink
from asv_common.px4 import custom_mode, mode_name
from mavlink_bridge.types import EventKind
from tests.conftest import free_udp_port


def run(coro):
    return asyncio.run(asyncio.wait_for(coro, 60))


async def _connect(port: int, **kw) -> System:
    return await System.connect(f"udpin://127.0.0.1:{port}", timeout_s=5, link_timeout_s=kw.pop("link_timeout_s", 1.0),
                                **kw)


def test_link_urls_parse_and_bad_ones_name_the_problem():
    assert parse_link_url("udpin://:14540").port == 14540
    assert parse_link_url("udpout://10.0.0.2:14550").host == "10.0.0.2"
    assert parse_link_url("tcpout://localhost:5760").scheme == "tcpout"
    u = parse_link_url("serial:///dev/ttyACM0:921600")
    assert (u.host, u.port) == ("/dev/ttyACM0", 921600)
    for bad, word in [("udp://:1", "scheme"), ("udpin://:x", "not a number"), ("udpin://:0", "range"),
                      ("udpout://:14550", "host"), ("serial:///dev/ttyS0:1234", "baud"), ("14540", "scheme")]:
        with pytest.raises(LinkUrlError, match=word):
            parse_link_url(bad)


def test_px4_mode_encoding_round_trips():
    assert custom_mode("OFFBOARD") == 6 << 16
    assert custom_mode("AUTO.LOITER") == (4 << 16) | (3 << 24)
    for name in ("MANUAL", "POSCTL", "OFFBOARD", "AUTO.TAKEOFF", "AUTO.MISSION", "AUTO.RTL", "AUTO.LAND"):
        assert mode_name(custom_mode(name)) == name
    with pytest.raises(ValueError):
        custom_mode("FLY")


def test_connect_discovers_autopilot_and_reports_mode_and_arm():
    port = free_udp_port()

    async def main():
        with Responder(port) as r:
            sysm = await _connect(port)
            try:
                assert sysm.conn.target_system == 1 and sysm.conn.target_component == 1
                st = await sysm.wait_for(lambda s: s.mode == "AUTO.LOITER", 3)
                assert st.link_ok and not st.armed
                ack = await sysm.action.arm()
                assert ack.result == mavlink.MAV_RESULT_ACCEPTED
                await sysm.wait_for(lambda s: s.armed, 3)
                await sysm.action.set_mode("POSCTL")
                await sysm.wait_for(lambda s: s.mode == "POSCTL", 3)
                assert r.custom_mode == custom_mode("POSCTL")
                # the responder sees our heartbeat as an onboard controller, compid 191
                assert r.log.messages.get("HEARTBEAT", 0) >= 1
            finally:
                await sysm.close()

    run(main())


def test_no_autopilot_is_a_connect_timeout():
    port = free_udp_port()

    async def main():
        with pytest.raises(ConnectTimeout, match="no autopilot heartbeat"):
            await System.connect(f"udpin://127.0.0.1:{port}", timeout_s=0.5)

    run(main())


def test_nack_and_silence_and_in_progress_are_typed():
    port = free_udp_port()

    async def main():
        with Responder(port) as r:
            sysm = await _connect(port)
            try:
                r.behaviour[mavlink.MAV_CMD_COMPONENT_ARM_DISARM] = DENY
                with pytest.raises(CommandError) as ei:
                    await sysm.action.arm()
                assert ei.value.result == mavlink.MAV_RESULT_DENIED and ei.value.result_name == "DENIED"
                assert not r.armed

                r.behaviour[mavlink.MAV_CMD_NAV_LAND] = SILENT
                n0 = len(r.log.commands)
                with pytest.raises(CommandTimeout) as et:
                    await sysm.action.land()
                assert et.value.attempts == 4
                sent = [c for c in r.log.commands[n0:] if c[0] == mavlink.MAV_CMD_NAV_LAND]
                # MAVSDK semantics: retries are the same packet, confirmation not incremented
                assert len(sent) == 4 and all(conf == 0 for _, conf in sent)

                r.behaviour[mavlink.MAV_CMD_NAV_RETURN_TO_LAUNCH] = IN_PROGRESS
                ack = await sysm.action.rtl()
                assert ack.result == mavlink.MAV_RESULT_ACCEPTED and ack.attempts == 1

                r.behaviour[mavlink.MAV_CMD_DO_SET_MODE] = TEMP_REJECT
                with pytest.raises(CommandError, match="TEMPORARILY_REJECTED"):
                    await sysm.action.set_mode("OFFBOARD")
                with pytest.raises(ValueError):
                    await sysm.action.set_mode("NOT_A_MODE")
                with pytest.raises(ValueError):
                    await sysm.action.takeoff(math.nan)
            finally:
                await sysm.close()

    run(main())


def test_params_px4_bytewise_int_and_float():
    port = free_udp_port()

    async def main():
        with Responder(port) as r:
            sysm = await _connect(port)
            try:
                assert await sysm.params.get("SYS_AUTOSTART") == 4001
                assert await sysm.params.get("COM_OF_LOSS_T") == pytest.approx(1.0)
                assert await sysm.params.set("NAV_DLL_ACT", 2) == 2
                assert r.params["NAV_DLL_ACT"][0] == 2
                assert await sysm.params.set("MIS_TAKEOFF_ALT", 4.5) == pytest.approx(4.5)
                with pytest.raises(ParamError, match="no answer"):
                    await sysm.params.get("NOPE_PARAM")
                with pytest.raises(ParamError, match="finite"):
                    await sysm.params.set("MIS_TAKEOFF_ALT", math.inf)
                allp = await sysm.params.get_all()
                assert set(allp) == set(r.params)
                # takeoff with an altitude goes through MIS_TAKEOFF_ALT (MAVSDK's way)
                await sysm.action.takeoff(3.0)
                assert r.params["MIS_TAKEOFF_ALT"][0] == pytest.approx(3.0)
            finally:
                await sysm.close()

    run(main())


class _StaleFirstResponder(Responder):
    """Answers a PARAM_SET first with the old value (what a late duplicate of an earlier read looks like on
    a lossy link), then with the new one; or, with ``refuse``, never takes the new value at all."""

    refuse = False

    def _on_param_set(self, m) -> None:
        name = m.param_id.rstrip("\x00") if isinstance(m.param_id, str) else m.param_id.decode().rstrip("\x00")
        if name in self.params:
            self._param_value(name, list(self.params).index(name))      # the stale answer
        if not self.refuse:
            super()._on_param_set(m)


def test_param_set_is_not_fooled_by_a_stale_answer_and_a_refusal_is_an_error():
    port = free_udp_port()

    async def main():
        with _StaleFirstResponder(port) as r:
            sysm = await _connect(port)
            sysm.params.timeout_s, sysm.params.retries = 0.3, 2
            try:
                assert await sysm.params.set("NAV_DLL_ACT", 3) == 3
                assert r.params["NAV_DLL_ACT"][0] == 3
                r.refuse = True
                with pytest.raises(ParamError, match="set to 1 but the autopilot reports 3"):
                    await sysm.params.set("NAV_DLL_ACT", 1)
            finally:
                await sysm.close()

    run(main())


def test_mission_upload_download_clear():
    port = free_udp_port()

    async def main():
        with Responder(port) as r:
            sysm = await _connect(port)
            try:
                items = [MissionItem.waypoint(i, 47.3977 + i * 1e-4, 8.5456, 5.0) for i in range(5)]
                await sysm.mission.upload(items)
                assert len(r.mission) == 5 and r.mission[3].x == items[3].x
                back = await sysm.mission.download()
                assert [(i.x, i.y, i.z) for i in back] == [(i.x, i.y, i.z) for i in items]
                await sysm.mission.clear()
                assert r.mission == [] and await sysm.mission.download() == []
            finally:
                await sysm.close()

    run(main())


@pytest.mark.parametrize("threaded", [False, True], ids=["asyncio", "thread"])
def test_setpoint_type_masks_rate_and_deadman_stops_streaming(threaded):
    port = free_udp_port()

    async def main():
        with Responder(port) as r:
            sysm = await _connect(port, deadman_s=0.3)
            sysm.offboard.configure(threaded=threaded)
            assert sysm.offboard.threaded == threaded
            events = []
            sysm.on_event(events.append)
            try:
                with pytest.raises(OffboardError):
                    await sysm.offboard.start()          # nothing fed yet
                with pytest.raises(ValueError):
                    sysm.offboard.feed((0, 0, -3))         # not a setpoint
                with pytest.raises(ValueError):
                    TrajectorySetpoint(0.0, position_ned_m=(0, 0, math.inf))
                with pytest.raises(ValueError):
                    TrajectorySetpoint(0.0)                # controls nothing
                current = [TrajectorySetpoint(0.0, position_ned_m=(1, 2, -3), yaw_rad=0.5)]

                async def producer():               # feeds while start() waits for the mode change
                    while True:
                        sysm.offboard.feed(current[0])
                        await asyncio.sleep(0.02)

                sysm.offboard.feed(current[0])
                prod = asyncio.ensure_future(producer())
                await sysm.offboard.start()
                await sysm.wait_for(lambda s: s.mode == "OFFBOARD", 3)
                await asyncio.sleep(0.2)
                current[0] = TrajectorySetpoint(0.5, velocity_ned_m_s=(0.5, 0, 0), yaw_rad=0.0)
                await asyncio.sleep(0.3)
                assert sysm.offboard.state == StreamState.STREAMING
                prod.cancel()
                # producer stalls: the dead-man stops the stream within deadman_s + a cycle
                await asyncio.sleep(0.8)
                assert sysm.offboard.state == StreamState.DEADMAN
                n = len(r.log.setpoints)
                await asyncio.sleep(0.4)
                assert len(r.log.setpoints) == n, "a stale setpoint was repeated after the dead-man"
                assert any(e.kind == EventKind.DEADMAN for e in events)
                masks = {m.type_mask for _, m in r.log.setpoints}
                assert 2552 in masks and 2503 in masks      # MAVSDK's position / velocity masks
                assert all(m.coordinate_frame == mavlink.MAV_FRAME_LOCAL_NED for _, m in r.log.setpoints)
                pos = [m for _, m in r.log.setpoints if m.type_mask == 2552][0]
                assert (pos.x, pos.y, pos.z, pos.yaw) == pytest.approx((1, 2, -3, 0.5))
            finally:
                await sysm.close()

    run(main())


def test_garbage_on_the_link_is_counted_not_fatal():
    port = free_udp_port()

    async def main():
        with Responder(port) as r:
            sysm = await _connect(port)
            try:
                import os as _os
                for _ in range(50):
                    r.send_bytes(_os.urandom(200))
                r.send_bytes(b"\xfd\x09\x00\x00\x00\x01\x01\x00\x00\x00" + b"\x00" * 11)   # v2 frame, bad CRC
                await asyncio.sleep(0.3)
                assert sysm.link_health.bad_packets > 0
                ack = await sysm.action.arm()       # still works
                assert ack.result == mavlink.MAV_RESULT_ACCEPTED
                assert sysm.state.link_ok
                assert sysm.link_health.loss_fraction == 0.0     # garbage is not counted as loss
            finally:
                await sysm.close()

    run(main())


def test_link_loss_reported_and_regained_with_state_kept():
    port = free_udp_port()

    async def main():
        with Responder(port) as r:
            sysm = await _connect(port, link_timeout_s=0.5)
            events = []
            sysm.on_event(events.append)
            try:
                await sysm.action.arm()
                await sysm.wait_for(lambda s: s.armed, 3)
                r.mute = True
                await sysm.wait_for(lambda s: not s.link_ok, 3)
                assert sysm.state.armed                 # last known state kept while the link is down
                r.mute = False
                await sysm.wait_for(lambda s: s.link_ok, 3)
                kinds = [e.kind for e in events]
                assert EventKind.LINK_LOST in kinds and EventKind.LINK_REGAINED in kinds
                await sysm.action.disarm()
            finally:
                await sysm.close()

    run(main())
