"""The commander and navigator of ``asv sim``: arming, flight modes, auto modes, offboard, failsafes.

For: the MAVLink server calls it for every command and setpoint, and once per control tick
(``update(t_s, state)``) to get the ``FlightCommand`` the vehicle tracks.  Pure and synchronous:
simulation time is passed in, nothing here touches sockets or clocks.

Consumes: ``VehicleState`` (sim_autopilot/types.py), parameters (``ParamStore``: COM_*, MIS_*, NAV_*,
RTL_*, MPC_*, GF_*), the world (geofence = world bounds plus GF_* limits), mission items.
Produces: ``FlightCommand``, the current PX4 mode name, armed flag, landed state, status texts,
mission progress (current item, items reached) for telemetry.

Behaviour follows PX4 v1.14 (commander, navigator, offboard failsafe) as measured in
../shared/FACTS.md: NAV_TAKEOFF with NaN altitude uses MIS_TAKEOFF_ALT and ends in AUTO.LOITER;
OFFBOARD needs the setpoint stream to be present first (a setpoint younger than COM_OF_LOSS_T);
losing it for COM_OF_LOSS_T triggers COM_OBL_RC_ACT; after landing in OFFBOARD the vehicle stays in
OFFBOARD and refuses to arm until the mode changes.  Manual modes take MANUAL_CONTROL (a GCS joystick) as
sticks: velocity and yaw-rate demands in the heading frame; without fresh sticks (no RC), MANUAL and
ALTCTL hold altitude with zero horizontal velocity (centred sticks) and POSCTL holds position.  After an automatic
disarm on landing in AUTO.LAND / AUTO.RTL the mode becomes AUTO.LOITER so the vehicle can be armed again.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from asv_common.mathx import wrap_pi
from asv_common.mavlink import mavlink
from asv_common.world import World, geodetic_to_ned
from sim_autopilot.faults import NO_FAULTS, FaultEffects, FaultInjector
from sim_autopilot.mav_types import ACCEPTED, MissionItem, OffboardSetpoint, Reply, StatusText
from sim_autopilot.params import ParamStore
from sim_autopilot.types import CommandKind, FlightCommand, VehicleState

NAN = float("nan")

# Mission items this vehicle flies (MAV_CMD values of the common dialect)
NAV_ITEMS = (mavlink.MAV_CMD_NAV_WAYPOINT, mavlink.MAV_CMD_NAV_LOITER_UNLIM, mavlink.MAV_CMD_NAV_LOITER_TIME,
             mavlink.MAV_CMD_NAV_RETURN_TO_LAUNCH, mavlink.MAV_CMD_NAV_LAND, mavlink.MAV_CMD_NAV_TAKEOFF)
# DO items accepted in a mission and passed over (no payload on this vehicle)
SKIPPED_DO_ITEMS = (mavlink.MAV_CMD_DO_CONTROL_VIDEO, mavlink.MAV_CMD_DO_SET_ROI, mavlink.MAV_CMD_DO_DIGICAM_CONTROL,
                    mavlink.MAV_CMD_DO_MOUNT_CONTROL, mavlink.MAV_CMD_DO_SET_CAM_TRIGG_DIST,
                    mavlink.MAV_CMD_IMAGE_START_CAPTURE, mavlink.MAV_CMD_IMAGE_STOP_CAPTURE,
                    mavlink.MAV_CMD_VIDEO_START_CAPTURE, mavlink.MAV_CMD_VIDEO_STOP_CAPTURE,
                    mavlink.MAV_CMD_DO_GIMBAL_MANAGER_PITCHYAW, mavlink.MAV_CMD_SET_CAMERA_MODE,
                    mavlink.MAV_CMD_SET_CAMERA_ZOOM, mavlink.MAV_CMD_DO_VTOL_TRANSITION,
                    mavlink.MAV_CMD_DO_SET_ROI_LOCATION, mavlink.MAV_CMD_DO_SET_ROI_NONE,
                    mavlink.MAV_CMD_DO_CHANGE_SPEED)

# MAV_FRAME groups for mission items
GLOBAL_FRAMES = (mavlink.MAV_FRAME_GLOBAL, mavlink.MAV_FRAME_GLOBAL_INT, mavlink.MAV_FRAME_GLOBAL_RELATIVE_ALT,
                 mavlink.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT)
RELATIVE_FRAMES = (mavlink.MAV_FRAME_GLOBAL_RELATIVE_ALT, mavlink.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT)

# The PX4 modes this vehicle flies (others are answered UNSUPPORTED).
SUPPORTED_MODES = ("MANUAL", "ALTCTL", "POSCTL", "OFFBOARD", "AUTO.TAKEOFF", "AUTO.LOITER", "AUTO.MISSION",
                   "AUTO.RTL", "AUTO.LAND")

FAILSAFE_MODES = {0: "POSCTL", 1: "ALTCTL", 2: "MANUAL", 3: "AUTO.RTL", 4: "AUTO.LAND", 5: "AUTO.LOITER"}
BREACH_MARGIN_M = 0.3      # a breach is this far beyond the fence (tracking overshoot at the fence is not)
MANUAL_TIMEOUT_S = 0.5     # sticks older than this count as released (centred)
ARMABLE_MODES = ("MANUAL", "ALTCTL", "POSCTL", "OFFBOARD", "AUTO.TAKEOFF", "AUTO.LOITER", "AUTO.MISSION")
# modes that need a valid local position estimate (PX4's mode requirements)
POSITION_MODES = ("POSCTL", "OFFBOARD", "AUTO.TAKEOFF", "AUTO.LOITER", "AUTO.MISSION", "AUTO.RTL")
# COM_LOW_BAT_ACT (PX4 v1.14): 0 warning, 2 Land at critical, 3 Return at critical and Land at emergency
LOW_BAT_ACTIONS = (0, 2, 3)


def _finite(*vals) -> bool:
    return all(v is not None and math.isfinite(v) for v in vals)


class Leg:
    """A straight, trapezoidal-speed setpoint path from ``start`` to ``target`` (local NED).

    Speed along the line is limited so that its horizontal part stays within ``v_xy`` and its vertical
    part within ``v_z``; it accelerates and brakes at ``acc``.  ``step(dt)`` advances the setpoint.
    """

    __slots__ = ("start", "target", "u", "length", "v_max", "acc", "s", "v")

    def __init__(self, start, target, v_xy: float, v_z: float, acc: float):
        self.start = tuple(float(c) for c in start)
        self.target = tuple(float(c) for c in target)
        d = [t - s for s, t in zip(self.start, self.target)]
        self.length = math.sqrt(sum(c * c for c in d))
        self.u = tuple(c / self.length for c in d) if self.length > 1e-9 else (0.0, 0.0, 0.0)
        uxy, uz = math.hypot(self.u[0], self.u[1]), abs(self.u[2])
        lim = [max(v_xy, 1e-3) / uxy if uxy > 1e-9 else math.inf, max(v_z, 1e-3) / uz if uz > 1e-9 else math.inf]
        self.v_max = min(lim) if self.length > 1e-9 else 0.0
        self.acc = max(acc, 1e-3)
        self.s = 0.0
        self.v = 0.0

    @property
    def done(self) -> bool:
        return self.s >= self.length - 1e-9

    def step(self, dt_s: float) -> tuple[tuple, tuple]:
        remaining = self.length - self.s
        if remaining > 1e-9:
            v_brake = math.sqrt(2.0 * self.acc * remaining)
            self.v = min(self.v + self.acc * dt_s, self.v_max, v_brake)
            self.s = min(self.length, self.s + self.v * dt_s)
            if self.s >= self.length - 1e-9:
                self.s, self.v = self.length, 0.0
        else:
            self.v = 0.0
        pos = tuple(a + u * self.s for a, u in zip(self.start, self.u))
        vel = tuple(u * self.v for u in self.u)
        return pos, vel


@dataclass(slots=True)
class _MissionRun:
    """Execution state of the current mission item."""

    seq: int = 0
    phase: str = "start"        # start | climb | go | hold | land | done
    hold_until_s: float = 0.0
    leg: Leg | None = None
    target: tuple | None = None
    finished: bool = False


class Commander:
    """PX4-like commander + navigator.  See the module docstring for the behaviour."""

    def __init__(self, params: ParamStore, world: World, *, rate_hz: float = 50.0):
        self.params = params
        self.world = world
        self.dt_s = 1.0 / rate_hz
        self.mode = "AUTO.LOITER"       # no RC: start in Hold, as PX4 does without a manual input
        self.armed = False
        self.home_ned_m: tuple[float, float, float] = (0.0, 0.0, 0.0)
        self.home_set = False
        self.state: VehicleState | None = None
        self.t_s = 0.0
        self.texts: list[StatusText] = []
        self.reached: list[int] = []
        self.mode_changed = False       # set on mode/arming change: the server sends a heartbeat now
        self.failsafe_active = False    # an automatic failsafe switched the mode (cleared by a user mode change)
        self.mission: list[MissionItem] = []
        self.mission_current = 0
        self.mission_changed = False
        self._run = _MissionRun()
        self._offboard_sp: OffboardSetpoint | None = None
        self._offboard_block_arm = False
        self._landed = True
        self._landed_since_s = 0.0
        self._has_flown = False
        self._arm_time_s = 0.0
        self._hold_pos: tuple | None = None
        self._hold_yaw: float | None = None
        self._leg: Leg | None = None
        self._leg_yaw: float | None = None
        self._phase = ""
        self._phase_until_s = 0.0
        self._cruise_override_m_s: float | None = None
        self._takeoff_alt_rel_m: float | None = None
        self._last_cmd = FlightCommand(CommandKind.IDLE)
        self._battery_warned = 0
        self._mission_yaw: float | None = None
        self._fence_breached = False
        self._sticks: tuple[float, float, float, float] | None = None
        self._sticks_t_s = -1e9
        self._manual_hold_xy: tuple | None = None
        self._manual_hold_z: float | None = None
        self.faults = FaultInjector()       # fault script and MAV_CMD_INJECT_FAILURE (sim_autopilot/faults.py)
        self.fault_effects: FaultEffects = NO_FAULTS
        self.position_valid = True          # the local position estimate (lost COM_POS_FS_DELAY after GPS)
        self._gps_lost_since_s: float | None = None
        self._descend = False               # AUTO.LAND without a position: PX4's Descend

    # ---- helpers --------------------------------------------------------------------------------------
    def _say(self, text: str, severity: int = mavlink.MAV_SEVERITY_INFO) -> None:
        self.texts.append(StatusText(severity, text[:400]))

    def _set_mode(self, name: str) -> None:
        if name != self.mode:
            self.mode = name
            self.mode_changed = True
            self._offboard_block_arm = False

    @property
    def last_command(self) -> FlightCommand:
        return self._last_cmd

    def _pos(self) -> tuple[float, float, float]:
        return self.state.pos_ned_m if self.state is not None else (0.0, 0.0, 0.0)

    def _yaw(self) -> float:
        return self.state.yaw_rad if self.state is not None else 0.0

    def v_xy(self) -> float:
        cruise = self._cruise_override_m_s or self.params["MPC_XY_CRUISE"]
        return max(0.05, min(cruise, self.params["MPC_XY_VEL_MAX"]))

    def v_up(self, takeoff: bool = False) -> float:
        v = self.params["MPC_Z_VEL_MAX_UP"]
        return min(v, self.params["MPC_TKO_SPEED"]) if takeoff else v

    def v_down(self, landing: bool = False) -> float:
        v = self.params["MPC_Z_VEL_MAX_DN"]
        return min(v, self.params["MPC_LAND_SPEED"]) if landing else v

    def acc(self) -> float:
        return max(0.1, min(self.params["MPC_ACC_HOR"], self.params["MPC_ACC_UP_MAX"]))

    def _leg_to(self, target, *, takeoff: bool = False, landing: bool = False) -> Leg:
        start = self._setpoint_origin()
        vz = self.v_up(takeoff) if target[2] < start[2] else self.v_down(landing)
        acc = self.acc()
        if takeoff:
            # PX4's smooth take-off: the climb speed ramps up to MPC_TKO_SPEED over MPC_TKO_RAMP_T
            ramp = self.params["MPC_TKO_RAMP_T"]
            if ramp > 0:
                acc = min(acc, max(vz, 0.1) / ramp)
        return Leg(start, target, self.v_xy(), vz, acc)

    def _setpoint_origin(self) -> tuple:
        """Start new legs from the current position (braking is the controller's job)."""
        return self._pos()

    def _stop_point(self) -> tuple:
        p = self._pos()
        if self.state is None:
            return p
        v = self.state.vel_ned_m_s
        a = max(self.acc(), 0.1)
        k = math.sqrt(sum(c * c for c in v)) / (2 * a)
        return (p[0] + v[0] * k, p[1] + v[1] * k, p[2] + v[2] * k)

    def fence_violation(self, p, margin_m: float = 0.0) -> str | None:
        """Why a position (local NED) is outside the geofence (by more than ``margin_m``), or None."""
        if any(math.isinf(c) for c in p):
            return "non-finite position"
        lo, hi = self.world.bounds_min_ned_m, self.world.bounds_max_ned_m
        for i, axis in enumerate("NED"):
            if math.isnan(p[i]):
                continue
            if p[i] < lo[i] - 1e-6 - margin_m or p[i] > hi[i] + 1e-6 + margin_m:
                return f"{axis} {p[i]:.1f} m outside world bounds [{lo[i]:g}, {hi[i]:g}]"
        h = self.home_ned_m
        gh, gv = self.params["GF_MAX_HOR_DIST"], self.params["GF_MAX_VER_DIST"]
        if gh > 0 and not math.isnan(p[0] + p[1]) and math.hypot(p[0] - h[0], p[1] - h[1]) > gh + margin_m:
            return f"beyond GF_MAX_HOR_DIST {gh:g} m from home"
        if gv > 0 and not math.isnan(p[2]) and (h[2] - p[2]) > gv + margin_m:
            return f"above GF_MAX_VER_DIST {gv:g} m"
        return None

    def _fence_top_z(self) -> float:
        top = self.world.bounds_min_ned_m[2] + 0.5
        gv = self.params["GF_MAX_VER_DIST"]
        if gv > 0:
            top = max(top, self.home_ned_m[2] - gv + 0.2)
        return top

    # ---- landed state ---------------------------------------------------------------------------------
    @property
    def landed(self) -> bool:
        return self._landed

    def landed_state(self) -> int:
        if self._landed:
            if self.armed and self.mode == "AUTO.TAKEOFF":
                return mavlink.MAV_LANDED_STATE_TAKEOFF
            return mavlink.MAV_LANDED_STATE_ON_GROUND
        if self.mode == "AUTO.TAKEOFF":
            return mavlink.MAV_LANDED_STATE_TAKEOFF
        if self.mode == "AUTO.LAND" or (self.mode == "AUTO.RTL" and self._phase == "land") or \
                (self.mode == "AUTO.MISSION" and self._run.phase == "land"):
            return mavlink.MAV_LANDED_STATE_LANDING
        return mavlink.MAV_LANDED_STATE_IN_AIR

    def _update_landed(self, state: VehicleState) -> None:
        """Land detector: on the ground and (nearly) still for 0.3 s → landed; off the ground → flying."""
        on = bool(state.on_ground) and abs(state.vel_ned_m_s[2]) < 0.5
        if on:
            if self._landed_since_s < 0:
                self._landed_since_s = self.t_s
            if not self._landed and self.t_s - self._landed_since_s >= 0.3:
                self._landed = True
                if self.armed:
                    self._say("Landing detected")
        else:
            self._landed_since_s = -1.0
            if self._landed and not state.on_ground:
                self._landed = False
                if self.armed:
                    self._has_flown = True

    # ---- arming ---------------------------------------------------------------------------------------
    def arm(self, force: bool = False) -> Reply:
        if self.armed:
            return ACCEPTED
        if not force:
            why = self._prearm_failure()
            if why:
                self._say(f"Arming denied: {why}", mavlink.MAV_SEVERITY_CRITICAL)
                return Reply(mavlink.MAV_RESULT_TEMPORARILY_REJECTED, why)
        self.armed = True
        self.mode_changed = True
        self._arm_time_s = self.t_s
        self._has_flown = not self._landed
        if not self.home_set or self._landed:
            self.home_ned_m = self._pos()
            self.home_set = True
        self._hold_pos = self._pos()
        self._hold_yaw = self._yaw()
        self._say("Armed by external command")
        if self.mode == "AUTO.TAKEOFF":
            self._start_takeoff(self._takeoff_alt_rel_m)
        elif self.mode == "AUTO.MISSION":
            self._mission_enter()
        return ACCEPTED

    def _prearm_failure(self) -> str | None:
        st = self.state
        if st is None:
            return "system not ready"
        if self._offboard_block_arm:
            return "landed in OFFBOARD, change mode first"
        if self.mode not in ARMABLE_MODES:
            return f"mode {self.mode} is not armable"
        if self.mode == "OFFBOARD" and not self.offboard_available():
            return "no offboard setpoints"
        if self.mode == "AUTO.MISSION" and not self.mission_valid():
            return "no valid mission"
        if not self._landed:
            return "vehicle not landed"
        if st.battery_remaining < self.params["BAT_CRIT_THR"]:
            return "battery critically low"
        if not self.position_valid and self.params.get_int("COM_ARM_WO_GPS") == 0:
            return "no valid local position"
        if self.world.signed_distance_m([st.pos_ned_m], include_ground=False)[0] < 0:
            return "vehicle inside world geometry"
        return None

    def disarm(self, force: bool = False, reason: str = "external command") -> Reply:
        if not self.armed:
            return ACCEPTED
        if not force and not self._landed:
            self._say("Disarming denied: not landed", mavlink.MAV_SEVERITY_CRITICAL)
            return Reply(mavlink.MAV_RESULT_DENIED, "not landed")
        self.armed = False
        self.mode_changed = True
        self.failsafe_active = False
        self._leg = None
        self._say(f"Disarmed by {reason}")
        return ACCEPTED

    # ---- modes ----------------------------------------------------------------------------------------
    def request_mode(self, name: str) -> Reply:
        if name not in SUPPORTED_MODES:
            return Reply(mavlink.MAV_RESULT_UNSUPPORTED, f"mode {name} not supported")
        if name == self.mode:
            return ACCEPTED
        if name == "OFFBOARD" and self.armed and not self.offboard_available():
            # PX4 (measured on the SITL): refused armed without a stream; disarmed it takes the mode (and
            # then refuses to arm until setpoints stream)
            self._say("Switching to Offboard is currently not possible", mavlink.MAV_SEVERITY_CRITICAL)
            return Reply(mavlink.MAV_RESULT_TEMPORARILY_REJECTED, "offboard setpoints not streaming")
        if name == "AUTO.MISSION" and not self.mission_valid():
            self._say("Mission mode not available: no valid mission", mavlink.MAV_SEVERITY_CRITICAL)
            return Reply(mavlink.MAV_RESULT_TEMPORARILY_REJECTED, "no valid mission")
        if name in POSITION_MODES and not self.position_valid:
            self._say(f"Switching to {name} is currently not possible: no local position",
                      mavlink.MAV_SEVERITY_CRITICAL)
            return Reply(mavlink.MAV_RESULT_TEMPORARILY_REJECTED, "no valid local position")
        self.failsafe_active = False
        self._enter_mode(name)
        return ACCEPTED

    def _enter_mode(self, name: str) -> None:
        self._set_mode(name)
        self._descend = name == "AUTO.LAND" and not self.position_valid
        self._leg = None
        self._leg_yaw = None
        self._phase = ""
        self._hold_pos = self._stop_point()
        self._hold_yaw = self._yaw()
        if name == "AUTO.TAKEOFF":
            self._takeoff_alt_rel_m = None
            if self.armed:
                self._start_takeoff(None)
        elif name == "AUTO.RTL":
            self._start_rtl()
        elif name == "AUTO.MISSION":
            self._mission_enter()
        elif name == "AUTO.LAND":
            self._phase = "land"

    # ---- actions --------------------------------------------------------------------------------------
    def takeoff(self, alt_rel_m: float | None) -> Reply:
        """NAV_TAKEOFF: ``alt_rel_m`` above home, None = MIS_TAKEOFF_ALT.  Disarmed, as PX4: accepted, the mode
        becomes AUTO.TAKEOFF and the take-off starts when the vehicle is armed."""
        if alt_rel_m is not None:
            if not math.isfinite(alt_rel_m) or alt_rel_m <= 0.0:
                return Reply(mavlink.MAV_RESULT_DENIED, f"takeoff altitude {alt_rel_m!r} not above home")
            z = self.home_ned_m[2] - alt_rel_m
            p = self._pos()
            why = self.fence_violation((p[0], p[1], z))
            if why:
                self._say(f"Takeoff denied: {why}", mavlink.MAV_SEVERITY_CRITICAL)
                return Reply(mavlink.MAV_RESULT_DENIED, why)
        self._set_mode("AUTO.TAKEOFF")
        self._takeoff_alt_rel_m = alt_rel_m
        if self.armed:
            self._start_takeoff(alt_rel_m)
        else:
            self._leg = None
        return ACCEPTED

    def _start_takeoff(self, alt_rel_m: float | None) -> None:
        alt = self.params["MIS_TAKEOFF_ALT"] if alt_rel_m is None else alt_rel_m
        p = self._pos()
        z = max(self.home_ned_m[2] - alt, self._fence_top_z())
        target = (p[0], p[1], min(z, p[2]) if not self._landed else z)
        self._leg = self._leg_to(target, takeoff=True)
        self._leg_yaw = self._yaw()
        self._hold_pos = target
        self._hold_yaw = self._yaw()
        self._say(f"Takeoff to {self.home_ned_m[2] - target[2]:.1f} m above home")

    def land(self) -> Reply:
        if self.armed and self._landed:
            return ACCEPTED
        self._enter_mode("AUTO.LAND")
        return ACCEPTED

    def rtl(self) -> Reply:
        if not self.home_set:
            return Reply(mavlink.MAV_RESULT_TEMPORARILY_REJECTED, "no home position")
        self._enter_mode("AUTO.RTL")
        return ACCEPTED

    def _rtl_return_alt(self) -> float:
        """Return altitude above home, as PX4's RTL computes it (rtl.cpp, calculate_return_alt_from_cone_half_angle):
        RTL_RETURN_ALT, lowered within RTL_MIN_DIST of home to the RTL_CONE_ANG cone, at least twice
        NAV_ACC_RAD (or twice the distance inside NAV_ACC_RAD), never below the current height."""
        p, h = self._pos(), self.home_ned_m
        dist = math.hypot(p[0] - h[0], p[1] - h[1])
        acc_rad = self.params["NAV_ACC_RAD"]
        alt = self.params["RTL_RETURN_ALT"]
        if dist <= acc_rad:
            alt = 2.0 * dist
        else:
            cone = self.params["RTL_CONE_ANG"]
            if cone > 0 and dist <= self.params["RTL_MIN_DIST"]:
                alt = min(dist / math.tan(math.radians(min(max(cone, 1.0), 89.0))), alt)
            alt = max(alt, 2.0 * acc_rad)
        return max(alt, h[2] - p[2])

    def _start_rtl(self) -> None:
        p = self._pos()
        z_ret = max(min(p[2], self.home_ned_m[2] - self._rtl_return_alt()), self._fence_top_z())
        if self._landed:
            self._phase = "land"
            return
        self._phase = "climb"
        self._leg = self._leg_to((p[0], p[1], z_ret))
        self._leg_yaw = self._yaw()
        self._say("RTL: climbing to return altitude" if z_ret < p[2] - 0.1 else "RTL: returning home")

    def reposition(self, target_ned_m: tuple, yaw_rad: float | None, speed_m_s: float | None) -> Reply:
        """DO_REPOSITION to a local NED point (NaN components = keep current)."""
        if not self.armed or self._landed:
            return Reply(mavlink.MAV_RESULT_TEMPORARILY_REJECTED, "not flying")
        p = self._pos()
        t = tuple(p[i] if not math.isfinite(target_ned_m[i]) else float(target_ned_m[i]) for i in range(3))
        why = self.fence_violation(t)
        if why:
            self._say(f"Reposition rejected: {why}", mavlink.MAV_SEVERITY_CRITICAL)
            return Reply(mavlink.MAV_RESULT_DENIED, why)
        if speed_m_s is not None and math.isfinite(speed_m_s) and speed_m_s > 0:
            self._cruise_override_m_s = speed_m_s
        self._enter_mode("AUTO.LOITER")
        self._leg = self._leg_to(t)
        self._leg_yaw = yaw_rad if yaw_rad is not None and math.isfinite(yaw_rad) else self._yaw()
        self._hold_pos = t
        self._hold_yaw = self._leg_yaw
        return ACCEPTED

    def set_home(self, home_ned_m: tuple | None) -> Reply:
        """DO_SET_HOME: the current position (None) or a point inside the world."""
        h = self._pos() if home_ned_m is None else tuple(float(c) for c in home_ned_m)
        lo, hi = self.world.bounds_min_ned_m, self.world.bounds_max_ned_m
        if not all(lo[i] <= h[i] <= hi[i] + 0.5 for i in range(3)):
            return Reply(mavlink.MAV_RESULT_DENIED, "home outside the world")
        self.home_ned_m = h
        self.home_set = True
        self._say("Home position set")
        return ACCEPTED

    def change_speed(self, speed_type: int, speed_m_s: float) -> Reply:
        if not math.isfinite(speed_m_s):
            return Reply(mavlink.MAV_RESULT_DENIED, "speed is not finite")
        if speed_m_s == -2:
            self._cruise_override_m_s = None
            return ACCEPTED
        if speed_m_s == -1:
            return ACCEPTED
        if speed_m_s <= 0 or speed_m_s > 20:
            return Reply(mavlink.MAV_RESULT_DENIED, f"speed {speed_m_s:g} m/s out of range")
        if speed_type in (0, 1):
            self._cruise_override_m_s = speed_m_s
            return ACCEPTED
        return Reply(mavlink.MAV_RESULT_UNSUPPORTED, "only ground speed changes are supported")

    # ---- offboard -------------------------------------------------------------------------------------
    def offboard_setpoint(self, sp: OffboardSetpoint) -> None:
        self._offboard_sp = sp

    def offboard_available(self) -> bool:
        """The offboard signal is present, as PX4's commander judges it: the latest setpoint is younger
        than COM_OF_LOSS_T (and than 0.5 s).  MAVSDK sends DO_SET_MODE right after its first streamed
        setpoint, so one fresh setpoint must be enough."""
        if self._offboard_sp is None:
            return False
        age = self.t_s - self._offboard_sp.received_s
        return age <= min(max(self.params["COM_OF_LOSS_T"], 0.05), 0.5)

    @property
    def offboard_setpoint_current(self) -> OffboardSetpoint | None:
        return self._offboard_sp

    # ---- missions -------------------------------------------------------------------------------------
    def mission_valid(self) -> bool:
        return any(it.command in NAV_ITEMS for it in self.mission)

    def set_mission(self, items: list[MissionItem]) -> None:
        self.mission = list(items)
        self.mission_current = 0
        for it in items:
            if it.current:
                self.mission_current = it.seq
                break
        self._run = _MissionRun(seq=self.mission_current)
        self.mission_changed = True
        if self.mode == "AUTO.MISSION" and not self.mission_valid():
            self._enter_mode("AUTO.LOITER")
        elif self.mode == "AUTO.MISSION":
            self._mission_enter()

    def set_mission_current(self, seq: int) -> bool:
        if not (0 <= seq < len(self.mission)):
            return False
        self.mission_current = seq
        self._run = _MissionRun(seq=seq)
        self.mission_changed = True
        return True

    def mission_state(self) -> int:
        """MISSION_STATE: 1 no mission, 2 not started, 3 active, 4 paused, 5 complete."""
        if not self.mission:
            return 1
        if self._run.finished:
            return 5
        if self.mode == "AUTO.MISSION" and self.armed:
            return 3
        return 4 if self.mission_current > 0 else 2

    def _mission_enter(self) -> None:
        if self._run.finished and self._landed:
            self.mission_current = 0
            self.mission_changed = True
        if self._run.finished and not self._landed:
            self._hold_pos = self._stop_point()
            return
        self._run = _MissionRun(seq=self.mission_current)

    def _item_target(self, it: MissionItem) -> tuple:
        """Local NED target of a nav item (NaN/0 lat-lon = current position)."""
        p = self._pos()
        n, e = p[0], p[1]
        if it.frame in GLOBAL_FRAMES and (it.x != 0 or it.y != 0):
            lat, lon = it.x * 1e-7, it.y * 1e-7
            n, e, _ = geodetic_to_ned(self.world.origin, lat, lon, self.world.origin.alt_m)
        elif it.frame == mavlink.MAV_FRAME_LOCAL_NED:
            n, e = it.x * 1e-4, it.y * 1e-4
        if it.frame in RELATIVE_FRAMES:
            d = self.home_ned_m[2] - float(it.z)
        elif it.frame in (mavlink.MAV_FRAME_GLOBAL, mavlink.MAV_FRAME_GLOBAL_INT):
            d = self.world.origin.alt_m - float(it.z)
        elif it.frame == mavlink.MAV_FRAME_LOCAL_NED:
            d = float(it.z)
        else:
            d = p[2]
        return (n, e, d)

    def _mission_update(self) -> FlightCommand:
        run = self._run
        if run.finished or run.seq >= len(self.mission):
            if not run.finished:
                run.finished = True
                self._say("Mission finished, loitering")
                self.mission_changed = True
                self._hold_pos = self._stop_point()
            return self._hold_cmd()
        it = self.mission[run.seq]
        now = self.t_s
        if run.phase == "start":
            self.mission_current = run.seq
            self.mission_changed = True
            if it.command == mavlink.MAV_CMD_NAV_DELAY:      # hold where we are for param1 seconds (MAVSDK's loiter)
                run.phase = "hold"
                run.hold_until_s = now + max(0.0, float(it.param1))
                self._hold_pos = self._stop_point() if not self._landed else self._pos()
                return self._hold_cmd() if not self._landed else FlightCommand(CommandKind.IDLE)
            if it.command not in NAV_ITEMS:
                if it.command == mavlink.MAV_CMD_DO_CHANGE_SPEED:
                    self.change_speed(int(it.param1), it.param2)
                return self._mission_advance()
            if it.command == mavlink.MAV_CMD_NAV_RETURN_TO_LAUNCH:
                self.reached.append(run.seq)
                self._enter_mode("AUTO.RTL")
                return self._hold_cmd()
            target = self._item_target(it)
            if it.command == mavlink.MAV_CMD_NAV_TAKEOFF:
                p = self._pos()
                target = (p[0], p[1], target[2])
            if it.command == mavlink.MAV_CMD_NAV_LAND:
                target = (target[0], target[1], self._pos()[2])
            run.target = target
            p = self._pos()
            if self._landed and it.command != mavlink.MAV_CMD_NAV_LAND:
                z = min(target[2], self.home_ned_m[2] - self.params["MIS_TAKEOFF_ALT"])
                run.leg = self._leg_to((p[0], p[1], z), takeoff=True)
                run.phase = "climb"
            else:
                run.leg = self._leg_to(target)
                run.phase = "go"
            # param4: yaw in degrees (MAVLink NAV_WAYPOINT), NaN = keep the heading
            self._mission_yaw = (wrap_pi(math.radians(it.param4)) if math.isfinite(it.param4)
                                 and it.command != mavlink.MAV_CMD_NAV_LAND else None)
        if run.phase == "climb":
            pos, vel = run.leg.step(self.dt_s)
            if run.leg.done and abs(self._pos()[2] - run.leg.target[2]) < self.params["NAV_MC_ALT_RAD"]:
                run.leg = self._leg_to(run.target)
                run.phase = "go"
            return self._traj(pos, vel, self._hold_yaw)
        yaw = self._mission_yaw if self._mission_yaw is not None else self._hold_yaw
        if run.phase == "go":
            pos, vel = run.leg.step(self.dt_s)
            radius = it.param2 if it.command == mavlink.MAV_CMD_NAV_WAYPOINT else 0.0
            if run.leg.done and self._near(run.target, radius):
                if it.command == mavlink.MAV_CMD_NAV_LAND:
                    run.phase = "land"
                    self._hold_pos = run.target
                    return self._land_cmd()
                self.reached.append(run.seq)
                self._hold_pos = run.target
                self._hold_yaw = yaw
                if it.command == mavlink.MAV_CMD_NAV_LOITER_UNLIM:
                    run.phase = "hold"
                    run.hold_until_s = math.inf
                elif it.command in (mavlink.MAV_CMD_NAV_WAYPOINT, mavlink.MAV_CMD_NAV_LOITER_TIME) and it.param1 > 0:
                    run.phase = "hold"
                    run.hold_until_s = now + float(it.param1)
                else:
                    return self._mission_advance(reached_already=True)
            return self._traj(pos, vel, yaw)
        if run.phase == "hold":
            if now >= run.hold_until_s:
                return self._mission_advance(reached_already=it.command != mavlink.MAV_CMD_NAV_DELAY)
            return self._hold_cmd() if not self._landed else FlightCommand(CommandKind.IDLE)
        if run.phase == "land":
            if self._landed:
                self.reached.append(run.seq)
                run.phase = "done"
                self._mission_advance(reached_already=True)
                return FlightCommand(CommandKind.IDLE)
            return self._land_cmd()
        return self._hold_cmd()

    def _mission_advance(self, reached_already: bool = False) -> FlightCommand:
        run = self._run
        if not reached_already:
            self.reached.append(run.seq)
        nxt = run.seq + 1
        self._run = _MissionRun(seq=nxt)
        if nxt < len(self.mission):
            self.mission_current = nxt
        self.mission_changed = True
        if self._landed and nxt >= len(self.mission):
            self._run.finished = True
            self._say("Mission finished")
            return FlightCommand(CommandKind.IDLE)
        return self._hold_cmd()

    def _near(self, target, radius_m: float) -> bool:
        p = self._pos()
        r = radius_m if radius_m and radius_m > 0 else self.params["NAV_ACC_RAD"]
        return (math.hypot(p[0] - target[0], p[1] - target[1]) <= r
                and abs(p[2] - target[2]) <= max(self.params["NAV_MC_ALT_RAD"], 0.05))

    # ---- the control tick -------------------------------------------------------------------------------
    def update(self, t_s: float, state: VehicleState) -> FlightCommand:
        self.t_s = t_s
        self.state = state
        self._update_faults(t_s)
        self._update_landed(state)
        cmd = self._update()
        self._last_cmd = cmd
        return cmd

    # ---- faults (sim_autopilot/faults.py) -----------------------------------------------------------------
    def inject_failure(self, params) -> Reply:
        """MAV_CMD_INJECT_FAILURE, as PX4: refused unless SYS_FAILURE_EN is 1."""
        if self.params.get_int("SYS_FAILURE_EN") != 1:
            self._say("Failure injection disabled (SYS_FAILURE_EN)", mavlink.MAV_SEVERITY_WARNING)
            return Reply(mavlink.MAV_RESULT_DENIED, "failure injection disabled (SYS_FAILURE_EN 0)")
        r = self.faults.inject(params[0], params[1], params[2], params[3], params[4])
        if r.unsupported:
            return Reply(mavlink.MAV_RESULT_UNSUPPORTED, r.text)
        if not r.ok:
            return Reply(mavlink.MAV_RESULT_DENIED, r.text)
        self._update_faults(self.t_s)
        return ACCEPTED

    def _update_faults(self, t_s: float) -> None:
        fx = self.faults.update(t_s)
        self.fault_effects = fx
        for text in self.faults.texts:
            self._say(text, mavlink.MAV_SEVERITY_WARNING)
        self.faults.texts.clear()
        if fx.position_valid:
            if not self.position_valid:
                self._say("Local position estimate valid again")
            self._gps_lost_since_s = None
            self.position_valid = True
            if self._descend:           # still landing (PX4's failsafe stays), now holding the position
                self._descend = False
                self._hold_pos = self._pos()
            return
        if self._gps_lost_since_s is None:
            self._gps_lost_since_s = t_s
        if self.position_valid and t_s - self._gps_lost_since_s >= self.params["COM_POS_FS_DELAY"]:
            self.position_valid = False
            self._say("Local position estimate invalid", mavlink.MAV_SEVERITY_CRITICAL)
            if self.armed and not self._landed and self.mode in POSITION_MODES + ("AUTO.LAND",):
                # PX4 without RC: no mode that needs a position is possible; Land, flown as Descend
                self._say("Failsafe activated: no local position, descending", mavlink.MAV_SEVERITY_CRITICAL)
                self.failsafe_active = True
                self._enter_mode("AUTO.LAND")
                self._descend = True

    def _descend_cmd(self) -> FlightCommand:
        """PX4's Descend: level attitude (no horizontal position or velocity control), land speed down."""
        return FlightCommand(CommandKind.TRAJECTORY, pos_ned_m=(NAN, NAN, NAN),
                             vel_ned_m_s=(NAN, NAN, self.v_down(landing=True)), acc_ned_m_s2=(0.0, 0.0, NAN),
                             yaw_rad=self._hold_yaw)

    def _update(self) -> FlightCommand:
        st = self.state
        if not self.armed:
            return FlightCommand(CommandKind.IDLE)
        # automatic disarm
        if self._landed:
            if self._has_flown:
                dl = self.params["COM_DISARM_LAND"]
                if dl >= 0 and self.t_s - self._landed_since_s >= dl + 0.3 and self._landed_since_s >= 0:
                    self._auto_disarm_landed()
                    return FlightCommand(CommandKind.IDLE)
            else:
                pf = self.params["COM_DISARM_PRFLT"]
                if pf >= 0 and self.t_s - self._arm_time_s >= pf and not self._wants_climb():
                    self.disarm(reason="auto preflight disarming")
                    return FlightCommand(CommandKind.IDLE)
        self._battery_check(st)
        if not self._landed:
            self._geofence_check()
        m = self.mode
        if m == "OFFBOARD":
            return self._offboard_update()
        if m == "AUTO.TAKEOFF":
            if self._leg is None:
                self._start_takeoff(self._takeoff_alt_rel_m)
            if self._landed and self.t_s - self._arm_time_s < self.params["COM_SPOOLUP_TIME"]:
                # PX4 spools the motors up for COM_SPOOLUP_TIME after arming before a take-off climbs
                return self._traj(self._leg.start, (0.0, 0.0, 0.0), self._hold_yaw)
            pos, vel = self._leg.step(self.dt_s)
            if self._leg.done and abs(self._pos()[2] - self._leg.target[2]) < 0.2:
                self._say("Takeoff complete")
                self._hold_pos = self._leg.target
                self._leg = None
                self._set_mode("AUTO.LOITER")
            return self._traj(pos, vel, self._hold_yaw)
        if m == "AUTO.LAND":
            if self._landed:
                return FlightCommand(CommandKind.IDLE)
            return self._descend_cmd() if self._descend else self._land_cmd()
        if m == "AUTO.RTL":
            return self._rtl_update()
        if m == "AUTO.MISSION":
            if self._landed and self._has_flown and self._run.finished:
                return FlightCommand(CommandKind.IDLE)
            return self._mission_update()
        # AUTO.LOITER, POSCTL, ALTCTL, MANUAL
        if m in ("POSCTL", "ALTCTL", "MANUAL") and self._sticks_fresh():
            return self._manual_update()
        if self._landed:
            return FlightCommand(CommandKind.IDLE)
        if self._leg is not None:
            pos, vel = self._leg.step(self.dt_s)
            return self._traj(pos, vel, self._leg_yaw)
        if m in ("ALTCTL", "MANUAL"):
            hp = self._hold_pos or self._pos()
            return FlightCommand(CommandKind.TRAJECTORY, pos_ned_m=(NAN, NAN, hp[2]), vel_ned_m_s=(0.0, 0.0, NAN),
                                 yaw_rad=self._hold_yaw)
        return self._hold_cmd()

    # ---- manual control (MANUAL_CONTROL: a joystick in QGC or MAVProxy) -------------------------------------
    def manual_input(self, pitch: float, roll: float, throttle: float, yaw: float) -> None:
        """Sticks, normalised: pitch/roll/yaw -1..1 (forward, right, clockwise), throttle 0..1 (0.5 centre)."""
        self._sticks = (max(-1.0, min(1.0, pitch)), max(-1.0, min(1.0, roll)), max(0.0, min(1.0, throttle)),
                        max(-1.0, min(1.0, yaw)))
        self._sticks_t_s = self.t_s

    def _sticks_fresh(self) -> bool:
        return self._sticks is not None and self.t_s - self._sticks_t_s <= MANUAL_TIMEOUT_S

    def _manual_update(self) -> FlightCommand:
        """POSCTL (ALTCTL, MANUAL alike): sticks are velocity and yaw-rate demands in the heading frame;
        centred sticks hold the position (POSCTL) or the altitude (ALTCTL, MANUAL)."""
        pitch, roll, thr, yaw = self._sticks
        db = 0.1

        def shape(v):
            return 0.0 if abs(v) < db else math.copysign((abs(v) - db) / (1 - db), v)

        fwd, right, up, yr = shape(pitch), shape(roll), shape(2.0 * thr - 1.0), shape(yaw)
        if self._landed and up <= 0.3:
            return FlightCommand(CommandKind.IDLE)
        vxy = max(0.0, min(self.params["MPC_VEL_MANUAL"], self.params["MPC_XY_VEL_MAX"]))
        c, sn = math.cos(self._yaw()), math.sin(self._yaw())
        vn, ve = (c * fwd - sn * right) * vxy, (sn * fwd + c * right) * vxy
        vd = -up * (self.v_up() if up > 0 else self.v_down())
        p = self._pos()
        hold_xy = fwd == 0.0 and right == 0.0 and self.mode == "POSCTL"
        hold_z = up == 0.0
        if hold_xy and self._manual_hold_xy is None:
            self._manual_hold_xy = self._stop_point()[:2]
        if not hold_xy:
            self._manual_hold_xy = None
        if hold_z and self._manual_hold_z is None:
            self._manual_hold_z = p[2]
        if not hold_z:
            self._manual_hold_z = None
        if yr != 0.0:
            self._hold_yaw = None
        elif self._hold_yaw is None:
            self._hold_yaw = self._yaw()
        pos = (self._manual_hold_xy[0] if hold_xy else NAN, self._manual_hold_xy[1] if hold_xy else NAN,
               self._manual_hold_z if hold_z else NAN)
        vel = self._fence_clamp_velocity((0.0 if hold_xy else vn, 0.0 if hold_xy else ve, 0.0 if hold_z else vd))
        self._hold_pos = (p[0], p[1], p[2])
        return FlightCommand(CommandKind.TRAJECTORY, pos_ned_m=pos, vel_ned_m_s=vel,
                             yaw_rad=self._hold_yaw if yr == 0.0 else None,
                             yaw_rate_rad_s=yr * math.radians(self.params["MPC_YAWRAUTO_MAX"]) if yr else None)

    def _wants_climb(self) -> bool:
        if self.mode in ("AUTO.TAKEOFF", "AUTO.MISSION"):
            return True
        if self.mode == "OFFBOARD" and self._offboard_sp is not None:
            sp = self._offboard_sp
            if sp.pos_ned_m is not None and math.isfinite(sp.pos_ned_m[2]) and sp.pos_ned_m[2] < self._pos()[2] - 0.1:
                return True
            if sp.vel_ned_m_s is not None and math.isfinite(sp.vel_ned_m_s[2]) and sp.vel_ned_m_s[2] < -0.05:
                return True
            if sp.kind == "attitude":
                return True
        return False

    def _auto_disarm_landed(self) -> None:
        self.disarm(reason="auto disarm on land")
        if self.mode == "OFFBOARD":
            self._offboard_block_arm = True
        elif self.mode in ("AUTO.LAND", "AUTO.RTL"):
            self._set_mode("AUTO.LOITER")
            self._offboard_block_arm = False
        self._has_flown = False

    def _geofence_check(self) -> None:
        """PX4 GF_ACTION on a breach (wind, a client's velocity): 1 warn, 2 Hold, 3 Return, 4/5 Land."""
        why = self.fence_violation(self._pos(), margin_m=BREACH_MARGIN_M)
        if why is None:
            self._fence_breached = False
            return
        if self._fence_breached:
            return
        self._fence_breached = True
        action = self.params.get_int("GF_ACTION")
        mode = {2: "AUTO.LOITER", 3: "AUTO.RTL", 4: "AUTO.LAND", 5: "AUTO.LAND"}.get(action)
        self._say(f"Geofence breached: {why}" + (f", switching to {mode}" if mode else ""),
                  mavlink.MAV_SEVERITY_CRITICAL)
        if mode is not None and mode != self.mode:
            self.failsafe_active = True
            self._enter_mode(mode)
            if mode == "AUTO.LOITER":       # hold where it is, back inside if it can
                p = self._pos()
                lo, hi = self.world.bounds_min_ned_m, self.world.bounds_max_ned_m
                self._hold_pos = tuple(min(max(p[i], lo[i] + 0.3), hi[i] - (0.3 if i < 2 else 0.0))
                                       for i in range(3))

    def _battery_check(self, st: VehicleState) -> None:
        """PX4's battery failsafe: a warning at BAT_LOW_THR; at BAT_CRIT_THR and BAT_EMERGEN_THR the
        COM_LOW_BAT_ACT action (0 warn only, 2 Land, 3 Return at critical then Land at emergency)."""
        rem = st.battery_remaining
        act = self.params.get_int("COM_LOW_BAT_ACT")
        level = 3 if rem < self.params["BAT_EMERGEN_THR"] else 2 if rem < self.params["BAT_CRIT_THR"] else \
            1 if rem < self.params["BAT_LOW_THR"] else 0
        if level <= self._battery_warned:
            return
        self._battery_warned = level
        if level == 1:
            self._say("Low battery level", mavlink.MAV_SEVERITY_WARNING)
            return
        name = "critical" if level == 2 else "emergency"
        mode = None
        if act == 2 or (act == 3 and level == 3):
            mode = "AUTO.LAND"
        elif act == 3 and level == 2:
            mode = "AUTO.RTL" if self.home_set and self.position_valid else "AUTO.LAND"
        if mode is None or self._landed or self.mode == mode or (self.mode == "AUTO.LAND" and mode == "AUTO.RTL"):
            self._say(f"Battery {name}: land now", mavlink.MAV_SEVERITY_CRITICAL)
            return
        self._say(f"Failsafe: battery {name}, switching to {mode}", mavlink.MAV_SEVERITY_CRITICAL)
        self.failsafe_active = True
        self._enter_mode(mode)

    def _hold_cmd(self) -> FlightCommand:
        if self._hold_pos is None:
            self._hold_pos = self._pos()
        return FlightCommand(CommandKind.TRAJECTORY, pos_ned_m=tuple(self._hold_pos), vel_ned_m_s=(0.0, 0.0, 0.0),
                             yaw_rad=self._hold_yaw)

    def _traj(self, pos, vel, yaw) -> FlightCommand:
        return FlightCommand(CommandKind.TRAJECTORY, pos_ned_m=tuple(pos), vel_ned_m_s=tuple(vel), yaw_rad=yaw)

    def _land_cmd(self) -> FlightCommand:
        hp = self._hold_pos or self._pos()
        return FlightCommand(CommandKind.TRAJECTORY, pos_ned_m=(hp[0], hp[1], NAN),
                             vel_ned_m_s=(0.0, 0.0, self.v_down(landing=True)), yaw_rad=self._hold_yaw)

    def _rtl_update(self) -> FlightCommand:
        if self._landed:
            return FlightCommand(CommandKind.IDLE)
        h = self.home_ned_m
        if self._phase == "climb":
            if self._leg is None:
                self._start_rtl()
                if self._phase != "climb":
                    return self._rtl_update()
            pos, vel = self._leg.step(self.dt_s)
            if self._leg.done and abs(self._pos()[2] - self._leg.target[2]) < 0.3:
                self._phase = "return"
                self._leg = self._leg_to((h[0], h[1], self._leg.target[2]))
            return self._traj(pos, vel, self._hold_yaw)
        if self._phase == "return":
            pos, vel = self._leg.step(self.dt_s)
            if self._leg.done and self._near(self._leg.target, 0.0):
                self._hold_pos = self._leg.target
                z_desc = h[2] - self.params["RTL_DESCEND_ALT"]
                if z_desc > self._leg.target[2] + 0.1:     # above RTL_DESCEND_ALT: descend to it first (PX4)
                    self._phase = "descend"
                    self._leg = self._leg_to((h[0], h[1], z_desc))
                    return self._traj(pos, vel, self._hold_yaw)
                self._rtl_delay()
            return self._traj(pos, vel, self._hold_yaw)
        if self._phase == "descend":
            pos, vel = self._leg.step(self.dt_s)
            if self._leg.done and self._near(self._leg.target, 0.0):
                self._hold_pos = self._leg.target
                self._rtl_delay()
            return self._traj(pos, vel, self._hold_yaw)
        if self._phase == "delay":
            if self.t_s >= self._phase_until_s:
                self._phase = "land"
                self._say("RTL: landing")
            return self._hold_cmd()
        if self._phase == "land":
            return self._land_cmd()
        self._start_rtl()
        return self._hold_cmd()

    def _rtl_delay(self) -> None:
        delay = self.params["RTL_LAND_DELAY"]
        self._phase = "delay"
        self._phase_until_s = self.t_s + (math.inf if delay < 0 else delay)
        self._leg = None

    def _offboard_update(self) -> FlightCommand:
        sp = self._offboard_sp
        loss = self.params["COM_OF_LOSS_T"]
        if sp is None or self.t_s - sp.received_s > loss:
            action = FAILSAFE_MODES.get(self.params.get_int("COM_OBL_RC_ACT"), "AUTO.LOITER")
            self._say(f"Failsafe: offboard lost, switching to {action}", mavlink.MAV_SEVERITY_CRITICAL)
            self.failsafe_active = True
            self._enter_mode(action)
            return self._update()
        if self._landed and not self._wants_climb():
            return FlightCommand(CommandKind.IDLE)
        if sp.kind == "attitude":
            return FlightCommand(CommandKind.ATTITUDE, q_wxyz=sp.q_wxyz, body_rates_rad_s=sp.body_rates_rad_s,
                                 thrust=sp.thrust)
        vel = sp.vel_ned_m_s
        if vel is not None:
            vel = self._fence_clamp_velocity(vel)
        return FlightCommand(CommandKind.TRAJECTORY, pos_ned_m=sp.pos_ned_m, vel_ned_m_s=vel,
                             acc_ned_m_s2=sp.acc_ned_m_s2, yaw_rad=sp.yaw_rad, yaw_rate_rad_s=sp.yaw_rate_rad_s)

    def _fence_clamp_velocity(self, vel) -> tuple:
        """Zero velocity components that would carry the vehicle through the fence before it can stop."""
        p = self._pos()
        lo, hi = self.world.bounds_min_ned_m, self.world.bounds_max_ned_m
        a = max(self.acc(), 0.1)
        out = list(vel)
        for i in range(3):
            v = out[i]
            if not math.isfinite(v) or v == 0:
                continue
            margin = 0.3 + v * v / (2 * a)
            if (v > 0 and p[i] + margin >= hi[i] and i != 2) or (v < 0 and p[i] - margin <= lo[i]):
                out[i] = 0.0
        return tuple(out)
