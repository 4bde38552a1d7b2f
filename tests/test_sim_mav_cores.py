"""The pure cores behind ``asv sim``'s MAVLink server, without sockets: offboard decoding, the mission
protocol under loss and duplication, parameters, command de-duplication, the commander's failsafes
(with the kinematic stand-in vehicle, stepped with an explicit dt)."""

from __future__ import annotations

import math
import random

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from asv_common.world import load_world
from sim_autopilot.mav_commander import Commander, Leg
from sim_autopilot.mav_commands import CommandDeduper, CommandHandler, CommandRequest
from sim_autopilot.mav_mission import MissionProtocol
from sim_autopilot.mav_offboard import SetpointRejected, decode_attitude_target, decode_position_target
from sim_autopilot.mav_standin import KinematicVehicle
from sim_autopilot.mav_types import ACCEPTED, MissionItem, OffboardSetpoint
from asv_common.px4 import decode_param_value, encode_param_value
from sim_autopilot.params import ParamError, ParamStore
from asv_common.profiles import load_profiles
from tests.conftest import CONFIGS

NAN = float("nan")
PLANT = load_world(CONFIGS / "worlds" / "plant.yaml")
PROFILES = load_profiles(CONFIGS / "profiles.yaml")


def _pt(type_mask, frame=1, x=1.0, y=2.0, z=-3.0, vx=0.1, vy=0.2, vz=0.3, a=(0.0, 0.0, 0.0), yaw=0.5, yaw_rate=0.1,
        pos=(0.0, 0.0, -2.0), cur_yaw=0.0):
    return decode_position_target(type_mask=type_mask, frame=frame, x=x, y=y, z=z, vx=vx, vy=vy, vz=vz, afx=a[0],
                                  afy=a[1], afz=a[2], yaw=yaw, yaw_rate=yaw_rate, pos_ned_m=pos, yaw_rad=cur_yaw,
                                  now_s=1.0)


def test_mavsdk_type_masks():
    sp = _pt(2552)                  # MAVSDK set_position_ned: position + yaw
    assert sp.pos_ned_m == (1.0, 2.0, -3.0) and sp.vel_ned_m_s is None and sp.acc_ned_m_s2 is None
    assert sp.yaw_rad == pytest.approx(0.5) and sp.yaw_rate_rad_s is None
    sp = _pt(2503)                  # MAVSDK set_velocity_ned: velocity + yaw
    assert sp.pos_ned_m is None and sp.vel_ned_m_s == (0.1, 0.2, 0.3) and sp.yaw_rad == pytest.approx(0.5)
    sp = _pt(0b100000111111)        # acceleration + yaw
    assert sp.acc_ned_m_s2 == (0.0, 0.0, 0.0) and sp.pos_ned_m is None and sp.vel_ned_m_s is None
    sp = _pt(1528)                  # position + yaw rate
    assert sp.yaw_rad is None and sp.yaw_rate_rad_s == pytest.approx(0.1)
    sp = _pt(0b110111111011)         # z only (altitude hold), nothing else
    assert math.isnan(sp.pos_ned_m[0]) and math.isnan(sp.pos_ned_m[1]) and sp.pos_ned_m[2] == -3.0


def test_frames():
    sp = _pt(2552, frame=7, pos=(10.0, 0.0, -2.0))                      # LOCAL_OFFSET_NED
    assert sp.pos_ned_m == (11.0, 2.0, -5.0)
    sp = _pt(2503, frame=8, cur_yaw=math.pi / 2)                        # BODY_NED: velocity in heading frame
    assert sp.vel_ned_m_s == pytest.approx((-0.2, 0.1, 0.3))
    sp = _pt(2552, frame=9, pos=(10.0, 0.0, -2.0), cur_yaw=math.pi / 2)  # BODY_OFFSET_NED
    assert sp.pos_ned_m == pytest.approx((8.0, 1.0, -5.0))
    assert sp.yaw_rad == pytest.approx(0.5 + math.pi / 2)
    with pytest.raises(SetpointRejected, match="frame"):
        _pt(2552, frame=3)


def test_bad_setpoints_are_rejected_with_a_reason():
    with pytest.raises(SetpointRejected, match="finite"):
        _pt(2552, x=math.inf)
    with pytest.raises(SetpointRejected, match="finite"):
        _pt(2503, vy=-math.inf)
    with pytest.raises(SetpointRejected, match="force"):
        _pt(512)
    with pytest.raises(SetpointRejected, match="nothing"):
        _pt(0b110111111111)
    with pytest.raises(SetpointRejected, match="nothing"):
        _pt(0b110111111000, x=NAN, y=NAN, z=NAN)
    with pytest.raises(SetpointRejected, match="thrust"):
        decode_attitude_target(type_mask=7, q=(1, 0, 0, 0), body_roll_rate=0, body_pitch_rate=0, body_yaw_rate=0,
                               thrust=1.5, now_s=0)
    with pytest.raises(SetpointRejected, match="unit"):
        decode_attitude_target(type_mask=7, q=(2, 0, 0, 0), body_roll_rate=0, body_pitch_rate=0, body_yaw_rate=0,
                               thrust=0.5, now_s=0)
    ok = decode_attitude_target(type_mask=7, q=(1, 0, 0, 0), body_roll_rate=0, body_pitch_rate=0, body_yaw_rate=0,
                                thrust=0.5, now_s=0)
    assert ok.q_wxyz == (1.0, 0.0, 0.0, 0.0) and ok.body_rates_rad_s is None and ok.thrust == 0.5


floats = st.one_of(st.floats(allow_nan=True, allow_infinity=True, width=32), st.just(NAN), st.just(math.inf))


@settings(max_examples=400, deadline=None, derandomize=True)
@given(tm=st.integers(0, 0xFFFF), frame=st.integers(0, 25), vals=st.lists(floats, min_size=11, max_size=11))
def test_any_setpoint_decodes_to_finite_values_or_a_rejection(tm, frame, vals):
    try:
        sp = _pt(tm, frame=frame, x=vals[0], y=vals[1], z=vals[2], vx=vals[3], vy=vals[4], vz=vals[5],
                 a=tuple(vals[6:9]), yaw=vals[9], yaw_rate=vals[10])
    except SetpointRejected:
        return
    for vec in (sp.pos_ned_m, sp.vel_ned_m_s, sp.acc_ned_m_s2):
        if vec is not None:
            assert all(math.isnan(c) or math.isfinite(c) for c in vec)
    assert sp.yaw_rad is None or math.isfinite(sp.yaw_rad)
    assert sp.yaw_rate_rad_s is None or math.isfinite(sp.yaw_rate_rad_s)


# ---- mission protocol ---------------------------------------------------------------------------------------

def _mi(seq, cmd=16):
    return MissionItem(seq, 6, cmd, 0, 1, 0.0, 0.0, 0.0, NAN, 473977420 + seq, 85455940, 2.0)


def _proto(store):
    return MissionProtocol(validate=lambda it: (0, "") if it.command != 999 else (3, "unsupported"),
                           commit=lambda items: store.__setitem__(0, items), items=lambda: store[0])


@pytest.mark.parametrize("seed", range(5))
def test_mission_upload_survives_loss_and_duplicates(seed):
    """Packets dropped and duplicated both ways: the client retries, the vehicle re-requests; the
    mission that lands is exactly the one sent (MAVSDK's lossy-transfer test, in miniature)."""
    rng = random.Random(seed)
    store = {0: []}
    p = _proto(store)
    items = [_mi(i) for i in range(12)]
    now = 0.0
    outs = p.on_count("gcs", len(items), 0, now)
    done = None
    for _ in range(2000):
        now += 0.1
        delivered = [o for o in outs if rng.random() > 0.3]
        if rng.random() < 0.2:
            delivered += delivered[:1]          # duplicate
        outs = []
        for o in delivered:
            if o.name == "mission_ack" and done is None:
                done = o.fields["type"]
                if done == 15:              # the vehicle gave up: the client starts the upload again
                    done = None
                    outs = p.on_count("gcs", len(items), 0, now)
                    break
            elif o.name == "mission_request_int":
                for _ in range(2 if rng.random() < 0.2 else 1):
                    if rng.random() > 0.3:
                        outs += p.on_item("gcs", items[o.fields["seq"]], now)
        if done is not None:
            break
        if not outs:
            outs = p.poll(now)        # the vehicle's retry after its timeout
            if not outs and not p.uploading:
                outs = p.on_count("gcs", len(items), 0, now)   # the client's retry of the whole upload
    assert done == 0
    assert [it.seq for it in store[0]] == list(range(12))


def test_mission_protocol_errors_leave_the_stored_mission():
    store = {0: [_mi(0)]}
    p = _proto(store)
    p.on_count("gcs", 3, 0, 0.0)
    p.on_item("gcs", _mi(0), 0.1)
    out = p.on_item("gcs", _mi(2), 0.2)
    assert out[0].name == "mission_ack" and out[0].fields["type"] == 13
    p.on_count("gcs", 2, 0, 1.0)
    out = p.on_item("gcs", _mi(0, cmd=999), 1.1)
    assert out[0].fields["type"] == 3
    p.on_count("gcs", 2, 0, 2.0)
    assert p.poll(2.6)[0].name == "mission_request_int"
    for t in range(1, 10):
        out = p.poll(2.6 + t * 0.6)
        if out and out[0].name == "mission_ack":
            break
    assert out[0].fields["type"] == 15
    assert len(store[0]) == 1
    assert p.on_item("gcs", _mi(0), 20.0)[0].fields["type"] == 13   # no transfer running
    assert p.on_count("gcs", 100000, 0, 21.0)[0].fields["type"] == 4


# ---- parameters ---------------------------------------------------------------------------------------------

def test_params_bytewise_and_persistence(tmp_path):
    path = tmp_path / "params.json"
    ps = ParamStore(path=path)
    d = ps.definition("COM_OBL_RC_ACT")
    for v in (0, 1, 5, 3):
        assert decode_param_value(encode_param_value(v, d.wire_type), 6) == v
    ps.set("COM_OBL_RC_ACT", 4)
    ps.set("COM_OF_LOSS_T", 0.5)
    with pytest.raises(ParamError, match="read-only"):
        ps.set("ASV_COLLISIONS", 3)
    with pytest.raises(ParamError, match="finite"):
        ps.set("COM_OF_LOSS_T", NAN)
    with pytest.raises(ParamError, match="integer"):
        ps.set("COM_OBL_RC_ACT", 1.5)
    # PX4 does not check its ranges on PARAM_SET (measured on the SITL): stored, and said to be outside
    assert ps.set("MPC_XY_VEL_MAX", 25.0) == 25.0 and not ps.in_range("MPC_XY_VEL_MAX")
    ps.set("MPC_XY_VEL_MAX", 12.0)
    # the simulator's own parameters keep theirs
    with pytest.raises(ParamError, match="outside"):
        ps.set("ASV_CTRL_PROF", 100)
    h = ps.hash_value()
    again = ParamStore(path=path)
    assert again.get("COM_OBL_RC_ACT") == 4 and again.get("COM_OF_LOSS_T") == 0.5
    assert again.hash_value() == h
    path.write_text('{"params": {"COM_OBL_RC_ACT": 1.5}}')
    with pytest.raises(ParamError, match="COM_OBL_RC_ACT"):
        ParamStore(path=path)


# ---- commands -----------------------------------------------------------------------------------------------

def test_duplicates_answered_again_but_acted_once():
    calls = []

    class FakeCommander:
        world = PLANT
        home_ned_m = (0.0, 0.0, 0.0)

        def arm(self, force=False):
            calls.append("arm")
            return ACCEPTED

        def disarm(self, force=False):
            calls.append("disarm")
            return ACCEPTED

    h = CommandHandler(FakeCommander(), request_message=lambda *a: ACCEPTED,
                       set_message_interval=lambda *a: ACCEPTED, get_message_interval=lambda *a: ACCEPTED)
    arm = CommandRequest(400, (1.0, 0, 0, 0, 0, 0, 0), (245, 190))
    disarm = CommandRequest(400, (0.0, 0, 0, 0, 0, 0, 0), (245, 190))
    for t in (0.0, 0.5, 0.9):
        assert h.handle(arm, t) == ACCEPTED
    assert calls == ["arm"]
    assert h.handle(arm, 2.5).ok and calls == ["arm", "arm"]        # outside the window: a new command
    assert h.handle(disarm, 2.6).ok and h.handle(arm, 2.7).ok      # a different command ends the window
    assert calls == ["arm", "arm", "disarm", "arm"]
    other = CommandRequest(400, (1.0, 0, 0, 0, 0, 0, 0), (1, 191))
    assert h.handle(other, 2.8).ok and calls[-1] == "arm" and len(calls) == 5
    assert h.handle(CommandRequest(400, (NAN, 0, 0, 0, 0, 0, 0), (245, 190)), 3.0).result == 2
    assert h.handle(CommandRequest(12345, (0,) * 7, (245, 190)), 3.0).result == 3
    assert CommandDeduper.key(CommandRequest(1, (NAN,) * 7, (1, 1))) == CommandDeduper.key(
        CommandRequest(1, (NAN,) * 7, (1, 1)))


# ---- commander + kinematic vehicle --------------------------------------------------------------------------

class Loop:
    def __init__(self, **params):
        self.params = ParamStore()
        for k, v in params.items():
            self.params.set(k, v, save=False)
        self.vehicle = KinematicVehicle(PLANT, PROFILES.by_name("transit"))
        self.c = Commander(self.params, PLANT)
        self.t = 0.0

    def run(self, seconds: float, feed=None):
        for _ in range(int(round(seconds / 0.02))):
            if feed is not None:
                feed(self)
            cmd = self.c.update(self.t, self.vehicle.state)
            self.vehicle.step(0.02, cmd)
            self.t += 0.02

    def setpoint(self, x, y, z):
        self.c.offboard_setpoint(OffboardSetpoint("trajectory", self.t, pos_ned_m=(x, y, z), yaw_rad=0.0))


def test_takeoff_with_nan_altitude_uses_mis_takeoff_alt_then_loiters():
    lp = Loop(MIS_TAKEOFF_ALT=2.0)
    lp.run(0.5)
    assert lp.c.arm() == ACCEPTED
    assert lp.c.takeoff(None) == ACCEPTED and lp.c.mode == "AUTO.TAKEOFF"
    lp.run(10.0)
    assert lp.c.mode == "AUTO.LOITER"
    assert lp.vehicle.state.pos_ned_m[2] == pytest.approx(-2.0, abs=0.2)
    assert lp.c.landed_state() == 2


@pytest.mark.parametrize("action, mode", [(0, "POSCTL"), (1, "ALTCTL"), (3, "AUTO.RTL"), (4, "AUTO.LAND"),
                                          (5, "AUTO.LOITER")])
def test_offboard_loss_triggers_the_configured_failsafe_after_com_of_loss_t(action, mode):
    lp = Loop(COM_OBL_RC_ACT=action, COM_OF_LOSS_T=0.8)
    lp.run(0.2)
    lp.c.arm()
    lp.c.takeoff(2.0)
    lp.run(8.0)
    assert lp.c.request_mode("OFFBOARD").result == 1           # not streaming yet
    feed = lambda loop: loop.setpoint(1.0, 0.0, -2.0)           # noqa: E731
    lp.run(0.5, feed)
    assert lp.c.request_mode("OFFBOARD") == ACCEPTED
    lp.run(3.0, feed)
    assert lp.c.mode == "OFFBOARD"
    t_stop = lp.t
    while lp.c.mode == "OFFBOARD" and lp.t < t_stop + 5:
        lp.run(0.02)
    assert lp.c.mode == mode
    assert 0.8 - 0.05 <= lp.t - t_stop <= 0.8 + 0.1
    assert lp.c.failsafe_active
    assert any("Failsafe" in tx.text for tx in lp.c.texts)


def test_arming_refused_where_px4_refuses_it():
    lp = Loop()
    lp.run(0.2)
    assert lp.c.request_mode("AUTO.RTL") == ACCEPTED
    r = lp.c.arm()
    assert r.result == 1 and "not armable" in r.text
    assert lp.c.request_mode("AUTO.MISSION").result == 1        # no mission
    assert lp.c.request_mode("ACRO").result == 3                 # a PX4 mode this vehicle does not fly
    assert lp.c.request_mode("POSCTL") == ACCEPTED
    assert lp.c.arm(force=False) == ACCEPTED
    assert lp.c.disarm() == ACCEPTED


@settings(max_examples=200, deadline=None, derandomize=True)
@given(start=st.tuples(*[st.floats(-20, 20)] * 3), target=st.tuples(*[st.floats(-20, 20)] * 3),
       vxy=st.floats(0.05, 5), vz=st.floats(0.05, 3), acc=st.floats(0.1, 5))
def test_auto_mode_legs_respect_speed_limits_and_arrive(start, target, vxy, vz, acc):
    leg = Leg(start, target, vxy, vz, acc)
    pos = start
    for _ in range(200000):
        pos, vel = leg.step(0.02)
        assert math.hypot(vel[0], vel[1]) <= vxy + 1e-6
        assert abs(vel[2]) <= vz + 1e-6
        if leg.done:
            break
    assert leg.done
    assert math.dist(pos, target) < 1e-6


# ---- the runner's pacing (manual clock, fake server) -------------------------------------------------------

class _FakeServer:
    def __init__(self):
        self.ticks = []

    def fileno_list(self):
        return []

    def control(self, t_s, state):
        from sim_autopilot.types import CommandKind, FlightCommand
        self.ticks.append(t_s)
        return FlightCommand(CommandKind.IDLE)

    def observe(self, t_s, state):
        pass

    def receive(self, now_s):
        return 0

    def service(self, now_s):
        pass

    def next_wake_s(self):
        return math.inf


def _paced_run(speed, stalls, wall_s=10.0, max_lag_s=1.0):
    from sim_autopilot.runner import Runner
    now = [0.0]
    pending = dict(stalls)          # wall time → stall length

    def wait(fds, timeout_s):
        for at in list(pending):
            if now[0] >= at:
                now[0] += pending.pop(at)   # the machine froze (another process, a GC pause...)
        now[0] += timeout_s
        return False

    srv = _FakeServer()
    r = Runner(KinematicVehicle(PLANT, PROFILES.default), srv, speed=speed, clock=lambda: now[0], wait=wait,
               max_lag_s=max_lag_s)
    stats = r.run(lambda: now[0] >= wall_s)
    return r, srv, stats


def test_runner_keeps_sim_time_at_speed_times_wall_and_catches_up_in_batches():
    r, srv, stats = _paced_run(3.0, {4.0: 0.6})
    assert stats.sim_s == pytest.approx(3.0 * stats.wall_s, abs=0.05)     # no drift, stall made up
    assert stats.dropped_sim_s == 0.0
    assert stats.max_batch >= int(0.6 * 3.0 / 0.02) - 1                  # the stall was caught up at once
    assert all(b - a == pytest.approx(0.02) for a, b in zip(srv.ticks, srv.ticks[1:]))   # fixed sim steps


def test_runner_drops_a_backlog_it_cannot_catch_up():
    r, srv, stats = _paced_run(2.0, {3.0: 5.0}, wall_s=12.0)
    assert stats.dropped_sim_s == pytest.approx(2.0 * 5.0, abs=0.1)
    assert stats.rtf == pytest.approx(2.0 * (12.0 - 5.0) / 12.0, abs=0.05)
    assert stats.max_batch <= int(1.0 * 2.0 / 0.02) + 1


# ---- missions and geofence in the commander -----------------------------------------------------------------

def _local_item(seq, cmd, n=0.0, e=0.0, alt=2.0, p1=0.0):
    from asv_common.world import ned_to_geodetic
    lat, lon, _ = ned_to_geodetic(PLANT.origin, n, e, 0.0)
    return MissionItem(seq, 6 if cmd != 20 else 2, cmd, 0, 1, p1, 0.0, 0.0, NAN, int(round(lat * 1e7)),
                       int(round(lon * 1e7)), alt)


def test_mission_takeoff_loiter_time_waypoint_rtl():
    lp = Loop(RTL_RETURN_ALT=3.0, MPC_XY_VEL_MAX=2.0)
    lp.run(0.2)
    items = [_local_item(0, 22, alt=2.0), _local_item(1, 19, n=3.0, alt=2.0, p1=2.0),
             _local_item(2, 16, n=3.0, e=3.0, alt=2.5), _local_item(3, 20)]
    lp.c.set_mission(items)
    assert lp.c.request_mode("AUTO.MISSION") == ACCEPTED
    assert lp.c.arm() == ACCEPTED
    reached, times = [], {}
    for _ in range(3000):
        lp.run(0.1)
        for seq in lp.c.reached:
            if seq not in reached:
                reached.append(seq)
                times[seq] = lp.t
        lp.c.reached.clear()
        if not lp.c.armed:
            break
    assert reached == [0, 1, 2, 3]
    assert lp.c.mode in ("AUTO.RTL", "AUTO.LOITER") and not lp.c.armed
    p = lp.vehicle.state.pos_ned_m
    assert math.hypot(p[0], p[1]) < 0.6 and p[2] > -0.05            # back home, on the ground


def test_geofence_params_reject_targets():
    lp = Loop(GF_MAX_HOR_DIST=4.0, GF_MAX_VER_DIST=5.0)
    lp.run(0.2)
    lp.c.arm()
    lp.c.takeoff(2.0)
    lp.run(8.0)
    assert lp.c.reposition((3.0, 0.0, -2.0), None, None) == ACCEPTED
    r = lp.c.reposition((6.0, 0.0, -2.0), None, None)
    assert r.result == 2 and "GF_MAX_HOR_DIST" in r.text
    r = lp.c.reposition((1.0, 0.0, -7.0), None, None)
    assert r.result == 2 and "GF_MAX_VER_DIST" in r.text
    r = lp.c.reposition((1.0, 0.0, 1.0), None, None)               # below ground: outside the world
    assert r.result == 2
    assert lp.c.takeoff(30.0).result == 2


def test_force_disarm_in_the_air_only_with_the_magic_number():
    lp = Loop()
    lp.run(0.2)
    lp.c.arm()
    lp.c.takeoff(2.0)
    lp.run(3.0)
    assert not lp.c.landed
    assert lp.c.disarm().result == 2 and lp.c.armed             # PX4: not landed → denied
    assert lp.c.disarm(force=True) == ACCEPTED and not lp.c.armed


def test_stream_schedule_in_sim_time_is_capped():
    from sim_autopilot.mav_telemetry import StreamSchedule
    wall = StreamSchedule({"ATTITUDE": 100.0, "ALTITUDE": 10.0, "HOME_POSITION": 0.5}, 0.0, speed=1.0)
    fast = StreamSchedule({"ATTITUDE": 100.0, "ALTITUDE": 10.0, "HOME_POSITION": 0.5}, 0.0, speed=4.0)
    counts = {"wall": {}, "fast": {}}
    t = 0.0
    while t < 10.0:
        for key, sch in (("wall", wall), ("fast", fast)):
            for name in sch.due(t):
                counts[key][name] = counts[key].get(name, 0) + 1
        t += 0.001
    assert counts["wall"]["ALTITUDE"] == pytest.approx(100, abs=2)
    assert counts["fast"]["ALTITUDE"] == pytest.approx(400, abs=4)       # 10 Hz of sim time at 4x
    assert counts["fast"]["ATTITUDE"] == pytest.approx(1000, abs=10)     # capped at 100 Hz wall
    assert counts["fast"]["HOME_POSITION"] == pytest.approx(20, abs=1)
    assert fast.interval_us("ALTITUDE") == 100000                        # what a client asked for, sim time


def test_mission_waypoint_yaw_is_in_degrees():
    lp = Loop(MPC_XY_VEL_MAX=2.0, MPC_YAWRAUTO_MAX=90.0)
    lp.run(0.2)
    wp = _local_item(1, 16, n=1.0, alt=2.0)
    from dataclasses import replace
    lp.c.set_mission([_local_item(0, 22, alt=2.0), replace(wp, param4=90.0), _local_item(2, 17, n=1.0, alt=2.0)])
    lp.c.request_mode("AUTO.MISSION")
    lp.c.arm()
    lp.run(20.0)
    assert lp.vehicle.state.yaw_rad == pytest.approx(math.pi / 2, abs=0.05)


def test_set_home_and_rtl_goes_there():
    lp = Loop(RTL_RETURN_ALT=3.0, MPC_XY_VEL_MAX=2.0)
    lp.run(0.2)
    lp.c.arm()
    lp.c.takeoff(2.0)
    lp.run(6.0)
    assert lp.c.set_home((2.0, 1.0, 0.0)) == ACCEPTED
    assert lp.c.set_home((500.0, 0.0, 0.0)).result == 2
    assert lp.c.rtl() == ACCEPTED
    lp.run(40.0)
    p = lp.vehicle.state.pos_ned_m
    assert math.hypot(p[0] - 2.0, p[1] - 1.0) < 0.6 and not lp.c.armed


def test_joystick_flies_posctl_and_centred_sticks_hold():
    lp = Loop(MPC_XY_VEL_MAX=1.0)
    lp.run(0.2)
    assert lp.c.request_mode("POSCTL") == ACCEPTED
    assert lp.c.arm() == ACCEPTED

    def sticks(pitch=0.0, roll=0.0, thr=0.5, yaw=0.0):
        return lambda loop: loop.c.manual_input(pitch, roll, thr, yaw)
    lp.run(1.0, sticks())                                       # throttle centred: stays on the ground
    assert lp.c.landed
    lp.run(4.0, sticks(thr=1.0))                                # full up: takes off and climbs
    assert lp.vehicle.state.pos_ned_m[2] < -1.0
    lp.run(3.0, sticks(pitch=1.0))                              # full forward (heading north): ~MPC_XY_VEL_MAX
    assert lp.vehicle.state.vel_ned_m_s[0] == pytest.approx(1.0, abs=0.1)
    lp.run(3.0, sticks())                                       # centred: brakes and holds
    p0 = lp.vehicle.state.pos_ned_m
    lp.run(3.0, sticks())
    assert math.dist(p0, lp.vehicle.state.pos_ned_m) < 0.05
    lp.run(2.0)                                                 # sticks lost: holds too
    assert math.dist(p0, lp.vehicle.state.pos_ned_m) < 0.1
    lp.c.manual_input(5.0, -9.0, 3.0, 2.0)                      # out of range: clamped, never more
    lp.run(2.0)
    assert math.hypot(*lp.vehicle.state.vel_ned_m_s[:2]) <= 1.0 * math.sqrt(2) + 0.05


@pytest.mark.parametrize("action, mode", [(1, "POSCTL"), (2, "AUTO.LOITER"), (3, "AUTO.RTL"), (5, "AUTO.LAND")])
def test_geofence_breach_action(action, mode):
    lp = Loop(GF_ACTION=action, GF_MAX_HOR_DIST=3.0, MPC_XY_VEL_MAX=1.0)
    lp.run(0.2)
    lp.c.request_mode("POSCTL")
    lp.c.arm()
    lp.c.takeoff(2.0)
    lp.run(6.0)
    lp.c.request_mode("POSCTL")
    lp.vehicle.reset((3.5, 0.0, -2.0), 0.0)          # a gust carried it out (the stand-in teleports)
    lp.run(0.5)
    assert lp.c.mode == mode
    assert any("Geofence breached" in tx.text for tx in lp.c.texts)
