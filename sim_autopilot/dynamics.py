"""Rigid-body dynamics of the simulated quadrotor: a thin wrapper around JSBSim.

What it is for: the one place where JSBSim's world (feet, slugs, pounds, geodetic position, its
property tree) meets ours (local NED metres, body FRD, newtons).  Everything else in sim_autopilot
sees only ``BodyState`` and SI units.

Model: ``configs/jsbsim/aircraft/asv_f450/asv_f450.xml``, a variant of the F450 bundled with the
jsbsim package (same mass 1.4 kg, inertia, rotor layout, DJI E305 motors and DJI 9450 propellers from
the package's engine directory) with no JSBSim flight-control system (our mixer writes
``fcs/throttle-cmd-norm[i]`` directly), no aero tables, and three external forces at the CG along local
North / East / Down through which drag, wind and contact forces enter, and three external moments about
the CG in body axes (the torque of a contact at the probe tip) (``external_reactions``).

Physics rate: 250 Hz by default, at least 200 Hz.  Measured (tests/test_sim_vehicle.py, and a sweep
of 100-1000 Hz): in the air the closed loop is equally good from 100 to 1000 Hz; the limit is the gear
contact.  A motors-off drop from 0.5 m onto the gear rests at 0.151 m with 1.6 cm of jitter at 100 Hz,
bounces back to 0.67 m at 120 Hz, and is still (< 1e-8 m) from 200 Hz up; a 0.7 m/s landing hops and
fails to settle below 200 Hz, settles with a 0.23 m/s rebound at 250 Hz and 0.06 m/s at 500 Hz.
Start-up on the ground: ``ic/h-agl-ft`` = 0, ``run_ic()``, then ``simulation/do_simple_trim`` = 2
(ground trim), as JSBSim's own F450 needs; in the air: initial conditions at the requested height with
zero velocity, then ``spin_up`` brings the rotors to hover thrust while a balancing force holds it.

Consumes: four throttles (0..1, rotor order of the model), an external force (N, local NED), an external
moment (N m, body FRD).
Produces: ``BodyState`` (time, position/velocity NED, attitude, body rates FRD, rotor thrusts, weight
on wheels).  Local NED origin: the point given to ``reset``; the ground is at down = 0.
"""

from __future__ import annotations

import math
import os
from dataclasses import dataclass
from pathlib import Path

import jsbsim

from asv_common.mathx import quat_from_euler, wrap_pi
from asv_common.resources import config_path
from sim_autopilot.control import Airframe

FT_M = 0.3048
LBF_N = 4.4482216152605
DEFAULT_MODEL = "asv_f450"
MIN_RATE_HZ = 200.0    # below this the gear contact bounces (see the module docstring)
MAX_RATE_HZ = 2000.0

# WGS84, for the flat-earth mapping between JSBSim's geodetic position and local NED
_A = 6378137.0
_E2 = 6.69437999014e-3

#: The F450 rotor model as the mixer sees it.  Rotor order is the JSBSim engine index: 0 front-right,
#: 1 aft-left, 2 front-left, 3 aft-right (body FRD x forward, y right).  The thrust curve is the static
#: thrust measured from this very model at 250 Hz (``measure_thrust_curve``; a test checks it still
#: matches); yaw sense: +1 rotors (engines 0, 1) yaw the vehicle nose-right when they speed up.
F450_AIRFRAME = Airframe(
    mass_kg=1.4,
    inertia_kg_m2=(0.0190, 0.0190, 0.0252),
    rotor_xy_m=((0.1651, 0.1651), (-0.1651, -0.1651), (0.1651, -0.1651), (-0.1651, 0.1651)),
    rotor_yaw_sense=(1.0, 1.0, -1.0, -1.0),
    yaw_torque_per_thrust_m=0.02,
    thrust_curve=((0.0, 0.0), (0.1, 0.241), (0.2, 0.928), (0.3, 1.976), (0.4, 3.323), (0.5, 4.924),
                  (0.6, 6.743), (0.7, 8.752), (0.8, 10.93), (0.9, 13.258), (1.0, 15.721)),
    idle_throttle=0.05,
)


@dataclass(frozen=True, slots=True)
class BodyState:
    """Rigid-body truth after a physics step (local NED metres, body FRD)."""

    time_s: float
    pos_ned_m: tuple[float, float, float]
    vel_ned_m_s: tuple[float, float, float]
    q_wxyz: tuple[float, float, float, float]
    rates_frd_rad_s: tuple[float, float, float]
    roll_rad: float
    pitch_rad: float
    yaw_rad: float
    rotor_thrust_n: tuple[float, float, float, float]
    weight_on_wheels: bool
    height_agl_m: float

    def finite(self) -> bool:
        vals = (*self.pos_ned_m, *self.vel_ned_m_s, *self.q_wxyz, *self.rates_frd_rad_s)
        return all(math.isfinite(v) for v in vals)


class JsbsimQuad:
    """JSBSim quadrotor stepped at a fixed rate; SI units and local NED outside."""

    def __init__(self, rate_hz: float = 250.0, *, model: str = DEFAULT_MODEL,
                 aircraft_dir: str | Path | None = None, lat_deg: float = 47.397742,
                 lon_deg: float = 8.545594):
        if not (math.isfinite(rate_hz) and MIN_RATE_HZ <= rate_hz <= MAX_RATE_HZ):
            raise ValueError(f"physics rate must be within {MIN_RATE_HZ:g}..{MAX_RATE_HZ:g} Hz (the gear "
                             f"contact bounces below {MIN_RATE_HZ:g} Hz), got {rate_hz!r}")
        self.rate_hz = float(rate_hz)
        self.dt_s = 1.0 / self.rate_hz
        self.model = model
        # JSBSim needs a real folder: the shipped one is installed as package data (asv_common.resources)
        self.aircraft_dir = Path(aircraft_dir) if aircraft_dir is not None else config_path("jsbsim", "aircraft")
        self.lat0_deg = lat_deg
        self.lon0_deg = lon_deg
        self._fdm: jsbsim.FGFDMExec | None = None
        self._origin_ne = (0.0, 0.0)      # local N, E of the JSBSim reset point
        self._lat0_rad = math.radians(lat_deg)
        self._lon0_rad = math.radians(lon_deg)
        s = math.sin(self._lat0_rad)
        self._r_north = _A * (1 - _E2) / (1 - _E2 * s * s) ** 1.5
        self._r_east = _A / math.sqrt(1 - _E2 * s * s) * math.cos(self._lat0_rad)
        self._n_gear = 0
        self._time0 = 0.0
        self.time_s = 0.0
        self.state: BodyState
        self.reset((0.0, 0.0, 0.0), 0.0)

    # -- lifecycle ------------------------------------------------------------------------------

    def _new_fdm(self) -> jsbsim.FGFDMExec:
        pkg = jsbsim.get_default_root_dir()
        jsbsim.FGJSBBase().debug_lvl = 0      # no start-up banner on stdout (JSBSim's own setting)
        fdm = jsbsim.FGFDMExec(pkg)
        fdm.set_debug_level(0)
        fdm.set_aircraft_path(str(self.aircraft_dir.resolve()))
        fdm.set_engine_path(os.path.join(pkg, "engine"))
        fdm.set_systems_path(os.path.join(pkg, "systems"))
        if not fdm.load_model(self.model):
            raise RuntimeError(f"JSBSim could not load model {self.model!r} from {self.aircraft_dir}")
        fdm.set_dt(self.dt_s)
        return fdm

    def reset(self, pos_ned_m, yaw_rad: float, *, time_s: float | None = None) -> BodyState:
        """(Re)start at a position (down >= -0.2 m means on the ground) with zero velocity."""
        n, e, d = (float(v) for v in pos_ned_m)
        if not all(math.isfinite(v) for v in (n, e, d, yaw_rad)):
            raise ValueError(f"reset: position and yaw must be finite, got {pos_ned_m!r}, {yaw_rad!r}")
        fdm = self._new_fdm()
        self._origin_ne = (n, e)
        fdm["ic/lat-geod-deg"] = self.lat0_deg
        fdm["ic/long-gc-deg"] = self.lon0_deg
        fdm["ic/terrain-elevation-ft"] = 0.0
        fdm["ic/psi-true-rad"] = float(yaw_rad) % (2 * math.pi)
        on_ground = d >= -0.2
        fdm["ic/h-agl-ft"] = 0.0 if on_ground else -d / FT_M
        for k in ("ic/u-fps", "ic/v-fps", "ic/w-fps", "ic/p-rad_sec", "ic/q-rad_sec", "ic/r-rad_sec"):
            fdm[k] = 0.0
        if not fdm.run_ic():
            raise RuntimeError("JSBSim run_ic failed")
        self._lat0_rad = fdm["position/lat-geod-rad"]
        self._lon0_rad = fdm["position/long-gc-rad"]
        if on_ground:
            fdm["simulation/do_simple_trim"] = 2
        self._fdm = fdm
        self._n_gear = 4
        self._bind()
        if time_s is not None:
            self.time_s = float(time_s)
        self._time0 = self.time_s - fdm.get_sim_time()
        self.state = self._read()
        return self.state

    def spin_up(self, throttle: float, duration_s: float = 0.5) -> BodyState:
        """Bring the rotors to ``throttle`` while a balancing force holds the vehicle where it is (an
        in-air start that begins hovering, not falling).  Simulation time does not advance."""
        t = self.time_s
        mass_kg = self._fdm["inertia/mass-slugs"] * 14.59390294
        for _ in range(int(duration_s * self.rate_hz)):
            lift = sum(self.state.rotor_thrust_n)
            self.step((throttle,) * 4, (0.0, 0.0, lift - mass_kg * 9.80665))
        self._time0 = t - self._fdm.get_sim_time()
        self.state = self._read()
        return self.state

    # -- stepping -------------------------------------------------------------------------------

    def _bind(self) -> None:
        """Look the per-step properties up once (node access is about twice as fast as by name)."""
        pm = self._fdm.get_property_manager()
        node = pm.get_node
        self._n_throttle = [node(f"fcs/throttle-cmd-norm[{i}]") for i in range(4)]
        self._n_force = [node(f"external_reactions/{k}/magnitude") for k in ("asv_north", "asv_east", "asv_down")]
        self._n_moment = [node(f"external_reactions/{k}/magnitude-lbsft") for k in ("asv_roll", "asv_pitch", "asv_yaw")]
        self._n_read = [node(k) for k in (
            "position/lat-geod-rad", "position/long-gc-rad", "position/h-agl-ft",
            "velocities/v-north-fps", "velocities/v-east-fps", "velocities/v-down-fps",
            "attitude/phi-rad", "attitude/theta-rad", "attitude/psi-rad",
            "velocities/p-rad_sec", "velocities/q-rad_sec", "velocities/r-rad_sec")]
        self._n_thrust = [node(f"propulsion/engine[{i}]/thrust-lbs") for i in range(4)]
        self._n_wow = [node(f"gear/unit[{i}]/WOW") for i in range(self._n_gear)]

    def step(self, throttles, force_ned_n=(0.0, 0.0, 0.0), moment_frd_n_m=(0.0, 0.0, 0.0)) -> BodyState:
        """Advance one physics step (1 / rate_hz) with these throttles, an external force at the CG (N, local
        NED) and an external moment about the CG (N m, body FRD)."""
        for node, u in zip(self._n_throttle, throttles):
            node.set_double_value(0.0 if not math.isfinite(u) else (1.0 if u > 1.0 else 0.0 if u < 0.0 else u))
        # JSBSim's external force magnitudes are in pounds-force
        for node, f in zip(self._n_force, force_ned_n):
            node.set_double_value(f / LBF_N if math.isfinite(f) else 0.0)
        for node, m in zip(self._n_moment, moment_frd_n_m):
            node.set_double_value(m / (LBF_N * FT_M) if math.isfinite(m) else 0.0)
        self._fdm.run()
        self.state = self._read()
        return self.state

    def _read(self) -> BodyState:
        (lat, lon, agl_ft, vn, ve, vd, roll, pitch, yaw, p, q, r) = [n.get_double_value() for n in self._n_read]
        n = self._origin_ne[0] + (lat - self._lat0_rad) * self._r_north
        e = self._origin_ne[1] + (lon - self._lon0_rad) * self._r_east
        agl = agl_ft * FT_M
        yaw = wrap_pi(yaw)
        thrust = tuple(nd.get_double_value() * LBF_N for nd in self._n_thrust)
        wow = any(nd.get_double_value() > 0.5 for nd in self._n_wow)
        self.time_s = self._time0 + self._fdm.get_sim_time()
        return BodyState(self.time_s, (n, e, -agl), (vn * FT_M, ve * FT_M, vd * FT_M),
                         quat_from_euler(roll, pitch, yaw), (p, q, r), roll, pitch, yaw,
                         thrust, wow, agl)  # type: ignore[arg-type]


def measure_thrust_curve(rate_hz: float = 250.0, throttles=(0.1, 0.2, 0.3, 0.4, 0.5, 0.6, 0.7, 0.8,
                                                             0.9, 1.0)) -> list[tuple[float, float]]:
    """Static thrust per rotor (N) at each throttle, the vehicle held on the ground by a force."""
    quad = JsbsimQuad(rate_hz)
    out = []
    for u in throttles:
        for _ in range(int(rate_hz)):
            st = quad.step((u,) * 4, (0.0, 0.0, 350.0))
        out.append((u, st.rotor_thrust_n[0]))
    return out


__all__ = ["BodyState", "JsbsimQuad", "F450_AIRFRAME", "measure_thrust_curve", "FT_M", "LBF_N"]
