"""The simulated autopilot's parameters: PX4 names, types, defaults, bounds, persistence.

For: ``asv sim``'s parameter protocol (``sim_autopilot.mav_params``) and the commander, which read
values from here.  Consumes: the table below, the controller profile table (``configs/profiles.yaml``,
whose limits become the ``MPC_*`` parameters), and a JSON params file (``--params-file`` or
``<state dir>/params.json``) holding the values set over MAVLink, so they survive restarts like PX4's
parameter storage.  Produces: typed values (the wire encoding, PX4's bytewise INT32, is
``asv_common.px4``'s codec, applied by ``sim_autopilot.mav_params``).

PX4 reference: the parameter reference of PX4 v1.14 (names, units and meanings kept; defaults chosen
for a small inspection vehicle in the plant world).  ``ASV_*`` parameters are this project's own:
``ASV_CTRL_PROF`` selects the controller profile (the seed's Cont.1/2/3 table), ``ASV_COLLISIONS`` is
a read-only counter of collisions with world geometry (tests and operators read it), ``ASV_TOUCHES`` one of
every touch of the vehicle's body at any speed (the probe tip's contact is not a touch).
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
from asv_common.profiles import px4_params

if TYPE_CHECKING:
    from asv_common.profiles import ControllerProfile

INT32 = "INT32"
REAL32 = "REAL32"


class ParamError(ValueError):
    """A parameter set that is refused (unknown, read-only, wrong type, non-finite, out of range)."""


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

    @property
    def wire_type(self) -> int:
        return mavlink.MAV_PARAM_TYPE_INT32 if self.type == INT32 else mavlink.MAV_PARAM_TYPE_REAL32


def _p(name, typ, default, lo, hi, unit="", desc="", readonly=False) -> ParamDef:
    return ParamDef(name, typ, float(default), float(lo), float(hi), unit, desc, readonly)


# Profile-derived defaults below are overwritten from configs/profiles.yaml at start (the default profile).
BASE_PARAMS: tuple[ParamDef, ...] = (
    _p("SYS_AUTOSTART", INT32, 4001, 0, 9999999, "", "airframe (4001: generic quadrotor x)", readonly=True),
    _p("MAV_SYS_ID", INT32, 1, 1, 250, "", "MAVLink system id (this sim always answers as 1)", readonly=True),
    _p("MAV_COMP_ID", INT32, 1, 1, 250, "", "MAVLink component id", readonly=True),
    _p("COM_OF_LOSS_T", REAL32, 1.0, 0.0, 60.0, "s", "offboard setpoint loss time before the failsafe"),
    _p("COM_OBL_RC_ACT", INT32, 0, 0, 5, "",
       "offboard loss action: 0 Position, 1 Altitude, 2 Manual, 3 Return, 4 Land, 5 Hold"),
    _p("COM_DISARM_LAND", REAL32, 2.0, -1.0, 20.0, "s", "auto-disarm this long after landing (<0: never)"),
    _p("COM_DISARM_PRFLT", REAL32, 10.0, -1.0, 60.0, "s", "auto-disarm if no takeoff within this time (<0: never)"),
    _p("COM_RC_IN_MODE", INT32, 1, 0, 4, "", "manual input: 1 MANUAL_CONTROL from a GCS joystick, 4 none "
       "(ignored); the sim has no RC receiver"),
    _p("COM_ARM_WO_GPS", INT32, 0, 0, 1, "", "allow arming without GPS"),
    _p("MIS_TAKEOFF_ALT", REAL32, 2.5, 0.5, 50.0, "m", "takeoff altitude above home"),
    _p("NAV_ACC_RAD", REAL32, 0.5, 0.05, 200.0, "m", "default waypoint acceptance radius"),
    _p("NAV_MC_ALT_RAD", REAL32, 0.3, 0.05, 200.0, "m", "waypoint altitude acceptance radius"),
    _p("RTL_RETURN_ALT", REAL32, 12.0, 0.5, 150.0, "m",
       "return altitude above home (plant world: clears the 10 m vent stack)"),
    _p("RTL_LAND_DELAY", REAL32, 0.0, -1.0, 300.0, "s", "hover over home before landing (<0: stay)"),
    _p("MPC_TKO_SPEED", REAL32, 1.5, 0.1, 5.0, "m/s", "takeoff climb speed (capped by MPC_Z_VEL_MAX_UP)"),
    _p("MPC_LAND_SPEED", REAL32, 0.7, 0.1, 3.0, "m/s", "landing descent speed (capped by MPC_Z_VEL_MAX_DN)"),
    _p("MPC_XY_CRUISE", REAL32, 5.0, 0.1, 20.0, "m/s", "auto-mode cruise speed (capped by MPC_XY_VEL_MAX)"),
    _p("MPC_XY_VEL_MAX", REAL32, 0.5, 0.01, 20.0, "m/s", "max horizontal speed"),
    _p("MPC_Z_VEL_MAX_UP", REAL32, 0.3, 0.01, 8.0, "m/s", "max climb speed"),
    _p("MPC_Z_VEL_MAX_DN", REAL32, 0.3, 0.01, 4.0, "m/s", "max descent speed"),
    _p("MPC_ACC_HOR", REAL32, 1.96133, 0.05, 15.0, "m/s^2", "max horizontal acceleration"),
    _p("MPC_ACC_HOR_MAX", REAL32, 1.96133, 0.05, 15.0, "m/s^2", "max horizontal acceleration (manual)"),
    _p("MPC_ACC_UP_MAX", REAL32, 1.96133, 0.05, 15.0, "m/s^2", "max upward acceleration"),
    _p("MPC_ACC_DOWN_MAX", REAL32, 1.96133, 0.05, 15.0, "m/s^2", "max downward acceleration"),
    _p("MPC_JERK_MAX", REAL32, 2000.0, 0.1, 5000.0, "m/s^3", "max jerk"),
    _p("MPC_JERK_AUTO", REAL32, 2000.0, 0.1, 5000.0, "m/s^3", "max jerk in auto modes"),
    _p("MPC_YAWRAUTO_MAX", REAL32, 11.459, 0.1, 360.0, "deg/s", "max yaw rate in auto modes"),
    _p("MPC_YAWRAUTO_ACC", REAL32, 112.4, 0.1, 1000.0, "deg/s^2", "max yaw acceleration in auto modes"),
    _p("MPC_XY_ERR_MAX", REAL32, 0.25, 0.01, 10.0, "m", "max horizontal tracking error (the profile's e_max)"),
    _p("GF_ACTION", INT32, 2, 0, 5, "", "geofence breach action: 0/1 warn, 2 Hold, 3 Return, 4/5 Land "
       "(setpoints and targets beyond the fence are always rejected)"),
    _p("GF_MAX_HOR_DIST", REAL32, 0.0, 0.0, 10000.0, "m", "max horizontal distance from home (0: off)"),
    _p("GF_MAX_VER_DIST", REAL32, 0.0, 0.0, 10000.0, "m", "max height above home (0: off)"),
    _p("BAT_LOW_THR", REAL32, 0.15, 0.05, 0.5, "", "battery low threshold (fraction)"),
    _p("BAT_CRIT_THR", REAL32, 0.07, 0.02, 0.5, "", "battery critical threshold (fraction)"),
    _p("BAT_EMERGEN_THR", REAL32, 0.05, 0.01, 0.5, "", "battery emergency threshold (fraction)"),
    _p("COM_LOW_BAT_ACT", INT32, 0, 0, 3, "",
       "battery failsafe: 0 warning, 2 Land at critical, 3 Return at critical and Land at emergency (1: as 0)"),
    _p("COM_POS_FS_DELAY", REAL32, 1.0, 0.0, 100.0, "s", "delay before a lost position estimate counts as lost"),
    _p("SYS_FAILURE_EN", INT32, 0, 0, 1, "", "accept MAV_CMD_INJECT_FAILURE (failure injection, simulation)"),
    _p("ASV_CTRL_PROF", INT32, 1, 0, 99, "", "controller profile index (configs/profiles.yaml)"),
    _p("ASV_COLLISIONS", INT32, 0, 0, 2 ** 31 - 1, "", "collisions with world geometry since start",
       readonly=True),
    _p("ASV_TOUCHES", INT32, 0, 0, 2 ** 31 - 1, "", "touches of the vehicle's body (not the probe tip) on world "
       "geometry since start, at any speed", readonly=True),
)

#: The simulator's own parameter selecting the controller profile by index (a stock PX4 has none).
PROFILE_PARAM = "ASV_CTRL_PROF"


def profile_params(profile: "ControllerProfile") -> dict[str, float | int]:
    """The parameter values that express a profile on this autopilot: PX4's map
    (``asv_common.profiles.px4_params``) plus ``ASV_CTRL_PROF``, the profile's index."""
    return {**px4_params(profile), PROFILE_PARAM: int(profile.index)}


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
                                            d.readonly)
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
        if v < d.min or v > d.max:
            raise ParamError(f"parameter {name}: {v:g} outside [{d.min:g}, {d.max:g}]")
        return v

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
        self._defs[name] = ParamDef(d.name, d.type, float(value), d.min, d.max, d.unit, d.description, d.readonly)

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
