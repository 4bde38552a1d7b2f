"""``asv bench contact``: docking to wall_a with a force setpoint, the contact controller against a naive one.

Flown offline on ``sim_autopilot.SimVehicle`` (the JSBSim vehicle, its cascaded PX4-like controllers, the
probe and its force/torque sensor), setpoints at 50 Hz as the Primitive Supervisor streams them, the force
from the sensor's readings (bias tared in free flight, as the companion does): deterministic, no MAVLink.

- ``admittance``: ``companion.supervisor.contact.ContactFollower`` (Docking: approach along the normal at
  the contact speed, contact from the force, ramp to the setpoint, hold; UnDocking: ramp down, retreat);
- ``naive`` baseline: a position setpoint pushed into the wall (the depth a 5 N spring push would need,
  probe stiffness from the vehicle file), approached at the same contact speed, no force loop; undocking is
  a position setpoint back at the standoff.

Figures per controller: force RMS error over a 10 s dwell at 5 N (from 2 s after contact), share of the
dwell within +-1 N, speed at first contact (along the normal, measured), peak force, undock clearance
(probe tip to the wall at the end), collisions counted by the vehicle.

WallSlide (``--slide``, default 2 m; ``--slide-dir right|left|up|down`` as the vehicle faces the wall,
default right = east; ``--point-tip``: also with a single rubber tip in place of the probe's two-wheel foot,
to show why the foot): after the dwell the contact loop slides the tip along the wall at its slide speed,
the force still regulated; figures, measured along the slide's tangent: slide distance done, share of the
slide's distance travelled with the true normal force within +-1 N, force RMS error during the slide.  The
naive baseline slides its position setpoint (still pushed into the wall) along the same line.
"""

from __future__ import annotations

import argparse
import math

import numpy as np

from asv.bench.report import Figure

DT = 0.02
WALL_FACE_N = 19.8
TARGET = (WALL_FACE_N, 0.0, -3.0)
NORMAL = (-1.0, 0.0, 0.0)


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("--force", type=float, default=5.0, help="force setpoint, N (default 5)")
    p.add_argument("--dwell", type=float, default=10.0, help="dwell in contact, s (default 10)")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--slide", type=float, default=2.0, help="WallSlide distance after the dwell, m (0: none)")
    p.add_argument("--point-tip", action="store_true",
                   help="also fly the contact loop with a single rubber tip instead of the two-wheel foot")
    p.add_argument("--slide-dir", choices=sorted(SLIDE_DIRS), default="right",
                   help="WallSlide direction as the vehicle faces wall_a (default right)")


class _Rig:
    """The vehicle hovering at the standoff, facing wall_a, and the sensor's readings as the companion sees
    them (normal force, tared)."""

    def __init__(self, seed: int, offset_ned_m=(0.0, 0.0, 0.0), tip: str = "foot"):
        from asv_common.profiles import load_profiles
        from asv_common.resources import config_path
        from asv_common.world import load_world
        from companion.supervisor.contact import ContactConfig
        from sim_autopilot.types import CommandKind, FlightCommand
        from sim_autopilot.vehicle import SimVehicle, load_vehicle_config
        self.CK, self.FC = CommandKind, FlightCommand
        self.vcfg = load_vehicle_config()
        self.cc = ContactConfig()
        if tip == "point":
            # the single rubber tip (no wheels): friction mu in every direction, and the feed-forward knows it
            import dataclasses
            self.vcfg = dataclasses.replace(self.vcfg, probe=dataclasses.replace(self.vcfg.probe, wheel_axle_frd=None))
            self.cc = dataclasses.replace(self.cc, slide_rolling_ff=self.vcfg.probe.friction_coeff)
        world = load_world(config_path("worlds", "plant.yaml"))
        self.cg_at_contact = (np.asarray(TARGET) + np.asarray(NORMAL) * self.cc.probe_reach_m
                              + np.array([0.0, 0.0, self.cc.probe_above_cg_m]))
        self.standoff = self.cg_at_contact + np.asarray(NORMAL) * self.cc.standoff_m + np.asarray(offset_ned_m)
        self.v = SimVehicle(world, load_profiles().by_name("cont3"), config=self.vcfg, seed=seed,
                            start_pos_ned_m=tuple(self.standoff))
        hold = FlightCommand(CommandKind.TRAJECTORY, pos_ned_m=tuple(self.standoff), yaw_rad=0.0)
        for _ in range(100):
            self.v.step(DT, hold)
        tare = self.v.take_wrench_samples()[-100:]
        self.bias = np.mean([s.force_frd_n for s in tare], axis=0)
        self.force_n = 0.0
        self.t = 0.0
        self.log: list[tuple[float, float, float, bool]] = []   # (t, force, true force, in contact)

    def step(self, pos, vel=None, acc=None, yaw=0.0):
        from asv_common.mathx import quat_to_rotmat
        cmd = self.FC(self.CK.TRAJECTORY, pos_ned_m=tuple(pos), vel_ned_m_s=None if vel is None else tuple(vel),
                      acc_ned_m_s2=None if acc is None else tuple(acc), yaw_rad=yaw)
        st = self.v.step(DT, cmd)
        self.t += DT
        w = self.v.take_wrench_samples()
        if w:
            f = np.mean([s.force_frd_n for s in w], axis=0) - self.bias
            self.force_n = float((quat_to_rotmat(st.q_wxyz) @ f) @ np.asarray(NORMAL))
        self.log.append((self.t, self.force_n, self.v.probe_contact.normal_force_n, self.v.probe_contact.in_contact))
        return st

    def clearance_m(self) -> float:
        return float(self.v.probe_contact.tip_distance_m)


def _metrics(rig: _Rig, t_contact, speed, force_sp, dwell_s, name) -> list[Figure]:
    log = np.asarray([(t, f, ft) for t, f, ft, _ in rig.log])
    ctx = {"controller": name, "setpoint_n": force_sp, "dwell_s": dwell_s, "profile": "cont3"}
    if t_contact is None:
        return [Figure("first contact", math.nan, "s", ctx)]
    t0 = t_contact + 2.0
    sel = (log[:, 0] >= t0) & (log[:, 0] < t0 + dwell_s)
    true = log[sel, 2]
    err = true - force_sp
    return [Figure("force RMS error in dwell", float(np.sqrt(np.mean(err ** 2))), "N", ctx),
            Figure("dwell within +-1 N", float(np.mean(np.abs(err) <= 1.0)) * 100.0, "%", ctx),
            Figure("speed at first contact", float(speed), "m/s", ctx),
            Figure("peak force", float(log[:, 2].max()), "N", ctx),
            Figure("undock clearance (tip to wall)", rig.clearance_m(), "m", ctx),
            Figure("collisions", float(rig.v.collisions), "", ctx)]


#: WallSlide directions as the vehicle faces wall_a (yaw 0, facing north): NED unit tangents
SLIDE_DIRS = {"right": (0.0, 1.0, 0.0), "left": (0.0, -1.0, 0.0), "up": (0.0, 0.0, -1.0), "down": (0.0, 0.0, 1.0)}


def _slide_figures(track, force_sp: float, name: str, direction: str) -> list[Figure]:
    """``track``: (time, CG position along the slide's tangent, true normal force, yaw) over the slide."""
    ctx = {"controller": name, "setpoint_n": force_sp, "profile": "cont3", "direction": direction}
    tr = np.asarray(track, float).reshape(-1, 4)
    if len(tr) < 2:
        return [Figure("slide distance", 0.0, "m", ctx)]
    err = tr[:, 2] - force_sp
    moved = np.abs(np.diff(tr[:, 1]))
    in_band = np.abs(err[1:]) <= 1.0
    dist = float(moved.sum())
    return [Figure("slide distance", float(tr[-1, 1] - tr[0, 1]), "m", ctx),
            Figure("slide distance within +-1 N", 100.0 * float(moved[in_band].sum()) / dist if dist > 0 else 0.0,
                   "%", ctx),
            Figure("force RMS error in slide", float(np.sqrt(np.mean(err ** 2))), "N", ctx),
            Figure("yaw excursion in slide", float(np.max(np.abs(tr[:, 3]))), "rad", ctx),
            Figure("slide collisions", float(track.collisions), "", ctx)]


class _Track(list):
    collisions = 0


def fly_admittance(force_sp=5.0, dwell_s=10.0, seed=0, slide_m=0.0, slide_dir="right",
                   tip="foot") -> tuple[_Rig, list[Figure]]:
    from asv_common.profiles import load_profiles
    from companion.control_manager import ControlManager
    from companion.supervisor.contact import ContactFollower, ContactOutcome, ContactPhase
    from planner.motion_types import TrajectoryState
    rig = _Rig(seed, tip=tip)
    name = "admittance" if tip == "foot" else "admittance, rubber point tip"
    limits = ControlManager(load_profiles()).select(None, profile="cont3").limits
    fol = ContactFollower(rig.cc, limits, DT, start=TrajectoryState(tuple(rig.standoff)), target_ned_m=TARGET,
                          normal_ned=NORMAL, force_n=force_sp, dwell_s=dwell_s + 2.0,
                          position_fn=lambda: rig.v.state.pos_ned_m, force_fn=lambda: rig.force_n)
    tangent = np.asarray(SLIDE_DIRS[slide_dir], float)
    t_contact = speed = None
    track = _Track()
    slid = slide_m <= 0
    c0 = 0
    for _ in range(int((dwell_s + 60 + 1.5 * slide_m / rig.cc.slide_speed_m_s) / DT)):
        s = fol.update()
        st = rig.step(s.pos_ned_m, s.vel_ned_m_s, s.acc_ned_m_s2, s.yaw_rad)
        if t_contact is None and rig.v.probe_contact.in_contact:
            t_contact, speed = rig.t, -float(np.asarray(st.vel_ned_m_s) @ np.asarray(NORMAL))
        if fol.sliding:
            track.append((rig.t, float(np.asarray(st.pos_ned_m) @ tangent), rig.v.probe_contact.normal_force_n,
                          float(st.yaw_rad)))
            track.collisions = rig.v.collisions - c0
        if fol.outcome is ContactOutcome.DOCKED and fol.mode == "dock":
            if not slid:
                c0 = rig.v.collisions
                fol.slide(tuple(tangent), slide_m)
                slid = True
            else:
                fol.undock()
        if fol.phase is ContactPhase.DONE:
            break
    for _ in range(50):
        s = fol.update()
        rig.step(s.pos_ned_m, s.vel_ned_m_s, s.acc_ned_m_s2, s.yaw_rad)
    figs = _metrics(rig, t_contact, speed, force_sp, dwell_s, name)
    if slide_m > 0:
        figs += _slide_figures(track, force_sp, name, slide_dir)
    figs.append(Figure("outcome", 1.0 if fol.outcome is ContactOutcome.UNDOCKED else 0.0, "ok",
                       {"controller": name, "outcome": fol.outcome.value}))
    return rig, figs


def fly_naive(force_sp=5.0, dwell_s=10.0, seed=0, slide_m=0.0, slide_dir="right") -> tuple[_Rig, list[Figure]]:
    rig = _Rig(seed)
    tangent = np.asarray(SLIDE_DIRS[slide_dir], float)
    track = _Track()
    slide_t = slide_m / rig.cc.slide_speed_m_s
    t_slide = None
    u = -np.asarray(NORMAL)
    depth = force_sp / rig.vcfg.probe.stiffness_n_m
    goal = rig.cg_at_contact + u * depth
    p = np.array(rig.standoff, float)
    t_contact = speed = None
    v = rig.cc.contact_speed_m_s
    t_end = None
    c0 = 0
    while rig.t < dwell_s + 60 + slide_t:
        if t_end is None:
            d = goal - p
            step = min(float(np.linalg.norm(d)), v * DT)
            p = p + (d / max(float(np.linalg.norm(d)), 1e-9)) * step
            st = rig.step(p, u * (v if step > 0 else 0.0))
        else:
            st = rig.step(rig.standoff)
        if t_contact is None and rig.v.probe_contact.in_contact:
            t_contact, speed = rig.t, float(np.asarray(st.vel_ned_m_s) @ u)
        if t_contact is not None and t_end is None and rig.t > t_contact + dwell_s + 4.0:
            if slide_m > 0 and t_slide is None:
                t_slide, c0 = rig.t, rig.v.collisions
            if t_slide is not None and rig.t <= t_slide + slide_t + 3.0:
                # the position setpoint (still the push's depth into the wall) moves along the tangent
                k = min(1.0, (rig.t - t_slide) / slide_t)
                goal = rig.cg_at_contact + u * depth + tangent * slide_m * k
                p = goal
                track.append((rig.t, float(np.asarray(st.pos_ned_m) @ tangent), rig.v.probe_contact.normal_force_n,
                          float(st.yaw_rad)))
                track.collisions = rig.v.collisions - c0
                continue
            t_end = rig.t
            rig.standoff = rig.standoff + tangent * (slide_m if t_slide is not None else 0.0)
        if t_end is not None and rig.t > t_end + 8.0:
            break
    name = "naive (position into the wall)"
    figs = _metrics(rig, t_contact, speed, force_sp, dwell_s, name)
    if slide_m > 0:
        figs += _slide_figures(track, force_sp, name, slide_dir)
    return rig, figs


def run(args) -> list[Figure]:
    f = getattr(args, "force", 5.0)
    dwell = getattr(args, "dwell", 10.0)
    seed = getattr(args, "seed", 0)
    out = []
    slide = getattr(args, "slide", 2.0)
    direction = getattr(args, "slide_dir", "right")
    out += fly_admittance(f, dwell, seed, slide, direction)[1]
    out += fly_naive(f, dwell, seed, slide, direction)[1]
    if getattr(args, "point_tip", False):
        out += fly_admittance(f, dwell, seed, slide, direction, tip="point")[1]
    return out
