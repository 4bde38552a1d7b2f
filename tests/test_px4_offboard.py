"""Offboard on a real PX4 SITL through ``mavlink_bridge``'s setpoint streamer, one PX4 for the module: PX4's
entry rule (no stream, no OFFBOARD), every setpoint form the companion uses (position, velocity, position with
velocity and acceleration feed-forward from a jerk-limited trajectory, yaw, yaw rate), and the bridge's
dead-man stopping the stream so that PX4's own offboard-loss failsafe leaves OFFBOARD."""

from __future__ import annotations

import asyncio
import math
import time

import numpy as np
import pytest

from asv_common.setpoint import TrajectorySetpoint
from mavlink_bridge import CommandError
from mavlink_bridge.offboard import StreamState
from mavlink_bridge.types import EventKind
from tests.px4fixture import connect, horizontal_distance, hover, land, px4, run  # noqa: F401

pytestmark = pytest.mark.px4

ALT = 2.5


def setpoint(*, pos_ned_m=None, vel_ned_m_s=None, yaw_rad=None, yaw_rate_rad_s=None):
    """A ``TrajectorySetpoint`` of the given fields (the others not controlled)."""
    nan3 = (math.nan,) * 3
    return TrajectorySetpoint(time.monotonic(), position_ned_m=pos_ned_m or nan3, velocity_ned_m_s=vel_ned_m_s or nan3,
                              yaw_rad=math.nan if yaw_rad is None else yaw_rad,
                              yaw_rate_rad_s=math.nan if yaw_rate_rad_s is None else yaw_rate_rad_s)


class Feeder:
    """The companion's producer: feeds ``target`` (a setpoint or a function of time) every 20 ms."""

    def __init__(self, s):
        self.s = s
        self.target = None
        self.stopped = False
        self.task = asyncio.get_running_loop().create_task(self._run())

    async def _run(self):
        while not self.stopped:
            t = self.target
            if t is not None:
                self.s.offboard.feed(t(time.monotonic()) if callable(t) else t)
            await asyncio.sleep(0.02)

    async def stop(self):
        self.stopped = True
        await self.task


def test_offboard_entry_setpoint_forms_and_deadman_failsafe(px4):  # noqa: F811  (px4 fixture)
    async def main():
        s = await connect(px4)
        events = []
        s.on_event(events.append)
        feeder = None
        try:
            # the position/velocity gains the companion sets on PX4 SIH (docs/px4.md): with PX4's defaults
            # (MPC_XY_VEL_I_ACC 0.4) a 0.6 m/s velocity setpoint reaches 0.35-0.5 m/s after 4 s against
            # SIH's drag (SIH_KDV 1 N per m/s on 1 kg)
            from asv.bench.px4 import PX4_SIH_GAINS
            for k, v in PX4_SIH_GAINS.items():
                assert await s.params.set(k, v) == pytest.approx(v)
            st = await hover(s, ALT)
            assert s.state.mode == "AUTO.LOITER"
            p0 = st.position_ned_m
            z_hold = p0[2]                   # the take-off height in PX4's local frame

            # --- entry rule: without a setpoint stream PX4 refuses OFFBOARD and stays where it is
            with pytest.raises(CommandError):
                await s.action.set_mode("OFFBOARD")
            await asyncio.sleep(0.5)
            assert s.state.mode == "AUTO.LOITER"

            # --- with the stream running (> 2 Hz) first, the switch is accepted
            hold = setpoint(pos_ned_m=(p0[0], p0[1], z_hold), yaw_rad=0.0)
            feeder = Feeder(s)
            feeder.target = hold
            await asyncio.sleep(0.1)
            await s.offboard.start(set_mode=True)        # streams 0.2 s, then DO_SET_MODE OFFBOARD
            # seen at once (the bridge asks for a heartbeat after the ACK; PX4's own come at 1 Hz), well
            # within the dead-man of a producer that waits for OFFBOARD before it feeds
            await s.wait_for(lambda st: st.mode == "OFFBOARD", 0.3)

            # --- position (with yaw): 2.5 m north, facing east
            target = (p0[0] + 2.5, p0[1], z_hold)
            feeder.target = setpoint(pos_ned_m=target, yaw_rad=math.pi / 2)
            st = await s.wait_for(lambda st: horizontal_distance(st.position_ned_m, target) < 0.4
                                  and abs(st.position_ned_m[2] - target[2]) < 0.3
                                  and abs(math.remainder(st.yaw_rad - math.pi / 2, 2 * math.pi)) < 0.1, 20)
            assert st.mode == "OFFBOARD"

            # --- yaw rate (position held): the heading turns at the commanded 0.4 rad/s (a line fitted
            # through 3 s of headings after 1.5 s to spin up; PX4 SIH flies 0.32-0.38 rad/s)
            here = st.position_ned_m
            feeder.target = setpoint(pos_ned_m=(here[0], here[1], z_hold), yaw_rate_rad_s=0.4)
            await asyncio.sleep(1.5)
            samples = []
            for _ in range(30):
                await asyncio.sleep(0.1)
                samples.append((time.monotonic(), s.state.yaw_rad))
            ts = np.array([t for t, _ in samples])
            rate = np.polyfit(ts - ts[0], np.unwrap([y for _, y in samples]), 1)[0]
            assert rate == pytest.approx(0.4, abs=0.1)

            # --- velocity only (no position): 0.6 m/s west, vz = 0.  PX4 then controls no height, only the
            # climb rate, and the height wanders (0.3-0.7 m in 4 s measured, docs/px4.md): the companion
            # streams positions with velocity feed-forward instead
            feeder.target = setpoint(vel_ned_m_s=(0.0, -0.6, 0.0), yaw_rad=s.state.yaw_rad)   # keep the heading
            p_start = s.state.position_ned_m
            await asyncio.sleep(4.0)
            v = s.state.velocity_ned_m_s
            p_end = s.state.position_ned_m
            assert v[1] == pytest.approx(-0.6, abs=0.15) and abs(v[0]) < 0.25
            assert p_end[1] - p_start[1] < -1.0                  # moved west (from rest), not north or south
            assert abs(p_end[2] - p_start[2]) < 1.0

            # --- position + velocity + acceleration feed-forward from a jerk-limited trajectory, 1 m/s
            from planner.motion_types import MotionLimits, TrajectoryState
            from planner.trajectory import TrajectoryGenerator
            from companion.supervisor import setpoint_of
            here = s.state.position_ned_m
            start = (here[0], here[1], z_hold)
            feeder.target = setpoint(pos_ned_m=start, yaw_rad=0.0)
            await s.wait_for(lambda st: horizontal_distance(st.position_ned_m, start) < 0.3
                             and max(map(abs, st.velocity_ned_m_s)) < 0.2, 20)
            lim = MotionLimits((1.0, 1.0, 0.5), (1.0, 1.0, 1.0), (5.0, 5.0, 5.0), 0.5, 1.0, 5.0, e_max_m=0.5)
            gen = TrajectoryGenerator(lim, 0.02, start=TrajectoryState(start))
            goal = (start[0] + 5.0, start[1], z_hold)
            gen.set_waypoints([goal])
            samples = []
            t_start = time.monotonic()

            def along(now):
                while len(samples) <= (now - t_start) / 0.02 and not gen.done:
                    samples.append(gen.update())
                return setpoint_of(samples[-1] if samples else gen.update(), acceleration=True)

            feeder.target = along
            speeds = []
            while not gen.done:
                await asyncio.sleep(0.1)
                speeds.append(math.hypot(*s.state.velocity_ned_m_s[:2]))
            assert samples and any(sp.acc_ned_m_s2[0] > 0.5 for sp in samples)   # acceleration was fed
            st = await s.wait_for(lambda st: horizontal_distance(st.position_ned_m, goal) < 0.4, 10)
            assert max(speeds) > 0.8                          # it flew the trajectory's speed, not a crawl

            # --- the dead-man: the producer stops, the stream stops, PX4's failsafe leaves OFFBOARD
            feeder.target = None
            t_last_feed = time.monotonic()
            await s.wait_for(lambda st: s.offboard.state is StreamState.DEADMAN, 3)
            t_deadman = time.monotonic()
            sent = s.offboard.sent
            st = await s.wait_for(lambda st: st.mode != "OFFBOARD", 5)
            t_left = time.monotonic()
            assert s.offboard.sent == sent                    # nothing streamed after the dead-man
            assert 0.4 < t_deadman - t_last_feed < 1.0        # deadman_s = 0.5
            # COM_OF_LOSS_T = 1.0 s after the last setpoint PX4 leaves OFFBOARD into its COM_OBL_RC_ACT
            # action (0 = position mode); the companion sees the mode in PX4's next HEARTBEAT, which comes
            # at 1 Hz (PX4 refuses a faster one): 1.0-2.1 s measured
            assert 0.9 < t_left - t_deadman < 2.5, t_left - t_deadman
            assert st.mode == "POSCTL"
            assert any(e.kind is EventKind.DEADMAN for e in events)
            await feeder.stop()
            feeder = None
            await land(s)
        finally:
            if feeder is not None:
                await feeder.stop()
            await s.close()

    run(main(), timeout_s=240)
