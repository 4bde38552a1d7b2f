"""Docking to wall_a in ``asv sim`` (its own process, MAVLink over UDP, the force/torque sensor over zenoh):
the Primitive Supervisor's contact loop (companion/supervisor/contact.py) fed by the companion's force sensor
component (companion/force.py), with cont3.

What a user relies on: Docking closes in below the contact speed, holds 5 N for the dwell (force RMS error
from the sensor's readings), stays docked between primitives, UnDocking ramps the force down and retreats
to the standoff, and the vehicle counts no collision; a force setpoint beyond what the vehicle may push is
refused before anything moves.  WallSlide: docked, the tip slides 1 m along the wall with the force in band,
the vehicle stays docked after it, and a slide is refused when not docked."""

from __future__ import annotations

import asyncio
import os

import numpy as np
import pytest

from asv_common.profiles import load_profiles
from asv_common.world import load_world
from companion.clock import VehicleClock
from companion.control_manager import ControlManager
from companion.force import ForceSensorComponent
from companion.supervisor import PrimitiveStatus, PrimitiveSupervisor, SupervisorConfig
from mavlink_bridge import System
from planner.primitives import Docking, FlyLinearTo, Land, TakeOff, UnDocking, WallSlide
from planner.motion_types import Waypoint
from tests.conftest import CONFIGS
from tests.simproc import start_sim

SPEED = float(os.environ.get("ASV_TEST_SIM_SPEED", "4"))
WORLD = load_world(CONFIGS / "worlds" / "plant.yaml")
FENCE = (tuple(WORLD.bounds_min_ned_m), tuple(WORLD.bounds_max_ned_m))
TARGET = (19.8, 0.0, -3.0)           # on wall_a's near face
NORMAL = (-1.0, 0.0, 0.0)
DWELL_S = 10.0


def sim_config(tmp_path):
    text = (CONFIGS / "sim.yaml").read_text().replace("pos_ned_m: [0.0, 0.0, 0.0]", "pos_ned_m: [16.0, 0.0, 0.0]")
    for name in ("worlds/plant.yaml", "profiles.yaml", "vehicle.yaml"):
        text = text.replace(f": {name}", f": {CONFIGS / name}")
    assert "[16.0, 0.0, 0.0]" in text
    p = tmp_path / "sim.yaml"
    p.write_text(text)
    return p


async def connect(sim):
    clock = VehicleClock(SPEED)
    s = await System.connect(sim.api_url, clock=clock, timeout_s=30, deadman_s=2.0)
    s.timesync.listeners.append(clock.observe)
    await s.wait_for(lambda st: st.health.all_ok and st.position_ned_m is not None, 30)
    cm = ControlManager(load_profiles(), s.params)
    sup = PrimitiveSupervisor(s, clock, cm, SupervisorConfig(geofence_ned_m=FENCE, feed_acceleration=False))
    import zenoh
    c = zenoh.Config()
    c.insert_json5("mode", '"peer"')
    c.insert_json5("connect/endpoints", f'["{sim.zenoh_endpoint}"]')
    c.insert_json5("scouting/multicast/enabled", "false")
    zs = zenoh.open(c)
    force = ForceSensorComponent(zs, "asv1", clock)
    await force.start()
    sup.force_sensor = force
    return s, cm, sup, force, zs, clock


def test_dock_hold_5n_and_undock_on_wall_a(tmp_path):
    async def main(sim):
        s, cm, sup, force, zs, clock = await connect(sim)
        try:
            await s.wait_for(lambda st: force.fresh(), 20)
            r = await sup.execute(TakeOff(2.9), profile="cont2")
            assert r.ok, r
            fol_cfg = sup.contact_config
            standoff = (TARGET[0] - fol_cfg.probe_reach_m - fol_cfg.standoff_m, 0.0,
                        TARGET[2] + fol_cfg.probe_above_cg_m)
            r = await sup.execute(FlyLinearTo([Waypoint(standoff, 0.0)]), profile="cont2")
            assert r.ok, r
            refused = await sup.execute(Docking(TARGET, NORMAL, force_n=40.0), profile="cont3")
            assert refused.status is PrimitiveStatus.BAD_INPUT and "may push" in refused.message
            samples = []
            t0 = clock.now_s()

            def record(_p=None):
                f = force.normal_force_n(s.state.attitude, NORMAL)
                if f is not None:
                    samples.append((clock.now_s(), f, s.state.position_ned_m[0]))
            sup.feed_listeners.append(record)
            sup.trace = []
            dock = await sup.execute(Docking(TARGET, NORMAL, force_n=5.0, dwell_s=DWELL_S + 2.0), profile="cont3")
            assert dock.ok, (dock, sup.contact_events)
            assert sup.contact is not None                       # still docked, still regulating
            await clock.sleep(1.0)
            undock = await sup.execute(UnDocking(NORMAL, 0.3), profile="cont3")
            assert undock.ok, (undock, sup.contact_events)
            sup.feed_listeners.remove(record)
            errs = [float(np.linalg.norm(np.subtract(a, b))) for _, a, b in sup.trace if b is not None]
            print(f"tracking error in contact: p95 {np.percentile(errs, 95):.3f} m, max {max(errs):.3f} m")
            collisions = await s.params.get("ASV_COLLISIONS")
            pos = s.state.position_ned_m
            r = await sup.execute(Land())
            await sup.stop()
            return samples, list(sup.contact_events), collisions, pos, t0
        finally:
            await force.stop()
            zs.close()
            await s.close()

    with start_sim(tmp_path, speed=SPEED, extra_args=["--config", str(sim_config(tmp_path))]) as sim:
        samples, events, collisions, pos, t0 = asyncio.run(asyncio.wait_for(main(sim), 400))
    kinds = [e[1] for e in events]
    assert kinds[:3] == ["contact", "holding", "docked"], events
    contact = events[0][2]
    # the reference closes in at 0.05 m/s (bounded at 0.1); the vehicle's measured speed at contact overshoots it
    # a little on a loaded machine (0.105 m/s seen once) and must stay well below the 0.35 m/s of a collision
    # (asv bench contact reports it against the 0.1 m/s target)
    assert contact["speed_m_s"] <= 0.15
    t_hold = events[1][0]
    t_docked = events[2][0]
    dwell = np.asarray([f for t, f, _ in samples if t_hold + 2.0 <= t <= t_docked])
    assert dwell.size > 100
    rms = float(np.sqrt(np.mean((dwell - 5.0) ** 2)))
    print(f"dwell {dwell.size} samples: force mean {dwell.mean():.2f} N, RMS error {rms:.2f} N, "
          f"in +-1 N {np.mean(np.abs(dwell - 5.0) <= 1.0) * 100:.0f} %, contact at {contact['speed_m_s']} m/s; "
          f"events {kinds}")
    assert rms <= 1.0
    assert collisions == 0
    # back at the standoff, the tip clear of the wall
    assert "standoff" in kinds
    assert TARGET[0] - 0.32 - pos[0] >= 0.2


SLIDE_M = 1.0


@pytest.mark.slow      # ~25 s unloaded, 57 s on a loaded machine; the slide's logic is tested fast in test_wallslide
@pytest.mark.scenario
def test_dock_slide_1m_right_and_undock_on_wall_a(tmp_path):
    async def main(sim):
        s, cm, sup, force, zs, clock = await connect(sim)
        try:
            await s.wait_for(lambda st: force.fresh(), 20)
            r = await sup.execute(TakeOff(2.9), profile="cont2")
            assert r.ok, r
            fol_cfg = sup.contact_config
            standoff = (TARGET[0] - fol_cfg.probe_reach_m - fol_cfg.standoff_m, 0.0,
                        TARGET[2] + fol_cfg.probe_above_cg_m)
            r = await sup.execute(FlyLinearTo([Waypoint(standoff, 0.0)]), profile="cont2")
            assert r.ok, r
            refused = await sup.execute(WallSlide("right", SLIDE_M))
            assert refused.status is PrimitiveStatus.BAD_INPUT and "not docked" in refused.message, refused
            samples = []

            def record(_p=None):
                f = force.normal_force_n(s.state.attitude, NORMAL)
                if f is not None:
                    samples.append((clock.now_s(), f, s.state.position_ned_m[1]))
            sup.feed_listeners.append(record)
            dock = await sup.execute(Docking(TARGET, NORMAL, force_n=5.0, dwell_s=2.0), profile="cont3")
            assert dock.ok, (dock, sup.contact_events)
            e0 = s.state.position_ned_m[1]
            slide = await sup.execute(WallSlide("right", SLIDE_M))
            assert slide.ok, (slide, sup.contact_events)
            assert sup.contact is not None and sup.contact.outcome.value == "docked"     # still docked
            e1 = s.state.position_ned_m[1]
            undock = await sup.execute(UnDocking(NORMAL, 0.3), profile="cont3")
            assert undock.ok, (undock, sup.contact_events)
            sup.feed_listeners.remove(record)
            collisions = await s.params.get("ASV_COLLISIONS")
            await sup.execute(Land())
            await sup.stop()
            return samples, list(sup.contact_events), collisions, e0, e1
        finally:
            await force.stop()
            zs.close()
            await s.close()

    with start_sim(tmp_path, speed=SPEED, extra_args=["--config", str(sim_config(tmp_path))]) as sim:
        samples, events, collisions, e0, e1 = asyncio.run(asyncio.wait_for(main(sim), 400))
    kinds = [e[1] for e in events]
    assert kinds[:3] == ["contact", "holding", "docked"] and "slide" in kinds and "slid" in kinds, events
    t_slide = next(e[0] for e in events if e[1] == "slide")
    t_slid = next(e[0] for e in events if e[1] == "slid")
    assert e1 - e0 == pytest.approx(SLIDE_M, abs=0.15)
    during = np.asarray([(f, e) for t, f, e in samples if t_slide <= t <= t_slid])
    assert during.shape[0] > 100
    err = during[:, 0] - 5.0
    moved = np.abs(np.diff(during[:, 1]))
    share = float(moved[np.abs(err[1:]) <= 1.0].sum() / max(moved.sum(), 1e-9))
    rms = float(np.sqrt(np.mean(err ** 2)))
    print(f"slide {e1 - e0:.3f} m in {t_slid - t_slide:.1f} s: force RMS error {rms:.2f} N, "
          f"{share * 100:.0f} % of the distance within +-1 N (sensor readings); events {kinds}")
    if os.environ.get("ASV_DEBUG_SLIDE"):         # the force second by second along the slide
        ts = np.asarray([t for t, f, e in samples if t_slide <= t <= t_slid])
        for k in range(int((t_slid - t_slide) / 1.0) + 1):
            sel = (ts >= t_slide + k) & (ts < t_slide + k + 1)
            if sel.any():
                d = during[sel]
                print(f"  t+{k:2d}s  F mean {d[:, 0].mean():5.2f} min {d[:, 0].min():5.2f} max {d[:, 0].max():5.2f}"
                      f"  east {d[-1, 1]:.3f}")
    assert share >= 0.9 and rms <= 1.0
    assert collisions == 0
    assert kinds.index("slid") < kinds.index("released")              # undocked only after the slide
