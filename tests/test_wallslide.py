"""WallSlide: the contact follower's slide (companion/supervisor/contact.py) on an ideal spring wall, the
WallSlide primitive's directions, the supervisor's refusals, and the probe's two-wheel foot (sim_autopilot/probe.py).
Fast, no sim process.

What a user relies on: a slide moves the reference along the surface by the distance asked, at no more than
the speed asked, while the normal force stays regulated; it pushes through the tip's friction (rolling on the
horizontal, the tyres sliding on the vertical); when the tip sticks the reference waits for the vehicle rather
than running away; after the slide the vehicle is still docked; a slide is refused unless docked, and a
direction into the wall, a distance or speed beyond the bounds are refused before anything moves.  The wheels
roll along the horizontal with little friction and grip vertically, and a yawed vehicle pressing both wheels
meets a moment that turns it back (a single point would turn it further)."""

from __future__ import annotations

import asyncio
from types import SimpleNamespace

import numpy as np
import pytest

from asv_common.mathx import quat_from_euler
from asv_common.profiles import load_profiles
from asv_common.world import load_world
from companion.control_manager import ControlManager
from companion.supervisor import PrimitiveStatus, PrimitiveSupervisor
from companion.supervisor.contact import ContactConfig, ContactFollower, ContactOutcome, ContactPhase
from planner.motion_types import MotionError, TrajectoryState
from planner.primitives import WallSlide
from sim_autopilot.probe import ProbeConfig, ProbeModel
from sim_autopilot.vehicle import load_vehicle_config

from .conftest import CONFIGS

DT = 0.02
LIM = ControlManager(load_profiles()).select(None, profile="cont3").limits
CFG = ContactConfig()
TARGET = (19.8, 0.0, -3.0)
NORMAL = (-1.0, 0.0, 0.0)
EAST = (0.0, 1.0, 0.0)
WORLD = load_world(CONFIGS / "worlds" / "plant.yaml")


class SpringWall:
    """The vehicle follows the reference exactly (``lag`` holds the lateral position back: a sticking tip);
    the wall is a spring at the tip's contact."""

    def __init__(self, k=800.0):
        self.k = k
        self.pos = None
        self.stuck_e = None

    def force(self):
        s = self.pos[0] - (19.8 - CFG.probe_reach_m)
        return max(0.0, self.k * s)

    def follow(self, sample):
        p = list(sample.pos_ned_m)
        if self.stuck_e is not None:
            p[1] = self.stuck_e
        self.pos = tuple(p)


def docked():
    plant = SpringWall()
    start = np.array(TARGET) + np.array([-(CFG.probe_reach_m + CFG.standoff_m), 0.0, CFG.probe_above_cg_m])
    plant.pos = tuple(start)
    fol = ContactFollower(CFG, LIM, DT, start=TrajectoryState(tuple(start)), target_ned_m=TARGET, normal_ned=NORMAL,
                          force_n=5.0, dwell_s=1.0, position_fn=lambda: plant.pos, force_fn=plant.force)
    for _ in range(int(40 / DT)):
        plant.follow(fol.update())
        if fol.outcome is ContactOutcome.DOCKED:
            break
    assert fol.outcome is ContactOutcome.DOCKED and fol.phase is ContactPhase.HOLD
    return fol, plant


def test_a_slide_moves_along_the_surface_at_the_speed_asked_holding_the_force():
    fol, plant = docked()
    p0 = np.asarray(plant.pos)
    fol.slide(EAST, 1.0, 0.05)
    assert fol.sliding and not fol.done
    samples = []
    for _ in range(int(60 / DT)):
        s = fol.update()
        plant.follow(s)
        samples.append((s, plant.force()))
        if fol.done:
            break
    assert fol.done and fol.mode == "dock" and fol.outcome is ContactOutcome.DOCKED    # still docked
    assert fol.phase is ContactPhase.HOLD
    p1 = np.asarray(plant.pos)
    assert p1[1] - p0[1] == pytest.approx(1.0, abs=1e-3)
    assert abs(p1[2] - p0[2]) < 1e-6 and abs(p1[0] - p0[0]) < 0.01                      # on the surface
    east_speed = np.diff([s.pos_ned_m[1] for s, _ in samples]) / DT
    assert east_speed.max() <= 0.05 + 1e-6 and east_speed.min() >= -1e-9
    assert max(abs(f - 5.0) for _, f in samples) < 0.2
    # friction feed-forward while moving: the wheels' rolling coefficient x the force / mass, along the slide
    moving = [s for s, _ in samples if s.vel_ned_m_s[1] > 0.04]
    assert moving
    acc_e = np.mean([s.acc_ned_m_s2[1] for s in moving])
    assert acc_e == pytest.approx(CFG.slide_rolling_ff * 5.0 / CFG.mass_kg, rel=0.05)
    kinds = [e[1] for e in fol.events]
    assert kinds[-2:] == ["slide", "slid"]
    st = fol.slide_stats
    assert st["distance_m"] == pytest.approx(1.0, abs=1e-3) and st["in_band_m"] == pytest.approx(1.0, abs=1e-3)
    # the docking point moved with the slide: a second slide starts from there
    assert fol.surface_point_ned_m[1] == pytest.approx(1.0, abs=1e-3)
    fol.slide((0.0, -1.0, 0.0), 0.5)
    for _ in range(int(30 / DT)):
        plant.follow(fol.update())
        if fol.done:
            break
    assert fol.done and plant.pos[1] == pytest.approx(0.5, abs=1e-3)


def test_a_vertical_slide_pushes_through_the_tyres_sliding_friction():
    fol, plant = docked()
    fol.slide((0.0, 0.0, -1.0), 0.5, 0.05)                   # up
    accs = []
    for _ in range(int(30 / DT)):
        s = fol.update()
        plant.follow(s)
        if s.vel_ned_m_s[2] < -0.04:
            accs.append(s.acc_ned_m_s2[2])
        if fol.done:
            break
    assert fol.done
    assert np.mean(accs) == pytest.approx(-CFG.slide_friction_ff * 5.0 / CFG.mass_kg, rel=0.05)


def test_when_the_tip_sticks_the_reference_waits_for_the_vehicle():
    fol, plant = docked()
    plant.stuck_e = plant.pos[1]
    fol.slide(EAST, 1.0)
    for _ in range(int(10 / DT)):
        s = fol.update()
        plant.follow(s)
        assert s.pos_ned_m[1] - plant.stuck_e <= CFG.max_slide_lead_m + 1e-9
    assert not fol.done and fol.sliding
    plant.stuck_e = None                                     # released: the slide goes on to its end
    for _ in range(int(60 / DT)):
        plant.follow(fol.update())
        if fol.done:
            break
    assert fol.done and plant.pos[1] == pytest.approx(1.0, abs=1e-3)


def test_slides_are_refused_unless_docked_and_within_bounds():
    plant = SpringWall()
    start = np.array(TARGET) + np.array([-(CFG.probe_reach_m + CFG.standoff_m), 0.0, CFG.probe_above_cg_m])
    plant.pos = tuple(start)
    fol = ContactFollower(CFG, LIM, DT, start=TrajectoryState(tuple(start)), target_ned_m=TARGET, normal_ned=NORMAL,
                          force_n=5.0, dwell_s=1.0, position_fn=lambda: plant.pos, force_fn=plant.force)
    with pytest.raises(MotionError, match="not docked"):
        fol.slide(EAST, 1.0)                                 # still approaching
    fol, plant = docked()
    with pytest.raises(MotionError, match="along the surface"):
        fol.slide((-1.0, 0.0, 0.0), 1.0)                     # into / out of the wall
    with pytest.raises(MotionError, match="distance_m"):
        fol.slide(EAST, CFG.max_slide_m + 1)
    with pytest.raises(MotionError, match="distance_m"):
        fol.slide(EAST, 0.0)
    with pytest.raises(MotionError, match="speed_m_s"):
        fol.slide(EAST, 1.0, CFG.max_slide_speed_m_s * 2)
    assert not fol.sliding and fol.outcome is ContactOutcome.DOCKED        # nothing changed
    fol.undock()
    with pytest.raises(MotionError, match="not docked"):
        fol.slide(EAST, 1.0)


def test_wallslide_directions_are_relative_to_the_wall_as_the_vehicle_faces_it():
    # facing wall_a (outward normal -north): the vehicle looks north, its right is east
    assert WallSlide("right", 1.0).tangent_ned(NORMAL) == pytest.approx((0.0, 1.0, 0.0))
    assert WallSlide("left", 1.0).tangent_ned(NORMAL) == pytest.approx((0.0, -1.0, 0.0))
    assert WallSlide("up", 1.0).tangent_ned(NORMAL) == pytest.approx((0.0, 0.0, -1.0))
    assert WallSlide("down", 1.0).tangent_ned(NORMAL) == pytest.approx((0.0, 0.0, 1.0))
    # a wall facing east (outward normal +east): the vehicle looks west, its right is north
    assert WallSlide("right", 1.0).tangent_ned((0.0, 1.0, 0.0)) == pytest.approx((1.0, 0.0, 0.0))
    with pytest.raises(MotionError, match="direction"):
        WallSlide("sideways", 1.0)
    with pytest.raises(MotionError, match="distance_m"):
        WallSlide("right", -1.0)
    with pytest.raises(MotionError, match="undefined on a horizontal"):
        WallSlide("right", 1.0).tangent_ned((0.0, 0.0, -1.0))


def test_the_supervisor_refuses_a_slide_unless_docked_before_anything_moves():
    fed = []
    system = SimpleNamespace(offboard=SimpleNamespace(lease=lambda name: fed.append(name)))
    sup = PrimitiveSupervisor(system, SimpleNamespace(now_s=lambda: 0.0), ControlManager(load_profiles()))
    r = asyncio.run(sup.execute(WallSlide("right", 1.0)))
    assert r.status is PrimitiveStatus.BAD_INPUT and "not docked" in r.message
    fol, _ = docked()
    sup.contact = fol
    for prim, words in ((WallSlide((-1.0, 0.0, 0.0), 1.0), "does not lie along"),
                        (WallSlide("right", CFG.max_slide_m + 5), "distance_m"),
                        (WallSlide("up", 1.0, 1.0), "speed_m_s")):
        r = asyncio.run(sup.execute(prim))
        assert r.status is PrimitiveStatus.BAD_INPUT and words in r.message, r
    assert sup.contact is fol and not fol.sliding and not fed           # still docked, nothing streamed


def _pressed(model, yaw, depth=0.006, vel=(0.0, 0.0, 0.0)):
    """The vehicle in front of wall_a, yawed by ``yaw``, pressed ``depth`` in at the probe's axis."""
    q = quat_from_euler(0.0, 0.0, yaw)
    reach = model.cfg.tip_offset_frd_m[0] + model.cfg.tip_radius_m
    cg = (19.8 - reach * np.cos(yaw) + depth, 0.0, -3.0 + 0.11)
    return model.update(cg, vel, q, (0.0, 0.0, 0.0))


def test_the_two_wheel_foot_rolls_along_the_horizontal_and_grips_vertically():
    cfg = load_vehicle_config().probe
    assert cfg.wheel_axle_frd is not None and cfg.wheel_track_m > 0
    m = ProbeModel(WORLD, cfg)
    east = _pressed(m, 0.0, vel=(0.0, 0.1, 0.0))
    assert east.in_contact and east.normal_force_n == pytest.approx(cfg.stiffness_n_m * 0.006, rel=0.02)
    assert east.force_ned_n[1] == pytest.approx(-cfg.rolling_friction_coeff * east.normal_force_n, rel=1e-3)
    up = _pressed(m, 0.0, vel=(0.0, 0.0, -0.1))
    assert up.force_ned_n[2] == pytest.approx(cfg.friction_coeff * up.normal_force_n, rel=1e-3)


def test_the_wheel_pair_turns_a_yawed_vehicle_back_a_single_point_turns_it_further():
    foot = ProbeModel(WORLD, load_vehicle_config().probe)
    point = ProbeModel(WORLD, ProbeConfig())
    for yaw in (0.03, -0.03):
        t_foot = _pressed(foot, yaw).torque_frd_n_m[2]
        t_point = _pressed(point, yaw).torque_frd_n_m[2]
        assert np.sign(t_foot) == -np.sign(yaw), (yaw, t_foot)
        assert np.sign(t_point) == np.sign(yaw), (yaw, t_point)


class _Flight:
    """Records the executor's calls; docking, sliding and moves succeed and move the vehicle as they would."""

    def __init__(self, pos):
        from companion.executive.runtime import Outcome
        self.Outcome = Outcome
        self.pos = np.asarray(pos, float)
        self.calls = []
        self.yaws = []
        self.sup = SimpleNamespace(contact_config=CFG, contact=None)

    async def fly_path(self, poses, cons, segments=None):
        self.calls.append(("fly", [round(float(x), 2) for x in poses[-1][:3]]))
        self.yaws.append(poses[-1][3])
        self.pos = np.asarray(poses[-1][:3], float)
        return self.Outcome(True)

    async def dock(self, wall_point, normal, force_n, dwell_s, cons):
        self.calls.append(("dock", [round(float(x), 2) for x in wall_point], force_n))
        fol, _ = docked()
        fol.cg_at_contact = np.asarray(wall_point) + np.asarray(normal) * CFG.probe_reach_m + \
            np.array([0.0, 0.0, CFG.probe_above_cg_m])
        self.sup.contact = fol
        return self.Outcome(True)

    async def wallslide(self, direction, distance_m, speed_m_s, cons):
        self.calls.append(("slide", direction, distance_m))
        self.pos = self.pos + np.asarray(WallSlide(direction, distance_m).tangent_ned(NORMAL)) * distance_m
        return self.Outcome(True)

    async def undock(self, cons):
        self.calls.append(("undock",))
        self.sup.contact = None
        return self.Outcome(True)


def _executor(pos):
    from companion.executive.executor import MotionExecutor
    flight = _Flight(pos)
    ex = MotionExecutor(flight, WORLD, state_source=lambda: SimpleNamespace(position_ned_m=tuple(flight.pos),
                                                                             yaw_rad=0.0))
    return ex, flight


def test_a_contact_scan_docks_slides_and_undocks_row_by_row_lawnmower_fashion():
    hover = (19.8 - 1.0, 0.0, -3.0)                # after the approach to 1 m, facing wall_a
    ex, flight = _executor(hover)
    out = asyncio.run(ex.execute(SimpleNamespace(primitive="ContactScanPass", args={
        "surface": "wall_a", "rows": 2, "spacing_m": 0.6, "length_m": 1.0, "force_n": 5.0, "dwell_s": 2.0,
        "speed_m_s": 0.05}, constraints={}), None))
    assert out.ok, out
    kinds = [c[0] for c in flight.calls]
    assert kinds == ["fly", "dock", "slide", "undock"] * 2
    (_, fly0), (_, dock0, _), slide0, _, (_, fly1), (_, dock1, _), slide1, _ = flight.calls
    assert slide0[1:] == ("right", 1.0) and slide1[1:] == ("left", 1.0)
    # row 0 at the tip's height (0.11 m above the CG), from 0.5 m left of the vehicle; row 1 0.6 m lower,
    # starting below where row 0 ended
    assert dock0 == pytest.approx([19.8, -0.5, -3.11], abs=0.01)
    assert dock1 == pytest.approx([19.8, 0.5, -2.51], abs=0.01)
    # between rows at the stand-off: the tip 0.3 m off the face
    assert fly0[0] == pytest.approx(19.8 - CFG.probe_reach_m - CFG.standoff_m, abs=0.01)
    assert fly1[1] == pytest.approx(0.5, abs=0.01)
    assert flight.yaws == pytest.approx([0.0, 0.0], abs=1e-9)          # facing the wall (north), not the row


def test_slides_into_an_object_on_the_wall_or_off_its_face_are_refused_before_moving():
    # the valve panel sits on wall_a's face at east 3.5..4.5: a row through it is blocked
    ex, flight = _executor((19.8 - 1.0, 4.0, -2.0))
    out = asyncio.run(ex.execute(SimpleNamespace(primitive="ContactScanPass", args={
        "surface": "wall_a", "rows": 1, "length_m": 1.0}, constraints={}), None))
    assert not out.ok and out.reason.startswith("slide_blocked") and "valve_panel" in out.reason, out
    assert flight.calls == []
    # docked near the face's east edge (8 m): a slide right of 1 m leaves the face
    ex, flight = _executor((19.8 - 1.0, 7.5, -5.0))
    asyncio.run(flight.dock((19.8, 7.5, -5.11), NORMAL, 5.0, 2.0, {}))
    ex.docked_surface = "wall_a"
    out = asyncio.run(ex.execute(SimpleNamespace(primitive="WallSlide", args={"distance_m": 1.0, "direction": "right"},
                                                 constraints={}), None))
    assert not out.ok and "leaves 'wall_a'" in out.reason, out
    out = asyncio.run(ex.execute(SimpleNamespace(primitive="WallSlide", args={"distance_m": 1.0, "direction": "left"},
                                                 constraints={}), None))
    assert out.ok, out
    assert [c[0] for c in flight.calls] == ["dock", "slide"]


def test_a_gentle_touch_below_the_threshold_is_still_a_contact_when_the_vehicle_stalls_at_the_wall():
    """The autopilot pushes a reference that runs ahead only through its velocity loop: a vehicle that reaches
    the wall slowly may stop against it pressing less than the contact threshold.  Stopped at the expected
    surface, its reference ahead and some force on the probe: that is a contact, not a missing wall."""
    wall = 19.8 - CFG.probe_reach_m
    state = {"pos": None}

    def force():
        return min(0.8, max(0.0, 800.0 * (state["pos"][0] - wall)))      # presses 0.8 N at most

    start = np.array(TARGET) + np.array([-(CFG.probe_reach_m + CFG.standoff_m), 0.0, CFG.probe_above_cg_m])
    state["pos"] = tuple(start)
    fol = ContactFollower(CFG, LIM, DT, start=TrajectoryState(tuple(start)), target_ned_m=TARGET, normal_ned=NORMAL,
                          force_n=5.0, dwell_s=1.0, position_fn=lambda: state["pos"], force_fn=force)
    for _ in range(int(30 / DT)):
        s = fol.update()
        p = list(s.pos_ned_m)
        p[0] = min(p[0], wall + 0.001)                                  # the wall stops the vehicle
        state["pos"] = tuple(p)
        if fol.phase is not ContactPhase.APPROACH:
            break
    assert fol.phase is ContactPhase.RAMP_UP and fol.outcome is ContactOutcome.RUNNING, fol.events
    kind, detail = fol.events[0][1], fol.events[0][2]
    assert kind == "contact" and detail["stalled"] and detail["force_n"] < CFG.contact_threshold_n
