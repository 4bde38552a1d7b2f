"""The contact controller's pure core (companion/supervisor/contact.py) against a spring wall, and on the
simulated vehicle offline.

What a user relies on: the approach toward the wall never exceeds the contact speed; contact is detected from
the force; the force is regulated to the setpoint (on asv sim's vehicle model: RMS error <= 0.5 N over a
10 s dwell at 5 N, no collision); UnDocking ramps the force down and retreats to the standoff; a force
spike or a lost contact aborts into a retreat; bad setpoints and geometry are refused before anything moves."""

from __future__ import annotations

import numpy as np
import pytest

from asv_common.profiles import load_profiles
from companion.control_manager import ControlManager
from companion.supervisor.contact import ContactConfig, ContactFollower, ContactOutcome, ContactPhase
from planner.motion_types import MotionError, TrajectoryState

DT = 0.02
LIM = ControlManager(load_profiles()).select(None, profile="cont3").limits
CFG = ContactConfig()
TARGET = (19.8, 0.0, -3.0)
NORMAL = (-1.0, 0.0, 0.0)


class SpringWall:
    """An ideal plant: the vehicle follows the reference exactly; the wall is a spring at s = 0."""

    def __init__(self, k=800.0):
        self.k = k
        self.pos = None
        self.extra = 0.0

    def force(self):
        if self.pos is None:
            return 0.0
        s = self.pos[0] - (19.8 - CFG.probe_reach_m)
        return max(0.0, self.k * s) + self.extra


def follower(plant, **kw):
    start = np.array(TARGET) + np.array([-(CFG.probe_reach_m + CFG.standoff_m), 0.0, CFG.probe_above_cg_m])
    plant.pos = tuple(start)
    args = dict(force_n=5.0, dwell_s=3.0) | kw
    return ContactFollower(CFG, LIM, DT, start=TrajectoryState(tuple(start)), target_ned_m=TARGET,
                           normal_ned=NORMAL, position_fn=lambda: plant.pos, force_fn=plant.force, **args)


def run(fol, plant, seconds, until=None):
    out = []
    for _ in range(int(seconds / DT)):
        s = fol.update()
        plant.pos = s.pos_ned_m
        out.append(s)
        if until is not None and until(fol):
            break
    return out


def test_dock_hold_and_undock_on_a_spring_wall():
    plant = SpringWall()
    fol = follower(plant)
    samples = run(fol, plant, 60, until=lambda f: f.outcome is ContactOutcome.DOCKED)
    assert fol.outcome is ContactOutcome.DOCKED and fol.done
    assert max(abs(s.vel_ned_m_s[0]) for s in samples) <= CFG.max_contact_speed_m_s + 1e-9
    assert [e[1] for e in fol.events][:3] == ["contact", "holding", "docked"]
    assert plant.force() == pytest.approx(5.0, abs=0.5)
    assert all(s.yaw_rad == pytest.approx(0.0) for s in samples)          # facing the wall (north)
    assert samples[-1].acc_ned_m_s2[0] > 0                               # pushing into it
    fol.undock()
    assert not fol.done
    run(fol, plant, 30, until=lambda f: f.phase is ContactPhase.DONE)
    assert fol.outcome is ContactOutcome.UNDOCKED and fol.done
    assert plant.force() == 0.0
    tip_gap = (19.8 - CFG.probe_reach_m) - plant.pos[0]
    assert tip_gap == pytest.approx(CFG.standoff_m, abs=1e-3)


def test_force_spike_aborts_into_a_retreat():
    plant = SpringWall()
    fol = follower(plant, dwell_s=30.0)
    run(fol, plant, 40, until=lambda f: f.phase is ContactPhase.HOLD)
    plant.extra = 20.0                                                   # something pushes back hard
    run(fol, plant, 2)
    assert fol.outcome is ContactOutcome.ABORTED_SPIKE
    plant.extra = 0.0
    run(fol, plant, 30, until=lambda f: f.phase is ContactPhase.DONE)
    assert fol.phase is ContactPhase.DONE and fol.outcome is ContactOutcome.ABORTED_SPIKE
    assert "abort" in [e[1] for e in fol.events]


def test_lost_contact_aborts_and_no_contact_aborts():
    plant = SpringWall()
    fol = follower(plant, dwell_s=30.0)
    run(fol, plant, 40, until=lambda f: f.phase is ContactPhase.HOLD)
    plant.k = 0.0                                                        # the surface gives way
    run(fol, plant, 3)
    assert fol.outcome is ContactOutcome.ABORTED_LOST
    nowall = SpringWall(k=0.0)
    fol2 = follower(nowall)
    run(fol2, nowall, 40, until=lambda f: f.outcome is not ContactOutcome.RUNNING)
    assert fol2.outcome is ContactOutcome.ABORTED_NO_CONTACT


def test_bad_input_is_refused_before_anything_moves():
    plant = SpringWall()
    with pytest.raises(MotionError, match="exceeds what the vehicle may push"):
        follower(plant, force_n=50.0)
    with pytest.raises(MotionError, match="force_n"):
        follower(plant, force_n=-1.0)
    with pytest.raises(MotionError, match="off the approach line"):
        ContactFollower(CFG, LIM, DT, start=TrajectoryState((15.0, 3.0, -3.0)), target_ned_m=TARGET,
                        normal_ned=NORMAL, force_n=5.0, dwell_s=1.0, position_fn=lambda: None,
                        force_fn=lambda: 0.0)
    with pytest.raises(ValueError, match="contact_speed_m_s"):
        ContactConfig(contact_speed_m_s=0.3)


def test_on_the_simulated_vehicle_force_is_held_within_half_a_newton():
    from asv.bench.contact import fly_admittance
    rig, figs = fly_admittance(5.0, 10.0)
    by = {f.name: f.value for f in figs}
    assert by["force RMS error in dwell"] <= 0.5
    assert by["dwell within +-1 N"] >= 90.0
    assert by["speed at first contact"] <= 0.1
    assert by["collisions"] == 0
    assert by["undock clearance (tip to wall)"] >= 0.25


def test_force_sensor_component_tares_and_gives_the_normal_force():
    from types import SimpleNamespace

    from asv_common.mathx import quat_from_euler
    from asv_common.wrench import WrenchSample, encode_batch
    from companion.force import ForceSensorComponent

    now = {"t": 0.0}
    clock = SimpleNamespace(now_s=lambda: now["t"])
    comp = ForceSensorComponent(None, "asv1", clock)
    assert comp.force_frd_n() is None and not comp.fresh()
    bias = (0.1, -0.05, 0.2)
    comp.feed(encode_batch([WrenchSample(5000 * i, bias, (0, 0, 0)) for i in range(100)], 0))
    assert comp.tare() == pytest.approx(bias)
    # pressing a wall ahead (outward normal -north) with the vehicle yawed 90 deg: the wall is east, the
    # probe reads the push along its -x axis
    comp.feed(encode_batch([WrenchSample(600000 + 5000 * i, (-5.0 + bias[0], bias[1], bias[2]), (0, 0, 0))
                            for i in range(4)], 1))
    att = SimpleNamespace(roll_rad=0.0, pitch_rad=0.0, yaw_rad=np.pi / 2)
    assert comp.normal_force_n(att, (0.0, -1.0, 0.0)) == pytest.approx(5.0, abs=1e-6)
    assert comp.normal_force_n(quat_from_euler(0, 0, 0), (-1.0, 0.0, 0.0)) == pytest.approx(5.0, abs=1e-6)
    comp.feed(b"garbage")
    assert comp.stats()["bad"] == 1 and comp.stats()["gaps"] == 0
    now["t"] = 10.0
    assert comp.normal_force_n(att, (0.0, -1.0, 0.0)) is None          # stale readings are not used


def test_on_the_simulated_vehicle_docking_off_the_wall_edge_aborts_and_retreats():
    """wall_a ends at east = 8 m: a Docking aimed just past its edge finds no contact, gives up 0.25 m past
    where the surface should be and retreats to the stand-off, without touching anything."""
    from asv.bench import contact as C
    off = np.array([0.0, 8.6, 0.0])
    rig = C._Rig(0, off)
    start = rig.standoff
    fol = ContactFollower(rig.cc, LIM, DT, start=TrajectoryState(tuple(start)),
                          target_ned_m=tuple(np.asarray(C.TARGET) + off), normal_ned=C.NORMAL, force_n=5.0,
                          dwell_s=2.0, position_fn=lambda: rig.v.state.pos_ned_m, force_fn=lambda: rig.force_n)
    for _ in range(int(60 / DT)):
        s = fol.update()
        rig.step(s.pos_ned_m, s.vel_ned_m_s, s.acc_ned_m_s2, s.yaw_rad)
        if fol.phase is ContactPhase.DONE:
            break
    assert fol.outcome is ContactOutcome.ABORTED_NO_CONTACT and fol.phase is ContactPhase.DONE
    assert rig.v.collisions == 0 and not rig.v.probe_contact.in_contact
    assert abs(rig.v.state.pos_ned_m[0] - start[0]) < 0.1              # back at the stand-off
