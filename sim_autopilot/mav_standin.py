"""A kinematic stand-in for ``SimVehicle`` (same interface), used only when the real one is absent.

For: running ``asv sim``'s MAVLink server before the JSBSim vehicle exists, and ``asv sim
--vehicle kinematic`` for fast protocol work.  Consumes ``FlightCommand``; produces ``VehicleState``.
Not physics: position/velocity setpoints are tracked by a P loop with the controller profile's
velocity and acceleration limits, the ground stops it at z = 0, collisions are counted when the
vehicle's 0.25 m sphere enters world geometry.
"""

from __future__ import annotations

import math

import numpy as np

from asv_common.mathx import quat_from_euler, wrap_pi
from asv_common.world import World
from asv_common.profiles import ControllerProfile
from sim_autopilot.types import CommandKind, FlightCommand, VehicleState

RADIUS_M = 0.25


class KinematicVehicle:
    def __init__(self, world: World, profile: ControllerProfile, *, rate_hz: float = 100.0, wind=None, seed: int = 0):
        self.world = world
        self.rate_hz = rate_hz
        self.profile = profile
        self._t = 0.0
        self._p = np.zeros(3)
        self._v = np.zeros(3)
        self._a = np.zeros(3)
        self._yaw = 0.0
        self._yaw_rate = 0.0
        self._thrust = 0.0
        self._battery = 1.0
        self._collisions = 0
        self._in_contact = False
        self._state = self._make_state()

    @property
    def state(self) -> VehicleState:
        return self._state

    def set_profile(self, profile: ControllerProfile) -> None:
        self.profile = profile

    def set_limits(self, profile: ControllerProfile | None = None, **_kw) -> None:
        if profile is not None:
            self.profile = profile

    def reset(self, pos_ned_m=(0.0, 0.0, 0.0), yaw_rad: float = 0.0) -> None:
        self._p = np.asarray(pos_ned_m, float)
        self._v[:] = 0
        self._yaw = yaw_rad
        self._state = self._make_state()

    def step(self, dt_s: float, cmd: FlightCommand) -> VehicleState:
        pr = self.profile
        vmax = np.asarray(pr.max_vel_m_s)
        amax = np.asarray(pr.max_acc_m_s2)
        on_ground = self._p[2] >= -1e-3
        v_des = np.zeros(3)
        if cmd.kind == CommandKind.TRAJECTORY:
            pos = np.asarray(cmd.pos_ned_m if cmd.pos_ned_m is not None else (math.nan,) * 3, float)
            ff = np.asarray(cmd.vel_ned_m_s if cmd.vel_ned_m_s is not None else (math.nan,) * 3, float)
            for i in range(3):
                v = 0.0 if math.isnan(ff[i]) else ff[i]
                if not math.isnan(pos[i]):
                    v += 1.5 * (pos[i] - self._p[i])
                v_des[i] = v
            v_des = np.clip(v_des, -vmax, vmax)
            self._thrust = 0.5
            if cmd.yaw_rad is not None:
                err = wrap_pi(cmd.yaw_rad - self._yaw)
                self._yaw_rate = max(-pr.yaw_max_rate_rad_s, min(pr.yaw_max_rate_rad_s, 2.0 * err))
            elif cmd.yaw_rate_rad_s is not None:
                self._yaw_rate = max(-pr.yaw_max_rate_rad_s, min(pr.yaw_max_rate_rad_s, cmd.yaw_rate_rad_s))
            else:
                self._yaw_rate = 0.0
        elif cmd.kind == CommandKind.ATTITUDE:
            th = cmd.thrust or 0.0
            v_des = np.array([0.0, 0.0, (0.5 - th) * 2.0])
            self._thrust = th
            self._yaw_rate = 0.0
        elif cmd.kind == CommandKind.LAND:
            v_des = np.array([0.0, 0.0, min(0.5, vmax[2])])
            self._thrust = 0.4
        else:  # IDLE
            self._thrust = 0.0
            self._yaw_rate = 0.0
            v_des = np.array([0.0, 0.0, vmax[2] * 3 if not on_ground else 0.0])
            if on_ground:
                self._v[:] = 0
        dv = np.clip(v_des - self._v, -amax * dt_s, amax * dt_s)
        self._a = dv / dt_s
        self._v = self._v + dv
        self._p = self._p + self._v * dt_s
        if self._p[2] > 0.0:
            self._p[2] = 0.0
            self._v[2] = min(self._v[2], 0.0)
        self._yaw = wrap_pi(self._yaw + self._yaw_rate * dt_s)
        d = float(self.world.at(self._t).signed_distance_m(self._p.reshape(1, 3), include_ground=False)[0])
        contact = d < RADIUS_M
        if contact and not self._in_contact:
            self._collisions += 1
        if contact:
            n = self.world.at(self._t).normal_at(self._p)
            self._p = self._p + n * (RADIUS_M - d)
            vn = float(self._v @ n)
            if vn < 0:
                self._v = self._v - vn * n
        self._in_contact = contact
        self._battery = max(0.0, self._battery - dt_s * self._thrust / 1200.0)
        self._t += dt_s
        self._state = self._make_state()
        return self._state

    def _make_state(self) -> VehicleState:
        q = quat_from_euler(0.0, 0.0, self._yaw)
        return VehicleState(
            time_s=self._t, pos_ned_m=tuple(float(c) for c in self._p), vel_ned_m_s=tuple(float(c) for c in self._v),
            acc_ned_m_s2=tuple(float(c) for c in self._a), q_wxyz=q, rates_frd_rad_s=(0.0, 0.0, self._yaw_rate),
            roll_rad=0.0, pitch_rad=0.0, yaw_rad=self._yaw, on_ground=bool(self._p[2] >= -0.02),
            thrust=self._thrust, battery_voltage_v=12.6 - 2.0 * (1 - self._battery),
            battery_current_a=self._thrust * 20.0, battery_remaining=self._battery, collisions=self._collisions,
            in_contact=self._in_contact, contact_force_n=0.0,
            touches=self._collisions, script_time_s=self._t)
