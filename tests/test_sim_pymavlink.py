"""``asv sim`` flown by a bare pymavlink client over real UDP: what any MAVLink client sees of PX4.

Each test starts ``asv sim`` as its own process (tests/simproc.py) on free ports, with the real
JSBSim vehicle, at --speed > 1 so flights stay short.
"""

from __future__ import annotations

import math
import struct
import time

import pytest

from asv_common.world import load_world
from tests.conftest import CONFIGS
from tests.simproc import LaunchError, MavClient, decode_param, start_sim

CMD_TAKEOFF, CMD_LAND, CMD_RTL = 22, 21, 20
CMD_SET_MODE, CMD_REPOSITION = 176, 192
CMD_ARM = 400
CMD_SET_INTERVAL, CMD_GET_INTERVAL, CMD_REQUEST_MESSAGE = 511, 510, 512
CMD_PROTOCOL_VERSION = 519
ACCEPTED, TEMP_REJECTED, DENIED, UNSUPPORTED = 0, 1, 2, 3
NAN = float("nan")

PLANT = load_world(CONFIGS / "worlds" / "plant.yaml")


def test_looks_like_px4_on_the_wire(tmp_path):
    """Heartbeat, health bits, landed state, position, capabilities, intervals, timesync, sim time."""
    with start_sim(tmp_path, speed=4.0) as sim:
        c = MavClient(sim.api_port)
        hb = c.wait("HEARTBEAT", lambda m: m.get_srcComponent() == 1)
        assert (hb.get_srcSystem(), hb.get_srcComponent()) == (1, 1)
        assert hb.autopilot == 12 and hb.type == 2          # MAV_AUTOPILOT_PX4, quadrotor
        assert hb.base_mode & 1 and not hb.base_mode & 128   # custom mode enabled, disarmed
        assert c.mode_of(hb) == "AUTO.LOITER"
        assert hb.custom_mode == (4 << 16) | (3 << 24)
        ss = c.wait("SYS_STATUS")
        need = 1 | 2 | 4 | 8 | 32 | 0x10000000
        assert ss.onboard_control_sensors_present & need == need
        assert ss.onboard_control_sensors_health & need == need
        assert c.latest("EXTENDED_SYS_STATE").landed_state == 1  # ON_GROUND
        gp = c.wait("GLOBAL_POSITION_INT")
        assert gp.lat == pytest.approx(PLANT.origin.lat_deg * 1e7, abs=20)
        assert gp.lon == pytest.approx(PLANT.origin.lon_deg * 1e7, abs=20)
        assert abs(gp.relative_alt) < 300
        assert c.command(CMD_REQUEST_MESSAGE, 242) == ACCEPTED          # MAVSDK keeps asking for home
        home = c.wait("HOME_POSITION", timeout_s=5)
        assert home.latitude == pytest.approx(PLANT.origin.lat_deg * 1e7, abs=20)
        assert c.command(179, 1) == ACCEPTED                       # DO_SET_HOME here
        assert c.command(410) == ACCEPTED                          # GET_HOME_POSITION (older clients)
        c.wait("HOME_POSITION", timeout_s=5)
        ds = c.wait("DISTANCE_SENSOR")
        assert ds.orientation == 0 and ds.max_distance > ds.min_distance
        c.wait("GPS_RAW_INT", lambda m: m.fix_type >= 3)
        for t in ("ATTITUDE", "ATTITUDE_QUATERNION", "ALTITUDE", "BATTERY_STATUS", "POSITION_TARGET_LOCAL_NED"):
            c.wait(t)

        # AUTOPILOT_VERSION on request, with PX4's capability bits for what is implemented
        assert c.command(CMD_REQUEST_MESSAGE, 148) == ACCEPTED
        av = c.wait("AUTOPILOT_VERSION")
        # MISSION_INT 4, COMMAND_INT 8, PARAM_ENCODE_BYTEWISE 16, SET_ATTITUDE_TARGET 64,
        # SET_POSITION_TARGET_LOCAL_NED 128, MAVLINK2 8192 (the values of MAV_PROTOCOL_CAPABILITY)
        for bit in (4, 8, 16, 64, 128, 8192):
            assert av.capabilities & bit, bit
        assert not av.capabilities & 256            # SET_POSITION_TARGET_GLOBAL_INT: not implemented
        assert c.command(520, 1) == ACCEPTED        # REQUEST_AUTOPILOT_CAPABILITIES
        c.wait("AUTOPILOT_VERSION")

        # unknown and unimplemented requests are answered, never ignored
        assert c.command(CMD_PROTOCOL_VERSION, 1) == UNSUPPORTED
        assert c.command(CMD_REQUEST_MESSAGE, 300) == UNSUPPORTED
        assert c.command(31999, 1, 2, 3) == UNSUPPORTED
        assert c.command(CMD_REQUEST_MESSAGE, NAN) == DENIED

        # message intervals: query, disable, restore
        assert c.command(CMD_GET_INTERVAL, 141) == ACCEPTED
        mi = c.wait("MESSAGE_INTERVAL", lambda m: m.message_id == 141)
        assert mi.interval_us == 100000              # ALTITUDE at 10 Hz on the onboard link
        assert c.command(CMD_SET_INTERVAL, 141, -1) == ACCEPTED
        c.pump(0.2)
        c.last.pop("ALTITUDE", None)
        c.pump(0.6)
        assert "ALTITUDE" not in c.last
        assert c.command(CMD_SET_INTERVAL, 141, 20000) == ACCEPTED
        c.wait("ALTITUDE", timeout_s=2)
        assert c.command(CMD_SET_INTERVAL, 141, -7) == DENIED
        assert c.command(CMD_SET_INTERVAL, 99999, 1000) == UNSUPPORTED

        # TIMESYNC answered; time fields carry sim time (speed 4: sim runs faster than the wall)
        c.mav.timesync_send(0, 123456789)
        ts = c.wait("TIMESYNC", lambda m: m.ts1 == 123456789 and m.tc1 != 0)
        assert ts.tc1 > 0
        a0 = c.latest("ATTITUDE")
        w0 = time.monotonic()
        c.pump(1.0)
        a1 = c.latest("ATTITUDE")
        w1 = time.monotonic()
        assert (a1.time_boot_ms - a0.time_boot_ms) / 1000.0 > 2.0 * (w1 - w0)

        # the GCS link streams too, on its own socket
        g = MavClient(sim.gcs_port)
        assert c.mode_of(g.wait("HEARTBEAT", lambda m: m.get_srcComponent() == 1)) == "AUTO.LOITER"
        g.wait("ATTITUDE")
        g.close()
        c.close()


def test_arm_takeoff_duplicates_land(tmp_path):
    with start_sim(tmp_path, speed=5.0) as sim:
        c = MavClient(sim.api_port)
        assert c.set_param("MIS_TAKEOFF_ALT", 1.5) == pytest.approx(1.5)
        # bad params: denied, nothing happens
        assert c.command(CMD_ARM, NAN) == DENIED
        assert c.command(CMD_ARM, 2) == DENIED
        # take-off while disarmed: PX4 accepts it and switches to AUTO.TAKEOFF; nothing moves until armed
        assert c.command(CMD_TAKEOFF, *[NAN] * 7) == ACCEPTED
        c.wait_mode("AUTO.TAKEOFF", timeout_s=5)
        assert not c.armed() and c.latest("EXTENDED_SYS_STATE").landed_state == 1
        assert c.set_mode("AUTO.LOITER") == ACCEPTED
        # not flying: reposition and disarm-in-air make no sense
        assert c.command(CMD_ARM, 1) == ACCEPTED
        hb = c.wait("HEARTBEAT", lambda m: m.base_mode & 128)
        assert hb.system_status == 4                                     # ACTIVE
        assert c.command(CMD_REPOSITION, -1, 1, 0, NAN, NAN, NAN, NAN) == TEMP_REJECTED
        assert c.latest("EXTENDED_SYS_STATE").landed_state == 1
        # MAVSDK-style retries: same command, confirmation not bumped → answered each time, acted once
        n_before = sum("Takeoff to" in t for t in c.texts)
        results = []
        for _ in range(3):
            c.mav.command_long_send(1, 1, CMD_TAKEOFF, 0, *[NAN] * 7)
        for _ in range(3):
            results.append(c.wait("COMMAND_ACK", lambda m: m.command == CMD_TAKEOFF).result)
        assert results == [ACCEPTED] * 3
        c.wait_mode("AUTO.TAKEOFF", timeout_s=5)
        assert c.wait("EXTENDED_SYS_STATE", lambda m: m.landed_state in (2, 3)).landed_state in (2, 3)
        c.wait_mode("AUTO.LOITER", timeout_s=30)
        c.pump(0.5)
        assert sum("Takeoff to" in t for t in c.texts) - n_before == 1
        p = c.latest("LOCAL_POSITION_NED")
        assert -p.z == pytest.approx(1.5 + 0.15, abs=0.35)       # above home (home: the gear height)
        assert c.latest("EXTENDED_SYS_STATE").landed_state == 2      # IN_AIR
        gp = c.wait("GLOBAL_POSITION_INT")
        assert gp.relative_alt / 1000.0 == pytest.approx(1.5, abs=0.35)
        # disarm in the air is refused without force
        assert c.command(CMD_ARM, 0) == DENIED
        assert c.armed()
        # reposition 1 m north via COMMAND_INT in the global frame, relative altitude
        from asv_common.world import ned_to_geodetic
        lat, lon, _ = ned_to_geodetic(PLANT.origin, 1.0, 0.0, 0.0)
        assert c.command_int(CMD_REPOSITION, 6, -1, 1, 0, NAN, int(lat * 1e7), int(lon * 1e7), 1.5) == ACCEPTED
        c.wait_position(lambda m: abs(m.x - 1.0) < 0.2 and abs(m.y) < 0.2, timeout_s=30)
        # land: LANDING, then ON_GROUND, then auto-disarm
        assert c.command(CMD_LAND) == ACCEPTED
        c.wait_mode("AUTO.LAND", timeout_s=5)
        c.wait("EXTENDED_SYS_STATE", lambda m: m.landed_state == 4, timeout_s=10)
        c.wait("EXTENDED_SYS_STATE", lambda m: m.landed_state == 1, timeout_s=40)
        c.wait("HEARTBEAT", lambda m: m.get_srcComponent() == 1 and not m.base_mode & 128, timeout_s=20)
        assert any("Disarmed" in t for t in c.texts)
        c.close()


def _stream(c: MavClient, n: int, *, x=0.0, y=0.0, z=-2.0, type_mask=2552, period_s=0.05, frame=1,
            vx=0.0, vy=0.0, vz=0.0, yaw=0.0):
    for _ in range(n):
        c.mav.set_position_target_local_ned_send(0, 1, 1, frame, type_mask, x, y, z, vx, vy, vz, 0, 0, 0, yaw, 0)
        c.pump()
        time.sleep(period_s)


def test_offboard_rules_and_loss_failsafe(tmp_path):
    with start_sim(tmp_path, speed=4.0) as sim:
        c = MavClient(sim.api_port)
        assert c.set_param("MIS_TAKEOFF_ALT", 1.5) == pytest.approx(1.5)
        assert c.set_param("COM_OBL_RC_ACT", 4, int32=True) == 4           # land on offboard loss
        assert c.command(CMD_ARM, 1) == ACCEPTED
        assert c.command(CMD_TAKEOFF, *[NAN] * 7) == ACCEPTED
        c.wait_mode("AUTO.LOITER", timeout_s=30)
        # OFFBOARD refused while nothing streams
        assert c.set_mode("OFFBOARD") == TEMP_REJECTED
        assert c.mode() == "AUTO.LOITER"
        here = c.latest("LOCAL_POSITION_NED")
        _stream(c, 10, x=here.x, y=here.y, z=-1.8)
        assert c.set_mode("OFFBOARD") == ACCEPTED
        c.wait_mode("OFFBOARD", timeout_s=2)
        # position + yaw (MAVSDK's 2552), with the horizontal speed limit lowered live through MPC_XY_VEL_MAX
        # (from PX4's 12 m/s, with which this 1.1 m move peaks well above 0.5 m/s)
        assert c.set_param("MPC_XY_VEL_MAX", 0.3) == pytest.approx(0.3)
        _stream(c, 40, x=here.x, y=here.y, z=-1.8)      # the vehicle slews its limits (bumpless), tau 0.5 s
        top_speed = 0.0
        t_end = time.monotonic() + 25
        while time.monotonic() < t_end:
            _stream(c, 5, x=1.0, y=-0.5, z=-1.8)
            p = c.last.get("LOCAL_POSITION_NED")
            if p:
                top_speed = max(top_speed, math.hypot(p.vx, p.vy))
            if p and math.dist((p.x, p.y, p.z), (1.0, -0.5, -1.8)) < 0.1:
                break
        # far lower than with the default limit; SimVehicle's shaper lets the reference reach about
        # 0.38 m/s after a live change to 0.3 (and 0.33 with 0.3 from the start): reported to its owner
        assert 0.15 < top_speed < 0.48
        p = c.latest("LOCAL_POSITION_NED")
        assert math.dist((p.x, p.y, p.z), (1.0, -0.5, -1.8)) < 0.3
        # non-finite and out-of-fence setpoints are ignored with a STATUSTEXT; the vehicle holds
        # (a stream of only ignored setpoints is a lost stream: PX4 would fail safe, so keep good ones coming)
        for _ in range(15):
            _stream(c, 1, x=math.inf, y=0.0, z=-1.8, type_mask=0b110111111000, period_s=0.0)
            _stream(c, 1, x=500.0, y=0.0, z=-1.8, period_s=0.0)
            _stream(c, 1, x=NAN, y=NAN, z=NAN, type_mask=0, vx=math.inf, period_s=0.0)
            _stream(c, 1, x=1.0, y=-0.5, z=-1.8)
        p = c.latest("LOCAL_POSITION_NED")
        assert math.dist((p.x, p.y, p.z), (1.0, -0.5, -1.8)) < 0.3
        assert any("ignored" in t and "finite" in t for t in c.texts)
        assert any("geofence" in t for t in c.texts)
        assert c.mode() == "OFFBOARD"
        # velocity + yaw (MAVSDK's 2503)
        t_end = time.monotonic() + 10
        while time.monotonic() < t_end:
            _stream(c, 4, type_mask=2503, vx=0.0, vy=0.3, vz=0.0, x=NAN, y=NAN, z=NAN)
            v = c.last.get("LOCAL_POSITION_NED")
            if v and abs(v.vy - 0.3) < 0.05 and abs(v.vx) < 0.05:
                break
        v = c.latest("LOCAL_POSITION_NED")
        assert abs(v.vy - 0.3) < 0.2 and abs(v.vx) < 0.2 and abs(v.vz) < 0.2
        # stop streaming: the COM_OBL_RC_ACT failsafe (Land) within COM_OF_LOSS_T + 0.5 s of sim time
        last = c.latest("ATTITUDE").time_boot_ms
        c.wait_mode("AUTO.LAND", timeout_s=10)
        after = c.wait("ATTITUDE").time_boot_ms
        lost_s = (after - last) / 1000.0
        assert lost_s <= 1.0 + 0.5 + 0.15, lost_s     # + one ATTITUDE period and the heartbeat hop
        assert lost_s >= 0.5, lost_s                   # (a loaded client reads its last sample late)
        assert any("Failsafe" in t and "offboard" in t for t in c.texts)
        c.close()


def test_after_landing_in_offboard_arm_refused_until_mode_change(tmp_path):
    with start_sim(tmp_path, speed=4.0, extra_args=["--params-file", str(tmp_path / "p.json")]) as sim:
        c = MavClient(sim.api_port)
        assert c.set_param("COM_DISARM_LAND", 0.5) == pytest.approx(0.5)
        _stream(c, 8, z=-1.0)
        assert c.set_mode("OFFBOARD") == ACCEPTED
        assert c.command(CMD_ARM, 1) == ACCEPTED
        t_end = time.monotonic() + 20
        while time.monotonic() < t_end:
            _stream(c, 4, z=-1.0)
            p = c.last.get("LOCAL_POSITION_NED")
            if p and p.z < -0.9:
                break
        assert c.latest("LOCAL_POSITION_NED").z < -0.7
        # descend to the ground in OFFBOARD: landed, auto-disarmed, still OFFBOARD
        t_end = time.monotonic() + 30
        while time.monotonic() < t_end:
            _stream(c, 4, type_mask=2503, x=NAN, y=NAN, z=NAN, vz=0.3)
            hb = c.last.get("HEARTBEAT")
            if hb is not None and not hb.base_mode & 128:
                break
        assert not c.armed()
        _stream(c, 4, z=-1.0)
        assert c.mode() == "OFFBOARD"
        assert c.command(CMD_ARM, 1) == TEMP_REJECTED
        assert c.set_mode("POSCTL") == ACCEPTED
        assert c.command(CMD_ARM, 1) == ACCEPTED
        assert c.command(CMD_ARM, 0) == ACCEPTED
        c.close()


def test_params_bytewise_hash_and_persistence(tmp_path):
    with start_sim(tmp_path, speed=2.0) as sim:
        c = MavClient(sim.api_port)
        c.mav.param_request_list_send(1, 1)
        got = {}
        first = c.wait("PARAM_VALUE")
        total = first.param_count
        got[first.param_id] = first
        end = time.monotonic() + 15
        while len(got) < total and time.monotonic() < end:
            m = c.wait("PARAM_VALUE", timeout_s=5)
            got[m.param_id] = m
        assert len(got) == total
        assert {m.param_index for m in got.values()} == set(range(total))
        for name in ("COM_OF_LOSS_T", "COM_OBL_RC_ACT", "MIS_TAKEOFF_ALT", "MPC_XY_VEL_MAX", "ASV_CTRL_PROF",
                     "ASV_COLLISIONS", "RTL_RETURN_ALT", "MPC_Z_VEL_MAX_UP", "MPC_ACC_HOR", "MPC_JERK_MAX"):
            assert name in got, name
        # INT32 carried bytewise (PX4): value -1 (no profile) is not the float -1.0
        prof = got["ASV_CTRL_PROF"]
        assert prof.param_type == 6 and decode_param(prof) == -1
        assert prof.param_value != -1.0
        # PX4's defaults, as the PX4 SITL reports them (configs/px4_defaults.yaml)
        assert got["MPC_XY_VEL_MAX"].param_type == 9 and got["MPC_XY_VEL_MAX"].param_value == pytest.approx(12.0)
        assert got["MPC_JERK_MAX"].param_value == pytest.approx(8.0)
        # _HASH_CHECK changes when a value changes
        c.mav.param_request_read_send(1, 1, b"_HASH_CHECK", -1)
        h0 = decode_param(c.wait("PARAM_VALUE", lambda m: m.param_id == "_HASH_CHECK"))
        g = MavClient(sim.gcs_port)
        assert c.set_param("COM_OBL_RC_ACT", 3, int32=True) == 3
        assert c.set_param("COM_OF_LOSS_T", 0.7) == pytest.approx(0.7)
        # a GCS on the other link hears of the change
        assert g.wait("PARAM_VALUE", lambda m: m.param_id == "COM_OF_LOSS_T").param_value == pytest.approx(0.7)
        g.close()
        c.mav.param_request_read_send(1, 1, b"_HASH_CHECK", -1)
        h1 = decode_param(c.wait("PARAM_VALUE", lambda m: m.param_id == "_HASH_CHECK"))
        assert h0 != h1
        # by index
        c.mav.param_request_read_send(1, 1, b"", got["COM_OF_LOSS_T"].param_index)
        assert c.wait("PARAM_VALUE", lambda m: m.param_id == "COM_OF_LOSS_T").param_value == pytest.approx(0.7)
        # as PX4 (measured on the SITL): values outside PX4's range are stored and echoed ...
        assert c.set_param("COM_OF_LOSS_T", 61.0) == pytest.approx(61.0)          # PX4's max is 60
        assert c.set_param("MPC_XY_VEL_MAX", 25.0) == pytest.approx(25.0)         # PX4's max is 20
        assert c.set_param("COM_OBL_RC_ACT", 99, int32=True) == 99
        assert c.set_param("COM_OF_LOSS_T", 0.7) == pytest.approx(0.7)
        assert c.set_param("COM_OBL_RC_ACT", 3, int32=True) == 3
        # ... a PARAM_SET of the wrong type is ignored: an INT32 parameter sent as a plain float gets no answer
        c.pump()
        c.mav.param_set_send(1, 1, b"COM_OBL_RC_ACT", 5.0, 9)
        c.mav.param_set_send(1, 1, b"COM_OF_LOSS_T", struct.unpack("<f", struct.pack("<i", 2))[0], 6)
        with pytest.raises(AssertionError, match="PARAM_VALUE"):
            c.wait("PARAM_VALUE", lambda m: m.param_id in ("COM_OBL_RC_ACT", "COM_OF_LOSS_T"), timeout_s=1.0)
        assert c.get_param("COM_OBL_RC_ACT") == 3 and c.get_param("COM_OF_LOSS_T") == pytest.approx(0.7)
        # refused by the simulator (it cannot fly a NaN; its own ASV_* check their bounds): the unchanged
        # value and a STATUSTEXT
        assert c.set_param("COM_OF_LOSS_T", NAN) == pytest.approx(0.7)
        assert c.set_param("ASV_COLLISIONS", 5, int32=True) == 0
        assert c.set_param("ASV_CTRL_PROF", 100, int32=True) == -1
        c.mav.param_set_send(1, 1, b"NO_SUCH_PARAM", 1.0, 9)
        c.pump(0.5)
        assert any("unknown parameter" in t for t in c.texts)
        assert sum("rejected" in t for t in c.texts) >= 3
        # the optional ASV_CTRL_PROF writes the PX4 limits of a profile of the seed's table
        assert c.set_param("ASV_CTRL_PROF", 2, int32=True) == 2
        assert c.get_param("MPC_XY_VEL_MAX") == pytest.approx(0.25)
        assert c.set_param("ASV_CTRL_PROF", 42, int32=True) == 2
        assert c.set_param("MPC_XY_VEL_MAX", 0.4) == pytest.approx(0.4)
        c.close()
    # a restart of the sim keeps what was set
    with start_sim(tmp_path, speed=2.0) as sim:
        c = MavClient(sim.api_port)
        assert c.get_param("COM_OF_LOSS_T") == pytest.approx(0.7)
        assert c.get_param("COM_OBL_RC_ACT") == 3
        assert c.get_param("ASV_CTRL_PROF") == 2
        assert c.get_param("MPC_XY_VEL_MAX") == pytest.approx(0.4)
        c.close()


def _item(c, seq, cmd=16, lat=None, lon=None, alt=2.0, frame=6, p1=0.0, p2=0.0, current=0):
    from asv_common.world import ned_to_geodetic
    if lat is None:
        lat, lon, _ = ned_to_geodetic(PLANT.origin, 1.0 * seq, 0.0, 0.0)
    c.mav.mission_item_int_send(1, 1, seq, frame, cmd, current, 1, p1, p2, 0, NAN, int(lat * 1e7), int(lon * 1e7),
                                alt, 0)


def _upload(c, items, *, expect=0):
    c.mav.mission_count_send(1, 1, len(items), 0)
    for _ in items:
        req = c.wait(["MISSION_REQUEST_INT", "MISSION_ACK"], timeout_s=5)
        if req.get_type() == "MISSION_ACK":
            return req.type
        items[req.seq]()
    return c.wait("MISSION_ACK", timeout_s=5).type


@pytest.mark.scenario
def test_mission_protocol_nacks_and_mission_flight(tmp_path):
    with start_sim(tmp_path, speed=6.0) as sim:
        c = MavClient(sim.api_port)
        assert c.set_param("MIS_TAKEOFF_ALT", 1.5) == pytest.approx(1.5)
        good = [lambda: _item(c, 0, cmd=22, alt=1.5), lambda: _item(c, 1, alt=1.5), lambda: _item(c, 2, cmd=21)]
        assert _upload(c, good) == 0
        # download gives it back
        c.mav.mission_request_list_send(1, 1, 0)
        assert c.wait("MISSION_COUNT").count == 3
        c.mav.mission_request_int_send(1, 1, 1, 0)
        it = c.wait("MISSION_ITEM_INT", lambda m: m.seq == 1)
        assert it.command == 16 and it.frame == 6 and it.z == pytest.approx(1.5)
        c.mav.mission_request_int_send(1, 1, 7, 0)
        assert c.wait("MISSION_ACK").type == 13                 # INVALID_SEQUENCE
        # broken sequence: item 2 when 1 is expected → NACK, stored mission untouched
        c.mav.mission_count_send(1, 1, 3, 0)
        c.wait("MISSION_REQUEST_INT", lambda m: m.seq == 0)
        _item(c, 0)
        c.wait("MISSION_REQUEST_INT", lambda m: m.seq == 1)
        _item(c, 2)
        assert c.wait("MISSION_ACK").type == 13
        # an item outside any transfer
        _item(c, 0)
        assert c.wait("MISSION_ACK").type == 13
        # unsupported command, unsupported frame, target outside the geofence, NaN altitude, too many items
        assert _upload(c, [lambda: _item(c, 0, cmd=31000)]) == 3
        assert _upload(c, [lambda: _item(c, 0, frame=4)]) == 2
        assert _upload(c, [lambda: _item(c, 0, lat=PLANT.origin.lat_deg + 0.01, lon=PLANT.origin.lon_deg)]) == 14
        assert _upload(c, [lambda: _item(c, 0, alt=NAN)]) == 12
        c.mav.mission_count_send(1, 1, 60000, 0)
        assert c.wait("MISSION_ACK").type == 4                  # NO_SPACE
        c.mav.mission_request_list_send(1, 1, 0)
        assert c.wait("MISSION_COUNT").count == 3
        # a stalled upload is re-requested, then cancelled
        c.mav.mission_count_send(1, 1, 2, 0)
        c.wait("MISSION_REQUEST_INT", lambda m: m.seq == 0)
        c.wait("MISSION_REQUEST_INT", lambda m: m.seq == 0, timeout_s=3)   # the retry
        assert c.wait("MISSION_ACK", timeout_s=10).type == 15              # OPERATION_CANCELLED
        c.mav.mission_write_partial_list_send(1, 1, 0, 1, 0)
        assert c.wait("MISSION_ACK").type == 3                  # partial writes: UNSUPPORTED, not ignored
        # fences and rally points: empty, uploads unsupported
        c.mav.mission_request_list_send(1, 1, 1)
        assert c.wait("MISSION_COUNT", lambda m: m.mission_type == 1).count == 0
        c.mav.mission_count_send(1, 1, 4, 1)
        assert c.wait("MISSION_ACK", lambda m: m.mission_type == 1).type == 3
        # set current; then fly it from item 0
        c.mav.mission_set_current_send(1, 1, 1)
        assert c.wait("MISSION_CURRENT", lambda m: m.seq == 1).total == 3
        c.mav.mission_set_current_send(1, 1, 0)
        c.wait("MISSION_CURRENT", lambda m: m.seq == 0)
        assert c.set_mode("AUTO.MISSION") == ACCEPTED
        assert c.command(CMD_ARM, 1) == ACCEPTED
        reached = []
        end = time.monotonic() + 60
        while len(reached) < 3 and time.monotonic() < end:
            m = c.wait(["MISSION_ITEM_REACHED"], timeout_s=60)
            reached.append(m.seq)
        assert reached == [0, 1, 2]
        c.wait("HEARTBEAT", lambda m: m.get_srcComponent() == 1 and not m.base_mode & 128, timeout_s=30)
        p = c.latest("LOCAL_POSITION_NED")
        assert math.hypot(p.x - 2.0, p.y) < 0.6 and p.z > -0.3     # landed at the land item (2 m north)
        # clear
        c.mav.mission_clear_all_send(1, 1, 0)
        assert c.wait("MISSION_ACK").type == 0
        c.mav.mission_request_list_send(1, 1, 0)
        assert c.wait("MISSION_COUNT").count == 0
        assert c.set_mode("AUTO.MISSION") == TEMP_REJECTED
        c.close()


def test_garbage_never_crashes_nor_moves(tmp_path):
    import os
    import random
    import socket
    with start_sim(tmp_path, speed=2.0) as sim:
        c = MavClient(sim.api_port)
        c.wait("HEARTBEAT", lambda m: m.get_srcComponent() == 1)
        p0 = c.latest("LOCAL_POSITION_NED")
        addr = ("127.0.0.1", sim.api_local_port)
        s = c.conn.port
        rng = random.Random(7)
        for _ in range(300):
            s.sendto(bytes(rng.getrandbits(8) for _ in range(rng.randint(1, 300))), addr)
        # frames that start like MAVLink 2 / 1 but are truncated or have a bad checksum
        good = c.mav.command_long_encode(1, 1, CMD_ARM, 0, 1, 0, 0, 0, 0, 0, 0).pack(c.mav)
        for cut in range(1, len(good)):
            s.sendto(good[:cut], addr)
        bad = bytearray(good)
        bad[-1] ^= 0xFF
        s.sendto(bytes(bad), addr)
        s.sendto(b"\xfd" + os.urandom(40), addr)
        s.sendto(b"\xfe\x09" + os.urandom(20), addr)
        # well-formed but meant for another system, or full of NaN and inf
        c.mav.command_long_send(5, 1, CMD_ARM, 0, 1, 0, 0, 0, 0, 0, 0)
        c.mav.command_long_send(1, 1, CMD_TAKEOFF, 0, NAN, NAN, NAN, NAN, NAN, NAN, math.inf)
        c.mav.command_long_send(1, 1, CMD_SET_MODE, 0, NAN, NAN, NAN, 0, 0, 0, 0)
        c.mav.command_long_send(1, 1, CMD_REPOSITION, 0, math.inf, 1, 0, NAN, 1e9, -1e9, NAN)
        c.mav.set_position_target_local_ned_send(0, 1, 1, 1, 0, NAN, math.inf, -NAN, math.inf, 0, 0, 0, 0, 0,
                                                 math.inf, NAN)
        c.mav.set_position_target_local_ned_send(0, 1, 1, 77, 0, 1, 1, -1, 0, 0, 0, 0, 0, 0, 0, 0)
        c.mav.set_attitude_target_send(0, 1, 1, 0, [NAN, 0, 0, 0], 0, 0, 0, 2.0)
        c.mav.param_set_send(1, 1, b"\xff\xfe\x00garbage", NAN, 77)
        c.mav.mission_count_send(1, 1, 2, 0)
        c.mav.mission_item_int_send(1, 1, 0, 6, 16, 0, 1, math.inf, NAN, NAN, NAN, 2**31 - 1, -(2**31), NAN, 0)
        c.mav.command_int_send(1, 1, 77, CMD_REPOSITION, 0, 0, NAN, NAN, NAN, NAN, 2**31 - 1, 2**31 - 1, math.inf)
        c.mav.timesync_send(0, -1)
        # garbage from another socket does not steal the link: telemetry keeps coming to the client
        with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as other:
            for _ in range(50):
                other.sendto(os.urandom(rng.randint(1, 280)), addr)
        c.pump(2.0)
        assert sim.alive()
        c.wait("HEARTBEAT", lambda m: m.get_srcComponent() == 1, timeout_s=3, fresh=True)
        assert c.wait("HEARTBEAT", lambda m: m.get_srcComponent() == 1).base_mode & 128 == 0   # never armed
        p1 = c.latest("LOCAL_POSITION_NED")
        assert math.dist((p0.x, p0.y, p0.z), (p1.x, p1.y, p1.z)) < 0.05
        assert c.latest("EXTENDED_SYS_STATE").landed_state == 1
        # and it still works normally afterwards
        assert c.command(CMD_ARM, 1) == ACCEPTED
        assert c.command(CMD_ARM, 0) == ACCEPTED
        c.close()
    assert "Traceback" not in sim.stderr_text()


CRASH_WORLD = """
name: crash_test
origin: {lat_deg: 47.397742, lon_deg: 8.545594, alt_m: 488.0}
bounds_ned_m: {min: [-10, -10, -10], max: [10, 10, 0]}
objects:
  - {name: test_wall, type: box, center_ned_m: [3.0, 0, -2], size_m: [0.4, 6, 4], surface: true}
"""


def test_collision_announced_and_counted_and_range_finder_sees_the_wall(tmp_path):
    world = tmp_path / "crash.yaml"
    world.write_text(CRASH_WORLD)
    with start_sim(tmp_path, speed=3.0, world=world) as sim:
        c = MavClient(sim.api_port)
        # the forward range finder (orientation 0, body x = north here) sees the wall's near face at 2.8 m
        ds = c.latest("DISTANCE_SENSOR")
        assert ds.orientation == 0
        assert ds.current_distance / 100.0 == pytest.approx(2.8, abs=0.05)
        assert c.get_param("ASV_COLLISIONS") == 0 and c.get_param("ASV_TOUCHES") == 0
        assert c.get_param("MPC_XY_VEL_MAX") == pytest.approx(12.0)      # PX4's default: no profile limits it
        assert c.set_param("MIS_TAKEOFF_ALT", 1.5) == pytest.approx(1.5)
        assert c.command(CMD_ARM, 1) == ACCEPTED
        assert c.command(CMD_TAKEOFF, *[NAN] * 7) == ACCEPTED
        c.wait_mode("AUTO.LOITER", timeout_s=30)
        # fly into the wall at 1.5 m/s (inside the world bounds, so the geofence lets it)
        _stream(c, 8, type_mask=2503, x=NAN, y=NAN, z=NAN, vx=1.5)
        assert c.set_mode("OFFBOARD") == ACCEPTED
        end = time.monotonic() + 15
        while time.monotonic() < end and not any("Collision" in t for t in c.texts):
            _stream(c, 4, type_mask=2503, x=NAN, y=NAN, z=NAN, vx=1.5)
        assert any(t.startswith("Collision with test_wall") for t in c.texts)
        assert c.get_param("ASV_COLLISIONS") >= 1
        # the body touched the wall: a touch too (every body contact counts, whatever its speed)
        c.pump(1.0)
        assert any(t.startswith("Touch #1: body touched test_wall") for t in c.texts)
        assert c.get_param("ASV_TOUCHES") >= 1
        p = c.latest("LOCAL_POSITION_NED")
        assert p.x < 2.8                                                   # it did not pass through
        _stream(c, 20, x=0.0, y=0.0, z=-1.5)
        c.close()


def test_attitude_setpoints_over_the_wire(tmp_path):
    from asv_common.mathx import quat_from_euler
    with start_sim(tmp_path, speed=3.0) as sim:
        c = MavClient(sim.api_port)
        assert c.set_param("MIS_TAKEOFF_ALT", 2.0) == pytest.approx(2.0)
        assert c.command(CMD_ARM, 1) == ACCEPTED
        assert c.command(CMD_TAKEOFF, *[NAN] * 7) == ACCEPTED
        c.wait_mode("AUTO.LOITER", timeout_s=30)
        q = quat_from_euler(math.radians(8.0), 0.0, 0.0)

        def att(n, thrust=0.45):
            for _ in range(n):
                c.mav.set_attitude_target_send(0, 1, 1, 0b00000111, list(q), 0, 0, 0, thrust)   # rates ignored
                c.pump()
                time.sleep(0.05)
        att(6)
        assert c.set_mode("OFFBOARD") == ACCEPTED
        att(16)
        a = c.latest("ATTITUDE")
        assert math.degrees(a.roll) == pytest.approx(8.0, abs=2.0)
        assert abs(math.degrees(a.pitch)) < 2.0
        p = c.latest("LOCAL_POSITION_NED")
        assert p.vy > 0.05                                                # rolled right: drifting east
        # back to position control before it goes far
        _stream(c, 6, x=p.x, y=p.y + 0.5, z=-2.0)
        assert c.set_mode("AUTO.LOITER") == ACCEPTED
        c.close()


def test_signing_refuses_unsigned_commands(tmp_path):
    key = bytes(range(32))
    keyfile = tmp_path / "sim.key"
    keyfile.write_text(key.hex() + "\n")
    with start_sim(tmp_path, speed=2.0, extra_args=["--signing-key", str(keyfile)]) as sim:
        signed = MavClient(sim.api_port, signing_key=key)
        hb = signed.wait("HEARTBEAT", lambda m: m.get_srcComponent() == 1)
        assert hb.get_signed()                                         # the vehicle signs what it sends
        # an unsigned client hears nothing it can trust and is not obeyed
        plain = MavClient(sim.gcs_port, wait_heartbeat_s=0)
        plain.wait("HEARTBEAT", lambda m: m.get_srcComponent() == 1)   # pymavlink reads signed packets too
        plain.mav.command_long_send(1, 1, CMD_ARM, 0, 1, 0, 0, 0, 0, 0, 0)
        with pytest.raises(AssertionError):
            plain.wait("COMMAND_ACK", timeout_s=2.0)
        assert not signed.armed()
        wrong = MavClient(sim.gcs_port, wait_heartbeat_s=0, signing_key=bytes(32))
        pkt = wrong.mav.command_long_encode(1, 1, CMD_ARM, 0, 1, 0, 0, 0, 0, 0, 0).pack(wrong.mav)
        assert pkt[2] & 0x01                                           # it is signed, with the wrong key
        wrong.conn.port.sendto(pkt, ("127.0.0.1", sim.gcs_local_port))
        time.sleep(1.0)
        assert not signed.armed()
        # the key holder is obeyed
        assert signed.command(CMD_ARM, 1) == ACCEPTED
        assert signed.command(CMD_ARM, 0) == ACCEPTED
        for c in (signed, plain, wrong):
            c.close()
    with pytest.raises(LaunchError, match="signing key"):
        bad = tmp_path / "bad.key"
        bad.write_text("abc")
        start_sim(tmp_path / "b", extra_args=["--signing-key", str(bad)])


def test_gcs_joystick_manual_control_in_posctl(tmp_path):
    """QGroundControl's virtual joystick sends MANUAL_CONTROL on the GCS link; PX4 flies POSCTL with it."""
    with start_sim(tmp_path, speed=5.0) as sim:
        g = MavClient(sim.gcs_port)
        assert g.set_mode("POSCTL") == ACCEPTED
        assert g.command(CMD_ARM, 1) == ACCEPTED

        def sticks(seconds, x=0, y=0, z=500, r=0):
            end = time.monotonic() + seconds
            while time.monotonic() < end:
                g.mav.manual_control_send(1, x, y, z, r, 0)
                g.pump()
                time.sleep(0.05)
        sticks(1.0, z=750)                                    # throttle up: take off (full: MPC_Z_VEL_MAX_UP 3 m/s)
        assert g.latest("LOCAL_POSITION_NED").z < -0.5
        assert g.mode() == "POSCTL" and g.armed()
        sticks(1.5, x=200)                                    # forward at ~1 m/s (full stick: MPC_VEL_MANUAL 10)
        p = g.latest("LOCAL_POSITION_NED")
        assert p.vx > 0.2 and p.x > 0.3
        sticks(1.2)                                           # centred: brakes, holds
        p0 = g.latest("LOCAL_POSITION_NED")
        sticks(1.0)
        p1 = g.latest("LOCAL_POSITION_NED")
        assert math.dist((p0.x, p0.y, p0.z), (p1.x, p1.y, p1.z)) < 0.15
        g.close()
