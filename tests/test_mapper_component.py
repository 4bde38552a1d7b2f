"""MappingComponent through real zenoh sessions: frames in, map summary and snapshots out, drops counted."""

import asyncio
import json
import threading
import time
from types import SimpleNamespace

import numpy as np
import pytest
import zenoh

from companion.mapping import MappingComponent
from mapper import snapshot
from asv_common.mathx import quat_from_euler
from mapper.occupancy import OccupancyMap
from mapper.stereo import StereoMatcher
from mapper.types import CellState
from asv_common.world import load_world
from sim_autopilot.camera import CameraConfig, StereoCamera
from sim_autopilot.sensor_pub import SensorPublisher
from tests.conftest import CONFIGS, free_tcp_port

VID = "mapper_t"


def session(listen=(), connect=()):
    c = zenoh.Config()
    c.insert_json5("mode", '"peer"')
    c.insert_json5("scouting/multicast/enabled", "false")
    if listen:
        c.insert_json5("listen/endpoints", json.dumps(list(listen)))
    if connect:
        c.insert_json5("connect/endpoints", json.dumps(list(connect)))
    return zenoh.open(c)


class Clock:
    def now_s(self):
        return time.monotonic()

    async def sleep(self, s):
        await asyncio.sleep(s)


@pytest.fixture
def sessions():
    ep = f"tcp/127.0.0.1:{free_tcp_port()}"
    comp_s = session(listen=(ep,))
    other = session(connect=(ep,))
    time.sleep(0.5)  # let the peers connect
    yield comp_s, other
    other.close()
    comp_s.close()


def state(n, e, d, yaw=0.0):
    return SimpleNamespace(pos_ned_m=(n, e, d), q_wxyz=quat_from_euler(0.0, 0.0, yaw))


async def wait_for(pred, timeout_s=30.0):
    t0 = time.monotonic()
    while not pred():
        if time.monotonic() - t0 > timeout_s:
            raise AssertionError("condition not met in time")
        await asyncio.sleep(0.02)


def test_frames_over_zenoh_build_the_map_and_summary_and_snapshots_are_served(sessions):
    comp_s, other = sessions
    world = load_world(CONFIGS / "worlds" / "plant.yaml")
    m = OccupancyMap.from_world(world)
    summaries = []
    other.declare_subscriber(f"asv/{VID}/map/summary", lambda s: summaries.append(json.loads(s.payload.to_bytes())))
    changes = []
    cam = StereoCamera(world, CameraConfig(width_px=320, height_px=240))
    pub = SensorPublisher(other, VID, cam, rate_hz=10.0)

    async def main():
        comp = MappingComponent(comp_s, VID, m, Clock(), summary_period_s=0.2, listeners=(changes.append,))
        async with asyncio.TaskGroup() as tg:
            await comp.start(tg)
            await asyncio.sleep(0.3)
            for i, e in enumerate((-1.0, 0.0, 1.0)):
                pub.wait_idle(10.0)
                assert pub.offer(state(14.0, e, -3.0), 1_000_000 + 200_000 * i)
                await wait_for(lambda i=i: comp.stats()["frames_integrated"] >= i + 1)
            # a corrupt payload on the sensor key is counted, not fatal
            other.put(f"asv/{VID}/sensors/stereo", b"ASVS garbage")
            await wait_for(lambda: comp.stats()["drops"].get("invalid", 0) == 1)
            await wait_for(lambda: any(s["frames_integrated"] >= 3 for s in summaries))
            # snapshots through a query from the other session
            replies = await asyncio.to_thread(lambda: list(other.get(f"asv/{VID}/map/snapshot", timeout=20.0)))
            snap = snapshot.from_npz_bytes(replies[0].ok.payload.to_bytes())
            ply = await asyncio.to_thread(lambda: list(other.get(f"asv/{VID}/map/snapshot",
                                                                payload=b'{"format": "ply"}', timeout=20.0)))
            bad = await asyncio.to_thread(lambda: list(other.get(f"asv/{VID}/map/snapshot",
                                                                payload=b'{"format": "jpeg"}', timeout=20.0)))
            planes = await asyncio.to_thread(lambda: list(other.get(
                f"asv/{VID}/map/planes", payload=b'{"viewpoint_ned_m": [14.1, 0, -3], "radius_m": 8}', timeout=20.0)))
            bad_planes = await asyncio.to_thread(lambda: list(other.get(
                f"asv/{VID}/map/planes", payload=b'{"viewpoint_ned_m": [1, "x"]}', timeout=20.0)))
            stats = comp.stats()
            await comp.stop()
        return snap, ply, bad, stats, planes, bad_planes

    try:
        snap, ply, bad, stats, planes, bad_planes = asyncio.run(asyncio.wait_for(main(), 120))
    finally:
        pub.close()
    # the wall in front of the camera is in the map
    occ = m.occupied_centers_ned_m()
    assert np.count_nonzero(np.abs(world.object("wall_a").signed_distance_m(occ)) <= 0.3) > 500
    assert m.state_at(np.array([[16.0, 0.0, -3.0]]))[0] == CellState.FREE  # the air in between
    assert stats["frames_integrated"] == 3 and stats["frames_received"] == 4
    assert stats["n_occupied"] > 1000 and stats["version"] == m.version
    s = summaries[-1]
    for key in ("n_occupied", "n_free", "n_unknown", "bounds_min_ned_m", "bounds_max_ned_m", "version",
                "rate_hz", "drops", "resolution_m"):
        assert key in s
    assert s["n_occupied"] + s["n_free"] + s["n_unknown"] == int(np.prod(m.shape))
    assert np.array_equal(snap.logodds_array(), m.logodds_array())
    assert ply[0].ok.payload.to_bytes().startswith(b"ply")
    assert bad[0].err is not None and b"format" in bad[0].err.payload.to_bytes()
    assert changes and all(not c.empty for c in changes)
    # the wall ahead, as a plane, over zenoh
    pl = json.loads(planes[0].ok.payload.to_bytes())
    assert pl["accepted"] and pl["planes"], pl
    wall = pl["planes"][0]
    assert wall["normal_ned"][0] < -0.99 and wall["distance_m"] == pytest.approx(19.8 - 14.1, abs=0.25)
    rej = json.loads(bad_planes[0].ok.payload.to_bytes())
    assert not rej["accepted"] and "viewpoint_ned_m" in rej["reason"]


class SlowMatcher:
    """The real matcher, made slow: each call waits (in the worker thread) until the event loop has
    ticked a few more times, so frames pile up, and so a blocked loop would show as a timeout."""

    def __init__(self, loop_ticks):
        self.inner = StereoMatcher()
        self.loop_ticks = loop_ticks  # a callable returning the event loop's tick count
        self.calls = 0
        self.loop_stalled = False

    def points_from_frame(self, frame):
        self.calls += 1
        t0 = self.loop_ticks()
        deadline = time.monotonic() + 20.0
        while self.loop_ticks() < t0 + 20:
            if time.monotonic() > deadline:
                self.loop_stalled = True  # the loop did not run while we worked
                break
            time.sleep(0.005)
        return self.inner.points_from_frame(frame)


def test_when_behind_it_keeps_the_latest_frame_and_the_loop_stays_responsive(sessions):
    comp_s, other = sessions
    world = load_world(CONFIGS / "worlds" / "plant.yaml")
    cam = StereoCamera(world, CameraConfig(width_px=160, height_px=120))
    frames = [cam.render(state(14.0, 0.0, -3.0), 1_000_000 + 100_000 * i).encode() for i in range(8)]
    m = OccupancyMap.from_world(world)
    ticks = 0
    matcher = SlowMatcher(lambda: ticks)
    pub = other.declare_publisher(f"asv/{VID}/sensors/stereo")

    async def main():
        nonlocal ticks
        comp = MappingComponent(comp_s, VID, m, Clock(), matcher=matcher, summary_period_s=0.2)

        async def ticker():
            nonlocal ticks
            while True:
                await asyncio.sleep(0.01)
                ticks += 1

        async with asyncio.TaskGroup() as tg:
            await comp.start(tg)
            t = tg.create_task(ticker())
            await wait_for(lambda: comp.ready)
            for f in frames:
                pub.put(f)
                await asyncio.sleep(0.02)
            await wait_for(lambda: comp.stats()["frames_received"] == len(frames))
            await wait_for(lambda: comp.updater._last_ts_us == 1_000_000 + 100_000 * 7)  # the latest one
            stats = comp.stats()
            t.cancel()
            await comp.stop()
        return stats

    stats = asyncio.run(asyncio.wait_for(main(), 120))
    assert stats["frames_integrated"] < len(frames)
    assert stats["drops"]["behind"] == len(frames) - stats["frames_integrated"]
    assert matcher.calls == stats["frames_integrated"]
    assert not matcher.loop_stalled  # the event loop kept running while frames were being integrated


def test_stop_without_frames_is_clean_and_bad_vehicle_id_is_refused(sessions):
    comp_s, _ = sessions
    m = OccupancyMap.from_world(load_world(CONFIGS / "worlds" / "plant.yaml"))
    with pytest.raises(ValueError):
        MappingComponent(comp_s, "a/b", m, Clock())

    async def main():
        comp = MappingComponent(comp_s, VID, m, Clock(), summary_period_s=0.05)
        async with asyncio.TaskGroup() as tg:
            await comp.start(tg)
            await asyncio.sleep(0.2)
            await comp.stop()
        return [t.get_name() for t in asyncio.all_tasks() if t.get_name().startswith("mapping")]

    left = asyncio.run(asyncio.wait_for(main(), 30))
    assert left == []
    assert threading.active_count() < 200


BOX_WORLD = """
name: mapper_box
origin: {lat_deg: 47.397742, lon_deg: 8.545594, alt_m: 488.0}
bounds_ned_m: {min: [-5, -8, -6], max: [12, 8, 0]}
objects:
  - {name: crate, type: box, center_ned_m: [4.0, 0.0, -0.75], size_m: [1.0, 2.0, 1.5], known: false}
"""


@pytest.mark.scenario
def test_asv_sim_process_frames_reveal_an_unknown_crate(tmp_path):
    """`asv sim` as a process publishes its camera over zenoh; the component maps what the prior lacks."""
    from mapper.prior import map_from_world
    from asv_common.world import load_world_text
    from tests.simproc import start_sim

    world_path = tmp_path / "box.yaml"
    world_path.write_text(BOX_WORLD)
    world = load_world_text(BOX_WORLD)
    m = map_from_world(world)  # prior: the ground only (the crate is not known)
    crate = world.object("crate")
    def crate_cells(occ):  # occupied cells on the crate, above the ground
        return np.count_nonzero((np.abs(crate.signed_distance_m(occ)) <= 0.15) & (occ[:, 2] < -0.25))

    assert m.counts()[0] > 0 and crate_cells(m.occupied_centers_ned_m()) == 0
    with start_sim(tmp_path, world=world_path, camera=True, extra_args=["--vehicle-id", VID]) as sim:
        s = session(connect=(sim.zenoh_endpoint,))
        try:
            async def main():
                comp = MappingComponent(s, VID, m, Clock(), summary_period_s=0.5)
                async with asyncio.TaskGroup() as tg:
                    await comp.start(tg)
                    await wait_for(lambda: comp.stats()["frames_integrated"] >= 3, timeout_s=90.0)
                    stats = comp.stats()
                    await comp.stop()
                return stats

            stats = asyncio.run(asyncio.wait_for(main(), 150))
        finally:
            s.close()
    assert stats["frames_integrated"] >= 3
    occ = m.occupied_centers_ned_m()
    assert crate_cells(occ) >= 50, crate_cells(occ)
    # the air between the vehicle and the crate is known free
    assert np.all(m.state_at(np.array([[1.5, 0.0, -0.4], [2.5, 0.0, -0.5], [3.0, 0.3, -0.6]])) == CellState.FREE)


@pytest.mark.slow      # the demo and the e2e tests fly the mapper too
@pytest.mark.scenario
def test_flying_asv_sim_past_the_plant_maps_the_wall_and_the_unknown_pallets(tmp_path):
    """Arm, take off and fly `asv sim` north over MAVLink; its camera frames, over zenoh, build the map
    (starting from nothing) of wall_a ahead and of the pallet stack that no prior knows."""
    from asv_common.world import ned_to_geodetic
    from tests.simproc import MavClient, start_sim

    world = load_world(CONFIGS / "worlds" / "plant.yaml")
    m = OccupancyMap.from_world(world)
    nan = float("nan")
    with start_sim(tmp_path, speed=2.0, camera=True, extra_args=["--vehicle-id", VID]) as sim:
        s = session(connect=(sim.zenoh_endpoint,))
        c = MavClient(sim.api_port)
        try:
            async def main():
                comp = MappingComponent(s, VID, m, Clock(), summary_period_s=0.5)
                async with asyncio.TaskGroup() as tg:
                    await comp.start(tg)
                    await wait_for(lambda: comp.ready, timeout_s=120.0)  # kernels compiled before take-off

                    def fly():
                        assert c.set_param("MIS_TAKEOFF_ALT", 3.0) == pytest.approx(3.0)
                        assert c.command(400, 1) == 0                      # arm
                        assert c.command(22, *[nan] * 7) == 0             # take off
                        c.wait_mode("AUTO.LOITER", timeout_s=60)
                        lat, lon, _ = ned_to_geodetic(world.origin, 15.0, 0.0, 0.0)
                        assert c.command_int(192, 6, -1, 1, 0, nan, int(lat * 1e7), int(lon * 1e7), 3.0) == 0
                        c.wait_position(lambda p: abs(p.x - 15.0) < 0.4 and abs(p.y) < 0.4, timeout_s=90)

                    await asyncio.to_thread(fly)
                    n = comp.stats()["frames_integrated"]
                    await wait_for(lambda: comp.stats()["frames_integrated"] >= n + 3, timeout_s=90.0)
                    stats = comp.stats()
                    await comp.stop()
                return stats

            stats = asyncio.run(asyncio.wait_for(main(), 240))
        finally:
            c.close()
            s.close()
    assert stats["frames_integrated"] >= 5
    occ = m.occupied_centers_ned_m()
    wall = np.abs(world.object("wall_a").signed_distance_m(occ)) <= 0.3
    assert np.count_nonzero(wall) >= 300, np.count_nonzero(wall)
    pallets = (np.abs(world.object("pallet_stack").signed_distance_m(occ)) <= 0.2) & (occ[:, 2] < -0.3)
    assert np.count_nonzero(pallets) >= 30, np.count_nonzero(pallets)
    # the air between the vehicle (hovering at north 15) and the wall is known free; of the air it flew
    # through, most (how much depends on how many frames a loaded machine kept up with)
    ahead = np.array([[x, e, -3.0] for x in (16.0, 17.0, 18.0, 19.0) for e in (-1.0, 0.0, 1.0)])
    path = np.array([[x, 0.0, -3.0] for x in np.arange(4.0, 12.0, 1.0)])
    print(f"frames {stats['frames_integrated']} drops {stats['drops']} wall cells {np.count_nonzero(wall)} "
          f"pallet cells {np.count_nonzero(pallets)} path free {np.mean(m.state_at(path) == CellState.FREE):.2f}")
    assert np.all(m.state_at(ahead) == CellState.FREE)
    assert np.mean(m.state_at(path) == CellState.FREE) >= 0.5
    # what it mapped is real: occupied cells lie on the plant's geometry (ground included)
    precision = float(np.mean(np.abs(world.signed_distance_m(occ)) <= 0.2))
    print(f"precision within 2 voxels {precision:.3f}")
    assert precision >= 0.85
