"""The simulated end-effector (sim_autopilot/probe.py) and its force/torque sensor, offline and fast.

What a user relies on: the probe's tip touches a wall before the airframe does; the force appears at
contact, points out of the surface, grows with the push and brings friction against sliding; the torque
on the airframe is r x F about the CG (and JSBSim turns it into the right angular acceleration); the sensor
at the probe base reads the force the wall exerts on the probe (with its bias and noise) at its rate, on the
vehicle's clock; the wire format round-trips and refuses garbage."""

from __future__ import annotations

import math

import numpy as np
import pytest

from asv_common.mathx import quat_from_euler, quat_to_rotmat
from asv_common.profiles import load_profiles
from asv_common.world import load_world
from asv_common.wrench import WireError, WrenchSample, decode_batch, encode_batch
from asv_common.yamlio import ConfigError, load_yaml_text
from sim_autopilot.dynamics import JsbsimQuad
from sim_autopilot.probe import ForceSensorConfig, ForceTorqueSensor, ProbeConfig, ProbeModel
from sim_autopilot.types import CommandKind, FlightCommand
from sim_autopilot.vehicle import SimVehicle, load_vehicle_config, parse_vehicle_config

from .conftest import CONFIGS

WORLD = load_world(CONFIGS / "worlds" / "plant.yaml")
FACE_N = 19.8            # wall_a's near face (outward normal -north)
LEVEL = quat_from_euler(0.0, 0.0, 0.0)


def test_force_appears_at_contact_along_the_outward_normal():
    m = ProbeModel(WORLD, ProbeConfig())
    reach = 0.30 + 0.02
    free = m.update((FACE_N - reach - 0.01, 0.0, -3.0), (0, 0, 0), LEVEL, (0, 0, 0))   # tip 0.11 m above the CG
    assert not free.in_contact and free.force_ned_n == (0.0, 0.0, 0.0)
    assert free.tip_distance_m == pytest.approx(0.01, abs=1e-6)
    pressed = m.update((FACE_N - reach + 0.005, 0.0, -3.0), (0, 0, 0), LEVEL, (0, 0, 0))
    assert pressed.in_contact and pressed.object_name == "wall_a"
    f = np.asarray(pressed.force_ned_n)
    assert f[0] == pytest.approx(-800.0 * 0.005, rel=1e-3)          # k * depth, out of the wall
    assert abs(f[1]) < 1e-6 and abs(f[2]) < 1e-6
    assert pressed.contact_point_ned_m[0] == pytest.approx(FACE_N + 0.005, abs=1e-6)   # the tip's far side
    deeper = m.update((FACE_N - reach + 0.01, 0.0, -3.0), (0, 0, 0), LEVEL, (0, 0, 0))
    assert deeper.normal_force_n == pytest.approx(2 * pressed.normal_force_n, rel=1e-3)


def test_torque_is_r_cross_f_about_the_cg_and_friction_opposes_sliding():
    cfg = ProbeConfig(tip_offset_frd_m=(0.45, 0.1, 0.08))
    m = ProbeModel(WORLD, cfg)
    yaw, pitch = 0.2, -0.1
    q = quat_from_euler(0.0, pitch, yaw)
    R = quat_to_rotmat(q)
    cg = np.array([19.0, 0.5, -3.0])
    tip = cg + R @ np.array(cfg.tip_offset_frd_m)
    cg = cg + np.array([FACE_N - tip[0] - 0.02 + 0.006, 0.0, 0.0])    # 6 mm into the wall
    vel = np.array([0.0, 0.3, 0.0])                                 # sliding east along the face
    c = m.update(tuple(cg), tuple(vel), q, (0.0, 0.0, 0.0))
    assert c.in_contact
    f = np.asarray(c.force_ned_n)
    assert f[0] < 0 and c.normal_force_n == pytest.approx(800.0 * 0.006, rel=0.02)
    assert f[1] == pytest.approx(-cfg.friction_coeff * c.normal_force_n, rel=1e-6)  # Coulomb, against the motion
    r_c = np.asarray(c.contact_point_ned_m) - cg
    np.testing.assert_allclose(R @ np.asarray(c.torque_frd_n_m), np.cross(r_c, f), atol=1e-9)
    assert np.linalg.norm(c.torque_frd_n_m) > 0.1
    # the contact point is on the face, a tip radius from the tip centre
    assert c.contact_point_ned_m[0] == pytest.approx(FACE_N, abs=0.007)
    # the sensor reads the force on the probe in body axes and its torque about the probe base
    f_s, t_s = m.sensor_wrench(c, q)
    np.testing.assert_allclose(R @ f_s, f, atol=1e-9)
    lever = np.asarray(c.lever_frd_m) - np.asarray(cfg.base_offset_frd_m)
    np.testing.assert_allclose(t_s, np.cross(lever, f_s), atol=1e-12)


def test_jsbsim_turns_the_body_moment_into_angular_acceleration():
    q = JsbsimQuad(250)
    q.reset((0.0, 0.0, -5.0), 0.0)
    m_frd = (0.0, 0.05, -0.03)                   # N m: pitch up, yaw left
    for _ in range(25):
        st = q.step((0.0,) * 4, (0.0, 0.0, -1.4 * 9.80665), m_frd)
    p, qr, r = st.rates_frd_rad_s
    assert abs(p) < 1e-3
    assert qr == pytest.approx(0.05 / 0.019 * 0.1, rel=0.1)
    assert r == pytest.approx(-0.03 / 0.0252 * 0.1, rel=0.1)


def test_sensor_rate_bias_noise_and_clock():
    cfg = ForceSensorConfig(rate_hz=200.0, force_noise_std_n=0.05, force_bias_n=(0.1, 0.0, -0.2))
    s = ForceTorqueSensor(cfg, np.random.default_rng(3))
    out = [x for k in range(1000) if (x := s.sample(k * 0.001, (-5.0, 0.0, 0.0), (0.0, 0.0, 0.0)))]
    assert len(out) == 200                                   # one second at 1 kHz physics
    assert out[1].timestamp_us - out[0].timestamp_us == 5000
    fx = np.array([o.force_frd_n[0] for o in out])
    assert fx.mean() == pytest.approx(-4.9, abs=0.02)
    assert fx.std() == pytest.approx(0.05, rel=0.25)


def hover_in_front(start_n):
    v = SimVehicle(WORLD, load_profiles(CONFIGS / "profiles.yaml").by_name("cont3"), config=load_vehicle_config(),
                   start_pos_ned_m=(start_n, 0.0, -3.0))
    return v


def test_vehicle_pushes_the_probe_on_the_wall_and_the_sensor_reads_it():
    v = hover_in_front(18.9)
    hold = FlightCommand(CommandKind.TRAJECTORY, pos_ned_m=(18.9, 0.0, -3.0), yaw_rad=0.0)
    for _ in range(50):
        v.step(0.02, hold)
    free = v.take_wrench_samples()
    assert len(free) == pytest.approx(200, abs=2)             # 1 s at 200 Hz
    assert abs(np.mean([s.force_frd_n[0] for s in free]) - 0.12) < 0.03      # only the bias
    # a position set-point behind the face with a forward acceleration feed-forward (about 4 N of push)
    push = FlightCommand(CommandKind.TRAJECTORY, pos_ned_m=(19.6, 0.0, -3.0), acc_ned_m_s2=(3.0, 0.0, 0.0),
                         yaw_rad=0.0)
    states = [v.step(0.02, push) for _ in range(400)]
    s = states[-1]
    assert s.in_contact and v.probe_contact.in_contact and s.collisions == 0
    assert s.pos_ned_m[0] < FACE_N - 0.3                      # the probe holds the airframe off the wall
    assert not v.contact.in_contact                           # the guards never touched
    w = v.take_wrench_samples()[-50:]
    fx = np.mean([x.force_frd_n[0] for x in w]) - 0.12
    assert fx < -0.25                                         # the wall pushes the probe back
    assert fx == pytest.approx(-v.probe_contact.normal_force_n, abs=0.5)
    assert w[-1].timestamp_us == pytest.approx(s.time_s * 1e6, abs=6000)   # the vehicle's clock


def test_wire_format_round_trip_and_errors():
    xs = [WrenchSample(1000 * i, (-1.0 * i, 0.5, 0.25), (0.0, 0.01, -0.02)) for i in range(5)]
    seq, back = decode_batch(encode_batch(xs, sequence=7))
    assert seq == 7 and [b.timestamp_us for b in back] == [x.timestamp_us for x in xs]
    np.testing.assert_allclose([b.force_frd_n for b in back], [x.force_frd_n for x in xs], atol=1e-6)
    data = encode_batch(xs)
    for bad in (b"", b"XXXX" + data[4:], data[:-3]):
        with pytest.raises(WireError):
            decode_batch(bad)
    with pytest.raises(WireError):
        encode_batch([WrenchSample(0, (math.nan, 0, 0), (0, 0, 0))])


def test_probe_config_from_the_vehicle_file_and_errors():
    cfg = load_vehicle_config()
    reach = float(np.linalg.norm(cfg.probe.tip_offset_frd_m)) + cfg.probe.tip_radius_m
    assert reach > cfg.contact.body_radius_m + 0.03                      # the tip reaches beyond the guards
    assert 100.0 <= cfg.force_sensor.rate_hz <= 200.0
    with pytest.raises(ConfigError, match=r"v.yaml:2: probe.stiffness_n_m"):
        parse_vehicle_config(load_yaml_text("physics_rate_hz: 250\nprobe: {stiffness_n_m: -3}\n", "v.yaml"), "v.yaml")
