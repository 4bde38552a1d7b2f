"""``asv sim`` flown by MAVSDK (the ``mavsdk`` 4.x native binding, a client nobody here wrote).

MAVSDK listens on the sim's API port (``udpin://0.0.0.0:PORT``) exactly as it does for PX4 SITL, and
must see a PX4 autopilot: flight modes, landed states, health, parameters, actions, offboard, missions.
"""

from __future__ import annotations

import asyncio
import math
import time

import pytest

from asv_common.world import load_world, ned_to_geodetic
from tests.conftest import CONFIGS
from tests.simproc import start_sim

mavsdk = pytest.importorskip("mavsdk", reason="the mavsdk package is a project dependency")
from mavsdk.asyncio import ComponentType, Configuration, Mavsdk  # noqa: E402
from mavsdk.asyncio.plugins.action import ActionAsync  # noqa: E402
from mavsdk.asyncio.plugins.mission import MissionAsync  # noqa: E402
from mavsdk.asyncio.plugins.offboard import OffboardAsync  # noqa: E402
from mavsdk.asyncio.plugins.param import ParamAsync  # noqa: E402
from mavsdk.asyncio.plugins.telemetry import TelemetryAsync  # noqa: E402
from mavsdk.plugins.mission import MissionItem, MissionPlan  # noqa: E402
from mavsdk.plugins.offboard import PositionNedYaw, VelocityNedYaw  # noqa: E402
from mavsdk.plugins.telemetry import FlightMode, LandedState  # noqa: E402

PLANT = load_world(CONFIGS / "worlds" / "plant.yaml")


async def _until(pred, timeout_s: float, what: str, period_s: float = 0.1):
    end = time.monotonic() + timeout_s
    last = None
    while time.monotonic() < end:
        last = await pred()
        if last:
            return last
        await asyncio.sleep(period_s)
    raise AssertionError(f"timed out waiting for {what} (last: {last!r})")


class Drone:
    def __init__(self, system):
        self.system = system
        self.tel = TelemetryAsync(system)
        self.action = ActionAsync(system)
        self.offboard = OffboardAsync(system)
        self.param = ParamAsync(system)
        self.mission = MissionAsync(system)

    async def mode(self):
        return await self.tel.flight_mode()

    async def wait_mode(self, mode, timeout_s=30.0):
        async def ok():
            return await self.tel.flight_mode() == mode
        await _until(ok, timeout_s, f"flight mode {mode.name}")

    async def pos(self):
        return (await self.tel.position_velocity_ned()).position

    async def vel(self):
        return (await self.tel.position_velocity_ned()).velocity


async def _connect(port: int):
    cfg = Configuration.create_with_component_type(ComponentType.GROUND_STATION)
    m = Mavsdk(cfg)
    await m.add_any_connection(f"udpin://0.0.0.0:{port}")
    system = await m.first_autopilot(timeout_s=20.0)
    assert system is not None, "MAVSDK found no autopilot"
    return m, Drone(system)


def _run(coro, timeout_s: float):
    asyncio.run(asyncio.wait_for(coro, timeout_s))


@pytest.mark.scenario
def test_mavsdk_flies_it_like_px4(tmp_path):
    async def flight(sim):
        m, d = await _connect(sim.api_port)
        try:
            from mavsdk.autopilot import Autopilot
            assert await d.system.autopilot_type() == Autopilot.PX4
            async def healthy():
                h = await d.tel.health()
                return h.is_armable and h.is_global_position_ok and h.is_local_position_ok and h.is_home_position_ok
            await _until(healthy, 20, "health all ok")
            assert await d.mode() == FlightMode.HOLD
            assert await d.tel.landed_state() == LandedState.ON_GROUND
            assert not await d.tel.armed()
            # int and float parameters, read and write
            assert await d.param.get_param_int("COM_OBL_RC_ACT") == 0
            await d.param.set_param_int("COM_OBL_RC_ACT", 5)
            assert await d.param.get_param_int("COM_OBL_RC_ACT") == 5
            assert await d.param.get_param_float("MIS_TAKEOFF_ALT") == pytest.approx(2.5)
            await d.param.set_param_float("MIS_TAKEOFF_ALT", 1.5)
            assert await d.param.get_param_float("MIS_TAKEOFF_ALT") == pytest.approx(1.5)
            await d.param.set_param_float("RTL_RETURN_ALT", 3.0)
            # arm, take off (MAVSDK sends NAV_TAKEOFF with NaN altitude → MIS_TAKEOFF_ALT)
            await d.action.arm()
            assert await _until(d.tel.armed, 5, "armed")
            await d.action.takeoff()
            await d.wait_mode(FlightMode.TAKEOFF, 5)
            async def taking_off():
                return await d.tel.landed_state() in (LandedState.TAKING_OFF, LandedState.IN_AIR)
            await _until(taking_off, 10, "taking off")
            async def in_air():
                return await d.tel.in_air()
            await _until(in_air, 20, "in air")
            await d.wait_mode(FlightMode.HOLD, 40)
            p = await d.pos()
            assert -p.down_m == pytest.approx(1.5 + 0.15, abs=0.35)
            assert await d.tel.landed_state() == LandedState.IN_AIR
            # offboard: position setpoints (type_mask 2552) to within 0.3 m
            target = (1.0, -1.0, -2.0)
            await d.offboard.set_position_ned(PositionNedYaw(*target, 0.0))
            await d.offboard.start()
            await d.wait_mode(FlightMode.OFFBOARD, 5)
            async def there():
                q = await d.pos()
                return math.dist((q.north_m, q.east_m, q.down_m), target) < 0.1
            await _until(there, 40, "offboard position target")
            await asyncio.sleep(1.0)
            q = await d.pos()
            assert math.dist((q.north_m, q.east_m, q.down_m), target) < 0.3
            # offboard: velocity setpoints (type_mask 2503) to within 0.2 m/s
            await d.offboard.set_velocity_ned(VelocityNedYaw(0.0, 0.3, 0.0, 0.0))
            async def moving():
                v = await d.vel()
                return abs(v.east_m_s - 0.3) < 0.05 and abs(v.north_m_s) < 0.05
            await _until(moving, 20, "offboard velocity")
            await asyncio.sleep(0.5)
            v = await d.vel()
            assert math.dist((v.north_m_s, v.east_m_s, v.down_m_s), (0.0, 0.3, 0.0)) < 0.2
            await d.offboard.set_position_ned(PositionNedYaw(*target, 0.0))
            await asyncio.sleep(0.5)
            await d.offboard.stop()
            await d.wait_mode(FlightMode.HOLD, 10)
            # goto (DO_REPOSITION as COMMAND_INT, AMSL altitude)
            lat, lon, _ = ned_to_geodetic(PLANT.origin, 0.5, -0.5, 0.0)
            await d.action.goto_location(lat, lon, PLANT.origin.alt_m + 2.5, 0.0)
            async def at_goto():
                q = await d.pos()
                return math.dist((q.north_m, q.east_m, q.down_m), (0.5, -0.5, -2.5)) < 0.2
            await _until(at_goto, 30, "goto location")
            # return to launch and land; auto-disarm
            await d.action.return_to_launch()
            await d.wait_mode(FlightMode.RETURN_TO_LAUNCH, 5)
            async def landing():
                return await d.tel.landed_state() == LandedState.LANDING
            await _until(landing, 60, "landing")
            async def disarmed():
                return not await d.tel.armed()
            await _until(disarmed, 60, "auto-disarm after landing")
            assert await d.tel.landed_state() == LandedState.ON_GROUND
            q = await d.pos()
            assert math.hypot(q.north_m, q.east_m) < 0.5
        finally:
            m.destroy()

    with start_sim(tmp_path, speed=5.0) as sim:
        _run(flight(sim), 240)


@pytest.mark.scenario
def test_mavsdk_mission_upload_download_fly(tmp_path):
    async def flight(sim):
        m, d = await _connect(sim.api_port)
        try:
            async def healthy():
                return (await d.tel.health()).is_armable
            await _until(healthy, 20, "armable")
            await d.param.set_param_float("MIS_TAKEOFF_ALT", 1.5)
            wps = [(1.5, 0.0, 1.5), (1.5, 1.5, 2.0), (0.0, 1.5, 1.5)]
            items = []
            for n, e, alt in wps:
                lat, lon, _ = ned_to_geodetic(PLANT.origin, n, e, 0.0)
                items.append(MissionItem(latitude_deg=lat, longitude_deg=lon, relative_altitude_m=alt,
                                         speed_m_s=1.0, is_fly_through=False, acceptance_radius_m=0.3,
                                         yaw_deg=float("nan"), loiter_time_s=0.5))
            await d.mission.upload_mission(MissionPlan(items))
            got = await d.mission.download_mission()
            assert len(got.mission_items) == len(items)
            for a, b in zip(got.mission_items, items):
                assert a.latitude_deg == pytest.approx(b.latitude_deg, abs=1e-7)
                assert a.longitude_deg == pytest.approx(b.longitude_deg, abs=1e-7)
                assert a.relative_altitude_m == pytest.approx(b.relative_altitude_m, abs=1e-3)
            await d.action.arm()
            await d.mission.start_mission()
            await d.wait_mode(FlightMode.MISSION, 5)
            seen = set()
            async def finished():
                pr = await d.mission.mission_progress()
                seen.add(pr.current)
                return await d.mission.is_mission_finished()
            await _until(finished, 120, "mission finished", period_s=0.2)
            assert len(seen) >= 2
            pr = await d.mission.mission_progress()
            assert pr.total == len(items)
            q = await d.pos()
            assert math.dist((q.north_m, q.east_m, q.down_m), (0.0, 1.5, -1.5 - 0.15)) < 0.6
            await d.action.land()
            await d.wait_mode(FlightMode.LAND, 5)
            async def disarmed():
                return not await d.tel.armed()
            await _until(disarmed, 60, "landed and disarmed")
            await d.mission.clear_mission()
            assert len((await d.mission.download_mission()).mission_items) == 0
        finally:
            m.destroy()

    with start_sim(tmp_path, speed=5.0) as sim:
        _run(flight(sim), 240)
