"""Telemetry streams of ``asv sim``: which messages, at which rates, and how each is filled in.

For: the MAVLink server, which keeps one ``StreamSchedule`` per link and asks ``build(name, snap, mav)``
for a message when it is due.  Consumes a ``Snapshot`` (vehicle state, commander, params, world,
range reading, sim time).  Produces pymavlink message objects.

Rates are PX4's per link mode (PX4 ``mavlink_main.cpp``: the API link is an "onboard" link, the GCS
link a "normal" one), changeable by SET_MESSAGE_INTERVAL / REQUEST_MESSAGE.  By default the rates hold
in wall time at any ``--speed`` (clients see the same load); with ``--sim-time-streams`` they hold in
simulation time, as PX4 SITL's under a speed factor, capped at 100 Hz of wall time per stream
(``StreamSchedule``).  The time fields in the messages (``time_boot_ms``, ``time_usec``) always carry
simulation time.  SYS_STATUS sets the sensor
present/enabled/health bits MAVSDK needs for ``health_all_ok`` (gyro, accel, mag, baro, GPS and the
pre-arm check bit, see ../shared/FACTS.md).
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass

from asv_common.mavlink import mavlink
from asv_common.px4 import base_mode, custom_mode
from asv_common.setpoint import type_mask_of
from asv_common.world import World, ned_to_geodetic
from sim_autopilot.params import ParamStore
from sim_autopilot.types import CommandKind, FlightCommand, VehicleState

# name -> message id, for the messages this vehicle sends
MESSAGE_IDS = {name: getattr(mavlink, f"MAVLINK_MSG_ID_{name}") for name in (
    "HEARTBEAT", "SYS_STATUS", "SYSTEM_TIME", "GPS_RAW_INT", "ATTITUDE", "ATTITUDE_QUATERNION",
    "LOCAL_POSITION_NED", "GLOBAL_POSITION_INT", "MISSION_CURRENT", "POSITION_TARGET_LOCAL_NED", "VFR_HUD",
    "ALTITUDE", "AUTOPILOT_VERSION", "BATTERY_STATUS", "DISTANCE_SENSOR", "HOME_POSITION", "EXTENDED_SYS_STATE")}
NAMES_BY_ID = {v: k for k, v in MESSAGE_IDS.items()}

ONBOARD_RATES_HZ = {
    "SYS_STATUS": 5.0, "EXTENDED_SYS_STATE": 5.0, "ATTITUDE": 100.0, "ATTITUDE_QUATERNION": 50.0,
    "LOCAL_POSITION_NED": 30.0, "GLOBAL_POSITION_INT": 50.0, "GPS_RAW_INT": 10.0, "HOME_POSITION": 0.5,
    "ALTITUDE": 10.0, "BATTERY_STATUS": 1.0, "POSITION_TARGET_LOCAL_NED": 10.0, "DISTANCE_SENSOR": 10.0,
    "VFR_HUD": 10.0, "MISSION_CURRENT": 1.0, "SYSTEM_TIME": 1.0,
}
NORMAL_RATES_HZ = {
    "SYS_STATUS": 1.0, "EXTENDED_SYS_STATE": 1.0, "ATTITUDE": 15.0, "ATTITUDE_QUATERNION": 10.0,
    "LOCAL_POSITION_NED": 1.0, "GLOBAL_POSITION_INT": 5.0, "GPS_RAW_INT": 1.0, "HOME_POSITION": 0.5,
    "ALTITUDE": 1.0, "BATTERY_STATUS": 0.5, "POSITION_TARGET_LOCAL_NED": 1.5, "DISTANCE_SENSOR": 0.5,
    "VFR_HUD": 4.0, "MISSION_CURRENT": 1.0, "SYSTEM_TIME": 1.0,
}
# messages that can be requested once (REQUEST_MESSAGE) but are not streams
ON_REQUEST = ("AUTOPILOT_VERSION", "HEARTBEAT")

# SYS_STATUS sensors present, enabled and healthy (what MAVSDK's health_all_ok reads), and the pre-arm bit
SENSORS = (mavlink.MAV_SYS_STATUS_SENSOR_3D_GYRO | mavlink.MAV_SYS_STATUS_SENSOR_3D_ACCEL
           | mavlink.MAV_SYS_STATUS_SENSOR_3D_MAG | mavlink.MAV_SYS_STATUS_SENSOR_ABSOLUTE_PRESSURE
           | mavlink.MAV_SYS_STATUS_SENSOR_GPS | mavlink.MAV_SYS_STATUS_SENSOR_BATTERY
           | mavlink.MAV_SYS_STATUS_PREARM_CHECK)

CAPABILITIES = (mavlink.MAV_PROTOCOL_CAPABILITY_MISSION_FLOAT | mavlink.MAV_PROTOCOL_CAPABILITY_MISSION_INT
                | mavlink.MAV_PROTOCOL_CAPABILITY_COMMAND_INT | mavlink.MAV_PROTOCOL_CAPABILITY_PARAM_ENCODE_BYTEWISE
                | mavlink.MAV_PROTOCOL_CAPABILITY_SET_ATTITUDE_TARGET
                | mavlink.MAV_PROTOCOL_CAPABILITY_SET_POSITION_TARGET_LOCAL_NED
                | mavlink.MAV_PROTOCOL_CAPABILITY_MAVLINK2)
# PX4 v1.14.0 release: major.minor.patch.type (0xFF = official release)
FLIGHT_SW_VERSION = (1 << 24) | (14 << 16) | (0 << 8) | 0xFF

RANGE_MIN_M = 0.1
RANGE_MAX_M = 20.0


@dataclass(slots=True)
class Snapshot:
    """What the messages are filled from, at one instant."""

    state: VehicleState
    mode: str
    armed: bool
    landed_state: int
    system_status: int
    home_ned_m: tuple
    world: World
    params: ParamStore
    command: FlightCommand
    range_m: float | None
    mission_seq: int
    mission_total: int
    mission_state: int
    boot_time_s: float        # simulation time
    position_valid: bool = True   # False while the position estimate is lost (sim_autopilot/faults.py)

    @property
    def time_boot_ms(self) -> int:
        return int(self.boot_time_s * 1000.0) & 0xFFFFFFFF

    @property
    def time_usec(self) -> int:
        return int(self.boot_time_s * 1e6)


class StreamSchedule:
    """Per-link stream intervals and due times (wall clock); counts what was sent.

    Intervals are PX4's, in the vehicle's (simulated) time; at ``speed`` > 1 a stream is sent ``speed``
    times as often on the wall clock, as PX4 SITL does under a speed factor, but no faster than
    ``cap_hz`` wall (or its own rate, if that is higher), so clients in Python keep up.
    """

    def __init__(self, rates_hz: dict[str, float], now_s: float, *, speed: float = 1.0, cap_hz: float = 100.0):
        self.speed = max(float(speed), 1e-3)
        self.cap_hz = cap_hz
        self.default_interval_s = {k: 1.0 / v for k, v in rates_hz.items() if v > 0}
        self.interval_s: dict[str, float] = dict(self.default_interval_s)
        self.next_due_s: dict[str, float] = {k: now_s for k in self.interval_s}
        self.sent: dict[str, int] = {}
        self.since_s = now_s

    def wall_interval_s(self, name: str) -> float:
        iv = self.interval_s[name]
        return max(iv / self.speed, min(iv, 1.0 / self.cap_hz))

    def set_interval(self, name: str, interval_us: float, now_s: float) -> None:
        """MAVLink semantics: -1 disable, 0 default, >0 interval in microseconds."""
        if interval_us == -1:
            self.interval_s.pop(name, None)
            self.next_due_s.pop(name, None)
            return
        if interval_us == 0:
            iv = self.default_interval_s.get(name)
            if iv is None:
                self.interval_s.pop(name, None)
                self.next_due_s.pop(name, None)
                return
        else:
            iv = interval_us * 1e-6
        self.interval_s[name] = iv
        self.next_due_s[name] = now_s

    def interval_us(self, name: str) -> int:
        iv = self.interval_s.get(name)
        return -1 if iv is None else int(round(iv * 1e6))

    def due(self, now_s: float) -> list[str]:
        out = []
        for name, t in self.next_due_s.items():
            if now_s >= t:
                out.append(name)
                iv = self.wall_interval_s(name)
                nt = t + iv
                self.next_due_s[name] = nt if nt > now_s - iv else now_s + iv   # no burst after a stall
        return out

    def count(self, name: str) -> None:
        self.sent[name] = self.sent.get(name, 0) + 1

    def next_time_s(self) -> float:
        return min(self.next_due_s.values()) if self.next_due_s else math.inf


def _i16(v: float) -> int:
    return max(-32768, min(32767, int(round(v))))


def build(name: str, s: Snapshot, mav):
    """A pymavlink message for ``name`` filled from the snapshot (None if it cannot be produced)."""
    st = s.state
    n, e, d = st.pos_ned_m
    vn, ve, vd = st.vel_ned_m_s
    if name == "HEARTBEAT":
        return mav.heartbeat_encode(mavlink.MAV_TYPE_QUADROTOR, mavlink.MAV_AUTOPILOT_PX4, base_mode(s.mode, s.armed),
                                    custom_mode(s.mode), s.system_status, 3)
    if name == "SYS_STATUS":
        health = SENSORS if s.position_valid else SENSORS & ~mavlink.MAV_SYS_STATUS_SENSOR_GPS
        return mav.sys_status_encode(SENSORS, SENSORS, health, 250, int(st.battery_voltage_v * 1000) & 0xFFFF,
                                     max(-1, min(32767, int(st.battery_current_a * 100))),
                                     max(-1, min(100, int(round(st.battery_remaining * 100)))), 0, 0, 0, 0, 0, 0)
    if name == "EXTENDED_SYS_STATE":
        return mav.extended_sys_state_encode(mavlink.MAV_VTOL_STATE_UNDEFINED, s.landed_state)
    if name == "ATTITUDE":
        p, q, r = st.rates_frd_rad_s
        return mav.attitude_encode(s.time_boot_ms, st.roll_rad, st.pitch_rad, st.yaw_rad, p, q, r)
    if name == "ATTITUDE_QUATERNION":
        w, x, y, z = st.q_wxyz
        p, q, r = st.rates_frd_rad_s
        return mav.attitude_quaternion_encode(s.time_boot_ms, w, x, y, z, p, q, r, [0.0, 0.0, 0.0, 0.0])
    if name in ("LOCAL_POSITION_NED", "GLOBAL_POSITION_INT") and not s.position_valid:
        return None       # PX4 sends these only while the estimate is valid
    if name == "LOCAL_POSITION_NED":
        return mav.local_position_ned_encode(s.time_boot_ms, n, e, d, vn, ve, vd)
    if name in ("GLOBAL_POSITION_INT", "GPS_RAW_INT"):
        lat, lon, alt = ned_to_geodetic(s.world.origin, n, e, d)
        if name == "GLOBAL_POSITION_INT":
            rel = s.home_ned_m[2] - d
            hdg = int(round(math.degrees(st.yaw_rad) % 360.0 * 100)) % 36000
            return mav.global_position_int_encode(s.time_boot_ms, int(round(lat * 1e7)), int(round(lon * 1e7)),
                                                  int(round(alt * 1000)), int(round(rel * 1000)),
                                                  _i16(vn * 100), _i16(ve * 100), _i16(vd * 100), hdg)
        if not s.position_valid:
            return mav.gps_raw_int_encode(s.time_usec, mavlink.GPS_FIX_TYPE_NO_FIX, 0, 0, 0, 65535, 65535, 0,
                                          65535, 0, 0, 0, 0, 0, 0, 0)
        gs = math.hypot(vn, ve)
        cog = int(round(math.degrees(math.atan2(ve, vn)) % 360.0 * 100)) % 36000 if gs > 0.2 else 65535
        return mav.gps_raw_int_encode(s.time_usec, mavlink.GPS_FIX_TYPE_3D_FIX, int(round(lat * 1e7)),
                                      int(round(lon * 1e7)),
                                      int(round(alt * 1000)), 50, 80, int(round(gs * 100)), cog, 16,
                                      int(round(alt * 1000)), 300, 400, 200, 5000, 0)
    if name == "HOME_POSITION":
        h = s.home_ned_m
        lat, lon, alt = ned_to_geodetic(s.world.origin, *h)
        return mav.home_position_encode(int(round(lat * 1e7)), int(round(lon * 1e7)), int(round(alt * 1000)),
                                        h[0], h[1], h[2], [1.0, 0.0, 0.0, 0.0], 0.0, 0.0, 0.0, s.time_usec)
    if name == "ALTITUDE":
        amsl = s.world.origin.alt_m - d
        rel = s.home_ned_m[2] - d
        clearance = -d if s.range_m is None else -d
        return mav.altitude_encode(s.time_usec, amsl, amsl, -d, rel, float("nan"), clearance)
    if name == "BATTERY_STATUS":
        cell = st.battery_voltage_v / 4.0
        volts = [int(cell * 1000)] * 4 + [65535] * 6
        return mav.battery_status_encode(0, mavlink.MAV_BATTERY_FUNCTION_ALL, mavlink.MAV_BATTERY_TYPE_LIPO, 32767,
                                         volts, max(-1, min(32767, int(st.battery_current_a * 100))),
                                         -1, -1, max(-1, min(100, int(round(st.battery_remaining * 100)))))
    if name == "POSITION_TARGET_LOCAL_NED":
        c = s.command
        nan = float("nan")
        pos = c.pos_ned_m if c.kind == CommandKind.TRAJECTORY and c.pos_ned_m is not None else (nan, nan, nan)
        vel = c.vel_ned_m_s if c.kind == CommandKind.TRAJECTORY and c.vel_ned_m_s is not None else (nan, nan, nan)
        acc = c.acc_ned_m_s2 if c.kind == CommandKind.TRAJECTORY and c.acc_ned_m_s2 is not None else (nan, nan, nan)
        yaw = c.yaw_rad if c.yaw_rad is not None else nan
        yr = c.yaw_rate_rad_s if c.yaw_rate_rad_s is not None else nan
        mask = type_mask_of(pos, vel, acc, yaw, yr)
        return mav.position_target_local_ned_encode(s.time_boot_ms, mavlink.MAV_FRAME_LOCAL_NED, mask,
                                                    pos[0], pos[1], pos[2], vel[0],
                                                    vel[1], vel[2], acc[0], acc[1], acc[2], yaw, yr)
    if name == "DISTANCE_SENSOR":
        max_cm = int(RANGE_MAX_M * 100)
        cur = max_cm + 1 if s.range_m is None else int(round(max(RANGE_MIN_M, s.range_m) * 100))
        return mav.distance_sensor_encode(s.time_boot_ms, int(RANGE_MIN_M * 100), max_cm, min(cur, 65535),
                                          mavlink.MAV_DISTANCE_SENSOR_LASER, 0, mavlink.MAV_SENSOR_ROTATION_NONE,
                                          255, math.radians(3.0), math.radians(3.0), [1.0, 0.0, 0.0, 0.0],
                                          100 if s.range_m is not None else 0)
    if name == "VFR_HUD":
        hdg = int(round(math.degrees(st.yaw_rad) % 360.0)) % 360
        return mav.vfr_hud_encode(math.hypot(vn, ve), math.hypot(vn, ve), hdg, int(round(st.thrust * 100)),
                                  s.world.origin.alt_m - d, -vd)
    if name == "MISSION_CURRENT":
        return mav.mission_current_encode(s.mission_seq, s.mission_total, s.mission_state, 0)
    if name == "SYSTEM_TIME":
        return mav.system_time_encode(int(time.time() * 1e6), s.time_boot_ms)
    if name == "AUTOPILOT_VERSION":
        return mav.autopilot_version_encode(CAPABILITIES, FLIGHT_SW_VERSION, 0, 0, 0, [0] * 8, [0] * 8, [0] * 8,
                                            0x26AC, 0x0001, 0x4153560000000001, [0] * 18)
    return None
