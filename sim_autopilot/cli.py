"""``asv sim``: the simulated PX4 vehicle as its own process.

    asv sim [--api-port 14540] [--gcs-port 14550] [--speed 1] [--world configs/worlds/plant.yaml]
            [--config configs/sim.yaml] [--state-dir DIR | --params-file FILE]
            [--zenoh-listen tcp/127.0.0.1:7447] [--zenoh-connect ENDPOINT] [--vehicle-id asv1]
            [--camera | --no-camera] [--vehicle jsbsim|kinematic] [--duration SIM_S] [--seed N]
            [--signing-key FILE] [--sim-time-streams] [--list-params] [--faults FILE]

Consumes: the sim config (configs/sim.yaml), the world, controller profiles and vehicle config it
names, and the persisted parameter file.  Produces: MAVLink 2 on UDP (API link → 127.0.0.1:api_port,
GCS link → 127.0.0.1:gcs_port, sysid 1 compid 1, like PX4 SITL), stereo frames on zenoh when the camera
is on, logs on stderr.  Prints ``asv sim: ready ...`` on stderr once the links are up (tests wait for
it).  SIGINT / SIGTERM end it cleanly (exit 0).  Bad arguments or files: exit 2 with one line naming the
file and the field.
"""

from __future__ import annotations

import argparse
import json
import logging
import math
import os
import signal
import sys
from dataclasses import dataclass, replace
from pathlib import Path

from asv_common.resources import config_path
from asv_common.yamlio import ConfigError, Fields, load_yaml



@dataclass(frozen=True, slots=True)
class SimConfig:
    """configs/sim.yaml (see the comments there for units and meaning)."""

    world: Path
    profiles: Path
    vehicle_config: Path
    control_rate_hz: float = 50.0
    max_lag_s: float = 1.0
    start_pos_ned_m: tuple[float, float, float] = (0.0, 0.0, 0.0)
    start_yaw_rad: float = 0.0
    range_max_m: float = 20.0
    camera_enabled: bool = True
    camera_rate_hz: float = 10.0
    camera_width_px: int = 640
    camera_height_px: int = 480
    camera_hfov_deg: float = 80.0
    camera_baseline_m: float = 0.12


def load_sim_config(path: str | Path) -> SimConfig:
    path = Path(path)
    data = load_yaml(path)
    src = str(path)
    f = Fields(data if data is not None else {}, src)
    base = path.parent

    def rel(key: str, default: str) -> Path:
        v = f.str(key, default)
        p = Path(v)
        return p if p.is_absolute() else (base / p)

    world = rel("world", "worlds/plant.yaml")
    profiles = rel("profiles", "profiles.yaml")
    vehicle = rel("vehicle_config", "vehicle.yaml")
    rate = f.float("control_rate_hz", 50.0, min=10.0, max=500.0)
    lag = f.float("max_lag_s", 1.0, min=0.05, max=60.0)
    s = f.sub("start", {})
    pos = s.vec("pos_ned_m", 3, (0.0, 0.0, 0.0))
    yaw = s.float("yaw_rad", 0.0, min=-math.pi, max=math.pi)
    s.done()
    r = f.sub("range_finder", {})
    rmax = r.float("max_m", 20.0, min=0.5, max=600.0)
    r.done()
    c = f.sub("camera", {})
    cam = dict(camera_enabled=c.bool("enabled", True), camera_rate_hz=c.float("rate_hz", 10.0, min=0.1, max=100.0),
               camera_width_px=c.int("width_px", 640, min=16, max=4096),
               camera_height_px=c.int("height_px", 480, min=16, max=4096),
               camera_hfov_deg=c.float("hfov_deg", 80.0, min=10.0, max=170.0),
               camera_baseline_m=c.float("baseline_m", 0.12, min=0.001, exclusive_min=True))
    c.done()
    f.done()
    return SimConfig(world, profiles, vehicle, rate, lag, tuple(pos), yaw, rmax, **cam)


def _port(text: str) -> int:
    try:
        v = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"not a port number: {text!r}") from None
    if not 1 <= v <= 65535:
        raise argparse.ArgumentTypeError(f"port {v} outside 1..65535")
    return v


def _bind_port(text: str) -> int:
    v = _port(text) if text != "0" else 0
    return v


def _speed(text: str) -> float:
    try:
        v = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"not a number: {text!r}") from None
    if not math.isfinite(v) or not 0.01 <= v <= 1000:
        raise argparse.ArgumentTypeError(f"speed {text} outside 0.01..1000")
    return v


def _positive(text: str) -> float:
    v = _speed(text) if text else 0
    return v


def _endpoint(text: str) -> str:
    if "/" not in text or not text.split("/", 1)[1]:
        raise argparse.ArgumentTypeError(f"zenoh endpoint must look like tcp/127.0.0.1:7447, got {text!r}")
    return text


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="asv sim", description="the simulated PX4 vehicle (MAVLink 2 over UDP)")
    p.add_argument("--api-port", type=_port, default=14540, help="API link remote port on 127.0.0.1 (PX4: 14540)")
    p.add_argument("--gcs-port", type=_port, default=14550, help="GCS link remote port on 127.0.0.1 (PX4: 14550)")
    p.add_argument("--api-local-port", type=_bind_port, default=0, help="local port of the API link (0: any)")
    p.add_argument("--gcs-local-port", type=_bind_port, default=0, help="local port of the GCS link (0: any)")
    p.add_argument("--remote-host", default="127.0.0.1", help="host the links send to before a client speaks")
    p.add_argument("--speed", type=_speed, default=1.0, help="simulation speed, x real time (default 1)")
    p.add_argument("--config", default=None, help="sim config file (default: the shipped configs/sim.yaml)")
    p.add_argument("--world", default=None, help="world file (default: the config's, configs/worlds/plant.yaml)")
    p.add_argument("--state-dir", default=None,
                   help="where parameters persist (default: $XDG_STATE_HOME/asv/sim or ~/.local/state/asv/sim)")
    p.add_argument("--params-file", default=None, help="parameter file (default: <state dir>/params.json)")
    p.add_argument("--zenoh-listen", type=_endpoint, action="append", default=[], help="zenoh endpoint to listen on")
    p.add_argument("--zenoh-connect", type=_endpoint, action="append", default=[],
                   help="zenoh endpoint to connect to (default, when neither --zenoh-listen nor --zenoh-connect is "
                        f"given: {DEFAULT_ZENOH_CONNECT}, where asv companion listens by default: the camera's "
                        "frames reach the companion as a camera driver's on the vehicle would)")
    p.add_argument("--vehicle-id", default="asv1", help="zenoh key chunk of this vehicle (asv/<id>/...)")
    cam = p.add_mutually_exclusive_group()
    cam.add_argument("--camera", dest="camera", action="store_true", default=None, help="publish stereo frames")
    cam.add_argument("--no-camera", dest="camera", action="store_false", help="no stereo camera")
    fs = p.add_mutually_exclusive_group()
    fs.add_argument("--force-sensor", dest="force_sensor", action="store_true", default=None,
                    help="publish the probe's force/torque readings on asv/<id>/sensors/wrench (default: "
                         "whenever a zenoh session is open)")
    fs.add_argument("--no-force-sensor", dest="force_sensor", action="store_false", help="no force sensor")
    p.add_argument("--camera-rate", type=_speed, default=None, help="camera frames per sim second")
    p.add_argument("--vehicle", choices=("jsbsim", "kinematic"), default="jsbsim",
                   help="jsbsim: the JSBSim vehicle (default); kinematic: a fast stand-in for protocol work")
    p.add_argument("--duration", type=_speed, default=None, help="stop after this many simulated seconds")
    p.add_argument("--signing-key", default=None,
                   help="MAVLink 2 signing key file (64 hex digits or 32 raw bytes): sign everything, "
                        "drop unsigned packets")
    p.add_argument("--seed", type=int, default=0, help="seed of wind gusts and sensor noise")
    p.add_argument("--log-level", default="INFO", choices=("DEBUG", "INFO", "WARNING", "ERROR"))
    p.add_argument("--sim-time-streams", action="store_true",
                   help="stream rates in simulation time (x speed, capped at 100 Hz wall per stream), as PX4 SITL "
                        "under a speed factor; default: the rates in wall time, whatever the speed")
    p.add_argument("--param", action="append", default=[], metavar="NAME=VALUE",
                   help="set a parameter at start, as PX4 SITL's start-up script does (repeatable)")
    p.add_argument("--faults", default=None, metavar="FILE",
                   help="fault script (YAML: faults: [{at_s: 20, fault: gps_loss, duration_s: 10}, ...]; "
                        "sim_autopilot/faults.py, docs/faults.md); faults can also be injected live with "
                        "MAV_CMD_INJECT_FAILURE once SYS_FAILURE_EN is 1, as on PX4")
    p.add_argument("--list-params", action="store_true",
                   help="print the parameters (name, type, value, range, unit, meaning) and exit")
    return p


class _Stop:
    def __init__(self):
        self.flag = False
        self.signum = 0

    def __call__(self) -> bool:
        return self.flag

    def handler(self, signum, _frame) -> None:
        self.flag = True
        self.signum = signum


def _default_state_dir() -> Path:
    base = os.environ.get("XDG_STATE_HOME") or str(Path.home() / ".local" / "state")
    return Path(base) / "asv" / "sim"


DEFAULT_ZENOH_CONNECT = "tcp/127.0.0.1:7447"


def _open_zenoh(listen: list[str], connect: list[str]):
    import zenoh
    c = zenoh.Config()
    c.insert_json5("mode", json.dumps("peer"))
    c.insert_json5("scouting/multicast/enabled", "false")
    if listen:
        c.insert_json5("listen/endpoints", json.dumps(listen))
    if connect:
        c.insert_json5("connect/endpoints", json.dumps(connect))
    return zenoh.open(c)


def main(argv: list[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    logging.basicConfig(stream=sys.stderr, level=getattr(logging, args.log_level),
                        format="%(asctime)s asv sim %(levelname)s %(message)s")
    log = logging.getLogger("asv.sim")
    stop = _Stop()
    import faulthandler
    faulthandler.register(signal.SIGUSR1, file=sys.stderr)   # `kill -USR1 <pid>`: where is it stuck?
    signal.signal(signal.SIGTERM, stop.handler)
    signal.signal(signal.SIGINT, stop.handler)
    try:
        return _run(args, log, stop)
    except ConfigError as exc:
        print(f"asv sim: error: {exc}", file=sys.stderr)
        return 2
    except _StartError as exc:
        print(f"asv sim: error: {exc}", file=sys.stderr)
        return 2


class _StartError(Exception):
    pass


def _run(args, log: logging.Logger, stop: _Stop) -> int:
    from asv_common.world import load_world
    from sim_autopilot.mav_commander import Commander
    from sim_autopilot.mavlink_server import Link, MavlinkServer, ServerHooks
    from sim_autopilot.mav_telemetry import NORMAL_RATES_HZ, ONBOARD_RATES_HZ
    from asv_common.profiles import UnknownProfileError, load_profiles, px4_params
    from sim_autopilot.params import (BASE_PARAMS, EST_PARAMS, GAIN_PARAMS, LIMIT_PARAMS, NO_PROFILE, PROFILE_PARAM,
                                      ParamError, ParamStore, limits_profile, position_gains)
    from sim_autopilot.runner import Runner
    import time

    if args.config is None:
        args.config = str(config_path("sim.yaml"))
    cfg = load_sim_config(args.config)
    fault_script = ()
    if args.faults:
        from sim_autopilot.faults import load_fault_script
        fault_script = load_fault_script(args.faults)
    world = load_world(args.world if args.world else cfg.world)
    table = load_profiles(cfg.profiles)

    # parameters: PX4's defaults (sim_autopilot.params), then the persisted values; no profile is imposed
    defs = list(BASE_PARAMS)
    params_path = Path(args.params_file) if args.params_file else \
        (Path(args.state_dir) if args.state_dir else _default_state_dir()) / "params.json"
    try:
        params = ParamStore(defs, path=params_path)
    except ParamError as exc:
        raise _StartError(str(exc)) from None
    for w in params.load_warnings:
        log.warning("%s", w)
    for item in args.param:
        name, sep, text = item.partition("=")
        name = name.strip()
        try:
            value = float(text)
        except ValueError:
            raise _StartError(f"--param {item[:60]!r}: expected NAME=NUMBER") from None
        if not sep or name not in params:
            raise _StartError(f"--param {item[:60]!r}: no parameter named {name[:20]!r}")
        try:
            params.set(name, value)
        except ParamError as exc:
            raise _StartError(f"--param {name}: {exc}") from None
    if args.list_params:
        for name in params.names():
            d = params.definition(name)
            v = params.get(name)
            vs = str(int(v)) if d.type == "INT32" else f"{v:g}"
            print(f"{name:<18} {d.type:<6} {vs:>10}  [{d.min:g}, {d.max:g}] {d.unit:<8} "
                  f"{'(read-only) ' if d.readonly else ''}{d.description}")
        return 0

    # the vehicle's limits: its MPC_* parameters (PX4's defaults unless written, here or persisted)
    if params.get_int(PROFILE_PARAM) != NO_PROFILE:
        try:
            table.by_index(params.get_int(PROFILE_PARAM))
        except UnknownProfileError:
            log.warning("%s %d names no profile; none applied", PROFILE_PARAM, params.get_int(PROFILE_PARAM))
            params.set_internal(PROFILE_PARAM, NO_PROFILE)
    vehicle = _make_vehicle(args, cfg, world, limits_profile(params), log)
    if hasattr(vehicle, "set_gains"):
        vehicle.set_gains(position_gains(params, vehicle.pos_ctl.g))
        vehicle.set_estimator_noise(params.get("ASV_EST_NOISE"), params.get("ASV_EST_TAU"))

    def on_param_set(name: str, value: float) -> str | None:
        if name == PROFILE_PARAM:
            # the simulator's optional extra: a profile index writes that profile's MPC_* values
            if int(value) == NO_PROFILE:
                return None
            try:
                prof = table.by_index(int(value))
            except UnknownProfileError as exc:
                return str(exc)[:40]
            for k, v in px4_params(prof).items():
                if k in params:
                    params.set_internal(k, float(v))
            params.set_internal(PROFILE_PARAM, float(value))
            params.save()
            vehicle.set_profile(limits_profile(params))
            log.info("controller profile %s (%d) written to MPC_*", prof.name, prof.index)
            return None
        if name in EST_PARAMS and hasattr(vehicle, "set_estimator_noise"):
            vals = {n: params.get(n) for n in EST_PARAMS}
            vals[name] = value
            vehicle.set_estimator_noise(vals["ASV_EST_NOISE"], vals["ASV_EST_TAU"])
            return None
        if name in GAIN_PARAMS and hasattr(vehicle, "set_gains"):
            old = params.get(name)
            params.set_internal(name, value)
            vehicle.set_gains(position_gains(params, vehicle.pos_ctl.g))
            params.set_internal(name, old)      # ParamProtocol stores it once this returns
            return None
        if name in LIMIT_PARAMS:
            if not params.in_range(name, value):
                # PX4 stores it too; the vehicle flies the value clamped into PX4's range
                d = params.definition(name)
                log.warning("%s = %g is outside PX4's range [%g, %g]: stored (as PX4 does), flown clamped",
                            name, value, d.min, d.max)
            old = params.get(name)
            params.set_internal(name, value)
            try:
                vehicle.set_profile(limits_profile(params))
            except ValueError as exc:
                params.set_internal(name, old)
                return str(exc)[:40]
        return None

    key = _load_key(args.signing_key) if args.signing_key else None
    range_fn = _range_function(world, cfg.range_max_m)
    now = time.monotonic()
    stream_speed = args.speed if args.sim_time_streams else 1.0
    try:
        links = [Link("api", args.api_port, ONBOARD_RATES_HZ, now, bind_port=args.api_local_port,
                      remote_host=args.remote_host, signing_key=key, link_id=0, speed=stream_speed),
                 Link("gcs", args.gcs_port, NORMAL_RATES_HZ, now, bind_port=args.gcs_local_port,
                      remote_host=args.remote_host, signing_key=key, link_id=1, speed=stream_speed)]
    except OSError as exc:
        raise _StartError(f"cannot open MAVLink links: {exc.strerror}") from None
    commander = Commander(params, world, rate_hz=cfg.control_rate_hz)
    commander.home_ned_m = tuple(cfg.start_pos_ned_m)
    if fault_script:
        from sim_autopilot.faults import FaultInjector
        commander.faults = FaultInjector(list(fault_script))
        if not hasattr(vehicle, "apply_faults") and any(f.fault in ("battery_sag", "battery_low", "weak_motor", "gust")
                                                        for f in fault_script):
            log.warning("the %s vehicle does not simulate battery, motor or gust faults: only gps_loss and "
                        "telemetry_stale act", args.vehicle)
        log.info("fault script %s: %s", args.faults, "; ".join(f"{f.describe()} at {f.at_s:g} s" for f in fault_script))
    server = MavlinkServer(world, params, commander, links, hooks=ServerHooks(on_param_set, range_fn), log=log)

    publisher, zsession = None, None
    camera_on = cfg.camera_enabled if args.camera is None else args.camera
    if camera_on or args.zenoh_listen or args.zenoh_connect:
        if camera_on:
            publisher, zsession = _make_camera(args, cfg, world, log)
    camera_pub = publisher is not None
    # the probe's force/torque sensor: published whenever there is a zenoh session (camera on, or a
    # --zenoh-listen / --zenoh-connect endpoint), unless --no-force-sensor
    force_on = args.force_sensor if args.force_sensor is not None else (camera_on or bool(
        args.zenoh_listen or args.zenoh_connect))
    if force_on and hasattr(vehicle, "take_wrench_samples"):
        from sim_autopilot.wrench_pub import Publishers, WrenchPublisher
        if zsession is None:
            connect = args.zenoh_connect or ([] if args.zenoh_listen else [DEFAULT_ZENOH_CONNECT])
            try:
                zsession = _open_zenoh(args.zenoh_listen, connect)
            except Exception as exc:  # noqa: BLE001 - zenoh raises its own error types
                raise _StartError(f"cannot open zenoh session for the force sensor: {exc}") from None
        wpub = WrenchPublisher(zsession, args.vehicle_id, vehicle)
        log.info("force/torque sensor at %.0f Hz on %s", vehicle.config.force_sensor.rate_hz, wpub.key)
        publisher = Publishers(publisher, wpub)
    runner = Runner(vehicle, server, speed=args.speed, control_rate_hz=cfg.control_rate_hz, publisher=publisher,
                    max_lag_s=cfg.max_lag_s, duration_s=args.duration, log=log)

    def ready():
        print(f"asv sim: ready api->127.0.0.1:{args.api_port} (local {links[0].local_port}) "
              f"gcs->127.0.0.1:{args.gcs_port} (local {links[1].local_port}) speed {args.speed:g} "
              f"world {world.name} vehicle {args.vehicle} camera {'on' if camera_pub else 'off'} "
              f"params {params_path}", file=sys.stderr, flush=True)

    try:
        stats = runner.run(stop, on_ready=ready)
    finally:
        if publisher is not None:
            try:
                publisher.close()
            except Exception as exc:  # noqa: BLE001
                log.warning("camera publisher close: %r", exc)
        if zsession is not None:
            try:
                zsession.close()
            except Exception as exc:  # noqa: BLE001
                log.warning("zenoh close: %r", exc)
        server.close()
    log.info("stopped%s: %.1f s simulated in %.1f s (real-time factor %.2f, %.1f s dropped), collisions %d, "
             "touches %d", f" by signal {stop.signum}" if stop.signum else "", stats.sim_s, stats.wall_s, stats.rtf,
             stats.dropped_sim_s, vehicle.state.collisions, vehicle.state.touches)
    # every link's traffic, one line each (asv bench fuzz reads these: packets in, messages, bad, sent)
    for lk in links:
        st = lk.stats
        log.info("link %s: rx_packets=%d rx_messages=%d rx_bad=%d tx_messages=%d tx_errors=%d", lk.name,
                 st.rx_packets, st.rx_messages, st.rx_bad, st.tx_messages, st.tx_errors)
    return 0


def _load_key(path: str) -> bytes:
    """A signing key file: 64 hex digits (whitespace ignored) or exactly 32 raw bytes."""
    try:
        raw = Path(path).read_bytes()
    except OSError as exc:
        raise _StartError(f"{path}: cannot read signing key: {exc.strerror}") from None
    if len(raw) == 32:
        return raw
    try:
        key = bytes.fromhex(raw.decode("ascii").strip())
    except (UnicodeDecodeError, ValueError):
        key = b""
    if len(key) != 32:
        raise _StartError(f"{path}: signing key must be 64 hex digits or 32 raw bytes")
    return key


def _make_vehicle(args, cfg: SimConfig, world, profile, log):
    if args.vehicle == "kinematic":
        from sim_autopilot.mav_standin import KinematicVehicle
        v = KinematicVehicle(world, profile, seed=args.seed)
        v.reset(cfg.start_pos_ned_m, cfg.start_yaw_rad)
        return v
    from sim_autopilot.vehicle import SimVehicle, load_vehicle_config
    vcfg = load_vehicle_config(cfg.vehicle_config)
    return SimVehicle(world, profile, seed=args.seed, config=vcfg, start_pos_ned_m=cfg.start_pos_ned_m,
                      start_yaw_rad=cfg.start_yaw_rad)


def _range_function(world, max_m: float):
    try:
        from sim_autopilot.camera import forward_range_m
    except ImportError:
        forward_range_m = None
    if forward_range_m is not None:
        return lambda st: forward_range_m(world, st, max_m)
    import numpy as np
    from asv_common.mathx import quat_to_rotmat

    def march(st):
        p = np.asarray(st.pos_ned_m, float)
        fwd = quat_to_rotmat(st.q_wxyz)[:, 0]
        t = 0.0
        while t < max_m:
            d = float(world.signed_distance_m(p + fwd * t)[0])
            if d < 0.01:
                return t
            t += max(d, 0.01)
        return None
    return march


def _make_camera(args, cfg: SimConfig, world, log):
    try:
        from sim_autopilot.camera import CameraConfig, StereoCamera
        from sim_autopilot.sensor_pub import SensorPublisher
    except ImportError as exc:
        log.warning("camera unavailable (%s); running without it", exc)
        return None, None
    cc = replace(CameraConfig(), rate_hz=args.camera_rate or cfg.camera_rate_hz, width_px=cfg.camera_width_px,
                 height_px=cfg.camera_height_px, hfov_deg=cfg.camera_hfov_deg, baseline_m=cfg.camera_baseline_m,
                 seed=args.seed)
    try:
        cc.validate()
    except ValueError as exc:
        raise _StartError(f"{args.config}: {exc}") from None
    connect = args.zenoh_connect or ([] if args.zenoh_listen else [DEFAULT_ZENOH_CONNECT])
    try:
        zs = _open_zenoh(args.zenoh_listen, connect)
    except Exception as exc:  # noqa: BLE001 - zenoh raises its own error types
        raise _StartError(f"cannot open zenoh session (listen {args.zenoh_listen}, connect {args.zenoh_connect}): "
                          f"{exc}") from None
    try:
        pub = SensorPublisher(zs, args.vehicle_id, StereoCamera(world, cc), cc.rate_hz)
    except ValueError as exc:
        zs.close()
        raise _StartError(f"--vehicle-id: {exc}") from None
    log.info("stereo camera %dx%d at %.1f Hz on asv/%s/sensors/stereo", cc.width_px, cc.height_px, cc.rate_hz,
             args.vehicle_id)
    return pub, zs
