"""The simulated autopilot's parameters: PX4's names, types, defaults and ranges; persistence.

For: ``asv sim``'s parameter protocol (``sim_autopilot.mav_params``) and the commander, which read
values from here.  Consumes: PX4's own parameter table (``asv_common.px4.px4_param_table``, i.e.
``configs/px4_defaults.yaml``: what a factory-fresh PX4 SITL reports over MAVLink, with PX4's min/max from
its metadata), and a JSON params file (``--params-file`` or ``<state dir>/params.json``) holding the
values set over MAVLink, so they survive restarts like PX4's parameter storage.  Produces: typed values
(the wire encoding, PX4's bytewise INT32, is ``asv_common.px4``'s codec, applied by
``sim_autopilot.mav_params``) and ``limits_profile(params)``, the limits the vehicle flies with.

The vehicle boots as PX4 does (MPC_XY_VEL_MAX 12 m/s, MPC_ACC_HOR 3 m/s^2, MPC_JERK_MAX 8 m/s^3, ...): no
controller profile is imposed; the seed's profiles are the companion's to set, through the same MPC_*
parameters it writes on a real PX4.  Every parameter of PX4's table is served (a companion reading one
gets PX4's value); those the simulation does not act on say so in their description.

As PX4 (measured on the SITL, docs/px4.md): PARAM_SET does NOT check PX4's min/max: a value outside them
is stored and echoed (the vehicle flies its limits clamped into PX4's range, ``limits_profile``); a
PARAM_SET whose type is not the parameter's (REAL32 for an INT32 one or the other way) is ignored.  The
simulator's own ``ASV_*`` parameters do check their bounds: ``ASV_CTRL_PROF`` (default -1, none: an
optional extra; writing a profile index of ``configs/profiles.yaml`` writes that profile's MPC_* values,
``asv_common.profiles.px4_params``), and ``ASV_COLLISIONS``, a read-only counter of collisions with world
geometry (tests and operators read it), and ``ASV_TOUCHES``, one of every touch of the vehicle's body at any
speed (the probe tip's contact is not a touch).  Non-finite values are refused (PX4 would store a NaN).
"""

from __future__ import annotations

import json
import math
import os
import struct
import zlib
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Iterable, Mapping

from asv_common.mavlink import mavlink
from asv_common.profiles import ControllerProfile, px4_params
from asv_common.px4 import px4_param_table

if TYPE_CHECKING:
    pass

INT32 = "INT32"
REAL32 = "REAL32"
INF = math.inf


class ParamError(ValueError):
    """A parameter set that is refused (unknown, read-only, wrong type, non-finite, out of an ASV_* range)."""


@dataclass(frozen=True, slots=True)
class ParamDef:
    name: str
    type: str              # INT32 | REAL32
    default: float
    min: float
    max: float
    unit: str = ""
    description: str = ""
    readonly: bool = False
    enforce_bounds: bool = False     # PX4 stores out-of-range values; only the sim's own ASV_* refuse them

    @property
    def wire_type(self) -> int:
        return mavlink.MAV_PARAM_TYPE_INT32 if self.type == INT32 else mavlink.MAV_PARAM_TYPE_REAL32


def _p(name, typ, default, lo, hi, unit="", desc="", readonly=False, enforce=False) -> ParamDef:
    return ParamDef(name, typ, float(default), float(lo), float(hi), unit, desc, readonly, enforce)


#: The parameters the simulation acts on, with what it does with them.  Defaults, types and ranges come
#: from PX4's table (``px4_param_table``) where PX4 has the parameter; the values below are used only for
#: those PX4's table does not hold (PX4's own defaults, from PX4's parameter reference).
USED_PARAMS: tuple[ParamDef, ...] = (
    _p("SYS_AUTOSTART", INT32, 10040, 0, 9999999, "", "airframe (10040: SIH quadrotor, as the PX4 SITL)",
       readonly=True),
    _p("MAV_SYS_ID", INT32, 1, 1, 250, "", "MAVLink system id (this sim always answers as 1)", readonly=True),
    _p("MAV_COMP_ID", INT32, 1, 1, 250, "", "MAVLink component id", readonly=True),
    _p("COM_OF_LOSS_T", REAL32, 1.0, 0.0, 60.0, "s", "offboard setpoint loss time before the failsafe"),
    _p("COM_OBL_RC_ACT", INT32, 0, 0, 7, "",
       "offboard loss action: 0 Position, 1 Altitude, 2 Manual, 3 Return, 4 Land, 5 Hold"),
    _p("COM_DISARM_LAND", REAL32, 2.0, -1.0, 20.0, "s", "auto-disarm this long after landing (<0: never)"),
    _p("COM_DISARM_PRFLT", REAL32, 10.0, -1.0, 60.0, "s", "auto-disarm if no takeoff within this time (<0: never)"),
    _p("COM_RC_IN_MODE", INT32, 1, 0, 4, "", "manual input: 1 MANUAL_CONTROL from a GCS joystick, 4 none "
       "(ignored); the sim has no RC receiver"),
    _p("COM_ARM_WO_GPS", INT32, 1, 0, 2, "", "allow arming without GPS (the sim always has a position)"),
    _p("COM_SPOOLUP_TIME", REAL32, 1.0, 0.0, 5.0, "s", "motor spool-up time after arming before a take-off climbs"),
    _p("MIS_TAKEOFF_ALT", REAL32, 2.5, 0.0, INF, "m", "takeoff altitude above home"),
    _p("NAV_ACC_RAD", REAL32, 2.0, 0.05, 200.0, "m", "default waypoint acceptance radius"),
    _p("NAV_MC_ALT_RAD", REAL32, 0.8, 0.05, 200.0, "m", "waypoint altitude acceptance radius"),
    _p("RTL_RETURN_ALT", REAL32, 30.0, 0.0, INF, "m", "return altitude above home (capped at the world's ceiling)"),
    _p("RTL_DESCEND_ALT", REAL32, 10.0, 0.0, INF, "m", "return: loiter/descend altitude above home before landing"),
    _p("RTL_CONE_ANG", INT32, 45, 0, 90, "deg", "return: half-angle of the return altitude cone"),
    _p("RTL_MIN_DIST", REAL32, 10.0, 0.5, INF, "m", "return: within this distance of home the cone applies"),
    _p("RTL_LAND_DELAY", REAL32, 0.0, -1.0, INF, "s", "hover over home before landing (<0: stay)"),
    _p("MPC_TKO_SPEED", REAL32, 1.5, 1.0, 5.0, "m/s", "takeoff climb speed (capped by MPC_Z_VEL_MAX_UP)"),
    _p("MPC_TKO_RAMP_T", REAL32, 3.0, 0.0, 5.0, "s", "take-off: time to ramp the climb speed up to MPC_TKO_SPEED"),
    _p("MPC_LAND_SPEED", REAL32, 0.7, 0.6, INF, "m/s", "landing descent speed (capped by MPC_Z_VEL_MAX_DN)"),
    _p("MPC_XY_CRUISE", REAL32, 5.0, 3.0, 20.0, "m/s", "auto-mode cruise speed (capped by MPC_XY_VEL_MAX)"),
    _p("MPC_VEL_MANUAL", REAL32, 10.0, 3.0, 20.0, "m/s", "POSCTL full-stick speed (capped by MPC_XY_VEL_MAX)"),
    _p("MPC_XY_VEL_MAX", REAL32, 12.0, 0.0, 20.0, "m/s", "max horizontal speed"),
    _p("MPC_Z_VEL_MAX_UP", REAL32, 3.0, 0.5, 8.0, "m/s", "max climb speed"),
    _p("MPC_Z_VEL_MAX_DN", REAL32, 1.5, 0.5, 4.0, "m/s", "max descent speed"),
    _p("MPC_ACC_HOR", REAL32, 3.0, 2.0, 15.0, "m/s^2", "horizontal acceleration of auto modes and set-point shaping"),
    _p("MPC_ACC_HOR_MAX", REAL32, 5.0, 2.0, 15.0, "m/s^2", "max horizontal acceleration (manual)"),
    _p("MPC_ACC_UP_MAX", REAL32, 4.0, 2.0, 15.0, "m/s^2", "max upward acceleration"),
    _p("MPC_ACC_DOWN_MAX", REAL32, 3.0, 2.0, 15.0, "m/s^2", "max downward acceleration"),
    _p("MPC_JERK_MAX", REAL32, 8.0, 0.5, 500.0, "m/s^3", "max jerk of set-point shaping"),
    _p("MPC_JERK_AUTO", REAL32, 4.0, 1.0, 80.0, "m/s^3", "jerk in auto modes"),
    _p("MPC_YAWRAUTO_MAX", REAL32, 45.0, 5.0, 360.0, "deg/s", "max yaw rate in auto modes"),
    _p("MPC_YAWRAUTO_ACC", REAL32, 60.0, 5.0, 360.0, "deg/s^2", "max yaw acceleration in auto modes"),
    _p("MPC_XY_ERR_MAX", REAL32, 2.0, 0.1, 10.0, "m", "max horizontal tracking error of PX4's trajectory "
       "generator (the companion writes its profile's e_max here)"),
    _p("MPC_XY_P", REAL32, 0.95, 0.0, 2.0, "1/s", "horizontal position gain (the position loop)"),
    _p("MPC_XY_VEL_P_ACC", REAL32, 1.8, 1.2, 5.0, "1/s", "horizontal velocity P gain"),
    _p("MPC_XY_VEL_I_ACC", REAL32, 0.4, 0.0, 60.0, "1/s^2", "horizontal velocity I gain"),
    _p("MPC_XY_VEL_D_ACC", REAL32, 0.2, 0.1, 2.0, "", "horizontal velocity D gain"),
    _p("MPC_Z_P", REAL32, 1.0, 0.1, 1.5, "1/s", "vertical position gain"),
    _p("MPC_Z_VEL_P_ACC", REAL32, 4.0, 2.0, 15.0, "1/s", "vertical velocity P gain"),
    _p("MPC_Z_VEL_I_ACC", REAL32, 2.0, 0.2, 3.0, "1/s^2", "vertical velocity I gain"),
    _p("MPC_Z_VEL_D_ACC", REAL32, 0.0, 0.0, 2.0, "", "vertical velocity D gain"),
    _p("MPC_TILTMAX_AIR", REAL32, 45.0, 20.0, 89.0, "deg", "max tilt in flight"),
    _p("GF_ACTION", INT32, 2, 0, 5, "", "geofence breach action: 0/1 warn, 2 Hold, 3 Return, 4/5 Land "
       "(setpoints and targets beyond the fence are always rejected)"),
    _p("GF_MAX_HOR_DIST", REAL32, 0.0, 0.0, 10000.0, "m", "max horizontal distance from home (0: off)"),
    _p("GF_MAX_VER_DIST", REAL32, 0.0, 0.0, 10000.0, "m", "max height above home (0: off)"),
    _p("BAT_LOW_THR", REAL32, 0.15, 0.12, 0.5, "", "battery low threshold (fraction)"),
    _p("BAT_CRIT_THR", REAL32, 0.07, 0.05, 0.5, "", "battery critical threshold (fraction)"),
    _p("BAT_EMERGEN_THR", REAL32, 0.05, 0.03, 0.5, "", "battery emergency threshold (fraction)"),
    _p("COM_LOW_BAT_ACT", INT32, 0, 0, 3, "",
       "battery failsafe: 0 warning, 2 Land at critical, 3 Return at critical and Land at emergency (1: as 0)"),
    _p("COM_POS_FS_DELAY", REAL32, 1.0, 0.0, 100.0, "s", "delay before a lost position estimate counts as lost"),
    _p("SYS_FAILURE_EN", INT32, 0, 0, 1, "", "accept MAV_CMD_INJECT_FAILURE (failure injection, simulation)"),
)

#: The simulator's own parameters (a stock PX4 has none of these): they check their bounds.
SIM_PARAMS: tuple[ParamDef, ...] = (
    _p("ASV_CTRL_PROF", INT32, -1, -1, 99, "", "optional: writing a profile index of configs/profiles.yaml "
       "writes its MPC_* values (-1: none, the default; the companion writes MPC_* itself)", enforce=True),
    _p("ASV_COLLISIONS", INT32, 0, 0, 2 ** 31 - 1, "", "collisions with world geometry since start",
       readonly=True, enforce=True),
    _p("ASV_TOUCHES", INT32, 0, 0, 2 ** 31 - 1, "", "touches of the vehicle's body (not the probe tip) on world "
       "geometry since start, at any speed", readonly=True, enforce=True),
    _p("ASV_EST_NOISE", REAL32, 0.0, 0.0, 2.0, "m", "optional: the position estimate wanders from the truth "
       "with this standard deviation per axis, as PX4 SIH's does (0: a perfect estimate, the default)",
       enforce=True),
    _p("ASV_EST_TAU", REAL32, 0.5, 0.05, 30.0, "s", "correlation time of that wander", enforce=True),
)
#: The simulator's estimator-error parameters (``SimVehicle.set_estimator_noise``)
EST_PARAMS = ("ASV_EST_NOISE", "ASV_EST_TAU")

#: The simulator's own parameter selecting a controller profile by index (a stock PX4 has none).
PROFILE_PARAM = "ASV_CTRL_PROF"
NO_PROFILE = -1


def _px4_defs() -> tuple[ParamDef, ...]:
    """``USED_PARAMS`` with PX4's defaults, types and ranges, then every other parameter of PX4's table."""
    table = px4_param_table()
    out: list[ParamDef] = []
    seen = set()
    for d in USED_PARAMS:
        px = table.get(d.name)
        if px is not None:
            d = ParamDef(d.name, px.type, px.value, -INF if px.min is None else px.min,
                         INF if px.max is None else px.max, px.unit or d.unit, d.description, d.readonly)
        out.append(d)
        seen.add(d.name)
    for name in sorted(table):
        if name in seen:
            continue
        px = table[name]
        out.append(ParamDef(name, px.type, px.value, -INF if px.min is None else px.min,
                            INF if px.max is None else px.max, px.unit,
                            f"{px.doc} (PX4's; not simulated by asv sim)"))
    return tuple(out)


BASE_PARAMS: tuple[ParamDef, ...] = _px4_defs() + SIM_PARAMS

#: The parameters the vehicle's limits are made of (``limits_profile``): a set of any of them re-limits it.
LIMIT_PARAMS = ("MPC_XY_VEL_MAX", "MPC_Z_VEL_MAX_UP", "MPC_Z_VEL_MAX_DN", "MPC_ACC_HOR", "MPC_ACC_UP_MAX",
                "MPC_ACC_DOWN_MAX", "MPC_JERK_MAX", "MPC_YAWRAUTO_MAX", "MPC_YAWRAUTO_ACC", "MPC_XY_ERR_MAX")
#: PX4's position / velocity loop gains and tilt limit (``position_gains``): a set of any of them re-tunes the loop
GAIN_PARAMS = ("MPC_XY_P", "MPC_XY_VEL_P_ACC", "MPC_XY_VEL_I_ACC", "MPC_XY_VEL_D_ACC", "MPC_Z_P", "MPC_Z_VEL_P_ACC",
               "MPC_Z_VEL_I_ACC", "MPC_Z_VEL_D_ACC", "MPC_TILTMAX_AIR")
#: The yaw jerk of set-point shaping (PX4 has no parameter for it): in effect unlimited
YAW_JERK_RAD_S3 = 2000.0


def profile_params(profile: ControllerProfile) -> dict[str, float | int]:
    """The parameter values that express a profile on this autopilot: PX4's map
    (``asv_common.profiles.px4_params``) plus ``ASV_CTRL_PROF``, the profile's index."""
    return {**px4_params(profile), PROFILE_PARAM: int(profile.index)}


def _in_range(params: "ParamStore", name: str) -> float:
    """A parameter's value clamped into PX4's range for it (PX4 stores values beyond it), and > 0."""
    d = params.definition(name)
    v = min(max(params.get(name), d.min), d.max)
    return max(v, 1e-3)


def position_gains(params: "ParamStore", base=None):
    """The vehicle's position and velocity loop gains (``sim_autopilot.control.PositionGains``) from PX4's
    parameters, each clamped into PX4's range; the fields PX4 has no parameter for stay ``base``'s."""
    from dataclasses import replace
    from sim_autopilot.control import PositionGains
    base = base or PositionGains()

    def g(n: str) -> float:
        d = params.definition(n)
        return min(max(params.get(n), d.min), d.max)
    return replace(base, pos_p_xy_1_s=g("MPC_XY_P"), vel_p_xy_1_s=g("MPC_XY_VEL_P_ACC"),
                   vel_i_xy_1_s2=g("MPC_XY_VEL_I_ACC"), vel_d_xy=g("MPC_XY_VEL_D_ACC"), pos_p_z_1_s=g("MPC_Z_P"),
                   vel_p_z_1_s=g("MPC_Z_VEL_P_ACC"), vel_i_z_1_s2=g("MPC_Z_VEL_I_ACC"), vel_d_z=g("MPC_Z_VEL_D_ACC"),
                   tilt_max_rad=math.radians(g("MPC_TILTMAX_AIR")))


def limits_profile(params: "ParamStore") -> ControllerProfile:
    """The limits the vehicle flies with, from its MPC_* parameters (PX4's defaults unless someone wrote
    them): horizontal speed / acceleration as norms (MPC_XY_VEL_MAX, MPC_ACC_HOR), one vertical limit per
    axis (the smaller of up and down), MPC_JERK_MAX, the auto yaw rate and acceleration, MPC_XY_ERR_MAX."""
    g = lambda n: _in_range(params, n)   # noqa: E731
    vxy, vz = g("MPC_XY_VEL_MAX"), min(g("MPC_Z_VEL_MAX_UP"), g("MPC_Z_VEL_MAX_DN"))
    axy, az = g("MPC_ACC_HOR"), min(g("MPC_ACC_UP_MAX"), g("MPC_ACC_DOWN_MAX"))
    j = g("MPC_JERK_MAX")
    prof = params.get_int(PROFILE_PARAM) if PROFILE_PARAM in params else NO_PROFILE
    return ControllerProfile(name="px4-params" if prof == NO_PROFILE else f"px4-params (ASV_CTRL_PROF {prof})",
                             index=prof, e_max_m=g("MPC_XY_ERR_MAX"), max_vel_m_s=(vxy, vxy, vz),
                             max_acc_m_s2=(axy, axy, az), max_jerk_m_s3=(j, j, j), yaw_max_step_rad=0.1,
                             yaw_max_rate_rad_s=math.radians(g("MPC_YAWRAUTO_MAX")),
                             yaw_max_acc_rad_s2=math.radians(g("MPC_YAWRAUTO_ACC")),
                             yaw_max_jerk_rad_s3=YAW_JERK_RAD_S3, description="the vehicle's MPC_* parameters")


class ParamStore:
    """Values by name, in a fixed order (PARAM_VALUE indices), with validation and persistence.

    ``path``: the JSON file values are saved to after every accepted set (None: not persisted).
    Only values that differ from their defaults are written.  Read-only parameters are never saved.
    """

    def __init__(self, defs: Iterable[ParamDef] = BASE_PARAMS, *, path: str | os.PathLike | None = None,
                 overrides: Mapping[str, float] | None = None):
        self._defs: dict[str, ParamDef] = {}
        for d in defs:
            self._defs[d.name] = d
        if overrides:
            for name, v in overrides.items():
                d = self._defs[name]
                self._defs[name] = ParamDef(d.name, d.type, float(v), d.min, d.max, d.unit, d.description,
                                            d.readonly, d.enforce_bounds)
        self._names = list(self._defs)
        self._values: dict[str, float] = {n: d.default for n, d in self._defs.items()}
        self.path = Path(path) if path is not None else None
        self.load_warnings: list[str] = []
        if self.path is not None and self.path.exists():
            self._load()

    # ---- access -----------------------------------------------------------------------------------
    def __contains__(self, name: str) -> bool:
        return name in self._defs

    def __len__(self) -> int:
        return len(self._names)

    def names(self) -> list[str]:
        return list(self._names)

    def definition(self, name: str) -> ParamDef:
        return self._defs[name]

    def index(self, name: str) -> int:
        return self._names.index(name)

    def name_at(self, index: int) -> str | None:
        return self._names[index] if 0 <= index < len(self._names) else None

    def get(self, name: str) -> float:
        return self._values[name]

    def get_int(self, name: str) -> int:
        return int(self._values[name])

    def __getitem__(self, name: str) -> float:
        return self._values[name]

    # ---- changes ----------------------------------------------------------------------------------
    def check(self, name: str, value: float) -> float:
        """The value as it would be stored, or ``ParamError`` saying why it is refused."""
        if name not in self._defs:
            raise ParamError(f"unknown parameter {name!r}")
        d = self._defs[name]
        if d.readonly:
            raise ParamError(f"parameter {name} is read-only")
        if not isinstance(value, (int, float)) or not math.isfinite(value):
            raise ParamError(f"parameter {name}: value {value!r} is not a finite number")
        v = float(value)
        if d.type == INT32:
            if v != int(v):
                raise ParamError(f"parameter {name} is an integer, got {v!r}")
            v = float(int(v))
        if d.enforce_bounds and (v < d.min or v > d.max):
            raise ParamError(f"parameter {name}: {v:g} outside [{d.min:g}, {d.max:g}]")
        return v

    def in_range(self, name: str, value: float | None = None) -> bool:
        """Whether a value (the current one by default) is inside PX4's range for the parameter."""
        d = self._defs[name]
        v = self._values[name] if value is None else float(value)
        return d.min <= v <= d.max

    def set(self, name: str, value: float, *, save: bool = True) -> float:
        v = self.check(name, value)
        self._values[name] = v
        if save:
            self.save()
        return v

    def set_internal(self, name: str, value: float) -> None:
        """Set by the autopilot itself (read-only counters, profile-derived limits): no bounds check."""
        self._values[name] = float(value)

    def set_default(self, name: str, value: float) -> None:
        """Change a default at start-up (e.g. from the controller profile table) before loading values."""
        d = self._defs[name]
        self._defs[name] = ParamDef(d.name, d.type, float(value), d.min, d.max, d.unit, d.description, d.readonly,
                                    d.enforce_bounds)

    # ---- hash ---------------------------------------------------------------------------------------
    def hash_value(self) -> int:
        """CRC32 over names and values, PX4's ``_HASH_CHECK`` idea: equal hash = cached list still valid."""
        crc = 0
        for n in self._names:
            d = self._defs[n]
            crc = zlib.crc32(n.encode(), crc)
            if d.type == INT32:
                crc = zlib.crc32(struct.pack("<i", int(self._values[n])), crc)
            else:
                crc = zlib.crc32(struct.pack("<f", self._values[n]), crc)
        return crc & 0xFFFFFFFF

    # ---- persistence ----------------------------------------------------------------------------------
    def _load(self) -> None:
        assert self.path is not None
        try:
            data = json.loads(self.path.read_text(encoding="utf-8"))
        except OSError as exc:
            raise ParamError(f"{self.path}: cannot read params file: {exc.strerror}") from None
        except json.JSONDecodeError as exc:
            raise ParamError(f"{self.path}:{exc.lineno}: params file is not valid JSON: {exc.msg}") from None
        if not isinstance(data, dict) or not isinstance(data.get("params", {}), dict):
            raise ParamError(f"{self.path}: params file must be an object with a 'params' mapping")
        for name, v in data.get("params", {}).items():
            if name not in self._defs or self._defs[name].readonly:
                self.load_warnings.append(f"{self.path}: ignoring unknown or read-only parameter {name!r}")
                continue
            try:
                self._values[name] = self.check(name, v if not isinstance(v, bool) else float("nan"))
            except ParamError as exc:
                raise ParamError(f"{self.path}: params.{name}: {exc}") from None

    def save(self) -> None:
        if self.path is None:
            return
        out = {n: (int(v) if self._defs[n].type == INT32 else v) for n, v in self._values.items()
               if not self._defs[n].readonly and v != self._defs[n].default}
        self.path.parent.mkdir(parents=True, exist_ok=True)
        tmp = self.path.with_suffix(self.path.suffix + ".tmp")
        tmp.write_text(json.dumps({"format": "asv-sim-params-1", "params": out}, indent=1, sort_keys=True),
                       encoding="utf-8")
        os.replace(tmp, self.path)
