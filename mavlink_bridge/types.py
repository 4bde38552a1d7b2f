"""Typed values of the MAVLink bridge: vehicle state, mission items, events, command results.

Consumes nothing; produced by ``telemetry`` (state), consumed by everyone who reads the vehicle.
All values are frozen, slotted dataclasses.  Frames and units are in the names: local NED metres,
radians, seconds.  ``*_time_s`` fields are the bridge clock's time when the value arrived (the clock
given to ``System.connect``; ``None`` = never received).  PX4 modes and the setpoint type are the
shared vocabulary (``asv_common.px4``, ``asv_common.setpoint``).
"""

from __future__ import annotations

import enum
import math
from dataclasses import dataclass, field

from asv_common.mavlink import enum_name, mavlink

Vec3 = tuple[float, float, float]


def result_name(result: int) -> str:
    """``MAV_RESULT`` name without its prefix, e.g. ``"DENIED"``."""
    return enum_name("MAV_RESULT", result, "MAV_RESULT_")


def command_name(command: int) -> str:
    """``MAV_CMD`` name without its prefix, e.g. ``"NAV_TAKEOFF"``."""
    return enum_name("MAV_CMD", command, "MAV_CMD_")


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
    foreign_packets: int = 0         # from other addresses or system ids: counted, never answered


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
    link_up_time_s: float | None = None         # when this link's first heartbeat from the autopilot arrived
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
    autopilot_boots: int = 0                    # restarts of the autopilot seen (its time_boot_ms went back)
    reboot_time_s: float | None = None          # when the last one was noticed (bridge clock)

    @property
    def yaw_rad(self) -> float | None:
        return None if self.attitude is None else self.attitude.yaw_rad

    @property
    def in_air(self) -> bool:
        return self.landed_state in (LandedState.IN_AIR, LandedState.TAKING_OFF, LandedState.LANDING)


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
    FOREIGN_PACKET = "foreign_packet"    # from a sender that is not our autopilot (rate-limited, with a count)
    AUTOPILOT_MOVED = "autopilot_moved"  # the lost autopilot's heartbeat came from a new address: lock moved
    AUTOPILOT_REBOOTED = "autopilot_rebooted"  # its time since boot went back: it restarted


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
