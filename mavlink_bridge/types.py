"""Typed values of the MAVLink bridge: vehicle state, setpoints, mission items, events, PX4 modes.

Consumes nothing; produced by ``telemetry`` (state), consumed by everyone who reads the vehicle.
All values are frozen, slotted dataclasses.  Frames and units are in the names: local NED metres,
radians, seconds.  ``*_time_s`` fields are the bridge clock's time when the value arrived (the clock
given to ``System.connect``; ``None`` = never received).  PX4 mode encoding (custom_mode =
main_mode << 16 | sub_mode << 24) follows PX4's ``px4_custom_mode.h``.
"""

from __future__ import annotations

import enum
import math
import os
from dataclasses import dataclass, field

os.environ.setdefault("MAVLINK20", "1")
from pymavlink.dialects.v20 import common as mavlink  # noqa: E402

Vec3 = tuple[float, float, float]

# ---------------------------------------------------------------------------------------------- PX4 modes

PX4_MODES: dict[str, tuple[int, int]] = {
    "MANUAL": (1, 0),
    "ALTCTL": (2, 0),
    "POSCTL": (3, 0),
    "AUTO.READY": (4, 1),
    "AUTO.TAKEOFF": (4, 2),
    "AUTO.LOITER": (4, 3),
    "AUTO.MISSION": (4, 4),
    "AUTO.RTL": (4, 5),
    "AUTO.LAND": (4, 6),
    "AUTO.FOLLOW_TARGET": (4, 8),
    "AUTO.PRECLAND": (4, 9),
    "ACRO": (5, 0),
    "OFFBOARD": (6, 0),
    "STABILIZED": (7, 0),
}
_MAIN_ONLY = {1: "MANUAL", 2: "ALTCTL", 3: "POSCTL", 5: "ACRO", 6: "OFFBOARD", 7: "STABILIZED", 8: "RATTITUDE"}


def px4_custom_mode(name: str) -> int:
    """custom_mode for a PX4 mode name (``"OFFBOARD"`` -> 6<<16).  ValueError on an unknown name."""
    try:
        main, sub = PX4_MODES[name]
    except KeyError:
        raise ValueError(f"unknown PX4 mode {name!r} (known: {', '.join(PX4_MODES)})") from None
    return (main << 16) | (sub << 24)


def px4_mode_name(custom_mode: int) -> str:
    """PX4 mode name from a HEARTBEAT custom_mode; ``"UNKNOWN(main/sub)"`` when not a PX4 mode."""
    main = (int(custom_mode) >> 16) & 0xFF
    sub = (int(custom_mode) >> 24) & 0xFF
    for name, (m, s) in PX4_MODES.items():
        if m == main and s == sub:
            return name
    if main in _MAIN_ONLY and main != 4:
        return _MAIN_ONLY[main]
    return f"UNKNOWN({main}/{sub})"


def _enum_name(enum_name: str, value: int, prefix: str) -> str:
    entry = mavlink.enums.get(enum_name, {}).get(int(value))
    if entry is None:
        return f"{prefix}{int(value)}"
    return entry.name.removeprefix(prefix)


def result_name(result: int) -> str:
    """``MAV_RESULT`` name without its prefix, e.g. ``"DENIED"``."""
    return _enum_name("MAV_RESULT", result, "MAV_RESULT_")


def command_name(command: int) -> str:
    """``MAV_CMD`` name without its prefix, e.g. ``"NAV_TAKEOFF"``."""
    return _enum_name("MAV_CMD", command, "MAV_CMD_")


class LandedState(enum.Enum):
    """EXTENDED_SYS_STATE.landed_state (MAV_LANDED_STATE)."""

    UNKNOWN = 0
    ON_GROUND = 1
    IN_AIR = 2
    TAKING_OFF = 3
    LANDING = 4


# ---------------------------------------------------------------------------------------------- state


@dataclass(frozen=True, slots=True)
class Attitude:
    roll_rad: float
    pitch_rad: float
    yaw_rad: float
    rollspeed_rad_s: float = 0.0
    pitchspeed_rad_s: float = 0.0
    yawspeed_rad_s: float = 0.0
    time_boot_ms: int = 0


@dataclass(frozen=True, slots=True)
class GlobalPosition:
    lat_deg: float
    lon_deg: float
    alt_amsl_m: float
    relative_alt_m: float
    time_boot_ms: int = 0


@dataclass(frozen=True, slots=True)
class Home:
    lat_deg: float
    lon_deg: float
    alt_amsl_m: float
    position_ned_m: Vec3


@dataclass(frozen=True, slots=True)
class Battery:
    voltage_v: float | None          # None: not reported
    current_a: float | None
    remaining: float | None          # 0..1, None: unknown


@dataclass(frozen=True, slots=True)
class Health:
    """From SYS_STATUS sensor bits, as MAVSDK derives ``health_all_ok``."""

    gyro_ok: bool = False
    accel_ok: bool = False
    mag_ok: bool = False
    gps_ok: bool = False
    prearm_ok: bool = False

    @property
    def all_ok(self) -> bool:
        return self.gyro_ok and self.accel_ok and self.mag_ok and self.gps_ok and self.prearm_ok


@dataclass(frozen=True, slots=True)
class StatusText:
    severity: int                    # MAV_SEVERITY (0 emergency .. 7 debug)
    text: str
    time_s: float


@dataclass(frozen=True, slots=True)
class LinkHealth:
    ok: bool                         # heartbeats from the autopilot arrive within the link timeout
    last_heartbeat_time_s: float | None
    received: int                    # good packets received on the autopilot link
    sent: int
    bad_packets: int                 # CRC / framing errors
    rejected_signature: int          # refused by signing (unsigned, bad signature, replayed)
    losses: int                      # times the link was declared lost
    loss_fraction: float | None = None   # share of the autopilot's packets missing (sequence gaps)


@dataclass(frozen=True, slots=True)
class VehicleStateView:
    """The latest vehicle state, one immutable snapshot (``System.state``)."""

    position_ned_m: Vec3 | None = None
    velocity_ned_m_s: Vec3 | None = None
    position_time_s: float | None = None            # when it arrived (bridge clock)
    position_sample_time_s: float | None = None     # when the autopilot estimated it: its time_boot_ms on the
                                                    # bridge clock through TIMESYNC (arrival time until synced)
    attitude: Attitude | None = None
    attitude_time_s: float | None = None
    global_position: GlobalPosition | None = None
    home: Home | None = None
    battery: Battery | None = None
    armed: bool = False
    mode: str = "UNKNOWN"
    custom_mode: int = 0
    system_status: int = 0
    heartbeat_time_s: float | None = None
    landed_state: LandedState = LandedState.UNKNOWN
    distance_sensor_m: float | None = None
    distance_sensor_time_s: float | None = None
    health: Health = field(default_factory=Health)
    sys_status_time_s: float | None = None     # when health/battery (SYS_STATUS) last arrived
    landed_state_time_s: float | None = None   # when EXTENDED_SYS_STATE last arrived
    status_texts: tuple[StatusText, ...] = ()   # the most recent ones, oldest first (bounded)
    link_ok: bool = False
    autopilot_sysid: int = 0
    autopilot_compid: int = 0

    @property
    def yaw_rad(self) -> float | None:
        return None if self.attitude is None else self.attitude.yaw_rad

    @property
    def in_air(self) -> bool:
        return self.landed_state in (LandedState.IN_AIR, LandedState.TAKING_OFF, LandedState.LANDING)


# ---------------------------------------------------------------------------------------------- setpoints


def _finite_vec(name: str, v) -> Vec3 | None:
    if v is None:
        return None
    try:
        t = tuple(float(x) for x in v)
    except (TypeError, ValueError):
        raise ValueError(f"{name} must be 3 numbers, got {v!r}") from None
    if len(t) != 3:
        raise ValueError(f"{name} must be 3 numbers, got {len(t)}")
    if not all(math.isfinite(x) for x in t):
        raise ValueError(f"{name} must be finite, got {t}")
    return t  # type: ignore[return-value]


@dataclass(frozen=True, slots=True)
class Setpoint:
    """One offboard setpoint in local NED.  ``None`` = that field is not controlled.

    Position with velocity/acceleration: velocity and acceleration are feed-forward (PX4 semantics).
    Construction validates: every given value must be finite (ValueError otherwise), at least one of
    position / velocity / acceleration must be given, and not both yaw and yaw rate.
    """

    pos_ned_m: Vec3 | None = None
    vel_ned_m_s: Vec3 | None = None
    acc_ned_m_s2: Vec3 | None = None
    yaw_rad: float | None = None
    yaw_rate_rad_s: float | None = None

    def __post_init__(self) -> None:
        object.__setattr__(self, "pos_ned_m", _finite_vec("pos_ned_m", self.pos_ned_m))
        object.__setattr__(self, "vel_ned_m_s", _finite_vec("vel_ned_m_s", self.vel_ned_m_s))
        object.__setattr__(self, "acc_ned_m_s2", _finite_vec("acc_ned_m_s2", self.acc_ned_m_s2))
        for name in ("yaw_rad", "yaw_rate_rad_s"):
            v = getattr(self, name)
            if v is not None:
                try:
                    v = float(v)
                except (TypeError, ValueError):
                    raise ValueError(f"{name} must be a number, got {v!r}") from None
                if not math.isfinite(v):
                    raise ValueError(f"{name} must be finite, got {v}")
                object.__setattr__(self, name, v)
        if self.pos_ned_m is None and self.vel_ned_m_s is None and self.acc_ned_m_s2 is None:
            raise ValueError("a setpoint needs a position, a velocity or an acceleration")
        if self.yaw_rad is not None and self.yaw_rate_rad_s is not None:
            raise ValueError("give yaw_rad or yaw_rate_rad_s, not both")

    @property
    def type_mask(self) -> int:
        """POSITION_TARGET_TYPEMASK: a bit set = that field is ignored."""
        m = 0
        if self.pos_ned_m is None:
            m |= 0b111
        if self.vel_ned_m_s is None:
            m |= 0b111 << 3
        if self.acc_ned_m_s2 is None:
            m |= 0b111 << 6
        if self.yaw_rad is None:
            m |= 1024
        if self.yaw_rate_rad_s is None:
            m |= 2048
        return m


# ---------------------------------------------------------------------------------------------- missions


@dataclass(frozen=True, slots=True)
class MissionItem:
    """One MISSION_ITEM_INT (x/y are degE7 in global frames, metres*1e4 in local ones)."""

    seq: int
    command: int
    frame: int = mavlink.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT
    current: int = 0
    autocontinue: int = 1
    param1: float = 0.0
    param2: float = 0.0
    param3: float = 0.0
    param4: float = 0.0
    x: int = 0
    y: int = 0
    z: float = 0.0
    mission_type: int = mavlink.MAV_MISSION_TYPE_MISSION

    @staticmethod
    def waypoint(seq: int, lat_deg: float, lon_deg: float, rel_alt_m: float, *, hold_s: float = 0.0,
                 accept_radius_m: float = 0.0, yaw_rad: float | None = None) -> "MissionItem":
        for n, v in (("lat_deg", lat_deg), ("lon_deg", lon_deg), ("rel_alt_m", rel_alt_m)):
            if not math.isfinite(v):
                raise ValueError(f"{n} must be finite, got {v}")
        return MissionItem(seq, mavlink.MAV_CMD_NAV_WAYPOINT, param1=hold_s, param2=accept_radius_m,
                           param4=math.nan if yaw_rad is None else math.degrees(yaw_rad),
                           x=int(round(lat_deg * 1e7)), y=int(round(lon_deg * 1e7)), z=float(rel_alt_m))


# ---------------------------------------------------------------------------------------------- events


class EventKind(enum.Enum):
    CONNECTED = "connected"              # first autopilot heartbeat
    LINK_LOST = "link_lost"
    LINK_REGAINED = "link_regained"
    MODE_CHANGED = "mode_changed"
    ARMED = "armed"
    DISARMED = "disarmed"
    LANDED_STATE = "landed_state"
    STATUS_TEXT = "status_text"
    DEADMAN = "deadman"                  # the setpoint producer went silent: streaming stopped
    STREAM_STARTED = "stream_started"
    STREAM_STOPPED = "stream_stopped"
    BAD_PACKET = "bad_packet"            # rate-limited: one event per burst, with a count
    SIGNATURE_REJECTED = "signature_rejected"


@dataclass(frozen=True, slots=True)
class BridgeEvent:
    kind: EventKind
    time_s: float
    detail: dict = field(default_factory=dict)

    def as_dict(self) -> dict:
        return {"kind": self.kind.value, "time_s": self.time_s, **self.detail}


@dataclass(frozen=True, slots=True)
class CommandAck:
    command: int
    result: int
    attempts: int
    progress: int | None = None
    result_param2: int = 0
