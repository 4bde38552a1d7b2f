"""The Primitive Supervisor's pure core (companion.supervisor.Execution): stepping a trajectory against a
vehicle, judging the tracking error against the profile's e_max, typed results, preemption at any cycle.

The vehicle here is a small model (the reference passed through a first-order lag) so every branch can
be driven deterministically; flights of the real ``asv sim`` are in tests/test_supervisor_sim.py."""

from __future__ import annotations

import numpy as np
import pytest

from asv_common.profiles import load_profiles
from companion.control_manager import ControlManager
from companion.supervisor import Execution, Preemption, PrimitiveStatus, SupervisorConfig
from planner.motion_types import TrajectoryState
from planner.trajectory import TrajectoryGenerator

CM = ControlManager(load_profiles())
CFG = SupervisorConfig(dt_s=0.02, error_grace_s=0.5, settle_timeout_s=3.0)


def make(profile="cont1", wps=((2, 0, -2), (2, 2, -2)), start=(0, 0, -2)):
    choice = CM.select(None, profile=profile)
    gen = TrajectoryGenerator(choice.limits, CFG.dt_s, start=TrajectoryState(start))
    gen.set_waypoints(list(wps))
    return Execution("FlyLinearTo", gen, choice, CFG, 0.0)


def fly(ex, *, lag_s=0.05, stuck_after_s=None, until=lambda t: False, max_s=120.0):
    """Step the execution with a lagging vehicle; returns (result, samples, positions)."""
    pos = np.asarray(ex.gen.state.pos_ned_m, dtype=float)
    t = 0.0
    samples, positions = [], []
    while t < max_s:
        t += CFG.dt_s
        out = ex.step(t, tuple(pos))
        samples.append(out.sample)
        positions.append(pos.copy())
        if out.result is not None:
            return out.result, samples, positions
        if stuck_after_s is None or t < stuck_after_s:
            pos = pos + (np.asarray(out.sample.pos_ned_m) - pos) * (CFG.dt_s / lag_s)
        until(t)
    raise AssertionError("no result")


def test_tracked_flight_succeeds_and_reports_its_error():
    ex = make()
    res, samples, _ = fly(ex)
    assert res.status is PrimitiveStatus.SUCCEEDED and res.ok
    assert res.profile == "cont1" and res.e_max_m == 0.25
    assert 0 < res.max_tracking_error_m < 0.25 and res.cycles == len(samples)
    assert np.allclose(samples[-1].pos_ned_m, (2, 2, -2))
    assert ex.progress(res.duration_s, 0.0).fraction == pytest.approx(1.0)


def test_vehicle_that_stops_following_fails_with_tracking_error():
    res, _, _ = fly(make(), stuck_after_s=1.0)
    assert res.status is PrimitiveStatus.TRACKING_ERROR
    assert "e_max 0.25" in res.message


def test_vehicle_that_never_settles_fails():
    # it follows but stays 0.3 m off the end (beyond cont3's e_max 0.1 m, inside the 2 x e_max failure band)
    ex = make("cont3", wps=((0.5, 0, -2),))
    pos_off = np.array([0.0, 0.15, 0.0])
    t = 0.0
    while True:
        t += CFG.dt_s
        out = ex.step(t, tuple(np.asarray(ex.gen.state.pos_ned_m) + pos_off))
        if out.result is not None:
            break
    assert out.result.status is PrimitiveStatus.TRACKING_ERROR and "did not settle" in out.result.message


def test_brake_preemption_at_any_cycle_stops_and_reports_preempted():
    for k in (1, 17, 60, 140):
        ex = make()
        n = [0]

        def at(t, n=n, k=k, ex=ex):
            n[0] += 1
            if n[0] == k:
                ex.preempt(Preemption.BRAKE, t)

        res, samples, _ = fly(ex, until=at)
        assert res.status is PrimitiveStatus.PREEMPTED and res.preemption is Preemption.BRAKE
        assert np.allclose(samples[-1].vel_ned_m_s, 0) and not np.allclose(samples[-1].pos_ned_m, (2, 2, -2))
        # the reference is continuous through the brake (no jump in position or velocity)
        P = np.array([s.pos_ned_m for s in samples])
        V = np.array([s.vel_ned_m_s for s in samples])
        assert np.all(np.abs(np.diff(P, axis=0)) <= 0.5 * CFG.dt_s * 1.0001 + 1e-9)
        assert np.all(np.abs(np.diff(V, axis=0)) <= 1.96133 * CFG.dt_s * 1.0001 + 1e-9)


def test_replan_continues_from_the_current_reference():
    ex = make()
    n = [0]

    def at(t):
        n[0] += 1
        if n[0] == 80:
            ex.replan([(0, 3, -2.5)])

    res, samples, _ = fly(ex, until=at)
    assert res.status is PrimitiveStatus.SUCCEEDED and ex.preemption is Preemption.REPLAN
    assert np.allclose(samples[-1].pos_ned_m, (0, 3, -2.5))
    V = np.array([s.vel_ned_m_s for s in samples])
    assert np.all(np.abs(np.diff(V, axis=0)) <= 1.96133 * CFG.dt_s * 1.0001 + 1e-9)


def test_superseded_execution_finishes_at_once():
    ex = make()
    ex.step(0.02, (0, 0, -2))
    res = ex.preempt(Preemption.SUPERSEDED, 0.02)
    assert res.status is PrimitiveStatus.PREEMPTED and res.preemption is Preemption.SUPERSEDED


def test_late_cycles_catch_up_and_latency_is_not_tracking_error():
    ex = make()
    out = ex.step(0.02, (0, 0, -2))
    t0 = out.sample.time_s
    out = ex.step(0.02 + 3 * CFG.dt_s, (0, 0, -2))          # the loop was late by two cycles
    assert out.sample.time_s == pytest.approx(t0 + 3 * CFG.dt_s)
    # a measurement taken at 0.02 s compares with the reference of 0.02 s, not the current one
    out2 = ex.step(0.02 + 4 * CFG.dt_s, ex._ref_at(0.02), measured_time_s=0.02)
    assert out2.tracking_error_m == pytest.approx(0.0, abs=1e-12)


def test_config_rejects_nonsense():
    for k in ("dt_s", "error_fail_factor", "settle_timeout_s"):
        with pytest.raises(ValueError, match=k):
            SupervisorConfig(**{k: 0.0})


def test_append_extends_the_running_flight_without_changing_it():
    ex = make(wps=((2, 0, -2),))
    ref = make(wps=((2, 0, -2),))
    for k in range(60):
        a = ex.step(0.02 * (k + 1), ex.gen.state.pos_ned_m)
        b = ref.step(0.02 * (k + 1), ref.gen.state.pos_ned_m)
        assert a.sample == b.sample
    ex.append([(2, 2, -2)])
    res, samples, _ = fly(ex)
    assert res.status is PrimitiveStatus.SUCCEEDED
    assert np.allclose(samples[-1].pos_ned_m, (2, 2, -2))


def test_yaw_error_beyond_the_tables_yaw_bound_fails():
    ex = make()
    assert ex.gen.limits.yaw_e_max_rad == 0.1          # the table's Δθ_max
    t, out = 0.0, None
    while out is None or out.result is None:
        t += CFG.dt_s
        out = ex.step(t, ex.gen.state.pos_ned_m, measured_yaw_rad=0.5)   # vehicle turned away
    assert out.result.status is PrimitiveStatus.TRACKING_ERROR and "yaw error" in out.result.message
    assert out.result.max_yaw_error_rad == pytest.approx(0.5)


# --------------------------------------------------------------------------- the asyncio shell, faults
# A fault inside the companion cannot be provoked in the real bridge, so this one test uses a small
# stand-in for mavlink_bridge.System (state, offboard.feed/start/stop, params) and the ManualClock.

class _Offboard:
    """A stand-in for the bridge's setpoint streamer (and the lease it hands out: itself)."""

    held = True

    def __init__(self):
        self.fed = []
        self.streaming = False

    def lease(self, owner):
        return self

    def release(self):
        pass

    def feed(self, sp):
        self.fed.append(sp)

    async def start(self):
        self.streaming = True

    async def stop(self, mode=None):
        self.streaming = False


class _State:
    def __init__(self):
        from mavlink_bridge.types import LandedState
        self.position_ned_m = (0.0, 0.0, -2.0)
        self.velocity_ned_m_s = (0.0, 0.0, 0.0)
        self.position_time_s = None
        self.yaw_rad = 0.0
        self.armed = True
        self.mode = "OFFBOARD"
        self.landed_state = LandedState.IN_AIR

    @property
    def in_air(self):
        return True


class _System:
    def __init__(self):
        self.state = _State()
        self.offboard = _Offboard()
        self.params = None


def test_a_fault_inside_a_cycle_fails_the_primitive_and_the_stream_goes_on():
    import asyncio

    from companion.clock import ManualClock
    from companion.supervisor import PrimitiveSupervisor
    from planner.primitives import FlyLinearTo

    async def main():
        clock = ManualClock()
        sys_ = _System()
        sup = PrimitiveSupervisor(sys_, clock, ControlManager(CM.table), SupervisorConfig())
        task = asyncio.ensure_future(sup.execute(FlyLinearTo([(2, 0, -2)]), profile="cont2"))
        for _ in range(20):
            await asyncio.sleep(0)
            clock.advance(0.02)
        assert sup.running == "FlyLinearTo"

        def broken(*a, **k):
            raise RuntimeError("injected fault")
        sup._running.execution.gen.update = broken
        for _ in range(5):
            await asyncio.sleep(0)
            clock.advance(0.02)
        res = await asyncio.wait_for(task, 1.0)
        n = len(sys_.offboard.fed)
        for _ in range(10):
            await asyncio.sleep(0)
            clock.advance(0.02)
        await sup.stop()
        return res, n, len(sys_.offboard.fed)

    res, n_at_fault, n_later = asyncio.run(main())
    assert res.status is PrimitiveStatus.INTERNAL_ERROR and "injected fault" in res.message
    assert n_later > n_at_fault          # still feeding (holding), so the dead-man does not trip
