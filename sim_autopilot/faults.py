"""Vehicle faults of ``asv sim``: a fault script and live injection (PX4's MAV_CMD_INJECT_FAILURE).

What it is for: testing how the autopilot and the companion react to a failing vehicle.  A fault is
one of

  gps_loss         the position estimate is lost: no valid local/global position (LOCAL_POSITION_NED and
                   GLOBAL_POSITION_INT stop, GPS_RAW_INT reports no fix, SYS_STATUS clears the GPS health
                   bit); the commander reacts as PX4's does (mav_commander.py: Descend without position);
  telemetry_stale  the named streams stop (``streams``, default: the position, attitude and battery
                   streams); heartbeats go on, so the link looks alive while its data grows old;
  battery_sag      the pack's terminal voltage drops by ``sag_v`` volts (a weak cell, a cold pack);
  battery_low      the charge jumps to ``remaining`` (fraction), as a pack that was not full would show;
  weak_motor       rotor ``motor`` (1..4) gives only ``thrust_factor`` of its commanded throttle;
  gust             a wind gust of ``speed_m_s`` from ``direction_deg`` (the direction it blows towards,
                   degrees from north, clockwise) and ``down_m_s``, ramped in and out over ``ramp_s``.

A fault starts at ``at_s`` (simulation seconds since start) and lasts ``duration_s`` (omitted: to the
end).  The script (``asv sim --faults FILE``) is YAML, validated with ``file:line: field`` errors:

    faults:
      - {at_s: 20, fault: gps_loss, duration_s: 10}
      - {at_s: 5, fault: weak_motor, motor: 2, thrust_factor: 0.7}

Live injection follows PX4's MAV_CMD_INJECT_FAILURE (param1 FAILURE_UNIT, param2 FAILURE_TYPE,
param3 instance, 0 = all), refused (DENIED) unless the parameter SYS_FAILURE_EN is 1, as on PX4:

  unit              type                            fault here
  SENSOR_GPS (4)    OFF (1)                         gps_loss          (PX4 SITL: ``failure gps off``)
  SENSOR_GPS        OK (0)                          gps_loss ends
  SYSTEM_MOTOR(101) OFF; WRONG (4) with param4      weak_motor, instance = motor, factor 0 (OFF) or param4
  SYSTEM_BATTERY    OFF / WRONG with param4         battery_low (remaining = param4, OFF: 0.0)
  (100)             SLOW (5) with param4            battery_sag (sag_v = param4, default 1.5 V)
  SYSTEM_MAVLINK_   OFF / STUCK (2)                 telemetry_stale (the default streams)
  SIGNAL (105)
  any               OK                              every fault of that unit ends

param5 (asv sim only; PX4 ignores it) is a duration in seconds (0: until OK).  Gusts have no PX4 failure
unit: they come from the script only.  Other combinations are answered UNSUPPORTED, as PX4's failure
injection module does for those it does not implement.

Pure and synchronous: ``FaultInjector.update(t_s)`` is called every control tick with simulation time and
returns the effects now in force (``FaultEffects``), plus the status texts to send.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from pathlib import Path

from asv_common.yamlio import ConfigError, Fields, load_yaml

FAULT_KINDS = ("gps_loss", "telemetry_stale", "battery_sag", "battery_low", "weak_motor", "gust")

#: streams a ``telemetry_stale`` fault stops when it names none
DEFAULT_STALE_STREAMS = ("LOCAL_POSITION_NED", "GLOBAL_POSITION_INT", "ATTITUDE", "ATTITUDE_QUATERNION",
                         "GPS_RAW_INT", "SYS_STATUS", "BATTERY_STATUS", "ALTITUDE", "VFR_HUD",
                         "POSITION_TARGET_LOCAL_NED", "EXTENDED_SYS_STATE", "DISTANCE_SENSOR")
STREAM_NAMES = DEFAULT_STALE_STREAMS + ("HOME_POSITION", "MISSION_CURRENT", "SYSTEM_TIME")
MAX_FAULTS = 1000
MAX_TIME_S = 1e6

# MAVLink FAILURE_UNIT / FAILURE_TYPE (common.xml)
UNIT_GPS, UNIT_BATTERY, UNIT_MOTOR, UNIT_MAVLINK = 4, 100, 101, 105
TYPE_OK, TYPE_OFF, TYPE_STUCK, TYPE_GARBAGE, TYPE_WRONG, TYPE_SLOW = 0, 1, 2, 3, 4, 5


@dataclass(frozen=True, slots=True)
class Fault:
    """One fault: what, when (simulation seconds), for how long (None: to the end), and its size."""

    fault: str
    at_s: float = 0.0
    duration_s: float | None = None
    streams: tuple[str, ...] = DEFAULT_STALE_STREAMS
    sag_v: float = 1.5
    remaining: float = 0.12
    motor: int = 1
    thrust_factor: float = 0.7
    speed_m_s: float = 5.0
    direction_deg: float = 0.0
    down_m_s: float = 0.0
    ramp_s: float = 1.0
    source: str = "script"        # script | MAVLink

    def end_s(self) -> float:
        return math.inf if self.duration_s is None else self.at_s + self.duration_s

    def describe(self) -> str:
        extra = {"telemetry_stale": lambda: f" streams={','.join(self.streams)}",
                 "battery_sag": lambda: f" sag_v={self.sag_v:g}",
                 "battery_low": lambda: f" remaining={self.remaining:g}",
                 "weak_motor": lambda: f" motor={self.motor} thrust_factor={self.thrust_factor:g}",
                 "gust": lambda: f" speed_m_s={self.speed_m_s:g} direction_deg={self.direction_deg:g}",
                 }.get(self.fault, lambda: "")()
        dur = "" if self.duration_s is None else f" for {self.duration_s:g} s"
        return f"{self.fault}{extra}{dur}"


@dataclass(frozen=True, slots=True)
class FaultEffects:
    """What the faults in force do right now (no fault: the defaults)."""

    position_valid: bool = True
    stale_streams: frozenset = frozenset()
    battery_sag_v: float = 0.0
    motor_factors: tuple[float, float, float, float] = (1.0, 1.0, 1.0, 1.0)
    gust_ned_m_s: tuple[float, float, float] = (0.0, 0.0, 0.0)


NO_FAULTS = FaultEffects()


def parse_fault(data, source: str, path: str) -> Fault:
    f = Fields(data, source, path)
    kind = f.str("fault", choices=FAULT_KINDS)
    at = f.float("at_s", 0.0, min=0.0, max=MAX_TIME_S)
    dur = f.float("duration_s", None, min=0.0, max=MAX_TIME_S, exclusive_min=True)
    kw: dict = {}
    if kind == "telemetry_stale":
        if f.has("streams"):
            streams = f.list("streams")
            if not streams or len(streams) > len(STREAM_NAMES):
                raise f.error("streams", f"expected 1..{len(STREAM_NAMES)} stream names")
            for s in streams:
                if s not in STREAM_NAMES:
                    raise f.error("streams", f"unknown stream {str(s)[:40]!r} (streams: {', '.join(STREAM_NAMES)})")
            kw["streams"] = tuple(dict.fromkeys(streams))
    elif kind == "battery_sag":
        kw["sag_v"] = f.float("sag_v", 1.5, min=0.0, max=50.0, exclusive_min=True)
    elif kind == "battery_low":
        kw["remaining"] = f.float("remaining", 0.12, min=0.0, max=1.0)
    elif kind == "weak_motor":
        kw["motor"] = f.int("motor", 1, min=1, max=4)
        kw["thrust_factor"] = f.float("thrust_factor", 0.7, min=0.0, max=1.0)
    elif kind == "gust":
        kw["speed_m_s"] = f.float("speed_m_s", 5.0, min=0.0, max=30.0)
        kw["direction_deg"] = f.float("direction_deg", 0.0, min=-360.0, max=360.0)
        kw["down_m_s"] = f.float("down_m_s", 0.0, min=-10.0, max=10.0)
        kw["ramp_s"] = f.float("ramp_s", 1.0, min=0.0, max=600.0)
    f.done()
    return Fault(kind, at, dur, **kw)


def parse_fault_script(data, source: str = "<faults>") -> tuple[Fault, ...]:
    f = Fields(data if data is not None else {}, source)
    items = f.list("faults", [])
    f.done()
    if len(items) > MAX_FAULTS:
        raise f.error("faults", f"{len(items)} faults, at most {MAX_FAULTS}")
    line = getattr(f.data, "line_of", lambda k: None)("faults")
    out = []
    for i, item in enumerate(items):
        if not isinstance(item, dict):
            raise ConfigError(f"expected a mapping, got {type(item).__name__}", source=source, line=line,
                              field=f"faults[{i}]")
        out.append(parse_fault(item, source, f"faults[{i}]"))
    return tuple(sorted(out, key=lambda x: x.at_s))


def load_fault_script(path: str | Path) -> tuple[Fault, ...]:
    """The faults of a script file; ``ConfigError`` (``file:line: field: problem``) when it is bad."""
    return parse_fault_script(load_yaml(path), str(path))


@dataclass(slots=True)
class InjectReply:
    ok: bool
    unsupported: bool = False
    text: str = ""


@dataclass
class FaultInjector:
    """The faults of a script plus those injected live; ``update(t_s)`` gives the effects in force."""

    scheduled: list[Fault] = field(default_factory=list)
    t_s: float = 0.0
    active: list[Fault] = field(default_factory=list)
    texts: list[str] = field(default_factory=list)      # status texts to send (start / end of a fault)
    log: list[tuple[float, str]] = field(default_factory=list)
    pending_remaining: float | None = None               # a battery_low fault that started: set the charge
    effects: FaultEffects = NO_FAULTS

    def __post_init__(self):
        self.scheduled = sorted(self.scheduled, key=lambda x: x.at_s)

    def add(self, fault: Fault) -> None:
        self.scheduled.append(fault)
        self.scheduled.sort(key=lambda x: x.at_s)

    def end(self, kinds: tuple[str, ...], reason: str = "OK") -> int:
        ended = [x for x in self.active if x.fault in kinds]
        for x in ended:
            self.active.remove(x)
            self._note(f"Fault ended: {x.fault} ({reason})")
        return len(ended)

    def _note(self, text: str) -> None:
        self.texts.append(text)
        self.log.append((round(self.t_s, 3), text))

    def update(self, t_s: float) -> FaultEffects:
        self.t_s = t_s
        while self.scheduled and self.scheduled[0].at_s <= t_s:
            x = self.scheduled.pop(0)
            self.active.append(x)
            self._note(f"Fault injected: {x.describe()}")
            if x.fault == "battery_low":
                self.pending_remaining = x.remaining
        for x in [x for x in self.active if t_s >= x.end_s()]:
            self.active.remove(x)
            self._note(f"Fault ended: {x.fault}")
        self.effects = self._effects(t_s)
        return self.effects

    def _effects(self, t_s: float) -> FaultEffects:
        if not self.active:
            return NO_FAULTS
        pos_ok = True
        stale: set[str] = set()
        sag = 0.0
        motors = [1.0, 1.0, 1.0, 1.0]
        gust = [0.0, 0.0, 0.0]
        for x in self.active:
            if x.fault == "gps_loss":
                pos_ok = False
            elif x.fault == "telemetry_stale":
                stale.update(x.streams)
            elif x.fault == "battery_sag":
                sag += x.sag_v
            elif x.fault == "weak_motor":
                motors[x.motor - 1] *= x.thrust_factor
            elif x.fault == "gust":
                k = 1.0
                if x.ramp_s > 0:
                    k = min(1.0, (t_s - x.at_s) / x.ramp_s, (x.end_s() - t_s) / x.ramp_s)
                    k = max(0.0, k)
                    k = 0.5 - 0.5 * math.cos(math.pi * k)       # a 1-cosine ramp, as gust models use
                d = math.radians(x.direction_deg)
                gust[0] += k * x.speed_m_s * math.cos(d)
                gust[1] += k * x.speed_m_s * math.sin(d)
                gust[2] += k * x.down_m_s
        return FaultEffects(pos_ok, frozenset(stale), sag, tuple(motors), tuple(gust))

    # ---- MAV_CMD_INJECT_FAILURE -------------------------------------------------------------------------
    def inject(self, unit: float, ftype: float, instance: float, p4: float, p5: float) -> InjectReply:
        """PX4's MAV_CMD_INJECT_FAILURE (the caller checks SYS_FAILURE_EN); see the module docstring."""
        vals = (unit, ftype, instance)
        if not all(isinstance(v, (int, float)) and math.isfinite(v) and v == int(v) for v in vals):
            return InjectReply(False, text="unit, type and instance must be whole numbers")
        unit, ftype, inst = int(unit), int(ftype), int(instance)
        dur = p5 if isinstance(p5, (int, float)) and math.isfinite(p5) and 0 < p5 <= MAX_TIME_S else None
        opt = p4 if isinstance(p4, (int, float)) and math.isfinite(p4) else None
        kinds = {UNIT_GPS: ("gps_loss",), UNIT_MOTOR: ("weak_motor",), UNIT_BATTERY: ("battery_low", "battery_sag"),
                 UNIT_MAVLINK: ("telemetry_stale",)}.get(unit)
        if kinds is None:
            return InjectReply(False, unsupported=True, text=f"failure unit {unit} not simulated")
        if ftype == TYPE_OK:
            if unit == UNIT_MOTOR and inst:
                ended = [x for x in self.active if x.fault == "weak_motor" and x.motor == inst]
                for x in ended:
                    self.active.remove(x)
                    self._note(f"Fault ended: weak_motor {inst} (OK)")
            else:
                self.end(kinds)
            self.effects = self._effects(self.t_s)
            return InjectReply(True, text="failure cleared")
        now = self.t_s
        if unit == UNIT_GPS and ftype == TYPE_OFF:
            f = Fault("gps_loss", now, dur, source="MAVLink")
        elif unit == UNIT_MAVLINK and ftype in (TYPE_OFF, TYPE_STUCK):
            f = Fault("telemetry_stale", now, dur, source="MAVLink")
        elif unit == UNIT_MOTOR and ftype in (TYPE_OFF, TYPE_WRONG):
            if not 0 <= inst <= 4:
                return InjectReply(False, text=f"motor instance {inst} outside 0..4")
            factor = 0.0 if ftype == TYPE_OFF else (opt if opt is not None else 0.7)
            if not 0.0 <= factor <= 1.0:
                return InjectReply(False, text=f"thrust factor {factor:g} outside 0..1")
            for m in ([inst] if inst else [1, 2, 3, 4]):
                self.add(Fault("weak_motor", now, dur, motor=m, thrust_factor=factor, source="MAVLink"))
            self.update(now)
            return InjectReply(True, text="motor failure injected")
        elif unit == UNIT_BATTERY and ftype in (TYPE_OFF, TYPE_WRONG):
            rem = 0.0 if ftype == TYPE_OFF else (opt if opt is not None else 0.12)
            if not 0.0 <= rem <= 1.0:
                return InjectReply(False, text=f"remaining {rem:g} outside 0..1")
            f = Fault("battery_low", now, dur, remaining=rem, source="MAVLink")
        elif unit == UNIT_BATTERY and ftype == TYPE_SLOW:
            sag = opt if opt is not None else 1.5
            if not 0.0 < sag <= 50.0:
                return InjectReply(False, text=f"sag {sag:g} V outside 0..50")
            f = Fault("battery_sag", now, dur, sag_v=sag, source="MAVLink")
        else:
            return InjectReply(False, unsupported=True, text=f"failure type {ftype} of unit {unit} not simulated")
        self.add(f)
        self.update(now)
        return InjectReply(True, text=f"{f.fault} injected")


__all__ = ["DEFAULT_STALE_STREAMS", "FAULT_KINDS", "Fault", "FaultEffects", "FaultInjector", "InjectReply",
           "NO_FAULTS", "STREAM_NAMES", "load_fault_script", "parse_fault_script"]
