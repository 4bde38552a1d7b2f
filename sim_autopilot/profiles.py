"""Controller profiles: the seed's Control Manager table, and its mapping to PX4 parameters.

What it is for: the low-level supervisory control of the seed (AIRobots, "Integrated Planning and
Execution for an Aerial Service Vehicle", Control Manager) picks, per motion primitive, a controller
whose trajectory limits (max velocity, acceleration, jerk per axis and the yaw row) keep the position
error within ``e_max``.  The simulated autopilot applies those limits in its setpoint shaping
(sim_autopilot/control.py); the MAVLink server publishes them as PX4-named parameters.

Consumes: ``configs/profiles.yaml`` (validated through ``mapper.yamlio``; errors name file:line:field).
Produces: ``ProfileTable`` of ``ControllerProfile`` (sim_autopilot/types.py), and the pure functions
``profile_to_params(profile) -> dict`` and ``params_to_limits(params, base) -> ControllerProfile``.

PX4 parameter semantics (PX4 mc_pos_control): MPC_XY_VEL_MAX, MPC_Z_VEL_MAX_UP, MPC_Z_VEL_MAX_DN (m/s),
MPC_ACC_HOR, MPC_ACC_UP_MAX, MPC_ACC_DOWN_MAX (m/s^2), MPC_JERK_MAX (m/s^3), MPC_YAWRAUTO_MAX (deg/s),
MPC_XY_ERR_MAX (PX4: max horizontal error for the velocity feed-forward; here the profile's e_max),
and ASV_CTRL_PROF (an asv parameter: the index of the active profile).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace
from pathlib import Path

from mapper.yamlio import ConfigError, Fields, load_yaml, load_yaml_text
from sim_autopilot.types import ControllerProfile

DEFAULT_PROFILES_PATH = Path(__file__).resolve().parent.parent / "configs" / "profiles.yaml"

#: PX4 parameter names a profile maps to (all REAL32 except ASV_CTRL_PROF, INT32).
PROFILE_PARAMS = ("MPC_XY_VEL_MAX", "MPC_Z_VEL_MAX_UP", "MPC_Z_VEL_MAX_DN", "MPC_ACC_HOR",
                  "MPC_ACC_UP_MAX", "MPC_ACC_DOWN_MAX", "MPC_JERK_MAX", "MPC_YAWRAUTO_MAX",
                  "MPC_XY_ERR_MAX", "ASV_CTRL_PROF")


@dataclass(frozen=True, slots=True)
class ProfileTable:
    """The validated profile table; ``default`` is the profile named by the file's ``default``."""

    profiles: tuple[ControllerProfile, ...]
    default_name: str
    source: str = ""

    def by_name(self, name: str) -> ControllerProfile:
        for p in self.profiles:
            if p.name == name:
                return p
        raise KeyError(f"no controller profile named {name!r} (have: {', '.join(self.names())})")

    def by_index(self, index: int) -> ControllerProfile:
        for p in self.profiles:
            if p.index == index:
                return p
        raise KeyError(f"no controller profile with index {index} "
                       f"(have: {', '.join(str(p.index) for p in self.profiles)})")

    def names(self) -> list[str]:
        return [p.name for p in self.profiles]

    @property
    def default(self) -> ControllerProfile:
        return self.by_name(self.default_name)


def parse_profiles(data, source: str = "<profiles>") -> ProfileTable:
    f = Fields(data, source)
    y = f.sub("yaw")
    yaw_step = y.float("max_step_rad", min=0.0, exclusive_min=True)
    yaw_rate = y.float("max_rate_rad_s", min=0.0, exclusive_min=True)
    yaw_acc = y.float("max_acc_rad_s2", min=0.0, exclusive_min=True)
    yaw_jerk = y.float("max_jerk_rad_s3", min=0.0, exclusive_min=True)
    y.done()
    items = f.list("profiles")
    if not items:
        raise f.error("profiles", "at least one profile is required")
    profiles: list[ControllerProfile] = []
    names: set[str] = set()
    indices: set[int] = set()
    for i, item in enumerate(items):
        p = Fields(item, source, f"profiles[{i}]")
        name = p.str("name")
        index = p.int("index", min=0, max=255)
        if name in names:
            raise p.error("name", f"duplicate profile name {name!r}")
        if index in indices:
            raise p.error("index", f"duplicate profile index {index}")
        names.add(name)
        indices.add(index)
        desc = p.str("description", "")
        e_max = p.float("e_max_m", min=0.0, exclusive_min=True)
        vel = p.vec("max_vel_m_s", 3, min=0.0, exclusive_min=True)
        acc = p.vec("max_acc_m_s2", 3, min=0.0, exclusive_min=True)
        jerk = p.vec("max_jerk_m_s3", 3, min=0.0, exclusive_min=True)
        # physical sanity: this airframe cannot do more than this, reject typos early
        if max(vel) > 15.0:
            raise p.error("max_vel_m_s", f"{max(vel):g} m/s exceeds the airframe's 15 m/s")
        if max(acc) > 9.80665:
            raise p.error("max_acc_m_s2", f"{max(acc):g} m/s^2 exceeds 1 g, beyond this airframe")
        ys = p.float("yaw_max_step_rad", yaw_step, min=0.0, exclusive_min=True)
        yr = p.float("yaw_max_rate_rad_s", yaw_rate, min=0.0, exclusive_min=True)
        ya = p.float("yaw_max_acc_rad_s2", yaw_acc, min=0.0, exclusive_min=True)
        yj = p.float("yaw_max_jerk_rad_s3", yaw_jerk, min=0.0, exclusive_min=True)
        p.done()
        profiles.append(ControllerProfile(name=name, index=index, e_max_m=e_max, max_vel_m_s=vel,
                                          max_acc_m_s2=acc, max_jerk_m_s3=jerk, yaw_max_rate_rad_s=yr,
                                          yaw_max_acc_rad_s2=ya, yaw_max_jerk_rad_s3=yj,
                                          yaw_max_step_rad=ys, description=desc))
    default = f.str("default")
    if default not in names:
        raise f.error("default", f"{default!r} is not a profile name (have: {', '.join(sorted(names))})")
    f.done()
    return ProfileTable(tuple(sorted(profiles, key=lambda q: q.index)), default, source)


def load_profiles(path: str | Path = DEFAULT_PROFILES_PATH) -> ProfileTable:
    """Load and validate a profile table; raises ``ConfigError`` naming the file, line and field."""
    return parse_profiles(load_yaml(path), str(path))


def load_profiles_text(text: str, source: str = "<profiles>") -> ProfileTable:
    return parse_profiles(load_yaml_text(text, source), source)


def profile_to_params(profile: ControllerProfile) -> dict[str, float | int]:
    """PX4 parameter values that express a profile (horizontal = the smaller of the x / y limits)."""
    vx, vy, vz = profile.max_vel_m_s
    ax, ay, az = profile.max_acc_m_s2
    return {
        "MPC_XY_VEL_MAX": float(min(vx, vy)),
        "MPC_Z_VEL_MAX_UP": float(vz),
        "MPC_Z_VEL_MAX_DN": float(vz),
        "MPC_ACC_HOR": float(min(ax, ay)),
        "MPC_ACC_UP_MAX": float(az),
        "MPC_ACC_DOWN_MAX": float(az),
        "MPC_JERK_MAX": float(min(profile.max_jerk_m_s3)),
        "MPC_YAWRAUTO_MAX": float(math.degrees(profile.yaw_max_rate_rad_s)),
        "MPC_XY_ERR_MAX": float(profile.e_max_m),
        "ASV_CTRL_PROF": int(profile.index),
    }


def params_to_limits(params: dict, base: ControllerProfile) -> ControllerProfile:
    """A profile with ``base``'s values overridden by whichever PX4 parameters ``params`` holds.

    Raises ``ValueError`` naming the parameter when a value is not a finite positive number.  The
    result keeps ``base``'s name and index (``ASV_CTRL_PROF`` selects a profile; it is not a limit).
    Vertical velocity and acceleration are one limit per axis here: up and down take the smaller.
    """
    def get(name: str, current: float) -> float:
        if name not in params:
            return current
        v = params[name]
        if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v) or v <= 0:
            raise ValueError(f"parameter {name}: expected a finite number > 0, got {v!r}")
        return float(v)

    vx, vy, vz = base.max_vel_m_s
    ax, ay, az = base.max_acc_m_s2
    jx, jy, jz = base.max_jerk_m_s3
    vxy = get("MPC_XY_VEL_MAX", min(vx, vy))
    vz = min(get("MPC_Z_VEL_MAX_UP", vz), get("MPC_Z_VEL_MAX_DN", vz))
    axy = get("MPC_ACC_HOR", min(ax, ay))
    az = min(get("MPC_ACC_UP_MAX", az), get("MPC_ACC_DOWN_MAX", az))
    j = get("MPC_JERK_MAX", min(jx, jy, jz))
    yaw_rate = math.radians(get("MPC_YAWRAUTO_MAX", math.degrees(base.yaw_max_rate_rad_s)))
    e_max = get("MPC_XY_ERR_MAX", base.e_max_m)
    return replace(base, max_vel_m_s=(vxy, vxy, vz), max_acc_m_s2=(axy, axy, az),
                   max_jerk_m_s3=(j, j, j), yaw_max_rate_rad_s=yaw_rate, e_max_m=e_max)


__all__ = ["ConfigError", "ProfileTable", "PROFILE_PARAMS", "DEFAULT_PROFILES_PATH", "load_profiles",
           "load_profiles_text", "parse_profiles", "profile_to_params", "params_to_limits"]
