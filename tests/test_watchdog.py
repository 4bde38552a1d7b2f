"""The companion's event-loop watchdog (companion/watchdog.py): a loop blocked for 2 s is caught by the
watchdog thread while it is blocked, the setpoint stream is halted (nothing more is sent until a primitive
starts it again) and a ``loop_stall`` event says so; flying ``asv sim`` offboard, the sim's own
offboard-loss failsafe then takes the vehicle."""

from __future__ import annotations

import asyncio
import json
import time

import pytest

from companion.watchdog import TEST_HOOK_ENV, LoopWatchdog


class _Streamer:
    """Stands for the bridge's SetpointStreamer: records when (wall) and from which thread halt() came."""

    def __init__(self):
        import threading
        self.halted_at: float | None = None
        self.halted_in_main_thread = None
        self._main = threading.main_thread()

    def halt(self, reason: str) -> bool:
        import threading
        self.halted_at = time.monotonic()
        self.halted_in_main_thread = threading.current_thread() is self._main
        return True


def test_a_blocked_loop_is_caught_while_blocked_and_reported_after():
    events: list = []
    sys_ = type("S", (), {})()
    sys_.offboard = _Streamer()

    async def main():
        wd = LoopWatchdog(sys_, event=lambda kind, **d: events.append((kind, d)), stall_s=0.3, beat_s=0.02,
                          report_period_s=0.5)
        async with asyncio.TaskGroup() as tg:
            await wd.start(tg)
            await asyncio.sleep(0.6)
            t0 = time.monotonic()
            time.sleep(1.5)                     # the loop is stuck
            t1 = time.monotonic()
            await asyncio.sleep(0.7)
            await wd.stop()
        return wd, t0, t1

    wd, t0, t1 = asyncio.run(main())
    off = sys_.offboard
    assert off.halted_at is not None and t0 + 0.25 < off.halted_at < t1        # during the stall, not after
    assert off.halted_in_main_thread is False
    stalls = [d for k, d in events if k == "loop_stall"]
    assert len(stalls) == 1 and stalls[0]["stream_halted"] is True and 1.3 < stalls[0]["stalled_s"] < 2.5
    assert wd.stats()["stalls"] == 1 and wd.max_lag_s > 1.3
    assert any(k == "loop_health" for k, _ in events)


def test_the_stream_halted_from_a_thread_sends_nothing_until_started_again():
    """The bridge's SetpointStreamer (its asyncio engine, real MAVLink encoding): halt() from another thread
    stops the sends; feeds afterwards send nothing; start() re-arms it."""
    import threading

    from asv_common.mavlink import mavlink
    from asv_common.setpoint import TrajectorySetpoint
    from mavlink_bridge.offboard import SetpointStreamer, StreamState

    class Conn:                       # the link side only: what the streamer sends
        link = type("L", (), {"can_send": True, "thread_safe_send": False})()
        mav = mavlink.MAVLink(None, srcSystem=245, srcComponent=191)
        target_system, target_component = 1, 1

        def __init__(self):
            self.sent = 0

        def send(self, msg):
            msg.pack(self.mav)
            self.sent += 1

        def emit(self, *a, **k):
            pass

    async def main():
        conn = Conn()
        st = SetpointStreamer(conn, rate_hz=50.0, deadman_s=0.5)
        sp = TrajectorySetpoint(0.0, position_ned_m=(0.0, 0.0, -2.0))
        st.feed(sp)
        await st.start(set_mode=False)
        for _ in range(10):
            st.feed(sp)
            await asyncio.sleep(0.02)
        before = conn.sent
        th = threading.Thread(target=st.halt, args=("test",))
        th.start()
        th.join()
        assert st.state == StreamState.HALTED and st.halts == 1 and not st.streaming
        for _ in range(10):
            st.feed(sp)
            await asyncio.sleep(0.02)
        quiet = conn.sent - before
        await st.start(set_mode=False)
        for _ in range(10):
            st.feed(sp)
            await asyncio.sleep(0.02)
        again = conn.sent - before - quiet
        await st.shutdown()
        return before, quiet, again

    before, quiet, again = asyncio.run(main())
    assert before > 5 and quiet == 0 and again > 5


@pytest.mark.scenario
@pytest.mark.slow      # ~35 s of wall time; detection and halting are tested in-process above
def test_a_stuck_companion_loop_halts_the_stream_and_the_sim_fails_safe(tmp_path, monkeypatch):
    from pymavlink import mavutil

    from tests.simproc import MavClient, start_sim
    from tests.test_companion_process import operator_session, start_companion, wait_until
    from tests.test_companion_sim import op

    hook = tmp_path / "block_loop"
    monkeypatch.setenv(TEST_HOOK_ENV, str(hook))
    speed = 2.0
    with start_sim(tmp_path, speed=speed, extra_args=("--vehicle", "kinematic")) as sim:
        gcs = MavClient(sim.gcs_port, sysid=250)
        try:
            with start_companion(tmp_path, sim.api_url, speed=speed) as cp:
                assert "test hook" in cp.stderr_text()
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
                    hook.write_text("2.0")                # the companion's loop blocks for 2 s (wall)
                    t0 = time.monotonic()
                    modes = set()
                    while time.monotonic() - t0 < 4.0:
                        gcs.pump(0.2)
                        hb = gcs.last.get("HEARTBEAT")
                        if hb is not None:
                            modes.add(mavutil.mode_string_v10(hb))
                    assert not hook.exists()
                    assert "POSCTL" in modes, modes           # COM_OBL_RC_ACT 0: the sim's failsafe
                    evf = cp.run_dir / "events.jsonl"
                    wait_until(lambda: "loop_stall" in evf.read_text(), 20, "loop_stall event")
                    stall = [json.loads(x) for x in evf.read_text().splitlines() if '"loop_stall"' in x][0]
                    assert stall["stream_halted"] is True and stall["stalled_s"] >= 1.5, stall
                    # the stream stayed halted: nothing put the vehicle back into OFFBOARD by itself
                    gcs.pump(1.0)
                    assert mavutil.mode_string_v10(gcs.last["HEARTBEAT"]) != "OFFBOARD"
                    assert "event loop stalled" in cp.stderr_text()
        finally:
            gcs.close()
