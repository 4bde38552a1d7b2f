"""The simulated vehicle as the MAVLink server drives it: ``SimVehicle.step(dt, FlightCommand)`` on the
real JSBSim model (configs/jsbsim/aircraft/asv_f450), with the plant world for contact.

What a user of ``asv sim`` relies on: it hovers, takes off, lands, follows position and velocity
set-points within the active profile's limits, switches profiles without a kick, pushes gently on a
wall without a 'collision' but counts a real crash and never flies through a wall, drains its battery
with thrust, and refuses bad commands without moving."""

from __future__ import annotations

import math
import os

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from asv_common.world import load_world
from asv_common.yamlio import ConfigError
from sim_autopilot.battery import Battery
from sim_autopilot.dynamics import F450_AIRFRAME, measure_thrust_curve
from asv_common.profiles import load_profiles
from sim_autopilot.types import CommandKind, FlightCommand
from sim_autopilot.vehicle import SimVehicle, load_vehicle_config, parse_vehicle_config
from sim_autopilot.wind import WindConfig

from .conftest import CONFIGS

DT = 0.02   # the MAVLink server's loop step; physics substeps inside
PROFILES = load_profiles(CONFIGS / "profiles.yaml")
WORLD = load_world(CONFIGS / "worlds" / "plant.yaml")


def pos_cmd(n, e, d, yaw=None, **kw) -> FlightCommand:
    return FlightCommand(CommandKind.TRAJECTORY, pos_ned_m=(n, e, d), yaw_rad=yaw, **kw)


def fly(v: SimVehicle, cmd: FlightCommand, seconds: float, dt: float = DT):
    return [v.step(dt, cmd) for _ in range(int(round(seconds / dt)))]


def hovering(profile="cont1", at=(0.0, 0.0, -3.0), world=None, **kw) -> SimVehicle:
    v = SimVehicle(world, PROFILES.by_name(profile), start_pos_ned_m=at, **kw)
    fly(v, pos_cmd(*at), 1.0)
    return v


def finite_state(s) -> bool:
    vals = (*s.pos_ned_m, *s.vel_ned_m_s, *s.acc_ned_m_s2, *s.q_wxyz, *s.rates_frd_rad_s, s.thrust,
            s.battery_voltage_v, s.battery_remaining, s.contact_force_n)
    return all(math.isfinite(x) for x in vals)


# --- the model ------------------------------------------------------------------------------------

def test_mixer_thrust_curve_matches_the_jsbsim_model():
    """The mixer inverts a thrust curve: it must be the model's (re-measured here)."""
    measured = measure_thrust_curve(250.0, throttles=(0.2, 0.4, 0.6, 0.8, 1.0))
    for u, t in measured:
        assert t == pytest.approx(F450_AIRFRAME.thrust_at(u), rel=0.03), u


def test_rests_on_the_ground_when_idle():
    v = SimVehicle(WORLD, PROFILES.default)
    states = fly(v, FlightCommand(CommandKind.IDLE), 3.0)
    s = states[-1]
    assert s.on_ground
    assert -0.2 < s.pos_ned_m[2] < -0.1        # CG height on the gear
    assert max(abs(x) for x in s.vel_ned_m_s) < 0.01
    assert s.thrust <= F450_AIRFRAME.idle_throttle + 1e-9
    assert s.collisions == 0


@pytest.mark.parametrize("rate_hz", [200.0, 250.0, 500.0])
def test_hover_holds_altitude_at_physics_rates(rate_hz):
    v = SimVehicle(None, PROFILES.by_name("cont1"), rate_hz=rate_hz, start_pos_ned_m=(0.0, 0.0, -3.0))
    states = fly(v, pos_cmd(0.0, 0.0, -3.0), 8.0)
    tail = states[len(states) // 4:]
    assert max(abs(s.pos_ned_m[2] + 3.0) for s in tail) < 0.05
    assert max(math.hypot(s.pos_ned_m[0], s.pos_ned_m[1]) for s in tail) < 0.02
    assert max(abs(s.roll_rad) + abs(s.pitch_rad) for s in tail) < math.radians(1.0)
    assert all(finite_state(s) for s in states) and not v.faults


def test_takeoff_from_ground_then_land():
    v = SimVehicle(WORLD, PROFILES.by_name("transit"))
    assert v.state.on_ground
    up = fly(v, pos_cmd(0.0, 0.0, -2.5), 6.0)
    assert not up[-1].on_ground
    assert up[-1].pos_ned_m[2] == pytest.approx(-2.5, abs=0.1)
    assert min(s.vel_ned_m_s[2] for s in up) > -1.0 * 1.15      # transit climbs at <= 1 m/s
    down = fly(v, FlightCommand(CommandKind.LAND), 6.0)
    descent = [s.vel_ned_m_s[2] for s in down if -2.0 < s.pos_ned_m[2] < -0.6]
    assert descent and max(descent) < 0.7 * 1.15 and sum(descent) / len(descent) > 0.5
    s = down[-1]
    assert s.on_ground
    assert s.thrust <= F450_AIRFRAME.idle_throttle + 1e-9         # motors cut to idle on touch-down
    assert math.hypot(s.pos_ned_m[0], s.pos_ned_m[1]) < 0.1        # landed where it was
    assert s.collisions == 0


# --- step responses per profile -------------------------------------------------------------------

@pytest.mark.parametrize("name,step_m", [("transit", (4.0, 0.0, 0.0)), ("cont1", (1.0, 0.0, 0.0)),
                                          ("cont2", (0.0, 0.6, 0.0)), ("cont3", (0.0, 0.0, -0.3))])
def test_position_step_response_within_profile(name, step_m):
    p = PROFILES.by_name(name)
    v = hovering(name)
    start = v.state.pos_ned_m
    target = tuple(start[i] + step_m[i] for i in range(3))
    axis = max(range(3), key=lambda i: abs(step_m[i]))
    sign = math.copysign(1.0, step_m[axis])
    dist = abs(step_m[axis])
    t_min = dist / p.max_vel_m_s[axis] + p.max_vel_m_s[axis] / p.max_acc_m_s2[axis]
    states = fly(v, pos_cmd(*target), t_min + 6.0)
    prog = [sign * (s.pos_ned_m[axis] - start[axis]) for s in states]
    overshoot = max(prog) - dist
    assert overshoot < p.e_max_m * 0.5, f"overshoot {overshoot:.3f} m"
    final = states[-1]
    assert math.dist(final.pos_ned_m, target) < p.e_max_m * 0.3
    assert max(abs(s.vel_ned_m_s[axis]) for s in states) <= p.max_vel_m_s[axis] * 1.15 + 0.02
    assert max(abs(s.acc_ned_m_s2[axis]) for s in states) <= p.max_acc_m_s2[axis] * 1.3 + 0.1
    # no slower than the profile allows, by much
    t_arrive = next(i for i, x in enumerate(prog) if x > dist - p.e_max_m) * DT
    assert t_arrive < t_min + 2.0


def test_velocity_setpoint_tracking():
    v = hovering("transit")
    cmd = FlightCommand(CommandKind.TRAJECTORY, vel_ned_m_s=(1.0, -0.5, 0.0))
    states = fly(v, cmd, 6.0)
    tail = states[-100:]
    for s in tail:
        assert s.vel_ned_m_s[0] == pytest.approx(1.0, abs=0.08)
        assert s.vel_ned_m_s[1] == pytest.approx(-0.5, abs=0.08)
        assert abs(s.vel_ned_m_s[2]) < 0.08


def test_yaw_setpoint_within_yaw_rate():
    p = PROFILES.by_name("cont1")
    v = hovering("cont1")
    states = fly(v, pos_cmd(0.0, 0.0, -3.0, yaw=1.0), 8.0)
    assert states[-1].yaw_rad == pytest.approx(1.0, abs=0.03)
    assert max(abs(s.rates_frd_rad_s[2]) for s in states) < p.yaw_max_rate_rad_s * 1.3
    assert max(math.hypot(*s.pos_ned_m[:2]) for s in states) < 0.05


def test_profile_switch_mid_flight_has_no_thrust_or_attitude_jump():
    v = hovering("transit")
    fly(v, pos_cmd(20.0, 0.0, -3.0), 4.0)           # cruising at transit speed
    before = v.state
    assert abs(before.vel_ned_m_s[0]) > 1.5
    states = [before]
    for k in range(int(6.0 / DT)):     # 2 m/s -> 0.1 m/s at cont3's 0.05 g takes ~4 s
        if k == 0:
            v.set_profile(PROFILES.by_name("cont3"))
        states.append(v.step(DT, pos_cmd(20.0, 0.0, -3.0)))
    d_thrust = max(abs(b.thrust - a.thrust) for a, b in zip(states, states[1:]))
    d_pitch = max(abs(b.pitch_rad - a.pitch_rad) for a, b in zip(states, states[1:]))
    d_roll = max(abs(b.roll_rad - a.roll_rad) for a, b in zip(states, states[1:]))
    assert d_thrust < 0.02                        # per 20 ms step, collective 0..1
    assert d_pitch < math.radians(1.5) and d_roll < math.radians(0.5)
    assert abs(states[-1].vel_ned_m_s[0]) <= 0.1 * 1.2 + 0.02    # now within cont3's speed


def test_set_limits_from_px4_params():
    v = hovering("cont1")
    v.set_limits({"MPC_XY_VEL_MAX": 1.0})
    states = fly(v, pos_cmd(6.0, 0.0, -3.0), 6.0)
    vmax = max(s.vel_ned_m_s[0] for s in states)
    assert 0.85 < vmax < 1.0 * 1.15
    with pytest.raises(ValueError, match="MPC_XY_VEL_MAX"):
        v.set_limits({"MPC_XY_VEL_MAX": math.nan})


def test_attitude_command_hover_and_tilt():
    v = hovering("cont1")
    hover_thrust = v.state.thrust
    level = FlightCommand(CommandKind.ATTITUDE, q_wxyz=(1.0, 0.0, 0.0, 0.0), thrust=hover_thrust)
    s = fly(v, level, 1.0)[-1]
    assert abs(s.vel_ned_m_s[2]) < 0.3 and abs(s.roll_rad) < 0.02
    half = math.radians(10.0) / 2
    nose_down = FlightCommand(CommandKind.ATTITUDE, q_wxyz=(math.cos(half), 0.0, -math.sin(half), 0.0),
                              thrust=hover_thrust)
    s = fly(v, nose_down, 1.5)[-1]
    assert s.pitch_rad == pytest.approx(math.radians(-10.0), abs=math.radians(1.5))
    assert s.vel_ned_m_s[0] > 0.5                 # nose down accelerates north


# --- wind ---------------------------------------------------------------------------------------

def test_gusts_are_rejected_and_reproducible_by_seed():
    wind = WindConfig(mean_ned_m_s=(2.0, 0.0, 0.0), gust_std_m_s=1.0, gust_tau_s=1.5)
    runs = []
    for _ in range(2):
        v = hovering("cont1", wind=wind, seed=7)
        runs.append(fly(v, pos_cmd(0.0, 0.0, -3.0), 6.0))
    assert runs[0][-1].pos_ned_m == runs[1][-1].pos_ned_m          # same seed, same flight
    assert max(math.dist(s.pos_ned_m, (0.0, 0.0, -3.0)) for s in runs[0][50:]) < 0.5
    other = fly(hovering("cont1", wind=wind, seed=8), pos_cmd(0.0, 0.0, -3.0), 6.0)
    assert other[-1].pos_ned_m != runs[0][-1].pos_ned_m


# --- contact with the world ---------------------------------------------------------------------

WALL_FACE_N = 19.8   # wall_a's near face


def test_gentle_push_against_wall_is_contact_not_collision():
    v = hovering("cont3", at=(19.3, 0.0, -3.0), world=WORLD)
    states = fly(v, pos_cmd(19.7, 0.0, -3.0), 8.0)
    s = states[-1]
    assert s.in_contact
    assert s.contact_force_n > 0.3        # on the probe's tip (sim_autopilot/probe.py), softer than the guards
    assert s.collisions == 0 and s.touches == 0   # the probe's tip touches, the body does not
    assert s.pos_ned_m[0] < WALL_FACE_N - 0.25     # the probe holds the body off the face
    assert abs(s.vel_ned_m_s[0]) < 0.02


def test_slow_touch_of_the_body_is_counted_but_the_probe_tip_contact_is_not():
    """Any touch of the body counts, at any speed (issue 13): yawed 90 degrees so that the probe points along
    the wall, the vehicle creeps north at cont3 speed until its guards touch wall_a; not a collision (below
    collision_speed_m_s), but one touch.  Pushing the probe's tip on the wall (docking) is no touch."""
    v = hovering("cont3", at=(19.0, 0.0, -3.0), world=WORLD)
    fly(v, pos_cmd(19.0, 0.0, -3.0, yaw=math.pi / 2), 4.0)
    states = fly(v, pos_cmd(19.7, 0.0, -3.0, yaw=math.pi / 2), 10.0)
    s = states[-1]
    assert max(abs(x.vel_ned_m_s[0]) for x in states) < 0.35
    assert s.in_contact and not v.probe_contact.in_contact
    assert s.touches == 1 and s.collisions == 0
    assert v.last_touch[0] == "wall_a"
    # the probe on the wall, pushed as in docking: contact, no touch
    tip = hovering("cont3", at=(19.3, 0.0, -3.0), world=WORLD)
    st = fly(tip, pos_cmd(19.7, 0.0, -3.0, yaw=0.0), 8.0)[-1]
    assert st.in_contact and tip.probe_contact.in_contact
    assert st.touches == 0 and st.collisions == 0


def test_a_scripted_box_that_moves_into_a_hovering_vehicle_touches_it_and_a_popup_is_felt_only_once_there():
    """The contact model sees scripted objects where they are at the vehicle's time: a box sliding east at
    0.2 m/s into a vehicle holding its position touches its body (one touch, pushed, no collision); a pillar
    that pops up 2 m away is no contact at all."""
    from asv_common.world import load_world_text
    w = load_world_text("""name: s
origin: {lat_deg: 47.0, lon_deg: 8.0, alt_m: 400}
bounds_ned_m: {min: [-10, -10, -10], max: [10, 10, 0]}
objects:
  - {name: cart, type: box, center_ned_m: [0, -3, -3], size_m: [1, 1, 1], velocity_ned_m_s: [0, 0.2, 0],
     moves_at_s: 2, moves_for_s: 12}
  - {name: popup, type: cylinder, center_ned_m: [2, 0, -3], radius_m: 0.3, height_m: 6, appears_at_s: 3}
""", "s.yaml")
    v = hovering("cont1", at=(0.0, 0.0, -3.0), world=w)
    states = fly(v, pos_cmd(0.0, 0.0, -3.0), 14.0)
    first = next(i for i, x in enumerate(states) if x.touches)
    assert states[first].time_s == pytest.approx(2.0 + (3.0 - 0.5 - 0.3) / 0.2, abs=0.3)   # face reaches 0.3 m
    assert states[-1].touches == 1 and states[-1].collisions == 0
    assert v.last_touch[0] == "cart"
    assert states[-1].pos_ned_m[1] > 0.1                  # pushed east by the cart


def test_fast_flight_into_wall_is_a_collision_and_does_not_pass_through():
    v = hovering("transit", at=(13.0, 0.0, -3.0), world=WORLD)
    states = fly(v, pos_cmd(26.0, 0.0, -3.0), 8.0)
    assert max(s.vel_ned_m_s[0] for s in states) > 1.5
    assert states[-1].collisions == 1 and states[-1].touches >= 1
    assert max(s.pos_ned_m[0] for s in states) < WALL_FACE_N
    assert all(finite_state(s) for s in states)
    assert states[-1].in_contact                   # still pressing toward the target behind it


# --- battery ------------------------------------------------------------------------------------

def test_battery_drains_faster_and_sags_more_at_higher_thrust():
    lo, hi = Battery(), Battery()
    for _ in range(1000):
        lo.step(0.01, (3.4,) * 4)
        hi.step(0.01, (7.0,) * 4)
    assert hi.remaining < lo.remaining < 1.0
    assert hi.current_a > lo.current_a > 0
    assert hi.voltage_v < lo.voltage_v < hi.open_circuit_v() + 1.0


def test_vehicle_battery_current_rises_with_climb():
    v = hovering("transit")
    hover_a = v.state.battery_current_a
    climb = fly(v, FlightCommand(CommandKind.TRAJECTORY, acc_ned_m_s2=(math.nan, math.nan, -2.0)), 0.5)
    assert max(s.battery_current_a for s in climb) > hover_a * 1.2
    assert 5.0 < hover_a < 30.0                      # a 1.4 kg quad on 4S hovers at roughly 10 A
    assert climb[-1].battery_remaining < 1.0


# --- bad input ----------------------------------------------------------------------------------

@pytest.mark.parametrize("cmd", [
    FlightCommand(CommandKind.TRAJECTORY, pos_ned_m=(math.nan, math.nan, math.nan)),
    FlightCommand(CommandKind.TRAJECTORY, pos_ned_m=(1.0, math.inf, -3.0)),
    FlightCommand(CommandKind.TRAJECTORY, pos_ned_m=(1.0, 0.0, -3.0), yaw_rad=math.inf),
    FlightCommand(CommandKind.TRAJECTORY),
    FlightCommand(CommandKind.ATTITUDE, q_wxyz=(math.nan, 0.0, 0.0, 0.0), thrust=0.5),
    FlightCommand(CommandKind.ATTITUDE, q_wxyz=(0.0, 0.0, 0.0, 0.0), thrust=0.5),
    FlightCommand(CommandKind.ATTITUDE, q_wxyz=(1.0, 0.0, 0.0, 0.0), thrust=1.5),
    FlightCommand(CommandKind.ATTITUDE, body_rates_rad_s=(0.0, math.nan, 0.0), thrust=0.5),
    FlightCommand(CommandKind.ATTITUDE, q_wxyz=(1.0, 0.0, 0.0, 0.0), thrust=math.nan),
    FlightCommand("takeoff"),  # type: ignore[arg-type]
])
def test_bad_command_is_rejected_without_changing_state(cmd):
    v = hovering("cont1")
    before = v.state
    with pytest.raises(ValueError):
        v.step(DT, cmd)
    assert v.state == before
    s = v.step(DT, pos_cmd(0.0, 0.0, -3.0))
    assert s.time_s > before.time_s and finite_state(s)


def test_bad_dt_is_rejected():
    v = SimVehicle(None, PROFILES.default)
    before = v.state
    for dt in (math.nan, -0.01, math.inf, 100.0):
        with pytest.raises(ValueError, match="dt_s"):
            v.step(dt, FlightCommand(CommandKind.IDLE))
    assert v.state == before


def test_per_axis_nan_means_not_controlled():
    """PX4 semantics: position in x/y, velocity in z."""
    v = hovering("transit")
    cmd = FlightCommand(CommandKind.TRAJECTORY, pos_ned_m=(1.0, 0.0, math.nan),
                        vel_ned_m_s=(math.nan, math.nan, -0.5))
    s = fly(v, cmd, 3.0)[-1]
    assert s.pos_ned_m[0] == pytest.approx(1.0, abs=0.15)
    assert s.vel_ned_m_s[2] == pytest.approx(-0.5, abs=0.08)


def test_vehicle_config_file_and_errors():
    cfg = load_vehicle_config(CONFIGS / "vehicle.yaml")
    assert cfg.physics_rate_hz == 250 and cfg.contact.body_radius_m == 0.3
    assert cfg.contact.collision_rearm_s == 1.0 and cfg.battery.capacity_mah == 5000.0
    assert 0.38 < SimVehicle(None, PROFILES.default, config=cfg).hover_thrust < 0.45
    with pytest.raises(ConfigError, match=r"v.yaml:2: contact.body_radius_m: .*must be >= 0.05"):
        from asv_common.yamlio import load_yaml_text
        parse_vehicle_config(load_yaml_text("physics_rate_hz: 250\ncontact: {body_radius_m: -1}\n", "v.yaml"),
                             "v.yaml")
    with pytest.raises(ConfigError, match="unknown field"):
        from asv_common.yamlio import load_yaml_text
        parse_vehicle_config(load_yaml_text("physics_rate: 250\n", "v.yaml"), "v.yaml")


def test_motors_cut_in_the_air_falls_and_counts_a_ground_impact():
    v = hovering("cont1", at=(0.0, 0.0, -4.0), world=WORLD)
    states = fly(v, FlightCommand(CommandKind.IDLE), 3.0)
    assert max(s.vel_ned_m_s[2] for s in states) > 4.0
    s = states[-1]
    assert s.on_ground and s.collisions == 1 and finite_state(s)
    assert s.pos_ned_m[2] < 0.0                      # on, not through, the ground


def test_reset_places_the_vehicle():
    v = SimVehicle(WORLD, PROFILES.default)
    s = v.reset((5.0, -2.0, -6.0), 1.2)
    assert s.pos_ned_m == pytest.approx((5.0, -2.0, -6.0), abs=0.01)
    assert s.yaw_rad == pytest.approx(1.2, abs=1e-3) and not s.on_ground
    s = fly(v, pos_cmd(5.0, -2.0, -6.0), 3.0)[-1]
    assert s.pos_ned_m == pytest.approx((5.0, -2.0, -6.0), abs=0.05)
    s = v.reset((1.0, 1.0, 0.0), 0.0)
    assert s.on_ground and s.pos_ned_m[:2] == pytest.approx((1.0, 1.0), abs=0.01)


_finite = st.floats(-30.0, 30.0)
_maybe_nan = st.one_of(_finite, st.just(math.nan))
_commands = st.one_of(
    st.builds(lambda p, y: FlightCommand(CommandKind.TRAJECTORY, pos_ned_m=p, yaw_rad=y),
              st.tuples(_finite, _finite, st.floats(-10.0, 0.0)), st.one_of(st.none(), st.floats(-4, 4))),
    st.builds(lambda vv: FlightCommand(CommandKind.TRAJECTORY, vel_ned_m_s=vv),
              st.tuples(_maybe_nan, _maybe_nan, _maybe_nan)),
    st.builds(lambda a: FlightCommand(CommandKind.TRAJECTORY, acc_ned_m_s2=a),
              st.tuples(_maybe_nan, _maybe_nan, _maybe_nan)),
    st.builds(lambda q, t: FlightCommand(CommandKind.ATTITUDE, q_wxyz=q, thrust=t),
              st.tuples(st.floats(-1, 1), st.floats(-1, 1), st.floats(-1, 1), st.floats(-1, 1)),
              st.floats(0.0, 1.0)),
    st.builds(lambda r, t: FlightCommand(CommandKind.ATTITUDE, body_rates_rad_s=r, thrust=t),
              st.tuples(st.floats(-20, 20), st.floats(-20, 20), st.floats(-20, 20)), st.floats(0.0, 1.0)),
    st.just(FlightCommand(CommandKind.LAND)),
    st.just(FlightCommand(CommandKind.IDLE)),
)


@settings(max_examples=int(os.environ.get("ASV_FUZZ_EXAMPLES", "25")), deadline=None)
@given(st.lists(st.tuples(_commands, st.floats(0.0, 0.6)), min_size=1, max_size=8))
def test_any_command_sequence_never_produces_nan(seq):
    """Whatever a client streams (including wild attitudes and body rates, into the world's walls and
    the ground), the vehicle stays finite or refuses the command; it never returns NaN."""
    v = SimVehicle(WORLD, PROFILES.by_name("transit"), start_pos_ned_m=(15.0, 0.0, -3.0))
    for cmd, seconds in seq:
        for _ in range(int(seconds / 0.05)):
            try:
                s = v.step(0.05, cmd)
            except ValueError:
                s = v.state
            assert finite_state(s)
    assert all(math.isfinite(x) for x in v.state.pos_ned_m)


@pytest.mark.parametrize("rate_hz", [200.0, 250.0, 500.0])
def test_landing_settles_on_the_gear_at_supported_rates(rate_hz):
    v = SimVehicle(None, PROFILES.by_name("transit"), rate_hz=rate_hz, start_pos_ned_m=(0.0, 0.0, -1.5))
    states = fly(v, FlightCommand(CommandKind.LAND), 5.0)
    touch = next(i for i, s in enumerate(states) if s.pos_ned_m[2] > -0.2)
    after = states[touch:]
    assert min(s.vel_ned_m_s[2] for s in after) > -0.3            # at most a small rebound
    assert states[-1].on_ground
    assert max(abs(s.pos_ned_m[2] - states[-1].pos_ned_m[2]) for s in states[-25:]) < 1e-3


def test_physics_rates_where_the_gear_bounces_are_refused():
    with pytest.raises(ValueError, match="gear contact"):
        SimVehicle(None, PROFILES.default, rate_hz=120.0)
    from asv_common.yamlio import load_yaml_text
    with pytest.raises(ConfigError, match="physics_rate_hz"):
        parse_vehicle_config(load_yaml_text("physics_rate_hz: 150\n", "v.yaml"), "v.yaml")


def test_contact_model_spring_damper_and_friction():
    from sim_autopilot.contact import ContactConfig, ContactModel
    cfg = ContactConfig(body_radius_m=0.3, stiffness_n_m=2000.0, damping_n_s_m=90.0, friction_coeff=0.5)
    cm = ContactModel(WORLD, cfg)
    far = cm.update((15.0, 0.0, -3.0), (0.0, 0.0, 0.0), 0.004)
    assert not far.in_contact and far.force_ned_n == (0.0, 0.0, 0.0)
    # 2 cm into wall_a's near face (x = 19.8), sliding east at 0.5 m/s, pressing at 0.05 m/s
    r = cm.update((19.52, 0.0, -3.0), (0.05, 0.5, 0.0), 0.004)
    assert r.in_contact and r.object_name == "wall_a" and not r.new_collision
    fn_expected = 2000.0 * 0.02 + 90.0 * 0.05
    assert r.normal_force_n == pytest.approx(fn_expected, rel=1e-3)
    fx, fy, fz = r.force_ned_n
    assert fx == pytest.approx(-fn_expected, rel=1e-3)           # pushes the vehicle back out (north -)
    assert fy == pytest.approx(-0.5 * fn_expected, rel=1e-3)     # Coulomb friction against the slide
    assert abs(fz) < 1e-6
    cm2 = ContactModel(WORLD, cfg)
    hit = cm2.update((19.505, 0.0, -3.0), (1.0, 0.0, 0.0), 0.004)
    assert hit.new_collision and hit.approach_speed_m_s == pytest.approx(1.0)


def test_body_rate_command():
    v = hovering("cont1", at=(0.0, 0.0, -6.0))
    cmd = FlightCommand(CommandKind.ATTITUDE, body_rates_rad_s=(0.0, 0.0, 0.5), thrust=v.state.thrust)
    states = fly(v, cmd, 1.5)
    assert states[-1].rates_frd_rad_s[2] == pytest.approx(0.5, abs=0.05)
    assert abs(states[-1].roll_rad) < 0.05 and abs(states[-1].pitch_rad) < 0.05


def test_drag_opposes_motion_through_the_air():
    from sim_autopilot.wind import Wind, WindConfig as WC
    still = Wind(WC())
    fx, fy, fz = still.drag_force_n((2.0, 0.0, 0.0))
    assert fx < 0 and fy == 0 and fz == 0
    windy = Wind(WC(mean_ned_m_s=(0.0, 3.0, 0.0)))
    fx, fy, fz = windy.drag_force_n((0.0, 0.0, 0.0))
    assert fy > 0 and fx == 0                   # a hovering vehicle is pushed downwind


@pytest.mark.parametrize("name,radius_m,speed_m_s,max_err_m", [("transit", 3.0, 1.0, 0.15),
                                                                ("cont1", 2.0, 0.4, 0.05)])
def test_streamed_circle_with_feed_forward_is_tracked(name, radius_m, speed_m_s, max_err_m):
    """What the companion does: stream position + velocity + acceleration (+ yaw, yaw rate) at 50 Hz."""
    v = SimVehicle(None, PROFILES.by_name(name), start_pos_ned_m=(radius_m, 0.0, -3.0))
    w = speed_m_s / radius_m
    errs = []
    for k in range(int(2 * math.pi / w / DT) + int(5.0 / DT)):
        t = k * DT
        c, s_ = math.cos(w * t), math.sin(w * t)
        pos = (radius_m * c, radius_m * s_, -3.0)
        vel = (-speed_m_s * s_, speed_m_s * c, 0.0)
        acc = (-speed_m_s * w * c, -speed_m_s * w * s_, 0.0)
        st_ = v.step(DT, FlightCommand(CommandKind.TRAJECTORY, pos_ned_m=pos, vel_ned_m_s=vel, acc_ned_m_s2=acc,
                                       yaw_rad=math.atan2(vel[1], vel[0]), yaw_rate_rad_s=w))
        if t > 5.0:      # after the start-up transient (the circle starts at full speed from rest)
            errs.append(math.dist(st_.pos_ned_m, pos))
    assert max(errs) < max_err_m


def test_a_non_finite_physics_state_is_never_returned():
    """The guard behind 'never NaN': JSBSim cannot be driven to NaN on purpose through our inputs
    (they are sanitized), so one physics step is replaced by one that returns NaN."""
    v = hovering("cont1", at=(2.0, 1.0, -4.0))
    real_step = v.dyn.step
    calls = {"n": 0}

    def poisoned(throttles, force, *moment):
        s = real_step(throttles, force, *moment)
        calls["n"] += 1
        if calls["n"] == 3:
            return type(s)(s.time_s, (math.nan,) * 3, s.vel_ned_m_s, s.q_wxyz, s.rates_frd_rad_s, s.roll_rad,
                           s.pitch_rad, s.yaw_rad, s.rotor_thrust_n, s.weight_on_wheels, s.height_agl_m)
        return s

    v.dyn.step = poisoned
    states = fly(v, pos_cmd(2.0, 1.0, -4.0), 2.0)
    assert all(finite_state(s) for s in states)
    assert len(v.faults) == 1 and "non-finite" in v.faults[0]
    assert states[-1].pos_ned_m == pytest.approx((2.0, 1.0, -4.0), abs=0.1)
    assert states[-1].time_s > states[0].time_s


def test_docking_push_with_commanded_acceleration_gives_that_force():
    """Dock / Manipulate: touch the wall gently, then press along the normal with an acceleration
    set-point; the contact force is mass x acceleration (bounded by the profile's acceleration)."""
    v = hovering("cont3", at=(19.3, 0.0, -3.0), world=WORLD)
    fly(v, pos_cmd(19.49, 0.0, -3.0), 4.0)
    push = FlightCommand(CommandKind.TRAJECTORY, pos_ned_m=(math.nan, 0.0, -3.0),
                         acc_ned_m_s2=(0.4, math.nan, math.nan))
    # the probe's tip sits above the CG line: its pitch moment makes the attitude settle in ~10 s
    s = fly(v, push, 12.0)[-1]
    assert s.in_contact and s.collisions == 0
    assert s.contact_force_n == pytest.approx(F450_AIRFRAME.mass_kg * 0.4, rel=0.15)
    assert abs(s.pos_ned_m[1]) < 0.05 and abs(s.pos_ned_m[2] + 3.0) < 0.05
    strong = FlightCommand(CommandKind.TRAJECTORY, pos_ned_m=(math.nan, 0.0, -3.0),
                           acc_ned_m_s2=(5.0, math.nan, math.nan))
    s = fly(v, strong, 8.0)[-1]
    cont3_acc = PROFILES.by_name("cont3").max_acc_m_s2[0]
    assert s.contact_force_n == pytest.approx(F450_AIRFRAME.mass_kg * cont3_acc, rel=0.15)


def test_wall_sliding_keeps_contact_against_friction():
    """Slide along wall_a while pressing on it: contact all the way, no collision, friction felt
    (the vehicle rolls into the slide to overcome it) and progress along the wall."""
    v = hovering("cont3", at=(19.3, 0.0, -3.0), world=WORLD)
    fly(v, pos_cmd(19.49, 0.0, -3.0), 4.0)
    slide = FlightCommand(CommandKind.TRAJECTORY, pos_ned_m=(math.nan, math.nan, -3.0),
                          vel_ned_m_s=(math.nan, 0.1, math.nan), acc_ned_m_s2=(0.4, math.nan, math.nan))
    states = fly(v, slide, 10.0)
    assert all(s.in_contact for s in states[25:]) and states[-1].collisions == 0
    assert states[-1].pos_ned_m[1] > 0.3
    assert 0.05 < states[-1].vel_ned_m_s[1] <= 0.12
    assert states[-1].roll_rad > math.radians(0.5)        # leaning into the slide against friction


def test_sim_time_follows_the_sum_of_steps():
    """dt that is not a multiple of the physics step: the remainder carries over, time never drifts."""
    v = SimVehicle(None, PROFILES.default)
    t0 = v.state.time_s
    total = 0.0
    for dt in [0.003, 0.0071, 0.02, 0.0005, 0.05] * 40:
        v.step(dt, FlightCommand(CommandKind.IDLE))
        total += dt
        assert total - v.dt_phys_s - 1e-9 <= v.state.time_s - t0 <= total + 1e-9
