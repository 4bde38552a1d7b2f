"""Control Manager: choose the controller profile a segment needs and switch the autopilot to it.

For: the Primitive Supervisor (``companion.supervisor``), which asks for a profile per micro-action and
hands its limits to trajectory generation.  The seed (AIRobots, "Low Level Supervisory Control"): the
Control Manager selects the controller from the waypoint constraints and the operative mode; each
controller has trajectory constraints (max velocity, acceleration, jerk) that guarantee a maximum
position error e_max; it sends the controller and its constraints to the Primitive Supervisor.

Consumes: the profile table (``asv_common.profiles.ProfileTable``, from ``configs/profiles.yaml``: the
same rows and PX4 parameter map the simulator uses), a segment's constraints (``SegmentDemand``: max speed, min
clearance, error tolerance — the planner's ``SegmentConstraints`` has the same fields), the operative
mode (free flight, approach, contact), and a parameter client with ``async get(name)`` / ``async
set(name, value)`` (``mavlink_bridge.System.params``).
Produces: a ``ProfileChoice`` (profile, ``planner.motion_types.MotionLimits``, reason) and, on
``apply``, the PX4 parameters of that profile on the autopilot (``asv_common.profiles.px4_params``:
MPC_XY_VEL_MAX, MPC_Z_VEL_MAX_UP/DN, MPC_ACC_HOR, MPC_ACC_UP_MAX, MPC_ACC_DOWN_MAX, MPC_JERK_MAX,
MPC_YAWRAUTO_MAX, MPC_XY_ERR_MAX), always inside PX4's ranges (``configs/px4_defaults.yaml``, PX4's own
metadata: PX4 stores out-of-range values without a word), with speed limits that leave its position loop
room to correct, plus the vehicle's own settings from the config (``extra_params``, e.g. tuned gains),
written once.  The autopilot is any PX4: nothing here knows whether it is ``asv sim``.  The user's values of
everything changed (and of the parameters PX4 rewrites by itself when its limits are lowered) are read
first and put back by ``restore`` at the companion's exit.

Selection rule (pure, ``select``): among the profiles allowed in the operative mode, fastest first, the
first whose e_max is within the segment's tolerance and whose stopping distance at its top speed plus
e_max fits in the segment's clearance.  Nothing fits → ``ControlError`` before anything moves.
"""

from __future__ import annotations

import enum
import logging
import math
from dataclasses import dataclass, field
from typing import Any, Iterable, Mapping, Protocol

from asv_common.profiles import PX4_PROFILE_PARAMS, ControllerProfile, ProfileTable, UnknownProfileError, px4_params
from asv_common.px4 import SELF_REWRITTEN_PARAMS, clamp_param, param_ranges
from planner.motion_types import MotionLimits

log = logging.getLogger("asv.control_manager")

Vec3 = tuple[float, float, float]


class ControlError(ValueError):
    """No profile can meet a demand, an unknown profile, or the autopilot refused the switch."""


class OperativeMode(enum.Enum):
    """The seed's operative modes of the low-level hybrid automaton."""
    FREE_FLIGHT = "free_flight"
    APPROACH = "approach"
    CONTACT = "contact"


@dataclass(frozen=True, slots=True)
class SegmentDemand:
    """What a segment asks of the controller (the planner's ``SegmentConstraints`` fields).

    ``None`` = no demand on that quantity.
    """
    max_speed_m_s: float | None = None
    min_clearance_m: float | None = None
    e_max_m: float | None = None

    def __post_init__(self) -> None:
        for k in ("max_speed_m_s", "min_clearance_m", "e_max_m"):
            v = getattr(self, k)
            if v is None:
                continue
            if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v) or v <= 0:
                raise ControlError(f"{k}: must be a finite number > 0, got {v!r}")
            object.__setattr__(self, k, float(v))

    @staticmethod
    def of(obj: Any) -> "SegmentDemand":
        """From a ``SegmentDemand``, a planner ``SegmentConstraints``, a mapping, or None."""
        if obj is None:
            return SegmentDemand()
        if isinstance(obj, SegmentDemand):
            return obj
        get = obj.get if isinstance(obj, Mapping) else (lambda k, d=None: getattr(obj, k, d))
        clearance = get("min_clearance_m", None)
        if clearance is not None and isinstance(clearance, (int, float)) and math.isinf(clearance):
            clearance = None
        return SegmentDemand(get("max_speed_m_s", None), clearance, get("e_max_m", None))


@dataclass(frozen=True, slots=True)
class ProfileChoice:
    profile: ControllerProfile
    limits: MotionLimits
    mode: OperativeMode
    reason: str


DEFAULT_MODE_PROFILES: dict[OperativeMode, tuple[str, ...]] = {
    OperativeMode.FREE_FLIGHT: ("transit", "cont1", "cont2", "cont3"),
    OperativeMode.APPROACH: ("cont2", "cont3"),
    OperativeMode.CONTACT: ("cont3",),
}


class ParamClientLike(Protocol):
    async def get(self, name: str) -> int | float: ...

    async def set(self, name: str, value: int | float) -> int | float: ...


@dataclass(frozen=True, slots=True)
class SwitchRecord:
    """One profile switch on the autopilot (for logs, tests and the operator)."""
    profile: str
    params: dict = field(default_factory=dict)
    profile_param: bool = False        # whether ASV_CTRL_PROF was set too


class ControlManager:
    """Chooses profiles (pure ``select``) and switches the autopilot (``async apply``)."""

    def __init__(self, table: ProfileTable, params: ParamClientLike | None = None, *,
                 mode_profiles: Mapping[OperativeMode, Iterable[str]] | None = None,
                 airframe_max_jerk_m_s3: float | None = 10.0, speed_margin: float = 0.7,
                 ranges: Mapping[str, tuple] | None = None, extra_params: Iterable[tuple[str, float]] = (),
                 on_event: Any = None):
        """``airframe_max_jerk_m_s3``: the jerk the vehicle's attitude loop can follow (the seed's table
        allows 500-2000 m/s^3; an F450-class airframe follows about 10 — the simulator's airframe cap).
        The trajectory's jerk is capped there; None = the table's jerk.  ``speed_margin`` [0.5, 1]
        scales the trajectory's velocity limits below the autopilot's, so its own limiter/shaper can
        follow a moving reference.  Default 0.7, measured on asv sim (SimVehicle, transit circle of 4.5 m
        with acceleration feed-forward): at 0.9 / 0.8 of the limit its shaper failed 555 / 15 times and
        the vehicle drifted 2.8 / 2.3 m (p95); at 0.7, no failure and 0.13 m; the default mission
        through the supervisor succeeds at 0.7 and fails at 0.97 (tracking error on the tank circle)."""
        if airframe_max_jerk_m_s3 is not None and not (isinstance(airframe_max_jerk_m_s3, (int, float))
                                                       and math.isfinite(airframe_max_jerk_m_s3)
                                                       and airframe_max_jerk_m_s3 > 0):
            raise ControlError(f"airframe_max_jerk_m_s3: must be a finite number > 0, got {airframe_max_jerk_m_s3!r}")
        if not (isinstance(speed_margin, (int, float)) and 0.5 <= speed_margin <= 1.0):
            raise ControlError(f"speed_margin: must be in [0.5, 1], got {speed_margin!r}")
        self.airframe_max_jerk_m_s3 = airframe_max_jerk_m_s3
        self.speed_margin = float(speed_margin)
        self.speed_scale: dict[str, float] = {}     # learnt per profile by observe() (1 = the table's speed)
        self.min_speed_scale = 0.4
        self.table = table
        self.params = params
        mp = dict(DEFAULT_MODE_PROFILES if mode_profiles is None else mode_profiles)
        self.mode_profiles: dict[OperativeMode, tuple[str, ...]] = {}
        for mode in OperativeMode:
            names = tuple(n for n in mp.get(mode, ()) if n in table.names)
            if mode_profiles is not None:
                for n in mp.get(mode, ()):
                    self._profile(n, table)   # unknown name in the configuration -> ControlError
            if not names:
                names = tuple(table.names)
            self.mode_profiles[mode] = names
        self.active: ControllerProfile | None = None
        self.switches: list[SwitchRecord] = []
        self.ranges = dict(param_ranges() if ranges is None else ranges)
        self.extra_params: tuple[tuple[str, float], ...] = tuple((str(k), float(v)) for k, v in extra_params)
        self.on_event = on_event
        self.notes: list[dict] = []
        self.missing: set[str] = set()
        self._originals: dict[str, float] | None = None
        self._gains: dict[str, float] = {}
        self._clamped_noted: set[str] = set()

    # ------------------------------------------------------------------ choice (pure)
    def _profile(self, name: str, table: ProfileTable | None = None) -> ControllerProfile:
        try:
            return (self.table if table is None else table).by_name(name)
        except UnknownProfileError as exc:
            raise ControlError(str(exc)) from None

    def select(self, demand: Any = None, mode: OperativeMode = OperativeMode.FREE_FLIGHT, *,
               profile: str | None = None) -> ProfileChoice:
        """The profile for ``demand`` in ``mode`` (or the named ``profile``, checked against both)."""
        if not isinstance(mode, OperativeMode):
            try:
                mode = OperativeMode(mode)
            except ValueError:
                raise ControlError(f"unknown operative mode {mode!r} "
                                   f"(known: {', '.join(m.value for m in OperativeMode)})") from None
        d = SegmentDemand.of(demand)
        if profile is not None:
            p = self._profile(profile)
            problem = self._misfit(p, d)
            if problem:
                raise ControlError(f"profile {p.name} cannot meet the segment: {problem}")
            return ProfileChoice(p, self.limits_of(p, d), mode, "requested")
        candidates = sorted((self._profile(n) for n in self.mode_profiles[mode]),
                            key=lambda p: (-min(p.max_vel_m_s[:2]), p.index))
        problems = []
        for p in candidates:
            problem = self._misfit(p, d)
            if not problem:
                why = f"fastest profile for {mode.value} meeting the segment"
                return ProfileChoice(p, self.limits_of(p, d), mode, why)
            problems.append(f"{p.name}: {problem}")
        raise ControlError(f"no controller profile for {mode.value} meets the segment ({'; '.join(problems)})")

    def limits_of(self, p: ControllerProfile, demand: Any = None) -> MotionLimits:
        """The trajectory limits handed to trajectory generation for ``p`` under ``demand``."""
        d = SegmentDemand.of(demand)
        return MotionLimits.from_profile(p, d.max_speed_m_s, max_jerk_cap_m_s3=self.airframe_max_jerk_m_s3,
                                         speed_margin=self.speed_margin * self.speed_scale.get(p.name, 1.0))

    def observe(self, profile: str, p95_error_m: float, cycles: int) -> float:
        """Learn from a flown primitive how fast this vehicle can follow ``profile`` within its e_max.

        A controller that trails the reference by a lag makes an error of about speed x lag, so when the
        95th percentile of the tracking error exceeds 0.9 e_max the profile's speed is scaled by
        0.9 e_max / p95 (never below ``min_speed_scale``); when it stays under half of e_max the scale
        relaxes back towards 1.  Short primitives (< 100 cycles) teach nothing.  Returns the scale.
        """
        p = self._profile(profile)
        scale = self.speed_scale.get(p.name, 1.0)
        if cycles < 100 or not math.isfinite(p95_error_m) or p95_error_m <= 0:
            return scale
        target = 0.9 * p.e_max_m
        if p95_error_m > target:
            scale = max(self.min_speed_scale, scale * target / p95_error_m)
        elif p95_error_m < 0.5 * p.e_max_m:
            scale = min(1.0, scale * 1.1)
        self.speed_scale[p.name] = scale
        return scale

    @staticmethod
    def _misfit(p: ControllerProfile, d: SegmentDemand) -> str:
        if d.e_max_m is not None and p.e_max_m > d.e_max_m + 1e-12:
            return f"e_max {p.e_max_m:g} m > tolerance {d.e_max_m:g} m"
        if d.min_clearance_m is not None:
            need = p.stopping_distance_m(d.max_speed_m_s) + p.e_max_m
            if need > d.min_clearance_m:
                return f"stop distance + e_max {need:.2f} m > clearance {d.min_clearance_m:g} m"
        return ""

    # ------------------------------------------------------------------ switching (async)
    def autopilot_values(self, p: ControllerProfile) -> dict[str, float]:
        """The autopilot parameters that express ``p``: PX4's map of the profile (``px4_params``) inside
        PX4's ranges, with speed limits that leave the position loop room to correct — in offboard PX4 clips
        feed-forward plus correction at MPC_XY_VEL_MAX, so a limit equal to the trajectory's speed leaves the
        vehicle lagging (docs/px4.md): the limit is the trajectory's speed plus MPC_XY_P x 2 e_max (the
        correction asked at the supervisor's failure threshold), likewise vertically with MPC_Z_P."""
        values = dict(px4_params(p))
        kxy = float(self._gains.get("MPC_XY_P", 0.95))
        kz = float(self._gains.get("MPC_Z_P", 1.0))
        scale = self.speed_margin * self.speed_scale.get(p.name, 1.0)
        vxy = min(p.max_vel_m_s[0], p.max_vel_m_s[1]) * scale
        vz = p.max_vel_m_s[2] * scale
        values["MPC_XY_VEL_MAX"] = max(values["MPC_XY_VEL_MAX"], vxy + kxy * 2 * p.e_max_m)
        values["MPC_Z_VEL_MAX_UP"] = max(values["MPC_Z_VEL_MAX_UP"], vz + kz * 2 * p.e_max_m)
        values["MPC_Z_VEL_MAX_DN"] = max(values["MPC_Z_VEL_MAX_DN"], vz + kz * 2 * p.e_max_m)
        out = {}
        for name, v in values.items():
            v2, moved = clamp_param(name, v, self.ranges)
            if moved and name not in self._clamped_noted:
                self._clamped_noted.add(name)
                self._note("param_clamped", name=name, wanted=round(v, 6), set=v2,
                           reason="outside PX4's range for it")
            out[name] = v2
        return out

    def _note(self, kind: str, **detail) -> None:
        self.notes.append({"kind": kind, **detail})
        if self.on_event is not None:
            self.on_event(kind, **detail)
        log.info("%s %s", kind, detail)

    async def _snapshot(self) -> None:
        """Once, before the first write: the user's values of everything this manager may change (restored
        by ``restore``), PX4's position gains (for the speed headroom), and which parameters are missing."""
        if self._originals is not None or self.params is None:
            return
        import asyncio
        self._originals = {}
        names = list(dict.fromkeys(list(PX4_PROFILE_PARAMS) + list(SELF_REWRITTEN_PARAMS)
                                   + [k for k, _ in self.extra_params] + ["MPC_XY_P", "MPC_Z_P"]))
        # all at once: a parameter the autopilot lacks costs its retries' time, in parallel, not in a row
        got = await asyncio.gather(*(self.params.get(n) for n in names), return_exceptions=True)
        for name, value in zip(names, got):
            if isinstance(value, BaseException):   # ParamError / timeout: the autopilot has no such parameter
                if isinstance(value, asyncio.CancelledError):
                    raise value
                self.missing.add(name)
                self._note("param_missing", name=name, reason=str(value)[:120])
            else:
                self._originals[name] = float(value)
        for k in ("MPC_XY_P", "MPC_Z_P"):
            if k in self._originals:
                self._gains[k] = self._originals[k]
        for name, value in self.extra_params:       # vehicle-specific settings from the config, once
            if name in self.missing:
                continue
            v, _ = clamp_param(name, value, self.ranges)
            if await self._set(name, v):
                if name in ("MPC_XY_P", "MPC_Z_P"):
                    self._gains[name] = v

    async def _set(self, name: str, value: float) -> bool:
        """Write one parameter; False (and an event) when the autopilot refuses it or keeps another value."""
        try:
            got = await self.params.set(name, value)
        except Exception as exc:
            self._note("param_refused", name=name, wanted=value, reason=str(exc)[:160])
            return False
        if (isinstance(got, (int, float)) and math.isfinite(got)
                and abs(float(got) - value) > 1e-3 * max(1.0, abs(value))):
            self._note("param_refused", name=name, wanted=value, got=float(got),
                       reason="the autopilot kept another value")
            return False
        return True

    async def apply(self, profile: ControllerProfile | str) -> SwitchRecord:
        """Switch the autopilot to ``profile`` through its parameters.

        A parameter the autopilot lacks is skipped (an event); one it refuses or answers with another value
        keeps the autopilot's own value (an event) and, for a speed limit, the profile is flown slower
        (its speed scale halves, never below ``min_speed_scale``).  ``ControlError`` only when the link does
        not answer at all."""
        p = self._profile(profile) if isinstance(profile, str) else profile
        if self.params is None:
            self.active = p
            rec = SwitchRecord(p.name)
            self.switches.append(rec)
            return rec
        try:
            await self._snapshot()
            values = self.autopilot_values(p)
            written: dict[str, float] = {}
            for name, value in values.items():
                if name in self.missing:
                    continue
                if await self._set(name, value):
                    written[name] = value
                elif name in ("MPC_XY_VEL_MAX", "MPC_Z_VEL_MAX_UP", "MPC_Z_VEL_MAX_DN"):
                    scale = max(self.min_speed_scale, 0.5 * self.speed_scale.get(p.name, 1.0))
                    self.speed_scale[p.name] = scale
                    self._note("profile_derated", profile=p.name, speed_scale=scale,
                               reason=f"{name} not taken: the autopilot's own limit stays")
        except ControlError:
            raise
        except Exception as exc:
            raise ControlError(f"switch to {p.name} refused: {exc}") from exc
        self.active = p
        rec = SwitchRecord(p.name, written, False)
        self.switches.append(rec)
        log.info("controller profile %s (index %d)", p.name, p.index)
        return rec

    async def restore(self) -> dict[str, float]:
        """Put back the user's values of every parameter this manager changed (the companion's exit);
        returns what was restored.  Never raises: a value that cannot be restored is an event."""
        if self.params is None or not self._originals:
            return {}
        done = {}
        for name, value in self._originals.items():
            if name in self.missing:
                continue
            try:
                if await self._set(name, value):
                    done[name] = value
            except Exception as exc:   # the link is gone at exit: say it
                self._note("param_not_restored", name=name, reason=str(exc)[:120])
        self._note("params_restored", count=len(done))
        return done


__all__ = ["ControlError", "ControlManager", "OperativeMode", "ProfileChoice", "SegmentDemand", "SwitchRecord"]
