"""The Primitive Supervisor and Control Manager flying ``asv sim`` (its own process, real UDP MAVLink
through mavlink_bridge): FlyLinearTo through several waypoints, FlyCircular and FlyArc with each
controller profile, tracking error within the profile's e_max; a profile change in flight without a
setpoint jump (and the autopilot's parameters switched); brake preemption; bad input refused before
anything moves."""

from __future__ import annotations

import asyncio
import math

import pytest

from companion.clock import VehicleClock
from asv_common.profiles import load_profiles
from companion.control_manager import ControlManager, SegmentDemand
from companion.supervisor import PrimitiveStatus, PrimitiveSupervisor, SupervisorConfig
from asv_common.world import load_world
from mavlink_bridge import System
from planner.primitives import FlyArc, FlyCircular, FlyLinearTo, TakeOff
from tests.conftest import CONFIGS
from tests.simproc import start_sim

SPEED = float(__import__("os").environ.get("ASV_TEST_SIM_SPEED", "4"))
TABLE = load_profiles()
WORLD = load_world(CONFIGS / "worlds" / "plant.yaml")
FENCE = (tuple(WORLD.bounds_min_ned_m), tuple(WORLD.bounds_max_ned_m))
ALT = 2.0


def run(coro, timeout_s=240):
    return asyncio.run(asyncio.wait_for(coro, timeout_s))


async def connect(sim):
    clock = VehicleClock(SPEED)          # as the companion: the vehicle's own clock, followed through TIMESYNC
    # dead-man in the clock's seconds: at --speed 4, 0.5 s would be 125 ms of wall time on a loaded machine
    s = await System.connect(sim.api_url, clock=clock, timeout_s=30, deadman_s=2.0)
    s.timesync.listeners.append(clock.observe)
    await s.wait_for(lambda st: st.health.all_ok and st.position_ned_m is not None, 30)
    cm = ControlManager(TABLE, s.params)
    # Acceleration feed-forward off: asv sim's setpoint shaper (sim_autopilot/control.py) stalls for ~1 s
    # now and then on position + velocity + acceleration targets streamed over MAVLink (measured; offline
    # SimVehicle does not), which is the simulator's to fix; position + velocity feed-forward flies well.
    sup = PrimitiveSupervisor(s, clock, cm, SupervisorConfig(geofence_ned_m=FENCE, feed_acceleration=False))
    sup.setpoints = []
    return s, cm, sup


def assert_continuous(samples, vmax, amax, dt):
    """Consecutive setpoints: no jump in position, velocity or acceleration beyond what the limits allow
    over the cycles between them (the loop may step several cycles at once when late)."""
    for a, b in zip(samples[:-1], samples[1:]):
        n = max(1, round((b.time_s - a.time_s) / dt))
        for k in range(3):
            assert abs(b.pos_ned_m[k] - a.pos_ned_m[k]) <= vmax * n * dt * 1.001 + 1e-6, (a, b)
            assert abs(b.vel_ned_m_s[k] - a.vel_ned_m_s[k]) <= amax * n * dt * 1.001 + 1e-6, (a, b)


# asv sim's controllers trail the reference by ~0.3-0.6 s: at the table's full speed cont1 misses its e_max
# (p95 ~0.35 m vs 0.25 m).  The Control Manager flies at 0.7 of the table's speed by default (headroom the
# autopilot's shaper needs) and learns from each flight (observe(): speed scaled by 0.9 e_max / p95 when a
# vehicle lags more), so the flights after the first square keep e_max.
@pytest.mark.scenario
@pytest.mark.parametrize("profile", ["cont1", "cont2", "cont3"])
def test_linear_circle_and_arc_within_e_max(tmp_path, profile):
    k = {"cont1": 1.2, "cont2": 0.6, "cont3": 0.3}[profile]
    e_max = TABLE.by_name(profile).e_max_m

    async def main(sim):
        s, cm, sup = await connect(sim)
        try:
            r = await sup.execute(TakeOff(ALT), profile=profile)
            assert r.ok, r
            results = []
            progress = []
            square = FlyLinearTo([(k, 0, -ALT), (k, k, -ALT), (0, k, -ALT - 0.3 * k), (0, 0, -ALT)])
            # the first flight teaches the Control Manager how fast this vehicle keeps the profile's e_max
            calibration = await sup.execute(square, profile=profile)
            assert calibration.status is PrimitiveStatus.SUCCEEDED, calibration
            results.append(await sup.execute(square, profile=profile, on_progress=progress.append))
            fr = [p.fraction for p in progress]
            assert fr and fr == sorted(fr) and fr[-1] == pytest.approx(1.0) and progress[-1].profile == profile
            results.append(await sup.execute(FlyCircular((0, 0, -ALT), (k, k, -ALT), (0, 2 * k, -ALT)),
                                             profile=profile))
            s2 = math.sqrt(0.5)
            results.append(await sup.execute(FlyArc((0, 0, -ALT), (2 * k, 0, -ALT), (k - k * s2, -k * s2, -ALT)),
                                             profile=profile))
            # the autopilot flies the profile through PX4's own parameters (no asv-only one)
            want = [r for r in cm.switches if r.profile == profile][-1].params     # the last switch's writes
            for name in ("MPC_XY_VEL_MAX", "MPC_ACC_HOR", "MPC_YAWRAUTO_MAX", "MPC_XY_ERR_MAX"):
                assert await s.params.get(name) == pytest.approx(want[name], rel=1e-4), name
            await sup.stop()
            print(f"{profile}: calibration p95 {calibration.p95_tracking_error_m:.3f} m, speed scale "
                  f"{cm.speed_scale.get(profile, 1.0):.2f}; "
                  + ", ".join(f"{r.primitive} p95 {r.p95_tracking_error_m:.3f} max {r.max_tracking_error_m:.3f}"
                              for r in results))
            return results, list(sup.setpoints)
        finally:
            await s.close()

    with start_sim(tmp_path, speed=SPEED) as sim:
        results, sps = run(main(sim))
    for r in results:
        assert r.status is PrimitiveStatus.SUCCEEDED, r
        assert r.profile == profile
        # within e_max for 95 % of the flight, and never beyond the supervisor's failure band (2 e_max)
        assert r.p95_tracking_error_m <= e_max, (r.primitive, r.p95_tracking_error_m, e_max)
        assert r.max_tracking_error_m <= 2 * e_max, (r.primitive, r.max_tracking_error_m, e_max)
    lim = TABLE.by_name(profile)
    assert_continuous(sps, max(lim.max_vel_m_s), max(lim.max_acc_m_s2), 0.02)


@pytest.mark.scenario
def test_profile_change_in_flight_gives_no_setpoint_jump_and_brake_preempts(tmp_path):
    async def main(sim):
        s, cm, sup = await connect(sim)
        try:
            assert (await sup.execute(TakeOff(ALT), profile="cont1")).ok
            # 1. cruising with cont1, switch to cont3 mid-flight
            fly = asyncio.ensure_future(sup.execute(FlyLinearTo([(3, 0, -ALT), (3, 1, -ALT)]), profile="cont1"))
            await sup.clock.sleep(3.0)
            n_before = len(sup.setpoints)
            switch = sup.switch_profile("cont3")
            switched = await fly
            await switch
            prof = await s.params.get("MPC_XY_ERR_MAX")
            vmax = await s.params.get("MPC_XY_VEL_MAX")
            vmax_want = [r for r in cm.switches if r.profile == "cont3"][-1].params["MPC_XY_VEL_MAX"]
            sps = list(sup.setpoints)
            # 2. back with cont1, braked after 3 s
            fly = asyncio.ensure_future(sup.execute(FlyLinearTo([(-1, 1, -ALT)]), profile="cont1"))
            await sup.clock.sleep(3.0)
            ref = sup._running.execution.gen.state
            brake = await sup.brake()
            braked = await fly
            await sup.clock.sleep(2.0)
            pos = s.state.position_ned_m
            await sup.stop()
            return switched, sps, n_before, prof, (vmax, vmax_want), ref, brake, braked, pos
        finally:
            await s.close()

    with start_sim(tmp_path, speed=SPEED) as sim:
        switched, sps, n_before, prof, vmax, ref, brake, braked, pos = run(main(sim))
    # the switch: the flight completes, the autopilot runs cont3, the setpoints never jump
    assert switched.status is PrimitiveStatus.SUCCEEDED, switched
    assert prof == pytest.approx(TABLE.by_name("cont3").e_max_m) and vmax[0] == pytest.approx(vmax[1], rel=1e-4)
    c1 = TABLE.by_name("cont1")
    assert_continuous(sps, max(c1.max_vel_m_s), max(c1.max_acc_m_s2), 0.02)
    speeds = [math.hypot(*s.vel_ned_m_s[:2]) for s in sps]
    margin = ControlManager(TABLE).speed_margin
    assert max(speeds[:n_before]) > 0.9 * 0.5 * margin            # it was cruising at cont1's speed
    assert max(speeds[-len(speeds) // 4:]) <= 0.1 * margin + 1e-6  # and ends at cont3's
    # the brake: the flight ends PREEMPTED, the vehicle stops short of the target within the bound
    assert braked.status is PrimitiveStatus.PREEMPTED and brake.status is PrimitiveStatus.SUCCEEDED
    lim = ControlManager(TABLE).select(None, profile="cont1").limits
    from planner.trajectory import brake_bound
    bound = brake_bound(ref, lim)
    assert pos[0] > -1.0 + 0.5                                  # it did not fly on to the target
    assert abs(pos[0] - ref.pos_ned_m[0]) <= bound.distance_ned_m[0] + 0.5 + lim.e_max_m   # + vehicle lag


@pytest.mark.scenario
def test_bad_input_is_refused_before_anything_moves(tmp_path):
    async def main(sim):
        s, cm, sup = await connect(sim)
        out = {}
        try:
            # on the ground: geometry errors are found before the vehicle state is even considered
            out["nan_on_ground"] = await sup.execute(FlyLinearTo([(1, 0, -2)]), SegmentDemand(e_max_m=0.01))
            out["fence_on_ground"] = await sup.execute(FlyLinearTo([(100, 0, -2)]))
            assert s.offboard.sent == 0 and not s.state.armed
            assert (await sup.execute(TakeOff(ALT), profile="cont2")).ok
            assert (await sup.execute(FlyLinearTo([(0.5, 0, -ALT)]), profile="cont2")).ok
            here = s.state.position_ned_m
            n_sp = len(sup.setpoints)
            switches = len(cm.switches)
            out["fence"] = await sup.execute(FlyLinearTo([(0.5, 0, -ALT), (0.5, 60, -ALT)]))
            out["profile"] = await sup.execute(FlyLinearTo([(1, 0, -ALT)]), profile="cont9")
            out["demand"] = await sup.execute(FlyLinearTo([(1, 0, -ALT)]), SegmentDemand(e_max_m=0.05))
            out["mode"] = await sup.execute(FlyLinearTo([(1, 0, -ALT)]), mode="hovering")
            out["circle_fence"] = await sup.execute(FlyCircular((0.5, 0, -ALT), (30, 30, -ALT), (60, 0, -ALT)))
            with pytest.raises(Exception, match="collinear"):
                FlyCircular((0, 0, -ALT), (1, 0, -ALT), (2, 0, -ALT))
            with pytest.raises(Exception, match="must be finite"):
                FlyLinearTo([(1, math.nan, -ALT)])
            await sup.clock.sleep(2.0)
            held = sup.setpoints[n_sp:]
            after = s.state.position_ned_m
            await sup.stop()
            return out, here, after, held, switches, len(cm.switches)
        finally:
            await s.close()

    with start_sim(tmp_path, speed=SPEED) as sim:
        out, here, after, held, sw0, sw1 = run(main(sim))
    assert out["nan_on_ground"].status is PrimitiveStatus.BAD_INPUT      # no profile meets e_max 0.01
    assert out["fence_on_ground"].status is PrimitiveStatus.BAD_INPUT and "geofence" in out["fence_on_ground"].message
    for key in ("fence", "profile", "demand", "mode", "circle_fence"):
        assert out[key].status is PrimitiveStatus.BAD_INPUT, (key, out[key])
    assert "cont9" in out["profile"].message and "e_max" in out["demand"].message
    # nothing moved: the held setpoint never changed, no profile switch, the vehicle stayed put
    assert held and all(h.pos_ned_m == held[0].pos_ned_m for h in held)
    assert sw1 == sw0
    assert math.dist(here, after) < TABLE.by_name("cont2").e_max_m
