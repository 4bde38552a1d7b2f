"""``mavlink_bridge`` against a real PX4 SITL (SIH quadrotor, ``../shared/px4-sitl``), one PX4 for the module:
heartbeat identity, telemetry state, parameters with PX4's types and (absent) bounds checks, TIMESYNC, and a
MISSION_ITEM_INT mission flown in AUTO.MISSION to its end."""

from __future__ import annotations

import asyncio
import math
import struct
import time

import pytest

from mavlink_bridge import MissionItem, ParamError
from mavlink_bridge.types import LandedState, mavlink
from tests.px4fixture import connect, px4, run  # noqa: F401  (px4 is a fixture)

pytestmark = pytest.mark.px4


def test_heartbeat_identity_and_telemetry_on_the_ground(px4):  # noqa: F811  (px4 fixture)
    # the launcher saw PX4's own heartbeat on the API port: a PX4 quadrotor, sysid = instance + 1
    assert (px4.heartbeat.autopilot, px4.heartbeat.mav_type) == (mavlink.MAV_AUTOPILOT_PX4, mavlink.MAV_TYPE_QUADROTOR)
    assert px4.heartbeat.sysid == px4.instance + 1 and px4.heartbeat.compid == 1

    async def main():
        s = await connect(px4)
        try:
            await s.wait_for(lambda st: st.home is not None and st.battery is not None
                             and st.landed_state is LandedState.ON_GROUND and st.global_position is not None, 20)
            st = s.state
            assert (st.autopilot_sysid, st.autopilot_compid) == (px4.sysid, 1)
            assert s.conn.autopilot_type == mavlink.MAV_AUTOPILOT_PX4
            assert st.mode == "AUTO.LOITER" and not st.armed          # PX4's mode on the ground after boot
            assert st.health.all_ok, st.health                        # gyro, accel, mag, GPS, pre-arm
            assert st.link_ok
            # SIH starts level at its configured origin, on the ground
            assert abs(st.attitude.roll_rad) < 0.05 and abs(st.attitude.pitch_rad) < 0.05
            assert math.hypot(st.position_ned_m[0], st.position_ned_m[1]) < 1.5 and abs(st.position_ned_m[2]) < 0.5
            origin = (await s.params.get("SIH_LOC_LAT0"), await s.params.get("SIH_LOC_LON0"))
            assert abs(st.global_position.lat_deg - origin[0]) < 2e-5
            assert abs(st.global_position.lon_deg - origin[1]) < 2e-5
            assert abs(st.home.lat_deg - origin[0]) < 2e-5
            # a full simulated 4S battery
            assert 15.0 < st.battery.voltage_v < 17.5
            assert st.battery.remaining is not None and st.battery.remaining > 0.9
            assert st.velocity_ned_m_s is not None and max(map(abs, st.velocity_ned_m_s)) < 0.3
        finally:
            await s.close()

    run(main())


def test_parameters_types_bounds_and_missing(px4):  # noqa: F811  (px4 fixture)
    async def main():
        s = await connect(px4)
        raw: list = []
        s.conn.subscribe("PARAM_VALUE", raw.append)
        try:
            # REAL32
            assert await s.params.get("MPC_XY_P") == pytest.approx(0.95, abs=1e-6)
            assert s.params.types["MPC_XY_P"] == mavlink.MAV_PARAM_TYPE_REAL32
            assert await s.params.set("MPC_XY_P", 1.25) == pytest.approx(1.25, abs=1e-6)
            assert await s.params.get("MPC_XY_P") == pytest.approx(1.25, abs=1e-6)
            # INT32, bytewise in PARAM_VALUE's float: 3 travels as the float whose bytes are int32 3
            assert await s.params.get("NAV_RCL_ACT") == 2
            assert s.params.types["NAV_RCL_ACT"] == mavlink.MAV_PARAM_TYPE_INT32
            assert await s.params.set("NAV_RCL_ACT", 3) == 3
            echo = [m for m in raw if m.param_id == "NAV_RCL_ACT"][-1]
            assert struct.unpack("<i", struct.pack("<f", echo.param_value))[0] == 3 and echo.param_value != 3.0
            assert await s.params.get("NAV_RCL_ACT") == 3
            assert await s.params.get("MAV_SYS_ID") == px4.sysid
            with pytest.raises(ParamError):
                await s.params.set("NAV_RCL_ACT", 2.5)              # not an integer: refused before sending
            # PX4 does not check its metadata bounds on PARAM_SET (MPC_XY_P is 0..2): it stores and echoes
            # 5.0, so a companion must keep values inside PX4's ranges itself (configs/px4_defaults.yaml)
            assert await s.params.set("MPC_XY_P", 5.0) == pytest.approx(5.0)
            assert await s.params.get("MPC_XY_P") == pytest.approx(5.0)
            assert await s.params.set("MPC_XY_P", 0.95) == pytest.approx(0.95, abs=1e-6)
            assert await s.params.set("NAV_RCL_ACT", 2) == 2
            # a parameter PX4 does not have: a typed error naming it, for get and for set
            with pytest.raises(ParamError, match="ASV_CTRL_PROF"):
                await s.params.get("ASV_CTRL_PROF")
            with pytest.raises(ParamError, match="ASV_CTRL_PROF"):
                await s.params.set("ASV_CTRL_PROF", 1)
        finally:
            await s.close()

    run(main())


def test_timesync_offset_matches_px4_boot_time(px4):  # noqa: F811  (px4 fixture)
    async def main():
        s = await connect(px4)
        try:
            t0 = time.monotonic()
            while s.timesync.exchanges < 4 and time.monotonic() - t0 < 10:
                await asyncio.sleep(0.2)
            assert s.timesync.exchanges >= 4
            assert 0 < s.timesync.rtt_s < 0.05                       # a loopback exchange
            # our clock + offset = PX4's boot clock: ATTITUDE.time_boot_ms agrees within 50 ms at arrival
            m = await s.conn.wait_message("ATTITUDE", timeout_s=2)
            arrived_s = s.clock.now_s()
            px4_now_s = arrived_s + s.timesync.offset_ns * 1e-9
            assert 0 <= px4_now_s - m.time_boot_ms * 1e-3 < 0.05
        finally:
            await s.close()

    run(main())


def _wp(seq, home, north_m, east_m, alt_m, command=mavlink.MAV_CMD_NAV_WAYPOINT, **kw):
    lat = home.lat_deg + math.degrees(north_m / 6371000.0)
    lon = home.lon_deg + math.degrees(east_m / (6371000.0 * math.cos(math.radians(home.lat_deg))))
    it = MissionItem.waypoint(seq, lat, lon, alt_m, accept_radius_m=0.5, **kw)
    return MissionItem(it.seq, command, it.frame, 1 if seq == 0 else 0, 1, it.param1, it.param2, it.param3,
                       it.param4, it.x, it.y, it.z)


def test_mission_upload_fly_progress_and_completion(px4):  # noqa: F811  (px4 fixture)
    """Take off, two waypoints, land: MISSION_ITEM_INT upload (and download back), AUTO.MISSION, progress
    through MISSION_CURRENT / MISSION_ITEM_REACHED, and the vehicle landed and disarmed at the last item."""

    async def main():
        s = await connect(px4)
        current: list[int] = []
        reached: list[int] = []
        s.conn.subscribe("MISSION_CURRENT",
                         lambda m: current.append(m.seq) if not current or current[-1] != m.seq else None)
        s.conn.subscribe("MISSION_ITEM_REACHED", lambda m: reached.append(m.seq) if m.seq not in reached else None)
        try:
            await s.wait_for(lambda st: st.home is not None, 20)
            home = s.state.home
            items = [_wp(0, home, 0, 0, 2.5, command=mavlink.MAV_CMD_NAV_TAKEOFF),
                     _wp(1, home, 4, 0, 2.5), _wp(2, home, 4, 3, 2.5),
                     _wp(3, home, 4, 3, 0.0, command=mavlink.MAV_CMD_NAV_LAND)]
            await s.mission.upload(items)
            back = await s.mission.download()
            assert [(i.command, i.x, i.y, round(i.z, 2)) for i in back] == \
                [(i.command, i.x, i.y, round(i.z, 2)) for i in items]
            await asyncio.sleep(2.5)       # PX4 offers AUTO.MISSION about 2 s after an upload
            await s.action.arm()
            await s.action.set_mode("AUTO.MISSION")
            await s.wait_for(lambda st: st.mode == "AUTO.MISSION", 5)
            # waypoint 2 (4 m north, 3 m east) reached, then landed there and disarmed
            await s.wait_for(lambda st: 2 in reached, 60)
            p = s.state.position_ned_m
            assert math.hypot(p[0] - home.position_ned_m[0] - 4, p[1] - home.position_ned_m[1] - 3) < 1.0
            # PX4 calls a waypoint reached within NAV_MC_ALT_RAD (0.8 m) of its height
            assert abs(home.position_ned_m[2] - p[2] - 2.5) < 0.85           # height above home
            await s.wait_for(lambda st: st.landed_state is LandedState.ON_GROUND and not st.armed, 60)
            assert reached[:3] == [0, 1, 2] or reached[:2] == [1, 2], reached
            assert current == sorted(current) and current[-1] == 3, current
            p = s.state.position_ned_m
            assert math.hypot(p[0] - home.position_ned_m[0] - 4, p[1] - home.position_ned_m[1] - 3) < 1.0
        finally:
            await s.close()

    run(main(), timeout_s=200)


def test_px4_defaults_file_matches_the_live_vehicle(px4):  # noqa: F811  (px4 fixture)
    """configs/px4_defaults.yaml was read from a PX4 like this one: its values are what a fresh PX4 reports."""
    from tests.test_px4_defaults import load

    defaults = load()
    names = ["COM_OF_LOSS_T", "COM_OBL_RC_ACT", "MPC_XY_VEL_MAX", "MPC_ACC_HOR", "MPC_JERK_MAX", "MPC_XY_P",
             "MPC_XY_VEL_I_ACC", "MPC_Z_VEL_MAX_UP", "NAV_ACC_RAD", "RTL_RETURN_ALT", "GF_ACTION"]

    async def main():
        s = await connect(px4)
        try:
            for n in names:
                assert await s.params.get(n) == pytest.approx(defaults[n]["value"], abs=1e-5), n
        finally:
            await s.close()

    run(main())
