"""Controller profiles: the seed's Control Manager table, its one file parser and its PX4 parameters.

What it is for: the low-level supervisory control of the seed (AIRobots, "Integrated Planning and
Execution for an Aerial Service Vehicle", Control Manager) picks, per motion primitive, a controller
whose trajectory limits (max velocity, acceleration, jerk per axis and the yaw row) keep the position
error within ``e_max``.  The companion's Control Manager chooses a profile and sets it on the autopilot
as PX4 parameters; the planner turns it into trajectory limits (``planner.motion_types.MotionLimits
.from_profile``); the simulated autopilot applies the MPC_* values written.  This module is the one
place all of them read it from.

Consumes: ``configs/profiles.yaml`` (``load_profiles``; errors name file:line:field).  Produces:
``ControllerProfile`` rows in a ``ProfileTable``, ``px4_params(profile) -> dict`` and its inverse
``params_to_profile(params, base)``.

PX4 parameter semantics (PX4 mc_pos_control): MPC_XY_VEL_MAX, MPC_Z_VEL_MAX_UP, MPC_Z_VEL_MAX_DN (m/s),
MPC_ACC_HOR, MPC_ACC_UP_MAX, MPC_ACC_DOWN_MAX (m/s^2), MPC_JERK_MAX (m/s^3), MPC_YAWRAUTO_MAX (deg/s)
and MPC_XY_ERR_MAX (PX4: the horizontal error beyond which the velocity feed-forward is reduced; here
the profile's e_max).  PX4 limits horizontal speed and acceleration as norms, so the horizontal value
is the smaller of the profile's x and y limits; up and down share the profile's z limit.  (``asv sim``
has its own optional ``ASV_CTRL_PROF``, which writes a profile's values when set; a stock PX4 has no such
parameter, so it is not part of this map.)
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace
from pathlib import Path
from typing import Any, Mapping

from asv_common.resources import config_path
from asv_common.yamlio import ConfigError, Fields, load_yaml, load_yaml_text

Vec3 = tuple[float, float, float]

G_M_S2 = 9.80665
#: Physical sanity bounds of this airframe class: a row beyond them is a typo, refused at load.
MAX_PROFILE_SPEED_M_S = 15.0
MAX_PROFILE_ACC_M_S2 = G_M_S2

#: The PX4 parameters a profile sets (all REAL32), in the order they are written.
PX4_PROFILE_PARAMS = ("MPC_XY_VEL_MAX", "MPC_Z_VEL_MAX_UP", "MPC_Z_VEL_MAX_DN", "MPC_ACC_HOR",
                      "MPC_ACC_UP_MAX", "MPC_ACC_DOWN_MAX", "MPC_JERK_MAX", "MPC_YAWRAUTO_MAX",
                      "MPC_XY_ERR_MAX")


class UnknownProfileError(LookupError):
    """No profile of that name or index in the table."""


@dataclass(frozen=True, slots=True)
class ControllerProfile:
    """One row of the seed's Control Manager table (configs/profiles.yaml).

    Velocity, acceleration and jerk are per local NED axis (north, east, down); the yaw row bounds the
    yaw step (the error the controller guarantees, the table's Δθ_max), rate, acceleration and jerk.
    """

    name: str
    index: int
    e_max_m: float
    max_vel_m_s: Vec3
    max_acc_m_s2: Vec3
    max_jerk_m_s3: Vec3
    yaw_max_step_rad: float
    yaw_max_rate_rad_s: float
    yaw_max_acc_rad_s2: float
    yaw_max_jerk_rad_s3: float
    description: str = ""

    def stopping_distance_m(self, max_speed_m_s: float | None = None) -> float:
        """Worst-axis distance to stop from the top speed (capped at ``max_speed_m_s``), jerk-limited
        trapezoid: v²/2a + v·a/2j."""
        vel = self.max_vel_m_s if max_speed_m_s is None else tuple(min(v, max_speed_m_s) for v in self.max_vel_m_s)
        return max(v * v / (2 * a) + v * a / (2 * j)
                   for v, a, j in zip(vel, self.max_acc_m_s2, self.max_jerk_m_s3))


@dataclass(frozen=True, slots=True)
class ProfileTable:
    """The validated profile table, sorted by index; ``default`` is the profile named by the file's
    ``default`` (the first listed when the file names none)."""

    profiles: tuple[ControllerProfile, ...]
    default_name: str
    source: str = ""

    def by_name(self, name: str) -> ControllerProfile:
        for p in self.profiles:
            if p.name == name:
                return p
        raise UnknownProfileError(f"unknown controller profile {name!r} (known: {', '.join(self.names)})")

    def by_index(self, index: int) -> ControllerProfile:
        for p in self.profiles:
            if p.index == index:
                return p
        raise UnknownProfileError(f"no controller profile with index {index} "
                                  f"(known: {', '.join(str(p.index) for p in self.profiles)})")

    @property
    def names(self) -> tuple[str, ...]:
        return tuple(p.name for p in self.profiles)

    @property
    def default(self) -> ControllerProfile:
        return self.by_name(self.default_name)


def parse_profiles(data: Any, source: str = "<profiles>") -> ProfileTable:
    """A ``ProfileTable`` from loaded YAML; ``ConfigError`` naming the file, line and field."""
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
    names: list[str] = []
    indices: set[int] = set()
    for i, item in enumerate(items):
        p = Fields(item, source, f"profiles[{i}]")
        name = p.str("name")
        index = p.int("index", min=0, max=255)
        if name in names:
            raise p.error("name", f"duplicate profile name {name!r}")
        if index in indices:
            raise p.error("index", f"duplicate profile index {index}")
        names.append(name)
        indices.add(index)
        desc = p.str("description", "")
        e_max = p.float("e_max_m", min=0.0, exclusive_min=True)
        vel = p.vec("max_vel_m_s", 3, min=0.0, exclusive_min=True)
        acc = p.vec("max_acc_m_s2", 3, min=0.0, exclusive_min=True)
        jerk = p.vec("max_jerk_m_s3", 3, min=0.0, exclusive_min=True)
        # physical sanity: this airframe cannot do more than this, reject typos early
        if max(vel) > MAX_PROFILE_SPEED_M_S:
            raise p.error("max_vel_m_s", f"{max(vel):g} m/s exceeds the airframe's {MAX_PROFILE_SPEED_M_S:g} m/s")
        if max(acc) > MAX_PROFILE_ACC_M_S2:
            raise p.error("max_acc_m_s2", f"{max(acc):g} m/s^2 exceeds 1 g, beyond this airframe")
        ys = p.float("yaw_max_step_rad", yaw_step, min=0.0, exclusive_min=True)
        yr = p.float("yaw_max_rate_rad_s", yaw_rate, min=0.0, exclusive_min=True)
        ya = p.float("yaw_max_acc_rad_s2", yaw_acc, min=0.0, exclusive_min=True)
        yj = p.float("yaw_max_jerk_rad_s3", yaw_jerk, min=0.0, exclusive_min=True)
        p.done()
        profiles.append(ControllerProfile(name=name, index=index, e_max_m=e_max,
                                          max_vel_m_s=vel, max_acc_m_s2=acc,  # type: ignore[arg-type]
                                          max_jerk_m_s3=jerk,  # type: ignore[arg-type]
                                          yaw_max_step_rad=ys, yaw_max_rate_rad_s=yr, yaw_max_acc_rad_s2=ya,
                                          yaw_max_jerk_rad_s3=yj, description=desc))
    default = f.str("default", names[0])
    if default not in names:
        raise f.error("default", f"{default!r} is not a profile name (known: {', '.join(names)})")
    f.done()
    return ProfileTable(tuple(sorted(profiles, key=lambda q: q.index)), default, source)


def default_profiles_path() -> Path:
    """The shipped ``profiles.yaml``."""
    return config_path("profiles.yaml")


def load_profiles(path: str | Path | None = None) -> ProfileTable:
    """Load and validate a profile table (the shipped one when ``path`` is None); ``ConfigError``
    naming the file, line and field."""
    path = default_profiles_path() if path is None else path
    return parse_profiles(load_yaml(path), str(path))


def load_profiles_text(text: str, source: str = "<profiles>") -> ProfileTable:
    return parse_profiles(load_yaml_text(text, source), source)


def px4_params(profile: ControllerProfile) -> dict[str, float]:
    """The PX4 parameter values that express a profile (``PX4_PROFILE_PARAMS``, all floats)."""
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
    }


def params_to_profile(params: Mapping[str, Any], base: ControllerProfile) -> ControllerProfile:
    """``base`` with its limits overridden by whichever of ``PX4_PROFILE_PARAMS`` ``params`` holds.

    The inverse of ``px4_params`` (``params_to_profile(px4_params(p), p)`` has ``p``'s limits, with
    x and y at the horizontal value).  Raises ``ValueError`` naming the parameter when a value is not a
    finite number > 0.  Keeps ``base``'s name, index and yaw step.  Vertical velocity and acceleration
    are one limit per axis here: up and down take the smaller.  Other names in ``params`` are ignored.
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


__all__ = ["ConfigError", "ControllerProfile", "G_M_S2", "MAX_PROFILE_ACC_M_S2", "MAX_PROFILE_SPEED_M_S",
           "PX4_PROFILE_PARAMS", "ProfileTable", "UnknownProfileError", "default_profiles_path", "load_profiles",
           "load_profiles_text", "params_to_profile", "parse_profiles", "px4_params"]
