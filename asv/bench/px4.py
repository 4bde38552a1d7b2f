"""``asv bench px4``: a real PX4 SITL (SIH quadrotor) and ``asv sim`` flying the same scenario, side by side.

For each autopilot, in one run (PX4 from ``../shared/px4-sitl`` through ``asv.launchers.px4``; ``asv sim`` as a
process through ``asv.launchers.sim``), flown with ``mavlink_bridge`` exactly as the companion flies:

1. command round trip: COMMAND_LONG (REQUEST_MESSAGE) -> COMMAND_ACK, wall time, on the ground;
2. take-off to ``--alt`` m (arm + NAV_TAKEOFF through MIS_TAKEOFF_ALT): time from the command until the
   height above home is within 0.15 m of the target and the vertical speed below 0.15 m/s;
3. OFFBOARD entry (a setpoint stream > 2 Hz first, then DO_SET_MODE), holding the take-off point;
4. per parameter set (``--tunings``: ``table`` = what the Control Manager writes today, ``ControlManager.apply``;
   ``px4-sih`` = ``px4_sih_params``; asv sim flies both, without the EKF2 settings it lacks) and per controller
   profile of ``configs/profiles.yaml``
   (transit, cont1, cont2, cont3): a hover of ``--hover-s`` on the take-off point (the error floor), then a
   straight leg out and back and a whole circle at ``--speed-fraction`` of the profile's speed, streamed at
   50 Hz as position + velocity + acceleration feed-forward + yaw from
   ``planner.trajectory.TrajectoryGenerator`` (jerk capped at 10 m/s^3 as the Control Manager does).
   Figures: tracking error p95 / max against e_max (3-D, and horizontal / vertical p95; LOCAL_POSITION_NED
   against the reference of the instant it was measured: ``time_boot_ms`` mapped to our clock through
   TIMESYNC), the same judged at arrival time (what the Primitive Supervisor does today), the message's age
   at arrival, cross-track error on the legs, the velocity lag (the delay that best fits the measured path
   to the reference) and the speed ratio at cruise; for PX4 also the estimate against SIH's ground truth
   (HIL_STATE_QUATERNION on the SIH display port, bias removed: how far the estimator wanders); the run stops
   if the autopilot leaves OFFBOARD;
5. offboard loss: the stream stops (the bridge's dead-man, ``DEADMAN_S``) and the time until the
   autopilot's heartbeat shows another mode, from the last setpoint sent (PX4: COM_OF_LOSS_T, then its
   failsafe, seen in its 1 Hz heartbeat);
6. land.

PX4 also gets SIM_BAT_DRAIN 600 / SIM_BAT_MIN_PCT 80 (simulation only) so that the long flight does not end
in SIH's battery failsafe.  A whole run (both autopilots, both parameter sets) takes about 12 minutes.
Both autopilots fly in vehicle time at the same speed (``--sim-speed``, default 1: real time, like SIH).
Context fields: ``autopilot``, ``profile``, ``e_max_m``, ``speed_m_s``, ``tuning``.
"""

from __future__ import annotations

import argparse
import asyncio
import math
import os
import socket
import tempfile
import time
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from asv.bench.report import Figure, percentile
from asv_common.profiles import px4_params

PROFILES = ("transit", "cont1", "cont2", "cont3")
DT_S = 0.02
LEG_TIME_S = 8.0            # a leg lasts this long at cruise speed (its length is speed x this)
CIRCLE_TIME_S = 15.0        # a whole circle at cruise speed
JERK_CAP_M_S3 = 10.0        # the Control Manager's airframe cap
# the bridge's dead-man for the benchmark's own stream: longer than the companion's 0.5 s, because on a
# shared, loaded machine one stall of this process past 0.5 s ended whole runs in the autopilot's
# offboard-loss failsafe; the offboard-loss figure is measured from the last setpoint sent either way
DEADMAN_S = 1.5

# What PX4 SIH needs to keep a profile's e_max, found by experiment with this benchmark (docs/px4.md): the
# position/velocity gains below (all inside PX4's ranges, configs/px4_defaults.yaml), a horizontal speed
# limit with headroom for the position loop (``px4_sih_params``), and the trajectory speed, as a fraction
# of the profile's max_vel, at which the e_max held.  None = no speed found at which it held.
PX4_SIH_GAINS: dict[str, float] = {"MPC_XY_P": 2.0, "MPC_XY_VEL_P_ACC": 5.0, "MPC_XY_VEL_I_ACC": 5.0,
                                   "MPC_XY_VEL_D_ACC": 0.4, "MPC_Z_P": 1.5, "MPC_Z_VEL_P_ACC": 8.0,
                                   "MPC_Z_VEL_I_ACC": 3.0}
# EKF2 noise settings that match SIH's simulated sensors (sih.cpp: accelerometer noise sigma 0.5/1.7/1.4 m/s^2,
# gyro 0.14/0.07/0.03 rad/s; GNSS height noise 0.5 m against the barometer's 0.14 m): PX4's defaults trust
# SIH's IMU far more than it deserves and take the height from GNSS.  They belong to the simulated vehicle,
# not to the profile: a real vehicle has its own sensors and its own EKF2 tuning.
PX4_SIH_ESTIMATOR: dict[str, float] = {"EKF2_ACC_NOISE": 1.0, "EKF2_GYR_NOISE": 0.05, "EKF2_HGT_REF": 0}
# measured (docs/px4.md): transit and cont1 hold e_max at the table's speed; cont2 and cont3 hold it at no
# speed - hovering alone PX4 SIH's error p95 is 0.15-0.20 m, and half speed changed nothing
PX4_SIH_SPEED_FRACTION: dict[str, float | None] = {"transit": 1.0, "cont1": 1.0, "cont2": None, "cont3": None}
TUNINGS = ("table", "px4-sih")
# asv sim's ASV_EST_NOISE (m, per axis, correlation 0.5 s) that gives about PX4 SIH's error floor with the px4-sih
# EKF2 settings (hover p95 0.12-0.27 m; asv sim in-process: 0.05 -> 0.14 m, 0.08 -> 0.22 m)
SIH_LIKE_EST_NOISE_M = 0.07
# parameters PX4 rewrites by itself (and keeps) when a profile lowers MPC_XY_VEL_MAX / MPC_Z_VEL_MAX_*:
# saved before the profiles and restored before landing, or its own landing and RTL stay at the profile's speed
PX4_DERIVED = ("MPC_Z_V_AUTO_UP", "MPC_Z_V_AUTO_DN", "MPC_XY_CRUISE", "MPC_VEL_MANUAL", "MPC_LAND_SPEED",
               "MPC_TKO_SPEED")
# simulation-only PX4 parameters the benchmark sets so that a long flight does not end in SIH's battery
# failsafe (its simulated battery drains in SIM_BAT_DRAIN seconds)
PX4_SIM_BATTERY = {"SIM_BAT_DRAIN": 600.0, "SIM_BAT_MIN_PCT": 80.0}


def px4_ranges() -> dict[str, tuple[float | None, float | None]]:
    """PX4's (min, max) per parameter, from configs/px4_defaults.yaml."""
    import yaml
    from asv_common.resources import config_path
    data = yaml.safe_load(config_path("px4_defaults.yaml").read_text())
    return {k: (v.get("min"), v.get("max")) for k, v in data["params"].items()}


def clamp_to_px4(params: dict[str, float], ranges: dict) -> dict[str, float]:
    out = {}
    for k, v in params.items():
        lo, hi = ranges.get(k, (None, None))
        if lo is not None:
            v = max(v, lo)
        if hi is not None:
            v = min(v, hi)
        out[k] = float(v)
    return out


def px4_sih_params(profile, speed_m_s: float, ranges: dict | None = None) -> dict[str, float]:
    """The profile's PX4 parameters for PX4 SIH: its own limits inside PX4's ranges, PX4_SIH_GAINS,
    PX4_SIH_ESTIMATOR and
    speed limits with headroom: MPC_XY_VEL_MAX = speed + MPC_XY_P x 2 e_max (what the position loop asks
    for at the supervisor's failure threshold; PX4 clips feed-forward plus correction at MPC_XY_VEL_MAX),
    the vertical ones likewise with MPC_Z_P."""
    ranges = px4_ranges() if ranges is None else ranges
    p = dict(px4_params(profile))
    p.update(PX4_SIH_GAINS)
    p.update(PX4_SIH_ESTIMATOR)
    p["MPC_XY_VEL_MAX"] = speed_m_s + PX4_SIH_GAINS["MPC_XY_P"] * 2 * profile.e_max_m
    vz = profile.max_vel_m_s[2] + PX4_SIH_GAINS["MPC_Z_P"] * 2 * profile.e_max_m
    p["MPC_Z_VEL_MAX_UP"] = max(p["MPC_Z_VEL_MAX_UP"], vz)
    p["MPC_Z_VEL_MAX_DN"] = max(p["MPC_Z_VEL_MAX_DN"], vz)
    return clamp_to_px4(p, ranges)


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("--autopilots", default="px4,sim", help="comma separated: px4, sim (default both)")
    p.add_argument("--profiles", default=",".join(PROFILES), help="comma separated profile names")
    p.add_argument("--speed-fraction", type=float, default=None,
                   help="trajectory speed as a fraction of the profile's max_vel (default: 1.0 for the "
                        "table, PX4_SIH_SPEED_FRACTION for px4-sih)")
    p.add_argument("--tunings", default="table,px4-sih",
                   help="parameter sets flown, comma separated: table (the profile's px4_params as the "
                        "Control Manager writes them), px4-sih (px4_sih_params); both autopilots fly each")
    p.add_argument("--hover-s", type=float, default=10.0, help="hover recorded per profile before the flight")
    p.add_argument("--alt", type=float, default=3.0, help="take-off height, m (default 3)")
    p.add_argument("--sim-speed", type=float, default=1.0, help="asv sim --speed (default 1, like SIH)")
    p.add_argument("--rtt-count", type=int, default=20, help="command round trips measured")
    p.add_argument("--sim-est-noise", type=float, default=0.0,
                   help="asv sim's ASV_EST_NOISE, m: a position estimate that wanders as PX4 SIH's does "
                        f"(default 0: a perfect estimate; {SIH_LIKE_EST_NOISE_M:g} comes close to PX4 SIH with "
                        "px4-sih's EKF2 settings)")


# ----------------------------------------------------------------------------------------------- pure core

@dataclass(slots=True)
class Track:
    """What one flown trajectory recorded (clock seconds; local NED)."""
    ref_t_s: list[float] = field(default_factory=list)
    ref_p: list[tuple] = field(default_factory=list)
    ref_v: list[tuple] = field(default_factory=list)
    ref_kind: list[str] = field(default_factory=list)     # "leg" | "circle" | "hold"
    meas_t_s: list[float] = field(default_factory=list)   # time_boot_ms mapped to our clock (finish())
    boot_s: list[float] = field(default_factory=list)     # time_boot_ms, s
    offset_s: list[float] = field(default_factory=list)   # TIMESYNC offset (autopilot - ours) at each sample
    arr_t_s: list[float] = field(default_factory=list)    # arrival time on our clock
    meas_p: list[tuple] = field(default_factory=list)
    meas_v: list[tuple] = field(default_factory=list)
    truth_err: list[tuple] = field(default_factory=list)  # estimate - SIH truth (PX4 only)

    def finish(self) -> "Track":
        """Map ``time_boot_ms`` to our clock with a line fitted through the flight's TIMESYNC offsets.

        A line, not a constant: PX4 SITL's clock is lockstepped to its simulator and ran 0.5-0.7 % slower
        than wall time here, 0.2 s over a 40 s flight - 0.4 m at 2 m/s if ignored.  Outliers (an exchange
        delayed on one side shifts the smoothed offset by half the delay) are dropped before the refit."""
        if len(self.offset_s) >= 2:
            b = np.asarray(self.boot_s)
            o = np.asarray(self.offset_s)
            keep = np.ones(len(b), dtype=bool)
            for _ in range(2):
                if np.ptp(b[keep]) < 1e-6:
                    coef = (0.0, float(np.median(o[keep])))
                    break
                coef = np.polyfit(b[keep], o[keep], 1)
                res = o - np.polyval(coef, b)
                mad = float(np.median(np.abs(res[keep] - np.median(res[keep])))) or 1e-4
                keep = np.abs(res) < 5 * mad + 2e-3
            self.meas_t_s = list(b - np.polyval(coef, b))
        return self


def interp_ref(ref_t: np.ndarray, ref_x: np.ndarray, t: np.ndarray) -> np.ndarray:
    """The reference (N x k) at times ``t`` (linear between the samples handed out)."""
    return np.stack([np.interp(t, ref_t, ref_x[:, i]) for i in range(ref_x.shape[1])], axis=1)


def tracking_errors(tr: Track, *, at_arrival: bool = False, kinds=("leg", "circle"),
                    axes: slice = slice(0, 3)) -> np.ndarray:
    """|measured - reference| at each measurement inside the flown part (``kinds``); ``axes`` slice(0, 2)
    for the horizontal part, slice(2, 3) for the vertical one."""
    rt = np.asarray(tr.ref_t_s)
    rp = np.asarray(tr.ref_p, dtype=float)
    t = np.asarray(tr.arr_t_s if at_arrival else tr.meas_t_s)
    mp = np.asarray(tr.meas_p, dtype=float)
    inside = _inside(tr, t, kinds)
    if not inside.any():
        return np.zeros(0)
    ref = interp_ref(rt, rp, t[inside])
    return np.linalg.norm((mp[inside] - ref)[:, axes], axis=1)


def _inside(tr: Track, t: np.ndarray, kinds) -> np.ndarray:
    rt = np.asarray(tr.ref_t_s)
    kind = np.asarray(tr.ref_kind)
    idx = np.clip(np.searchsorted(rt, t, side="right") - 1, 0, len(rt) - 1)
    ok = np.isin(kind[idx], list(kinds))
    return ok & (t >= rt[0]) & (t <= rt[-1])


def cross_track_errors(tr: Track, legs: list[tuple[np.ndarray, np.ndarray]]) -> np.ndarray:
    """Distance of each measured position on a leg from that leg's straight line (the sideways drift)."""
    t = np.asarray(tr.meas_t_s)
    mp = np.asarray(tr.meas_p, dtype=float)
    inside = _inside(tr, t, ("leg",))
    out = []
    for p in mp[inside]:
        best = math.inf
        for a, b in legs:
            ab = b - a
            u = float(np.clip(np.dot(p - a, ab) / max(np.dot(ab, ab), 1e-12), 0.0, 1.0))
            best = min(best, float(np.linalg.norm(p - (a + u * ab))))
        out.append(best)
    return np.asarray(out)


def fit_lag_s(tr: Track, max_lag_s: float = 2.0, step_s: float = 0.01) -> float:
    """The delay tau that best explains the measured path as the reference delayed by tau (RMS)."""
    rt = np.asarray(tr.ref_t_s)
    rp = np.asarray(tr.ref_p, dtype=float)
    t = np.asarray(tr.meas_t_s)
    mp = np.asarray(tr.meas_p, dtype=float)
    inside = _inside(tr, t, ("leg", "circle"))
    if inside.sum() < 10:
        return float("nan")
    t, mp = t[inside], mp[inside]
    best, best_tau = math.inf, 0.0
    for tau in np.arange(-0.2, max_lag_s + 1e-9, step_s):
        ref = interp_ref(rt, rp, t - tau)
        rms = float(np.sqrt(np.mean(np.sum((mp - ref) ** 2, axis=1))))
        if rms < best:
            best, best_tau = rms, float(tau)
    return best_tau


def cruise_speed_ratio(tr: Track, cruise_m_s: float) -> float:
    """Mean measured speed / mean reference speed where the reference cruises (> 0.95 of cruise)."""
    rt = np.asarray(tr.ref_t_s)
    rv = np.asarray(tr.ref_v, dtype=float)
    t = np.asarray(tr.meas_t_s)
    mv = np.asarray(tr.meas_v, dtype=float)
    inside = _inside(tr, t, ("leg", "circle"))
    if not inside.any():
        return float("nan")
    ref_v = interp_ref(rt, rv, t[inside])
    ref_s = np.linalg.norm(ref_v[:, :2], axis=1)
    cruise = ref_s > 0.95 * cruise_m_s
    if not cruise.any():
        return float("nan")
    return float(np.mean(np.linalg.norm(mv[inside][cruise][:, :2], axis=1)) / np.mean(ref_s[cruise]))


def scenario_items(center_ned_m, speed_m_s: float):
    """The flown items: a leg out north and back, then a whole circle starting at the centre point."""
    from planner.primitives import circle_path
    c = np.asarray(center_ned_m, dtype=float)
    length = speed_m_s * LEG_TIME_S
    radius = speed_m_s * CIRCLE_TIME_S / (2 * math.pi)
    a, b = c.copy(), c + np.array([length, 0.0, 0.0])
    legs = [tuple(b), tuple(a)]
    circle = circle_path(tuple(c), tuple(c + np.array([radius, radius, 0.0])),
                         tuple(c + np.array([0.0, 2 * radius, 0.0])))
    return legs, circle, [(a, b), (b, a)]


# ----------------------------------------------------------------------------------------------- flight

def hold_setpoint(pos_ned_m, t_s: float = 0.0):
    """A position hold facing north (``TrajectorySetpoint``)."""
    from asv_common.setpoint import TrajectorySetpoint
    return TrajectorySetpoint(t_s, position_ned_m=tuple(float(x) for x in pos_ned_m), yaw_rad=0.0)


class SihTruth:
    """SIH's ground truth (HIL_STATE_QUATERNION on the SIH display link, 127.0.0.1:19410+N) -> local NED."""

    def __init__(self, port: int):
        self.port = port
        self.latest: tuple[int, float, float, float] | None = None   # time_usec, lat, lon, alt (deg, m)
        self._sock: socket.socket | None = None
        self._parser = None

    def open(self, loop: asyncio.AbstractEventLoop) -> None:
        os.environ.setdefault("MAVLINK20", "1")
        from pymavlink.dialects.v20 import common as mavlink
        self._parser = mavlink.MAVLink(None)
        self._parser.robust_parsing = True
        s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        s.bind(("127.0.0.1", self.port))
        s.setblocking(False)
        self._sock = s
        loop.add_reader(s.fileno(), self._read)

    def _read(self) -> None:
        try:
            while True:
                data = self._sock.recv(65536)
                for m in self._parser.parse_buffer(data) or []:
                    if m.get_type() == "HIL_STATE_QUATERNION":
                        self.latest = (m.time_usec, m.lat * 1e-7, m.lon * 1e-7, m.alt * 1e-3)
        except (BlockingIOError, OSError):
            return

    def close(self, loop: asyncio.AbstractEventLoop) -> None:
        if self._sock is not None:
            loop.remove_reader(self._sock.fileno())
            self._sock.close()
            self._sock = None

    @staticmethod
    def to_ned(lat: float, lon: float, alt: float, ref: tuple[float, float, float]) -> tuple[float, float, float]:
        r = 6371000.0
        n = math.radians(lat - ref[0]) * r
        e = math.radians(lon - ref[1]) * r * math.cos(math.radians(ref[0]))
        return (n, e, -(alt - ref[2]))


class Flight:
    """One autopilot flown through ``mavlink_bridge``: recording, take-off, offboard, profiles, loss."""

    def __init__(self, system, clock, *, truth: SihTruth | None = None):
        self.s = system
        self.clock = clock
        self.truth = truth
        self.track: Track | None = None
        self._kind = "hold"
        self._truth_ref: tuple[float, float, float] | None = None
        self._unsub = system.conn.subscribe("LOCAL_POSITION_NED", self._on_lpos)

    def close(self) -> None:
        self._unsub()

    def _on_lpos(self, m) -> None:
        tr = self.track
        if tr is None:
            return
        off = self.s.timesync.offset_ns
        if off is None:
            return
        tr.boot_s.append(m.time_boot_ms * 1e-3)
        tr.offset_s.append(off * 1e-9)
        tr.meas_t_s.append(m.time_boot_ms * 1e-3 - off * 1e-9)
        tr.arr_t_s.append(self.clock.now_s())
        tr.meas_p.append((m.x, m.y, m.z))
        tr.meas_v.append((m.vx, m.vy, m.vz))
        if self.truth is not None and self.truth.latest is not None:
            _t, lat, lon, alt = self.truth.latest
            if self._truth_ref is None:
                # reference: the truth where the estimate is now (the bias is removed later anyway)
                self._truth_ref = (lat, lon, alt)
                self._truth_origin = (m.x, m.y, m.z)
            n, e, d = SihTruth.to_ned(lat, lon, alt, self._truth_ref)
            o = self._truth_origin
            tr.truth_err.append((m.x - (o[0] + n), m.y - (o[1] + e), m.z - (o[2] + d)))

    async def command_rtt_s(self, count: int) -> list[float]:
        from mavlink_bridge.types import mavlink
        out = []
        for _ in range(count):
            t0 = time.monotonic()
            await self.s.commands.long(mavlink.MAV_CMD_REQUEST_MESSAGE, mavlink.MAVLINK_MSG_ID_AUTOPILOT_VERSION)
            out.append(time.monotonic() - t0)
            await asyncio.sleep(0.05)
        return out

    async def takeoff(self, alt_m: float, timeout_s: float = 60.0, tol_m: float = 0.15) -> float:
        """Arm and take off; the clock seconds until within ``tol_m`` of ``alt_m`` above home with the climb
        over (|vz| < 0.15 m/s); NaN if that never happens within ``timeout_s`` (the flight goes on).
        (PX4's local origin is the EKF's, not the ground: the height is measured from HOME_POSITION's z.)"""
        st = await self.s.wait_for(lambda st: st.home is not None, 30)
        ground_z = st.home.position_ned_m[2]
        await self.s.action.arm()
        t0 = self.clock.now_s()
        await self.s.action.takeoff(alt_m)
        try:
            await self.s.wait_for(lambda st: st.position_ned_m is not None and st.velocity_ned_m_s is not None
                                  and abs(ground_z - st.position_ned_m[2] - alt_m) < tol_m
                                  and abs(st.velocity_ned_m_s[2]) < 0.15, timeout_s)
        except (asyncio.TimeoutError, TimeoutError):
            return float("nan")
        return self.clock.now_s() - t0

    async def enter_offboard(self) -> tuple[float, float, float]:
        p = self.s.state.position_ned_m
        hold = (float(p[0]), float(p[1]), float(p[2]))
        self._hold = hold_setpoint(hold)
        self._feeding = True
        self.s.offboard.feed(self._hold)
        self._feeder = asyncio.get_running_loop().create_task(self._feed_hold())
        await self.s.offboard.start(set_mode=True, warmup_s=0.5)
        await self.s.wait_for(lambda st: st.mode == "OFFBOARD", 5)
        return hold

    async def _feed_hold(self) -> None:
        while self._feeding:
            if self._hold is not None:
                self.s.offboard.feed(self._hold)
            await self.clock.sleep(DT_S)

    async def fly(self, limits, center, speed_m_s: float, settle_s: float = 1.0,
                  drag_ff_per_s: float = 0.0) -> tuple[Track, list]:
        """The leg out and back and the circle; returns the record and the legs (for cross-track).

        ``drag_ff_per_s``: add this times the reference's horizontal velocity to the acceleration
        feed-forward (compensation of a linear drag the autopilot's velocity loop would otherwise
        have to find through its integrator)."""
        from asv_common.setpoint import TrajectorySetpoint
        from planner.motion_types import TrajectoryState
        from planner.trajectory import TrajectoryGenerator
        from companion.supervisor import setpoint_of
        legs, circle, leg_lines = scenario_items(center, speed_m_s)
        gen = TrajectoryGenerator(limits, DT_S, start=TrajectoryState(tuple(center), yaw_rad=0.0))
        self.track = tr = Track()
        self._hold = None
        parts = [("leg", legs), ("circle", [circle])]
        next_t = self.clock.now_s()
        for kind, items in parts:
            gen.set_waypoints(items)
            while not gen.done:
                s = gen.update()
                sp = setpoint_of(s, acceleration=True)
                if drag_ff_per_s:
                    a, v = sp.acceleration_ned_m_s2, sp.velocity_ned_m_s
                    sp = TrajectorySetpoint(sp.timestamp_s, position_ned_m=sp.position_ned_m, velocity_ned_m_s=v,
                                            yaw_rad=sp.yaw_rad, acceleration_ned_m_s2=(
                                                a[0] + drag_ff_per_s * v[0], a[1] + drag_ff_per_s * v[1], a[2]))
                self.s.offboard.feed(sp)
                now = self.clock.now_s()
                tr.ref_t_s.append(now)
                tr.ref_p.append(tuple(s.pos_ned_m))
                tr.ref_v.append(tuple(s.vel_ned_m_s))
                tr.ref_kind.append(kind)
                next_t += DT_S
                await self.clock.sleep(max(0.0, next_t - self.clock.now_s()))
        end = tuple(gen.state.pos_ned_m)
        self._hold = hold_setpoint(end)      # the hold feeder takes over
        for _ in range(2):                                       # the end point, recorded as "hold"
            tr.ref_t_s.append(self.clock.now_s())
            tr.ref_p.append(end)
            tr.ref_v.append((0.0, 0.0, 0.0))
            tr.ref_kind.append("hold")
            await self.clock.sleep(settle_s)
        self.track = None
        return tr.finish(), leg_lines

    async def offboard_loss_s(self, timeout_s: float = 10.0) -> tuple[float, str]:
        """Stop feeding: the dead-man stops the stream; clock seconds from the last setpoint sent until the
        mode is no longer OFFBOARD, and the mode it went to."""
        from mavlink_bridge.types import EventKind
        sent = {"n": self.s.offboard.sent, "t": self.clock.now_s()}
        tripped = asyncio.Event()

        def on_ev(ev) -> None:
            if ev.kind is EventKind.DEADMAN:
                tripped.set()

        self.s.on_event(on_ev)
        self._feeding = False
        self._hold = None
        await asyncio.sleep(0)
        while not tripped.is_set():
            if self.s.offboard.sent != sent["n"]:
                sent = {"n": self.s.offboard.sent, "t": self.clock.now_s()}
            await asyncio.sleep(0.001)
        last_sent = sent["t"]
        st = await self.s.wait_for(lambda st: st.mode != "OFFBOARD", timeout_s)
        return self.clock.now_s() - last_sent, st.mode

    async def land(self, timeout_s: float = 90.0) -> None:
        from mavlink_bridge.types import LandedState
        self._feeding = False
        await self.s.offboard.stop()
        await self.s.action.land()
        await self.s.wait_for(lambda st: st.landed_state == LandedState.ON_GROUND and not st.armed, timeout_s)


def _profile_table():
    from asv_common.profiles import load_profiles
    return load_profiles()


def profile_limits(profile, speed_fraction: float):
    from planner.motion_types import MotionLimits
    return MotionLimits.from_profile(profile, None, max_jerk_cap_m_s3=JERK_CAP_M_S3, speed_margin=speed_fraction)


def track_figures(tr: Track, leg_lines, ctx: dict, e_max: float, speed: float) -> list[Figure]:
    err = tracking_errors(tr)
    err_arr = tracking_errors(tr, at_arrival=True)
    xt = cross_track_errors(tr, leg_lines)
    figs = [Figure("tracking error p95", percentile(err, 95), "m", ctx),
            Figure("tracking error max", float(err.max()) if len(err) else float("nan"), "m", ctx),
            Figure("tracking p95 / e_max", percentile(err, 95) / e_max, "", ctx),
            Figure("tracking error p95 horizontal", percentile(tracking_errors(tr, axes=slice(0, 2)), 95), "m", ctx),
            Figure("tracking error p95 vertical", percentile(tracking_errors(tr, axes=slice(2, 3)), 95), "m", ctx),
            Figure("tracking error p95 at arrival time", percentile(err_arr, 95), "m", ctx),
            Figure("cross-track error on legs p95", percentile(xt, 95), "m", ctx),
            Figure("cross-track error on legs max", float(xt.max()) if len(xt) else float("nan"), "m", ctx),
            Figure("velocity lag (best-fit delay)", fit_lag_s(tr), "s", ctx),
            Figure("speed ratio at cruise", cruise_speed_ratio(tr, speed), "", ctx)]
    lat = np.asarray(tr.arr_t_s) - np.asarray(tr.meas_t_s)
    if len(lat):
        figs.append(Figure("LOCAL_POSITION_NED age at arrival p50", percentile(lat, 50) * 1e3, "ms", ctx))
    if tr.truth_err:
        te = np.asarray(tr.truth_err)
        te = te - te.mean(axis=0)
        figs.append(Figure("estimate vs SIH truth p95 (bias removed)",
                           percentile(np.linalg.norm(te, axis=1), 95), "m", ctx))
    return figs


async def _write_params(system, params: dict[str, float]) -> dict[str, float]:
    """Write each parameter; returns those the autopilot lacks or refused (name -> value), skipping them."""
    from mavlink_bridge import ParamError
    failed = {}
    for k, v in params.items():
        try:
            await system.params.set(k, v)
        except ParamError:
            failed[k] = v
    return failed


async def _read_params(system, names) -> dict[str, float]:
    """The current values of those of ``names`` the autopilot has."""
    from mavlink_bridge import ParamError
    out = {}
    for n in dict.fromkeys(names):
        try:
            out[n] = await system.params.get(n)
        except ParamError:
            pass
    return out


async def fly_autopilot(system, clock, name: str, args, *, truth: SihTruth | None = None) -> list[Figure]:
    """The whole scenario on one connected autopilot; figures with ``autopilot=name``."""
    from asv.bench.report import percentile as pct
    from companion.control_manager import ControlManager
    figs: list[Figure] = []
    table = _profile_table()
    ranges = px4_ranges()
    base = {"autopilot": name}
    await system.wait_for(lambda st: st.health.all_ok and st.position_ned_m is not None, 60)
    if name == "px4":
        await _write_params(system, PX4_SIM_BATTERY)
    f = Flight(system, clock, truth=truth)
    try:
        rtt = await f.command_rtt_s(args.rtt_count)
        figs += [Figure("command round trip p50", pct(rtt, 50) * 1e3, "ms", base),
                 Figure("command round trip p95", pct(rtt, 95) * 1e3, "ms", base)]
        saved = await _read_params(system, tuple(px4_params(table.default)) + PX4_DERIVED
                                   + tuple(PX4_SIH_GAINS) + tuple(PX4_SIH_ESTIMATOR))
        t_to = await f.takeoff(args.alt, tol_m=float(getattr(args, "takeoff_tol_m", 0.15)))
        figs.append(Figure(f"take-off to {args.alt:g} m", t_to, "s", base))
        center = await f.enter_offboard()
        # asv sim flies every parameter set too: it takes PX4's gains (MPC_XY_P, MPC_*_VEL_*_ACC) and limits as
        # PX4 does; the EKF2_* settings of px4-sih it lacks (it has no estimator) are skipped
        tunings = args.tuning_list
        stopped = ""
        for tuning in tunings:
            if tuning == "px4-sih":
                # the estimator settings first (a height-reference change resets the EKF's height): settle
                if name == "px4":
                    await _write_params(system, PX4_SIH_ESTIMATOR)
                    await clock.sleep(5.0)
            for name_p in args.profile_list:
                prof = table.by_name(name_p)
                frac = args.speed_fraction
                if frac is None:
                    frac = (PX4_SIH_SPEED_FRACTION.get(name_p) or 1.0) if tuning == "px4-sih" else 1.0
                speed = min(prof.max_vel_m_s[:2]) * frac
                if tuning == "table":
                    # what the Control Manager writes today (ASV_CTRL_PROF where the autopilot has it)
                    await ControlManager(table, system.params).apply(prof)
                    params = px4_params(prof)
                else:
                    params = px4_sih_params(prof, speed, ranges)
                    await _write_params(system, params)
                outside = sorted(k for k, v in px4_params(prof).items()
                                 if clamp_to_px4({k: v}, ranges)[k] != float(v))
                ctx = {**base, "profile": name_p, "e_max_m": prof.e_max_m, "speed_m_s": round(speed, 3),
                       "tuning": tuning}
                if tuning == "table" and name == "px4" and outside:
                    ctx["outside_px4_range"] = "+".join(outside)
                if args.hover_s > 0:
                    figs += await _hover_figures(f, clock, center, args.hover_s, ctx)
                tr, legs = await f.fly(profile_limits(prof, frac), center, speed)
                figs += track_figures(tr, legs, ctx, prof.e_max_m, speed)
                st = system.state
                flying = st.mode == "OFFBOARD" and st.armed and st.in_air
                figs.append(Figure("still flying in OFFBOARD after the flight", float(flying), "", ctx))
                if not flying:        # a failsafe (PX4 returns to OFFBOARD after landing: check armed too)
                    stopped = f"{name_p}/{tuning}: mode {st.mode}, armed {st.armed}, {st.landed_state.name}"
                    break
            if stopped:
                break
        figs.append(Figure("bridge dead-man trips during the profiles", float(system.offboard.deadman_trips), "",
                           base))
        if stopped:
            # the rest of this autopilot's run would measure a failsafe, not the scenario: say so and land
            figs.append(Figure("run stopped: the autopilot left the flight", 1.0, "", {**base, "where": stopped}))
            await _write_params(system, {k: v for k, v in saved.items() if not k.startswith("EKF2_")})
            try:
                await f.land()
            except (asyncio.TimeoutError, TimeoutError):
                pass
            await _write_params(system, saved)
            return figs
        await _write_params(system, {k: v for k, v in saved.items() if not k.startswith("EKF2_")})
        loss_s, mode = await f.offboard_loss_s()
        figs.append(Figure("offboard loss -> left OFFBOARD", loss_s, "s", {**base, "new_mode": mode}))
        try:
            await f.land()
        except (asyncio.TimeoutError, TimeoutError):
            figs.append(Figure("landed within 90 s after the failsafe", 0.0, "", base))
        await _write_params(system, saved)
    finally:
        f.close()
    return figs


async def _hover_figures(f: Flight, clock, center, seconds: float, ctx: dict) -> list[Figure]:
    """Hold ``center`` for ``seconds`` (after 2 s to settle): the error floor of the profile's parameters."""
    f._hold = hold_setpoint(tuple(center))
    await clock.sleep(2.0)
    tr = Track(ref_t_s=[clock.now_s()], ref_p=[tuple(center)], ref_v=[(0.0, 0.0, 0.0)], ref_kind=["leg"])
    f.track = tr
    await clock.sleep(seconds)
    f.track = None
    tr.ref_t_s.append(clock.now_s())
    tr.ref_p.append(tuple(center))
    tr.ref_v.append((0.0, 0.0, 0.0))
    tr.ref_kind.append("leg")
    tr.finish()
    err = tracking_errors(tr)
    return [Figure("hover error p95 (floor)", percentile(err, 95), "m", ctx),
            Figure("hover error p95 horizontal", percentile(tracking_errors(tr, axes=slice(0, 2)), 95), "m", ctx)]


def _run_px4(args, workdir: Path) -> list[Figure]:
    from asv.launchers.px4 import start_px4
    from mavlink_bridge import System

    with start_px4(workdir) as px4:
        async def main() -> list[Figure]:
            from mavlink_bridge.connection import MonotonicClock
            clock = MonotonicClock()
            s = await System.connect(px4.api_url, clock=clock, timeout_s=30, deadman_s=DEADMAN_S)
            truth = SihTruth(19410 + px4.instance)
            truth.open(asyncio.get_running_loop())
            try:
                figs = [Figure("ready after start", px4.ready_after_s, "s", {"autopilot": "px4"})]
                return figs + await fly_autopilot(s, clock, "px4", args, truth=truth)
            finally:
                truth.close(asyncio.get_running_loop())
                await s.close()
        return asyncio.run(main())


def _run_sim(args, workdir: Path) -> list[Figure]:
    from asv.launchers.sim import start_sim
    from companion.clock import ScaledClock
    from mavlink_bridge import System

    with start_sim(workdir, speed=args.sim_speed) as sim:
        async def main() -> list[Figure]:
            clock = ScaledClock(args.sim_speed)
            s = await System.connect(sim.api_url, clock=clock, timeout_s=30, deadman_s=DEADMAN_S)
            try:
                noise = float(getattr(args, "sim_est_noise", 0.0) or 0.0)
                if noise > 0:
                    await s.params.set("ASV_EST_NOISE", noise)
                figs = await fly_autopilot(s, clock, "sim", args)
                return [Figure(f.name, f.value, f.unit, {**f.context, "sim_est_noise_m": noise})
                        if noise > 0 else f for f in figs]
            finally:
                await s.close()
        return asyncio.run(main())


#: The figures ``summary`` puts side by side (in this order), and the context that tells their rows apart
SIDE_BY_SIDE = ("ready after start", "command round trip p50", "command round trip p95", "take-off to",
                "hover error p95 (floor)", "tracking error p95", "tracking error max", "velocity lag (best-fit delay)",
                "speed ratio at cruise", "offboard loss -> left OFFBOARD", "bridge dead-man trips during the profiles")


def side_by_side(figures: list[Figure]) -> list[tuple[str, str, dict[str, float]]]:
    """(figure, where, {autopilot: value}) rows: each figure of ``SIDE_BY_SIDE`` once per profile / tuning
    (asv sim always flies the table: its row is matched with PX4's table row)."""
    rows: dict[tuple[str, str], dict[str, float]] = {}
    order: list[tuple[str, str]] = []
    for f in figures:
        key = next((k for k in SIDE_BY_SIDE if f.name == k or (k == "take-off to" and f.name.startswith(k))), None)
        if key is None:
            continue
        ctx = f.context
        where = ""
        if "profile" in ctx:
            where = f"{ctx['profile']} (e_max {ctx.get('e_max_m', '')} m, {ctx.get('speed_m_s', '')} m/s)"
            if ctx.get("tuning", "table") != "table":
                where += f" {ctx['tuning']}"
        k = (f.name, where)
        if k not in rows:
            rows[k] = {}
            order.append(k)
        rows[k][str(ctx.get("autopilot", "?"))] = f.value
    return [(name, where, rows[(name, where)]) for name, where in order]


def summary(figures: list[Figure]) -> str:
    """PX4 and asv sim side by side, one line per figure (``asv bench px4`` prints it after the table)."""
    from asv.bench.report import _fmt
    rows = side_by_side(figures)
    if not rows:
        return ""
    aps = [a for a in ("px4", "sim") if any(a in r[2] for r in rows)]
    units = {f.name: f.unit for f in figures}
    head = ["figure", "where"] + [{"px4": "PX4 SITL", "sim": "asv sim"}[a] for a in aps] + ["unit"]
    body = [[n, w] + [_fmt(v[a]) if a in v else "-" for a in aps] + [units.get(n, "")] for n, w, v in rows]
    widths = [max(len(str(c)) for c in col) for col in zip(head, *body)]
    out = ["PX4 SITL and asv sim, side by side (same scenario, same client)"]
    out.append("  ".join(h.ljust(wd) for h, wd in zip(head, widths)).rstrip())
    out.append("  ".join("-" * wd for wd in widths))
    out += ["  ".join(str(c).ljust(wd) for c, wd in zip(r, widths)).rstrip() for r in body]
    return "\n".join(out) + "\n"


def run(args) -> list[Figure]:
    args.profile_list = [p.strip() for p in args.profiles.split(",") if p.strip()]
    args.tuning_list = [t.strip() for t in args.tunings.split(",") if t.strip()]
    for t in args.tuning_list:
        if t not in TUNINGS:
            raise SystemExit(f"asv bench px4: unknown tuning {t!r} (known: {', '.join(TUNINGS)})")
    table = _profile_table()
    for p in args.profile_list:
        table.by_name(p)
    figs: list[Figure] = []
    with tempfile.TemporaryDirectory(prefix="asv-bench-px4-") as d:
        for ap in [a.strip() for a in args.autopilots.split(",") if a.strip()]:
            if ap == "px4":
                figs += _run_px4(args, Path(d) / "px4")
            elif ap == "sim":
                figs += _run_sim(args, Path(d) / "sim")
            else:
                raise SystemExit(f"asv bench px4: unknown autopilot {ap!r} (px4, sim)")
    return figs
