"""Telemetry: autopilot messages -> one typed, timestamped ``VehicleStateView`` snapshot.

Consumes (from the autopilot, PX4 streams): HEARTBEAT, LOCAL_POSITION_NED, ATTITUDE,
GLOBAL_POSITION_INT, HOME_POSITION, SYS_STATUS, BATTERY_STATUS, EXTENDED_SYS_STATE, DISTANCE_SENSOR,
STATUSTEXT.  Produces: ``Telemetry.state`` (replaced, never mutated, on every update), change events
(mode, armed, landed state, status text) and ``await wait_for(pred)``.  Health bits as MAVSDK derives
them from SYS_STATUS.  Like MAVSDK, it asks for HOME_POSITION until it has one.
"""

from __future__ import annotations

import asyncio
import math
import time
from dataclasses import replace
from typing import Callable

from asv_common.mavlink import mavlink
from asv_common.px4 import mode_name
from mavlink_bridge.connection import MavConnection
from mavlink_bridge.types import (Attitude, Battery, EventKind, GlobalPosition, Health, Home, LandedState,
                                  StatusText, VehicleStateView)
from mavlink_bridge.aio import cancel_and_wait

_S = mavlink  # sensor bit names
_MAX_TEXTS = 20


def _f(v) -> float | None:
    return float(v) if v is not None and math.isfinite(v) else None


class Telemetry:
    def __init__(self, conn: MavConnection):
        self.conn = conn
        self.state = VehicleStateView()
        self._waiters: list[tuple[Callable[[VehicleStateView], bool], asyncio.Future]] = []
        self._unsubs = [conn.subscribe(t, getattr(self, "_on_" + t.lower())) for t in (
            "HEARTBEAT", "LOCAL_POSITION_NED", "ATTITUDE", "GLOBAL_POSITION_INT", "HOME_POSITION",
            "SYS_STATUS", "BATTERY_STATUS", "EXTENDED_SYS_STATE", "DISTANCE_SENSOR", "STATUSTEXT")]
        self._task: asyncio.Task | None = None
        self._last_link_ok = False
        self._boot_ref: tuple[float, int] | None = None      # (wall monotonic, time_boot_ms) first seen
        self._boot_last: tuple[float, int] | None = None
        self._boot_first_wall: float | None = None
        #: autopilot time - our clock, seconds (``System`` wires it to TIMESYNC); None until known
        self.autopilot_offset_s: Callable[[], float | None] = lambda: None

    def start(self) -> None:
        self._task = asyncio.get_running_loop().create_task(self._housekeeping(), name="telemetry-housekeeping")

    async def stop(self) -> None:
        for u in self._unsubs:
            u()
        await cancel_and_wait(self._task)

    # ------------------------------------------------------------------ helpers

    def _from_autopilot(self, m) -> bool:
        c = self.conn
        return c.target_system != 0 and m.get_srcSystem() == c.target_system and \
            m.get_srcComponent() == c.target_component

    def _set(self, **changes) -> None:
        self.state = replace(self.state, **changes)
        if self._waiters:
            keep = []
            for pred, fut in self._waiters:
                if fut.done():
                    continue
                try:
                    ok = pred(self.state)
                except Exception as exc:
                    fut.set_exception(exc)
                    continue
                if ok:
                    fut.set_result(self.state)
                else:
                    keep.append((pred, fut))
            self._waiters = keep

    async def wait_for(self, pred: Callable[[VehicleStateView], bool], timeout_s: float) -> VehicleStateView:
        """The first state for which ``pred`` holds (now or later); ``asyncio.TimeoutError`` after ``timeout_s``."""
        if pred(self.state):
            return self.state
        fut = asyncio.get_running_loop().create_future()
        self._waiters.append((pred, fut))
        try:
            return await asyncio.wait_for(fut, timeout_s)
        finally:
            if not fut.done():
                fut.cancel()

    def _boot_time(self, time_boot_ms: int) -> None:
        now = time.monotonic()
        if self._boot_last is not None and time_boot_ms + 1000 < self._boot_last[1]:
            self._boot_ref = None                     # the autopilot rebooted: start again
            self._set(autopilot_boots=self.state.autopilot_boots + 1, reboot_time_s=self.conn.clock.now_s())
            self.conn.emit(EventKind.AUTOPILOT_REBOOTED, time_boot_ms=int(time_boot_ms),
                           before_ms=int(self._boot_last[1]), boots=self.state.autopilot_boots)
        if self._boot_ref is None:
            self._boot_ref = (now, time_boot_ms)
            self._boot_first_wall = now
        elif self._boot_first_wall is not None and now - self._boot_first_wall > 1.0:
            # the first second may be a backlog queued in the socket before we listened: measure from here
            self._boot_ref = (now, time_boot_ms)
            self._boot_first_wall = None
        self._boot_last = (now, time_boot_ms)

    @property
    def vehicle_time_rate(self) -> float | None:
        """How fast the autopilot's clock (time_boot_ms) runs against wall time: 1.0 for a real vehicle,
        X for ``asv sim --speed X``.  None until 3 s of wall time have been seen."""
        if self._boot_ref is None or self._boot_last is None or self._boot_first_wall is not None:
            return None
        dw = self._boot_last[0] - self._boot_ref[0]
        if dw < 3.0:
            return None
        return (self._boot_last[1] - self._boot_ref[1]) / 1000.0 / dw

    async def _housekeeping(self) -> None:
        """Link health into the state; ask for HOME_POSITION until it arrives (as MAVSDK does)."""
        n = 0
        while True:
            c = self.conn
            if c.link_ok != self.state.link_ok:
                self._set(link_ok=c.link_ok)
            if self.state.home is None and c.target_system and n % 10 == 0 and c.link.can_send:
                c.send(c.mav.command_long_encode(c.target_system, c.target_component,
                                                 mavlink.MAV_CMD_REQUEST_MESSAGE, 0,
                                                 mavlink.MAVLINK_MSG_ID_HOME_POSITION, 0, 0, 0, 0, 0, 0))
            n += 1
            await asyncio.sleep(0.1)

    # ------------------------------------------------------------------ handlers

    def _on_heartbeat(self, m) -> None:
        if not self._from_autopilot(m):
            return
        now = self.conn.clock.now_s()
        armed = bool(m.base_mode & mavlink.MAV_MODE_FLAG_SAFETY_ARMED)
        if m.base_mode & mavlink.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED:
            mode = mode_name(m.custom_mode) if m.autopilot == mavlink.MAV_AUTOPILOT_PX4 else \
                f"custom_mode {m.custom_mode}"
        else:
            mode = "UNKNOWN"
        old = self.state
        self._set(armed=armed, mode=mode, custom_mode=m.custom_mode, system_status=m.system_status,
                  heartbeat_time_s=now, link_ok=True, autopilot_sysid=m.get_srcSystem(),
                  autopilot_compid=m.get_srcComponent(),
                  link_up_time_s=now if old.link_up_time_s is None else old.link_up_time_s)
        if old.mode != mode:
            self.conn.emit(EventKind.MODE_CHANGED, mode=mode, previous=old.mode)
        if old.armed != armed:
            self.conn.emit(EventKind.ARMED if armed else EventKind.DISARMED)

    def _on_local_position_ned(self, m) -> None:
        if not self._from_autopilot(m):
            return
        now = self.conn.clock.now_s()
        off = self.autopilot_offset_s()
        sample = now if off is None else min(now, m.time_boot_ms * 1e-3 - off)
        self._set(position_ned_m=(m.x, m.y, m.z), velocity_ned_m_s=(m.vx, m.vy, m.vz),
                  position_time_s=now, position_sample_time_s=sample)

    def _on_attitude(self, m) -> None:
        if not self._from_autopilot(m):
            return
        self._boot_time(m.time_boot_ms)
        self._set(attitude=Attitude(m.roll, m.pitch, m.yaw, m.rollspeed, m.pitchspeed, m.yawspeed, m.time_boot_ms),
                  attitude_time_s=self.conn.clock.now_s())

    def _on_global_position_int(self, m) -> None:
        if not self._from_autopilot(m):
            return
        self._set(global_position=GlobalPosition(m.lat * 1e-7, m.lon * 1e-7, m.alt * 1e-3,
                                                 m.relative_alt * 1e-3, m.time_boot_ms))

    def _on_home_position(self, m) -> None:
        if not self._from_autopilot(m):
            return
        self._set(home=Home(m.latitude * 1e-7, m.longitude * 1e-7, m.altitude * 1e-3, (m.x, m.y, m.z)))

    def _on_sys_status(self, m) -> None:
        if not self._from_autopilot(m):
            return

        def ok(bit: int) -> bool:
            return bool(m.onboard_control_sensors_present & bit and m.onboard_control_sensors_enabled & bit
                        and m.onboard_control_sensors_health & bit)

        def sensor_ok(bit: int) -> bool:
            # PX4 (main, 2024) reports the accelerometer's health bit without marking it present; MAVSDK
            # then takes the health bit alone (its calibration fallback).  A sensor marked present must
            # also be enabled and healthy.
            if m.onboard_control_sensors_present & bit:
                return ok(bit)
            return bool(m.onboard_control_sensors_health & bit)

        prearm = mavlink.MAV_SYS_STATUS_PREARM_CHECK
        health = Health(gyro_ok=sensor_ok(_S.MAV_SYS_STATUS_SENSOR_3D_GYRO),
                        accel_ok=sensor_ok(_S.MAV_SYS_STATUS_SENSOR_3D_ACCEL),
                        mag_ok=sensor_ok(_S.MAV_SYS_STATUS_SENSOR_3D_MAG), gps_ok=ok(_S.MAV_SYS_STATUS_SENSOR_GPS),
                        prearm_ok=bool(m.onboard_control_sensors_health & prearm))
        old = self.state.battery
        volt = m.voltage_battery / 1000.0 if m.voltage_battery != 0xFFFF else None
        cur = m.current_battery / 100.0 if m.current_battery >= 0 else None
        rem = m.battery_remaining / 100.0 if m.battery_remaining >= 0 else None
        if old is not None:  # BATTERY_STATUS may be richer; keep what SYS_STATUS does not say
            volt = volt if volt is not None else old.voltage_v
            cur = cur if cur is not None else old.current_a
            rem = rem if rem is not None else old.remaining
        self._set(health=health, battery=Battery(volt, cur, rem), sys_status_time_s=self.conn.clock.now_s())

    def _on_battery_status(self, m) -> None:
        if not self._from_autopilot(m) or m.id != 0:
            return
        cells = [v for v in m.voltages if v != 0xFFFF]
        volt = sum(cells) / 1000.0 if cells else None
        cur = m.current_battery / 100.0 if m.current_battery >= 0 else None
        rem = m.battery_remaining / 100.0 if m.battery_remaining >= 0 else None
        self._set(battery=Battery(volt, cur, rem))

    def _on_extended_sys_state(self, m) -> None:
        if not self._from_autopilot(m):
            return
        try:
            ls = LandedState(m.landed_state)
        except ValueError:
            ls = LandedState.UNKNOWN
        changed = ls != self.state.landed_state
        self._set(landed_state=ls, landed_state_time_s=self.conn.clock.now_s())
        if changed:
            self.conn.emit(EventKind.LANDED_STATE, landed_state=ls.name)

    def _on_distance_sensor(self, m) -> None:
        if not self._from_autopilot(m):
            return
        d = m.current_distance / 100.0
        valid = m.min_distance <= m.current_distance <= m.max_distance
        self._set(distance_sensor_m=d if valid else None, distance_sensor_time_s=self.conn.clock.now_s())

    def _on_statustext(self, m) -> None:
        if not self._from_autopilot(m):
            return
        text = m.text if isinstance(m.text, str) else bytes(m.text).decode("utf-8", "replace")
        text = text.rstrip("\x00")
        st = StatusText(m.severity, text, self.conn.clock.now_s())
        self._set(status_texts=(self.state.status_texts + (st,))[-_MAX_TEXTS:])
        self.conn.emit(EventKind.STATUS_TEXT, severity=m.severity, text=text)
