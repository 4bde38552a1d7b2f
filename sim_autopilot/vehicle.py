"""The simulated vehicle: JSBSim dynamics + cascaded controllers + contact + battery + wind.

What it is for: the one object the MAVLink server (sim_autopilot/mavlink_server.py) steps.  It is the
"low level" of the seed (AIRobots, "Integrated Planning and Execution for an Aerial Service Vehicle"):
controllers selected by profile (Control Manager table), free-flight and contact operative modes.

Consumes: ``FlightCommand`` each step (sim_autopilot/types.py), a ``World`` (mapper/world.py) for
contact, a ``ControllerProfile``, ``configs/vehicle.yaml`` (``load_vehicle_config``).
Produces: ``VehicleState`` (ground truth, local NED metres, body FRD).

Contract (docs/contracts.md): ``SimVehicle(world, profile, *, rate_hz=..., wind=..., seed=0)``,
``step(dt_s, cmd) -> VehicleState``, ``state``, ``set_profile(profile)`` (bumpless), ``set_limits(...)``
(PX4 parameters), ``reset(pos_ned_m, yaw_rad)``.

Command semantics (PX4-like):
  IDLE        motors at idle; on the ground the vehicle rests on its gear; controllers reset.
  TRAJECTORY  position / velocity / acceleration set-points (NaN per axis = not controlled), shaped by
              the profile's jerk-limited limits; on the ground it stays idle until the set-point asks
              it to climb (take-off: vertical first, horizontal once off the gear).  A position given
              with a velocity is a moving target, carried on between set-points (at most 0.5 s).
  ATTITUDE    attitude quaternion (or body rates) + normalized collective thrust 0..1 (PX4 sense:
              the throttle all four rotors would share; hover is about 0.41 here).
  LAND        hold the horizontal position where LAND began, descend at ``land_speed_m_s`` (PX4
              MPC_LAND_SPEED 0.7 m/s), detect touch-down, then motors idle and ``on_ground``.
Invalid commands (non-finite numbers other than PX4's per-axis NaN, thrust outside 0..1, a zero
quaternion, a TRAJECTORY with nothing to track) raise ``ValueError`` before anything changes.
A non-finite physics state is never returned: the dynamics restart at the last good pose, at rest,
and the event is recorded in ``faults``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Mapping

import numpy as np

from asv_common.profiles import ControllerProfile, params_to_profile
from asv_common.resources import config_path
from asv_common.yamlio import Fields, load_yaml
from sim_autopilot.battery import Battery, BatteryConfig
from sim_autopilot.contact import ContactConfig, ContactModel
from sim_autopilot.control import (AttitudeControl, ControlLimits, Mixer, MotorOutput, PositionControl,
                                   PositionGains, RateControl, Reference, SetpointShaper)
from sim_autopilot.dynamics import F450_AIRFRAME, BodyState, JsbsimQuad
from sim_autopilot.faults import NO_FAULTS, FaultEffects
from sim_autopilot.probe import ForceSensorConfig, ForceTorqueSensor, ProbeConfig, ProbeContact, ProbeModel
from sim_autopilot.types import CommandKind, FlightCommand, VehicleState
from sim_autopilot.wind import Wind, WindConfig

MAX_EXTRAPOLATION_S = 0.5     # how far a held moving set-point is carried on (see _control)


@dataclass(frozen=True, slots=True)
class VehicleConfig:
    """configs/vehicle.yaml."""

    physics_rate_hz: float = 250.0
    land_speed_m_s: float = 0.7
    ground_impact_speed_m_s: float = 2.0
    contact: ContactConfig = field(default_factory=ContactConfig)
    battery: BatteryConfig = field(default_factory=BatteryConfig)
    wind: WindConfig = field(default_factory=WindConfig)
    probe: ProbeConfig = field(default_factory=ProbeConfig)
    force_sensor: ForceSensorConfig = field(default_factory=ForceSensorConfig)


def parse_vehicle_config(data, source: str = "<vehicle>") -> VehicleConfig:
    f = Fields(data, source)
    rate = f.float("physics_rate_hz", 250.0, min=200.0, max=2000.0)
    land = f.float("land_speed_m_s", 0.7, min=0.1, max=3.0)
    impact = f.float("ground_impact_speed_m_s", 2.0, min=0.1, max=20.0)
    c = f.sub("contact", {})
    contact = ContactConfig(
        body_radius_m=c.float("body_radius_m", 0.3, min=0.05, max=2.0),
        stiffness_n_m=c.float("stiffness_n_m", 2000.0, min=1.0, max=1e5),
        damping_n_s_m=c.float("damping_n_s_m", 90.0, min=0.0, max=1e4),
        friction_coeff=c.float("friction_coeff", 0.5, min=0.0, max=2.0),
        collision_speed_m_s=c.float("collision_speed_m_s", 0.35, min=0.0, max=20.0),
        collision_rearm_s=c.float("collision_rearm_s", 1.0, min=0.0, max=60.0))
    c.done()
    b = f.sub("battery", {})
    battery = BatteryConfig(
        cells=b.int("cells", 4, min=1, max=14),
        capacity_mah=b.float("capacity_mah", 5000.0, min=100.0, max=1e6),
        internal_resistance_ohm=b.float("internal_resistance_ohm", 0.03, min=0.0, max=5.0),
        avionics_current_a=b.float("avionics_current_a", 0.6, min=0.0, max=50.0),
        initial_remaining=b.float("initial_remaining", 1.0, min=0.0, max=1.0))
    b.done()
    w = f.sub("wind", {})
    wind = WindConfig(
        mean_ned_m_s=w.vec("mean_ned_m_s", 3, (0.0, 0.0, 0.0)),
        gust_std_m_s=w.float("gust_std_m_s", 0.0, min=0.0, max=20.0),
        gust_tau_s=w.float("gust_tau_s", 2.0, min=0.01, exclusive_min=True),
        drag_area_m2=w.float("drag_area_m2", 0.06, min=0.0, max=10.0),
        drag_linear_n_s_m=w.float("drag_linear_n_s_m", 0.15, min=0.0, max=100.0))
    w.done()
    p = f.sub("probe", {})
    d = ProbeConfig()
    probe = ProbeConfig(
        enabled=p.bool("enabled", True),
        tip_offset_frd_m=p.vec("tip_offset_frd_m", 3, d.tip_offset_frd_m),
        base_offset_frd_m=p.vec("base_offset_frd_m", 3, d.base_offset_frd_m),
        tip_radius_m=p.float("tip_radius_m", d.tip_radius_m, min=0.001, max=0.5),
        stiffness_n_m=p.float("stiffness_n_m", d.stiffness_n_m, min=1.0, max=1e5),
        damping_n_s_m=p.float("damping_n_s_m", d.damping_n_s_m, min=0.0, max=1e4),
        friction_coeff=p.float("friction_coeff", d.friction_coeff, min=0.0, max=2.0),
        collision_speed_m_s=p.float("collision_speed_m_s", d.collision_speed_m_s, min=0.0, max=20.0),
        **_wheels(p))
    p.done()
    s = f.sub("force_sensor", {})
    ds = ForceSensorConfig()
    sensor = ForceSensorConfig(
        rate_hz=s.float("rate_hz", ds.rate_hz, min=1.0, max=2000.0),
        force_noise_std_n=s.float("force_noise_std_n", ds.force_noise_std_n, min=0.0, max=100.0),
        torque_noise_std_n_m=s.float("torque_noise_std_n_m", ds.torque_noise_std_n_m, min=0.0, max=100.0),
        force_bias_n=s.vec("force_bias_n", 3, ds.force_bias_n),
        torque_bias_n_m=s.vec("torque_bias_n_m", 3, ds.torque_bias_n_m))
    s.done()
    f.done()
    return VehicleConfig(rate, land, impact, contact, battery, wind, probe, sensor)


def _wheels(p: Fields) -> dict:
    """``probe.wheels`` (optional): the tip as a foot of two wheels (see ``ProbeConfig``)."""
    if not p.has("wheels") or p.raw("wheels") is None:
        return {}
    w = p.sub("wheels")
    axle = w.vec("axle_frd", 3, (0.0, 0.0, 1.0))
    if math.hypot(*axle) < 1e-6:
        raise w.error("axle_frd", "must not be the zero vector")
    out = {"wheel_axle_frd": tuple(axle),
           "wheel_track_m": w.float("track_m", 0.16, min=0.0, max=1.0),
           "rolling_friction_coeff": w.float("rolling_friction_coeff", 0.03, min=0.0, max=2.0)}
    w.done()
    return out


def load_vehicle_config(path: str | Path | None = None) -> VehicleConfig:
    """Load and validate a vehicle config (the shipped configs/vehicle.yaml when ``path`` is None);
    ``ConfigError`` names the file, line and field."""
    path = config_path("vehicle.yaml") if path is None else path
    return parse_vehicle_config(load_yaml(path), str(path))


def _finite_opt(name: str, v) -> None:
    if v is not None and (isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v)):
        raise ValueError(f"FlightCommand.{name} must be a finite number or None, got {v!r}")


def _vec_opt(name: str, v, n: int, allow_nan: bool) -> None:
    if v is None:
        return
    if not isinstance(v, (tuple, list)) or len(v) != n:
        raise ValueError(f"FlightCommand.{name} must be {n} numbers or None, got {v!r}")
    for x in v:
        if isinstance(x, bool) or not isinstance(x, (int, float)):
            raise ValueError(f"FlightCommand.{name} must hold numbers, got {v!r}")
        if math.isinf(x) or (math.isnan(x) and not allow_nan):
            raise ValueError(f"FlightCommand.{name} holds a non-finite value: {v!r}")


def validate_command(cmd: FlightCommand) -> None:
    """Raise ``ValueError`` (with the field) for any command the vehicle must not act on."""
    if not isinstance(cmd, FlightCommand):
        raise ValueError(f"expected a FlightCommand, got {type(cmd).__name__}")
    if not isinstance(cmd.kind, CommandKind):
        raise ValueError(f"FlightCommand.kind must be a CommandKind, got {cmd.kind!r}")
    _vec_opt("pos_ned_m", cmd.pos_ned_m, 3, True)
    _vec_opt("vel_ned_m_s", cmd.vel_ned_m_s, 3, True)
    _vec_opt("acc_ned_m_s2", cmd.acc_ned_m_s2, 3, True)
    for name in ("yaw_rad", "yaw_rate_rad_s"):
        v = getattr(cmd, name)
        if v is not None and (isinstance(v, bool) or not isinstance(v, (int, float)) or math.isinf(v)):
            raise ValueError(f"FlightCommand.{name} must be a number (NaN = not controlled), got {v!r}")
    _vec_opt("q_wxyz", cmd.q_wxyz, 4, False)
    _vec_opt("body_rates_rad_s", cmd.body_rates_rad_s, 3, False)
    _finite_opt("thrust", cmd.thrust)
    if cmd.kind is CommandKind.TRAJECTORY:
        vals = [x for v in (cmd.pos_ned_m, cmd.vel_ned_m_s, cmd.acc_ned_m_s2) if v is not None for x in v]
        if not any(math.isfinite(x) for x in vals):
            raise ValueError("TRAJECTORY command has no finite position, velocity or acceleration")
    if cmd.kind is CommandKind.ATTITUDE:
        if cmd.thrust is None or not (0.0 <= cmd.thrust <= 1.0):
            raise ValueError(f"ATTITUDE command needs thrust within 0..1, got {cmd.thrust!r}")
        if cmd.q_wxyz is None and cmd.body_rates_rad_s is None:
            raise ValueError("ATTITUDE command needs q_wxyz or body_rates_rad_s")
        if cmd.q_wxyz is not None and math.sqrt(sum(x * x for x in cmd.q_wxyz)) < 1e-6:
            raise ValueError(f"ATTITUDE command has a zero quaternion {cmd.q_wxyz!r}")


class SimVehicle:
    """The simulated quadrotor; ``step(dt_s, cmd)`` advances physics by dt_s (substeps inside)."""

    def __init__(self, world, profile: ControllerProfile, *, rate_hz: float | None = None,
                 wind: WindConfig | None = None, seed: int = 0, config: VehicleConfig | None = None,
                 start_pos_ned_m=(0.0, 0.0, 0.0), start_yaw_rad: float = 0.0):
        self.config = config or VehicleConfig()
        self.rate_hz = float(rate_hz if rate_hz is not None else self.config.physics_rate_hz)
        self.world = world
        self.profile = profile
        self.af = F450_AIRFRAME
        lat, lon = 47.397742, 8.545594
        if world is not None and getattr(world, "origin", None) is not None:
            lat, lon = world.origin.lat_deg, world.origin.lon_deg
        self.dyn = JsbsimQuad(self.rate_hz, lat_deg=lat, lon_deg=lon)
        self.dt_phys_s = self.dyn.dt_s
        self.rng = np.random.default_rng(seed)
        self.wind = Wind(wind if wind is not None else self.config.wind, self.rng)
        self.battery = Battery(self.config.battery)
        self.contact = ContactModel(world, self.config.contact)
        self.probe = ProbeModel(world, self.config.probe)
        self.force_sensor = ForceTorqueSensor(self.config.force_sensor, np.random.default_rng(seed + 7919))
        self.wrench_samples: list = []      # F/T readings not yet taken (take_wrench_samples)
        self.probe_contact: ProbeContact = self.probe.last
        self.shaper = SetpointShaper(ControlLimits.from_profile(profile), self.dt_phys_s)
        self.pos_ctl = PositionControl(self.af)
        self.att_ctl = AttitudeControl()
        self.rate_ctl = RateControl(self.af)
        self.mixer = Mixer(self.af)
        self.collisions = 0
        self.touches = 0                 # body contacts at any speed (the probe tip's contacts are not touches)
        self.last_touch: tuple[str, float] = ("", 0.0)   # (object, approach speed m/s) of the latest touch
        # the world's script clock (scripted objects: asv_common/world.py) starts at the first flight command
        self._script_t0_s: float | None = None
        self._since_collision_s = math.inf
        self.faults: list[str] = []
        self.last_reference: Reference | None = None
        self._time_acc_s = 0.0
        self._cmd_age_s = 0.0               # time since the current command arrived
        self._last_cmd: FlightCommand | None = None
        self._motor = self.mixer.idle()
        self._acc = (0.0, 0.0, 0.0)
        self._last_vel = (0.0, 0.0, 0.0)
        self._mode: CommandKind = CommandKind.IDLE
        self._land_hold_ne: tuple[float, float] | None = None
        self._landed_s = 0.0
        self._landed = True
        self._contact_force = 0.0
        self._in_contact = False
        self._was_wow = True
        self._last_good: BodyState | None = None
        self.fault_effects: FaultEffects = NO_FAULTS
        self._est_sigma_m, self._est_tau_s = 0.0, 0.5
        self._est_err: tuple[float, float, float] = (0.0, 0.0, 0.0)
        self._est_rng = np.random.default_rng(seed + 104729)
        self.reset(start_pos_ned_m, start_yaw_rad)

    # -- public API -----------------------------------------------------------------------------

    @property
    def state(self) -> VehicleState:
        return self._state

    @property
    def limits(self) -> ControlLimits:
        return self.shaper.limits

    @property
    def hover_thrust(self) -> float:
        """Normalized collective that holds this airframe in hover (PX4's MPC_THR_HOVER)."""
        return self.af.thrust_n_to_collective(self.af.mass_kg * 9.80665)

    def set_profile(self, profile: ControllerProfile) -> None:
        """Switch controller profile in flight: integrators kept, limits slewed (bumpless)."""
        self.profile = profile
        self.shaper.set_limits(ControlLimits.from_profile(profile))

    def set_estimator_noise(self, sigma_m: float, tau_s: float = 0.5) -> None:
        """A position estimate that wanders from the truth, as an estimator fusing a noisy GNSS does (PX4 SIH:
        0.2-0.4 m p95 from the truth, docs/px4.md): per axis a Gauss-Markov process of stationary standard
        deviation ``sigma_m`` and correlation time ``tau_s``.  The controllers fly the estimate and the state
        says how far it is off (``VehicleState.est_error_ned_m``); 0 (the default) = a perfect estimate."""
        if not (math.isfinite(sigma_m) and sigma_m >= 0 and math.isfinite(tau_s) and tau_s > 0):
            raise ValueError(f"estimator noise needs sigma_m >= 0 and tau_s > 0, got {sigma_m!r}, {tau_s!r}")
        self._est_sigma_m, self._est_tau_s = float(sigma_m), float(tau_s)
        if sigma_m == 0:
            self._est_err = (0.0, 0.0, 0.0)

    def set_gains(self, gains: PositionGains) -> None:
        """PX4's position / velocity loop gains (MPC_XY_P, MPC_XY_VEL_*_ACC, ...), from the next step on."""
        self.pos_ctl.g = gains

    def set_limits(self, limits: Mapping[str, float] | ControllerProfile) -> None:
        """Override the active limits from PX4 parameters (MPC_XY_VEL_MAX, ...) or a profile."""
        if isinstance(limits, ControllerProfile):
            prof = limits
        else:
            prof = params_to_profile(dict(limits), self.profile)
        self.set_profile(prof)

    def reset(self, pos_ned_m=(0.0, 0.0, 0.0), yaw_rad: float = 0.0) -> VehicleState:
        """Put the vehicle at rest at a pose (down >= -0.2 m: on the ground)."""
        body = self.dyn.reset(pos_ned_m, yaw_rad)
        if not body.weight_on_wheels:
            body = self.dyn.spin_up(self.af.thrust_n_to_collective(self.af.mass_kg * 9.80665))
        self._last_good = body
        self.shaper.deactivate()
        self.pos_ctl.reset_integrators()
        self.rate_ctl.reset_integrators()
        self.contact.reset()
        self.probe.reset()
        self.force_sensor.reset()
        self.wrench_samples = []
        self._motor = self.mixer.idle()
        self._acc = (0.0, 0.0, 0.0)
        self._last_vel = body.vel_ned_m_s
        self._landed = body.weight_on_wheels
        self._was_wow = body.weight_on_wheels
        self._mode = CommandKind.IDLE
        self._time_acc_s = 0.0
        self._state = self._make_state(body)
        return self._state

    def apply_faults(self, effects: FaultEffects, set_remaining: float | None = None) -> None:
        """Vehicle faults now in force (sim_autopilot/faults.py): a weak rotor (its throttle scaled), a
        gust (added to the wind), a voltage sag; ``set_remaining`` sets the pack's charge (battery_low)."""
        self.fault_effects = effects
        self.wind.extra_ned_m_s = effects.gust_ned_m_s
        if set_remaining is not None:
            self.battery.remaining = min(max(float(set_remaining), 0.0), 1.0)
            self.battery.consumed_mah = (1.0 - self.battery.remaining) * self.battery.cfg.capacity_mah

    def take_wrench_samples(self) -> list:
        """The force/torque sensor's readings since the last call (``asv_common.wrench.WrenchSample``)."""
        out, self.wrench_samples = self.wrench_samples, []
        return out

    def step(self, dt_s: float, cmd: FlightCommand) -> VehicleState:
        """Advance by dt_s (whole physics steps; a remainder carries to the next call)."""
        if isinstance(dt_s, bool) or not isinstance(dt_s, (int, float)) or not math.isfinite(dt_s) \
                or dt_s < 0 or dt_s > 10.0:
            raise ValueError(f"dt_s must be a finite number within 0..10 s, got {dt_s!r}")
        validate_command(cmd)
        if self._script_t0_s is None and cmd.kind is not CommandKind.IDLE:
            self._script_t0_s = self.dyn.state.time_s
        if cmd is not self._last_cmd and cmd != self._last_cmd:
            self._last_cmd = cmd
            self._cmd_age_s = 0.0
        self._time_acc_s += dt_s
        n = int(self._time_acc_s / self.dt_phys_s + 1e-9)
        self._time_acc_s -= n * self.dt_phys_s
        for _ in range(n):
            self._physics_step(cmd)
            self._cmd_age_s += self.dt_phys_s
        return self._state

    # -- one physics step -----------------------------------------------------------------------

    def _physics_step(self, cmd: FlightCommand) -> None:
        dt = self.dt_phys_s
        body = self.dyn.state
        self._update_mode(cmd, body)
        if self._est_sigma_m > 0:
            a = math.exp(-dt / self._est_tau_s)
            k = self._est_sigma_m * math.sqrt(1.0 - a * a)
            w = self._est_rng.standard_normal(3)
            self._est_err = tuple(a * e + k * float(n) for e, n in zip(self._est_err, w))
            e = self._est_err
            p = body.pos_ned_m
            motor = self._control(cmd, replace(body, pos_ned_m=(p[0] + e[0], p[1] + e[1], p[2] + e[2])))
        else:
            motor = self._control(cmd, body)
        self._motor = motor
        self.wind.step(dt)
        drag = self.wind.drag_force_n(body.vel_ned_m_s) if not body.weight_on_wheels else (0.0, 0.0, 0.0)
        t_w = self.script_time_s(body.time_s)
        c = self.contact.update(body.pos_ned_m, body.vel_ned_m_s, dt, t_w)
        pc = self.probe.update(body.pos_ned_m, body.vel_ned_m_s, body.q_wxyz, body.rates_frd_rad_s, t_w)
        self.probe_contact = pc
        # one crash is one collision, whichever part (probe tip, then the guards) touched first: a new
        # fast contact counts only after collision_rearm_s without any contact
        if (c.new_collision or pc.new_collision) and self._since_collision_s >= self.config.contact.collision_rearm_s:
            self.collisions += 1
        self._since_collision_s = 0.0 if (c.in_contact or pc.in_contact) else self._since_collision_s + dt
        if c.new_touch:
            self.touches += 1
            self.last_touch = (c.object_name, c.approach_speed_m_s)
        if self.force_sensor.due(body.time_s):
            f_s, t_s = self.probe.sensor_wrench(pc, body.q_wxyz)
            sample = self.force_sensor.sample(body.time_s, f_s, t_s)
            self.wrench_samples.append(sample)
            if len(self.wrench_samples) > 10000:      # nobody takes them: keep the newest
                del self.wrench_samples[:5000]
        self._in_contact = c.in_contact or pc.in_contact
        self._contact_force = c.normal_force_n + pc.normal_force_n
        force = tuple(drag[i] + c.force_ned_n[i] + pc.force_ned_n[i] for i in range(3))
        throttles = motor.throttles
        mf = self.fault_effects.motor_factors
        if mf != (1.0, 1.0, 1.0, 1.0):
            throttles = tuple(u * k for u, k in zip(throttles, mf))
        new = self.dyn.step(throttles, force, pc.torque_frd_n_m)
        if not new.finite():
            self._recover(new)
            new = self.dyn.state
        # ground impact
        if new.weight_on_wheels and not self._was_wow and body.vel_ned_m_s[2] > self.config.ground_impact_speed_m_s:
            self.collisions += 1
        self._was_wow = new.weight_on_wheels
        self.battery.step(dt, new.rotor_thrust_n)
        v0, v1 = self._last_vel, new.vel_ned_m_s
        a_raw = tuple((v1[i] - v0[i]) / dt for i in range(3))
        k = 0.2
        self._acc = tuple(self._acc[i] + k * (a_raw[i] - self._acc[i]) for i in range(3))
        self._last_vel = v1
        self._last_good = new
        self._state = self._make_state(new)

    def _recover(self, bad: BodyState) -> None:
        good = self._last_good
        self.faults.append(f"t={bad.time_s:.3f}s: non-finite dynamics state; restarted at rest at "
                           f"{tuple(round(x, 2) for x in good.pos_ned_m)}")
        body = self.dyn.reset(good.pos_ned_m, good.yaw_rad, time_s=good.time_s)
        if not body.weight_on_wheels:
            self.dyn.spin_up(self.hover_thrust)
        self.shaper.deactivate()
        self.pos_ctl.reset_integrators()
        self.rate_ctl.reset_integrators()

    def _update_mode(self, cmd: FlightCommand, body: BodyState) -> None:
        kind = cmd.kind
        if kind is not self._mode:
            if kind is CommandKind.LAND:
                self._land_hold_ne = (body.pos_ned_m[0], body.pos_ned_m[1])
            if kind in (CommandKind.TRAJECTORY, CommandKind.LAND) and self._mode not in (
                    CommandKind.TRAJECTORY, CommandKind.LAND):
                self.shaper.deactivate()
            if kind is CommandKind.ATTITUDE:
                self.shaper.deactivate()
            self._mode = kind
        # landed detector: weight on wheels and nearly still for 0.3 s
        still = abs(body.vel_ned_m_s[2]) < 0.3 and math.hypot(*body.vel_ned_m_s[:2]) < 0.5
        if body.weight_on_wheels and still:
            self._landed_s += self.dt_phys_s
        else:
            self._landed_s = 0.0
        if self._landed_s >= 0.3:
            self._landed = True
        elif not body.weight_on_wheels:
            self._landed = False

    def _ground_idle(self, body: BodyState) -> MotorOutput:
        self.shaper.deactivate()
        self.pos_ctl.reset_integrators()
        self.rate_ctl.reset_integrators()
        return self.mixer.idle()

    def _control(self, cmd: FlightCommand, body: BodyState) -> MotorOutput:
        dt = self.dt_phys_s
        kind = cmd.kind
        if kind is CommandKind.IDLE:
            return self._ground_idle(body)
        if kind is CommandKind.ATTITUDE:
            thrust_n = self.af.collective_to_thrust_n(cmd.thrust)
            if body.weight_on_wheels and thrust_n < 0.8 * self.af.mass_kg * 9.80665:
                return self._ground_idle(body)
            if cmd.q_wxyz is not None:
                yaw_ff = cmd.yaw_rate_rad_s if cmd.yaw_rate_rad_s is not None and math.isfinite(
                    cmd.yaw_rate_rad_s) else 0.0
                rates_sp = self.att_ctl.update(body.q_wxyz, tuple(cmd.q_wxyz), yaw_ff)
            else:
                rates_sp = tuple(cmd.body_rates_rad_s)
            return self._rates_to_motors(dt, rates_sp, body, thrust_n)
        # TRAJECTORY or LAND
        pos_sp, vel_sp, acc_sp = cmd.pos_ned_m, cmd.vel_ned_m_s, cmd.acc_ned_m_s2
        if kind is CommandKind.TRAJECTORY and pos_sp is not None and vel_sp is not None:
            # a position set-point with a velocity is a moving target: between set-points (a client
            # streams at 10-50 Hz) move its position on with its velocity, for at most
            # MAX_EXTRAPOLATION_S, so the shaper never chases a target that stands still.  The velocity
            # set-point is not moved on with the acceleration (nor the position): the acceleration may be
            # a force feed-forward, not the target's motion (a contact controller pushing on a wall, 3.6
            # m/s^2 for 5 N), and extrapolating it fed the velocity loop 0.03 m/s into the wall on average,
            # winding its integrator up over a long contact; PX4 itself extrapolates neither
            t = min(self._cmd_age_s, MAX_EXTRAPOLATION_S)
            if t > 0.0:
                pos_sp = tuple(pos_sp[i] + vel_sp[i] * t
                               if math.isfinite(pos_sp[i]) and math.isfinite(vel_sp[i]) else pos_sp[i]
                               for i in range(3))
        yaw_sp, yaw_rate_sp = cmd.yaw_rad, cmd.yaw_rate_rad_s
        extra_vz = 0.0
        if kind is CommandKind.LAND:
            if self._landed:
                return self._ground_idle(body)
            hold = self._land_hold_ne or (body.pos_ned_m[0], body.pos_ned_m[1])
            pos_sp = (hold[0], hold[1], math.nan)
            vel_sp = (0.0, 0.0, self.config.land_speed_m_s)
            acc_sp = None
            yaw_sp, yaw_rate_sp = None, None
            extra_vz = self.config.land_speed_m_s
        if self._landed or body.weight_on_wheels:
            if not self._wants_climb(pos_sp, vel_sp, acc_sp, body):
                return self._ground_idle(body)
            if kind is CommandKind.TRAJECTORY:
                # take-off (PX4's spool-up / take-off state): climb straight up first; horizontal
                # set-points apply once the gear is off the ground (no tipping on the skids)
                z = pos_sp[2] if pos_sp is not None else math.nan
                vz = vel_sp[2] if vel_sp is not None else math.nan
                az = acc_sp[2] if acc_sp is not None else math.nan
                pos_sp = (body.pos_ned_m[0], body.pos_ned_m[1], z)
                vel_sp = (0.0, 0.0, vz)
                acc_sp = (math.nan, math.nan, az)
                yaw_sp, yaw_rate_sp = None, None
                self.pos_ctl.vel_int[0] = self.pos_ctl.vel_int[1] = 0.0
        if not self.shaper.active:
            self.shaper.reset(body.pos_ned_m, body.vel_ned_m_s, self._acc, body.yaw_rad,
                              body.rates_frd_rad_s[2])
        # LAND: the land speed overrides the profile's vertical speed limit
        ref = self.shaper.update(pos_sp, vel_sp, acc_sp, yaw_sp, yaw_rate_sp, min_vel_limit_z_m_s=extra_vz)
        if (kind is CommandKind.TRAJECTORY and pos_sp is not None and vel_sp is not None
                and all(math.isfinite(pos_sp[i]) and math.isfinite(vel_sp[i]) for i in range(3))
                and not (self._landed or body.weight_on_wheels)):
            # a complete trajectory point (PX4 offboard with position + velocity): the client already
            # made it smooth, so it is tracked as given, as PX4 does; re-shaping it would only add lag.
            # Velocity and acceleration are bounded by the active limits; yaw stays shaped.
            ref = self._direct_reference(pos_sp, vel_sp, acc_sp, ref)
        self.last_reference = ref
        pos_c = tuple(pos_sp is not None and math.isfinite(pos_sp[i]) for i in range(3))
        vel_c = tuple(pos_c[i] or (vel_sp is not None and math.isfinite(vel_sp[i])) for i in range(3))
        # acceleration-only axes: no velocity loop
        vel_c = tuple(vel_c[i] or not (acc_sp is not None and math.isfinite(acc_sp[i])) for i in range(3))
        att = self.pos_ctl.update(dt, ref, body.pos_ned_m, body.vel_ned_m_s, self._acc, self.shaper.limits,
                                  pos_controlled=pos_c, vel_controlled=vel_c, extra_vel_limit_z_m_s=extra_vz)
        rates_sp = self.att_ctl.update(body.q_wxyz, att.q_wxyz, att.yaw_rate_ff_rad_s)
        return self._rates_to_motors(dt, rates_sp, body, att.thrust_n)

    def _direct_reference(self, pos_sp, vel_sp, acc_sp, shaped: Reference) -> Reference:
        lim = self.shaper.limits
        vel = [min(max(vel_sp[i], -lim.max_vel_m_s[i]), lim.max_vel_m_s[i]) for i in range(3)]
        vxy = math.hypot(vel[0], vel[1])
        if vxy > lim.max_vel_m_s[0] > 0.0:   # horizontal speed is a norm limit (MPC_XY_VEL_MAX)
            vel[0] *= lim.max_vel_m_s[0] / vxy
            vel[1] *= lim.max_vel_m_s[0] / vxy
        acc = [0.0, 0.0, 0.0]
        if acc_sp is not None:
            # as PX4's offboard position control: the acceleration feed-forward is not bounded by
            # MPC_ACC_HOR (that limits PX4's own trajectory generator); horizontally only the tilt limit
            # bounds it (a contact controller pushing on a wall feeds its force this way), vertically the
            # profile's limit stays
            acc = [acc_sp[i] if math.isfinite(acc_sp[i]) else 0.0 for i in range(3)]
            a_hor = 9.80665 * math.tan(self.pos_ctl.g.tilt_max_rad)
            h = math.hypot(acc[0], acc[1])
            if h > a_hor:
                acc[0] *= a_hor / h
                acc[1] *= a_hor / h
            acc[2] = min(max(acc[2], -lim.max_acc_m_s2[2]), lim.max_acc_m_s2[2])
        pos = tuple(float(v) for v in pos_sp)
        self.shaper.follow(pos, vel, acc)
        return Reference(pos, tuple(vel), tuple(acc), shaped.yaw_rad, shaped.yaw_rate_rad_s)

    def _wants_climb(self, pos_sp, vel_sp, acc_sp, body: BodyState) -> bool:
        z = body.pos_ned_m[2]
        if pos_sp is not None and math.isfinite(pos_sp[2]):
            return pos_sp[2] < z - 0.1
        if vel_sp is not None and math.isfinite(vel_sp[2]):
            return vel_sp[2] < -0.05
        if acc_sp is not None and math.isfinite(acc_sp[2]):
            return acc_sp[2] < -0.1
        return False

    def _rates_to_motors(self, dt: float, rates_sp, body: BodyState, thrust_n: float) -> MotorOutput:
        torque = self.rate_ctl.update(dt, rates_sp, body.rates_frd_rad_s, saturated=self._motor.saturated)
        return self.mixer.mix(thrust_n, torque)

    def script_time_s(self, time_s: float) -> float:
        """The world's script clock at vehicle time ``time_s``: seconds since the first flight command (the
        take-off; 0 before it), so that a scripted surprise happens at the same point of every mission."""
        return 0.0 if self._script_t0_s is None else max(0.0, time_s - self._script_t0_s)

    def _make_state(self, b: BodyState) -> VehicleState:
        on_ground = self._landed or (b.weight_on_wheels and abs(b.vel_ned_m_s[2]) < 0.3
                                     and self._motor.collective <= self.af.idle_throttle + 1e-6)
        return VehicleState(
            time_s=b.time_s, pos_ned_m=b.pos_ned_m, vel_ned_m_s=b.vel_ned_m_s,
            acc_ned_m_s2=self._acc, q_wxyz=b.q_wxyz, rates_frd_rad_s=b.rates_frd_rad_s,
            roll_rad=b.roll_rad, pitch_rad=b.pitch_rad, yaw_rad=b.yaw_rad, on_ground=bool(on_ground),
            thrust=self._motor.collective,
            battery_voltage_v=max(0.0, self.battery.voltage_v - self.fault_effects.battery_sag_v),
            battery_current_a=self.battery.current_a, battery_remaining=self.battery.remaining,
            collisions=self.collisions, in_contact=self._in_contact, contact_force_n=self._contact_force,
            touches=self.touches, script_time_s=self.script_time_s(b.time_s),
            est_error_ned_m=self._est_err)


__all__ = ["SimVehicle", "VehicleConfig", "load_vehicle_config", "parse_vehicle_config",
           "validate_command"]
