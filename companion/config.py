"""The companion's configuration: one validated schema per section, composed at the root.

Consumes: a YAML file (``configs/companion.yaml``) read through ``asv_common.yamlio`` so every error names
``file:line: field: problem``.  Produces: ``CompanionConfig`` whose sections are frozen dataclasses:
``config.bridge``, ``config.zenoh``, ``config.telemetry``, ``config.operator``, ``config.shutdown``, ...

Every field is declared with ``setting(default, unit=..., min=..., max=..., doc=...)``; the generic
loader reads floats, ints, bools, strings (with ``choices``), fixed-length float tuples and nested
section dataclasses, checks bounds, and refuses unknown keys.  A section class may instead define
``from_fields(cls, fields: Fields)`` for anything the generic loader does not cover.

Adding a section is one line in ``SECTIONS`` below: ``"name": "package.module:ClassName"`` (imported
lazily, so a section's module is loaded only by the companion).  A missing section in the file means
its defaults.  PX4's parameter YAML (default/unit/min/max/description) is the model.
"""

from __future__ import annotations

import dataclasses
import importlib
import typing
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from asv_common.yamlio import ConfigError, Fields, load_yaml, load_yaml_text


def setting(default: Any, *, unit: str = "", min: float | None = None, max: float | None = None,
            doc: str = "", choices: tuple[str, ...] | None = None, exclusive_min: bool = False):
    """A config field with its unit, bounds and description (used by the loader and ``describe()``)."""
    meta = {"unit": unit, "min": min, "max": max, "doc": doc, "choices": choices, "exclusive_min": exclusive_min}
    if isinstance(default, (list, dict, set)):
        raise TypeError("use a tuple for sequence defaults")
    return field(default=default, metadata=meta)


class SettingError(ValueError):
    """A section's cross-field check failed (raised in ``__post_init__``): names the field to blame."""

    def __init__(self, field_name: str, message: str):
        super().__init__(message)
        self.field_name = field_name


# ---------------------------------------------------------------------------------------------- sections


@dataclass(frozen=True, slots=True)
class SigningSettings:
    enabled: bool = setting(False, doc="sign MAVLink 2 traffic and refuse unsigned packets (except the whitelist)")
    key_file: str = setting("", doc="file with the 32-byte key as 64 hex digits (relative to the config file)")
    timestamp_file: str = setting("signing_timestamp", doc="where the signing timestamp persists "
                                  "(relative to the state dir); keeps timestamps monotonic across restarts")
    link_id: int = setting(0, min=0, max=255, doc="MAVLink signing link id of our outgoing packets")
    unsigned_whitelist: tuple[str, ...] = setting(("RADIO_STATUS",), doc="message names accepted unsigned")


@dataclass(frozen=True, slots=True)
class BridgeSettings:
    """The MAVLink side (mavlink_bridge.System)."""

    autopilot_url: str = setting("udpin://:14540", doc="link to the autopilot (udpin/udpout/tcpout/serial URL)")
    gcs_forward_url: str = setting("", doc="optional link to forward autopilot traffic to (e.g. udpout://127.0.0.1:14551)")
    allowed_peers: tuple[str, ...] = setting((), doc="udpin autopilot link: addresses (HOST:PORT, e.g. a GCS) that may "
                                             "talk and are answered besides the autopilot; everyone else is counted "
                                             "and ignored")
    autopilot_sysid: int = setting(0, min=0, max=255, doc="the autopilot's MAVLink system id (0: the first "
                                   "autopilot heartbeat's)")
    sysid: int = setting(245, min=1, max=255, doc="our MAVLink system id")
    compid: int = setting(191, min=1, max=255, doc="our component id (191 = onboard computer)")
    connect_timeout_s: float = setting(30.0, unit="s", min=0.1, doc="wait this long for the autopilot heartbeat")
    link_timeout_s: float = setting(3.0, unit="s", min=0.2, doc="no heartbeat for this long = link lost (wall time)")
    setpoint_rate_hz: float = setting(50.0, unit="Hz", min=2.0, max=500.0,
                                      doc="offboard setpoint rate, in vehicle time")
    deadman_s: float = setting(0.5, unit="s", min=0.02, max=10.0,
                               doc="stop streaming when the producer has not fed a setpoint for this long")
    deadman_min_wall_s: float = setting(0.25, unit="s", min=0.0, max=10.0,
                                        doc="the dead-man also waits this much wall time (matters at --speed > 1)")
    setpoint_thread: bool = setting(False, doc="stream setpoints from a dedicated thread instead of an asyncio "
                                    "task (see asv bench bridge)")
    command_timeout_s: float = setting(0.5, unit="s", min=0.05, max=10.0, doc="wait per command attempt (wall)")
    command_retries: int = setting(3, min=0, max=10, doc="re-sends of a command without an ACK")
    signing: SigningSettings = field(default_factory=SigningSettings, metadata={"doc": "MAVLink 2 signing"})


@dataclass(frozen=True, slots=True)
class ZenohSettings:
    mode: str = setting("peer", choices=("peer", "client", "router"), doc="zenoh session mode")
    listen: tuple[str, ...] = setting(("tcp/127.0.0.1:7447",),
                                      doc="endpoints to listen on (loopback by default: operators on this machine)")
    connect: tuple[str, ...] = setting((), doc="endpoints to connect to (routers or peers)")
    multicast_scouting: bool = setting(False, doc="multicast scouting (off: explicit endpoints only)")


@dataclass(frozen=True, slots=True)
class SecuritySettings:
    """Who may talk to the companion over zenoh (companion/security.py).  Without a users file, commands are
    accepted only from this machine (every endpoint loopback) as ``anonymous`` with ``anonymous_role``."""

    users_file: str = setting("", doc="zenoh user/password dictionary (user:password lines, mode 600): turns on "
                              "authentication; relative paths: to the config file's folder")
    roles_file: str = setting("", doc="YAML {users: {name: viewer|operator|admin|sensor}} (TLS: certificate CNs)")
    credentials_file: str = setting("", doc="the companion's own user:password toward routers (mode 600)")
    anonymous_role: str = setting("operator", choices=("none", "viewer", "operator", "admin"),
                                  doc="role of unauthenticated peers (only possible when every endpoint is loopback)")
    allow_plain_tcp: bool = setting(False, doc="allow authentication over plain tcp/ beyond loopback (a trusted "
                                    "network only: passwords travel in the clear)")
    tls_certificate: str = setting("", doc="TLS certificate (PEM) for tls/ endpoints")
    tls_private_key: str = setting("", doc="its private key (PEM, mode 600)")
    tls_root_ca_certificate: str = setting("", doc="the CA that signs the peers' certificates")
    tls_mtls: bool = setting(False, doc="mutual TLS: peers present certificates; their common names are the roles "
                             "file's names")
    max_payload_bytes: int = setting(262144, min=256, max=16 << 20, doc="largest command payload accepted (bytes)")
    max_json_depth: int = setting(32, min=2, max=256, doc="deepest JSON nesting accepted in a command")
    audit_excerpt_chars: int = setting(200, min=16, max=4096,
                                       doc="how much of a command's arguments the audit event keeps")


@dataclass(frozen=True, slots=True)
class TelemetrySettings:
    """Rates of ``asv/<id>/telemetry/<topic>`` (vehicle time; 0 = not published)."""

    pose_hz: float = setting(10.0, unit="Hz", min=0, max=100)
    velocity_hz: float = setting(10.0, unit="Hz", min=0, max=100)
    attitude_hz: float = setting(10.0, unit="Hz", min=0, max=100)
    battery_hz: float = setting(1.0, unit="Hz", min=0, max=20)
    mode_hz: float = setting(2.0, unit="Hz", min=0, max=20, doc="mode, armed, landed state (also on change)")
    link_hz: float = setting(1.0, unit="Hz", min=0, max=20)


@dataclass(frozen=True, slots=True)
class OperatorSettings:
    enabled: bool = setting(True, doc="offer the command queryables asv/<id>/cmd/<verb>")
    takeoff_alt_m: float = setting(2.5, unit="m", min=0.5, max=100, doc="takeoff altitude when none is given")
    max_goto_distance_m: float = setting(60.0, unit="m", min=0.1, doc="refuse a goto farther than this")
    min_goto_altitude_m: float = setting(0.5, unit="m", min=0.0, doc="refuse a goto below this height (z > -this)")
    max_goto_altitude_m: float = setting(50.0, unit="m", min=0.5, doc="refuse a goto above this height")

    def __post_init__(self) -> None:
        if self.min_goto_altitude_m >= self.max_goto_altitude_m:
            raise SettingError("min_goto_altitude_m", f"{self.min_goto_altitude_m:g} m must be below "
                               f"max_goto_altitude_m ({self.max_goto_altitude_m:g} m)")
        if not self.min_goto_altitude_m <= self.takeoff_alt_m <= self.max_goto_altitude_m:
            raise SettingError("takeoff_alt_m", f"{self.takeoff_alt_m:g} m must lie within min_goto_altitude_m "
                               f"and max_goto_altitude_m ({self.min_goto_altitude_m:g} .. "
                               f"{self.max_goto_altitude_m:g} m)")


@dataclass(frozen=True, slots=True)
class ShutdownSettings:
    action: str = setting("land", choices=("land", "hold", "none"),
                          doc="what the vehicle does when the companion stops while flying")
    timeout_s: float = setting(5.0, unit="s", min=0.1, max=60, doc="wall time allowed for the safe ending")


@dataclass(frozen=True, slots=True)
class WatchdogSettings:
    """The event-loop watchdog (companion/watchdog.py): a stuck loop halts the setpoint stream."""

    enabled: bool = setting(True, doc="watch the event loop from a thread")
    stall_s: float = setting(0.5, unit="s", min=0.05, max=10, doc="wall seconds without a heartbeat of the loop "
                             "before the setpoint stream is halted (PX4's offboard-loss failsafe then takes over)")
    beat_s: float = setting(0.05, unit="s", min=0.005, max=1, doc="heartbeat period of the loop (wall seconds)")
    report_period_s: float = setting(30.0, unit="s", min=1, max=3600,
                                     doc="a loop_health event (loop lag p50/p99/max) this often (wall seconds)")


@dataclass(frozen=True, slots=True)
class CompanionSettings:
    vehicle_id: str = setting("asv1", doc="name under asv/<vehicle_id>/... on zenoh")
    speed: float = setting(1.0, min=0.01, max=100, exclusive_min=True,
                           doc="vehicle time runs this many times wall time (match asv sim --speed)")
    run_dir: str = setting("runs", doc="parent folder of each run's folder (tlog, events.jsonl)")
    log_format: str = setting("json", choices=("json", "kv"), doc="structured log lines on stderr")


@dataclass(frozen=True, slots=True)
class WorldSettings:
    """The site: the prior map and the named surfaces and objects missions refer to."""

    file: str = setting("worlds/plant.yaml", doc="world file (relative: to the config file's folder, then to "
                        "the packaged configs); a mission's own world wins when --world is not given")


@dataclass(frozen=True, slots=True)
class ExecutiveSettings:
    """The BDI executive (companion/executive): plan library, deliberation timing, the motion executor."""

    plan_library: str = setting("plan_library.yaml", doc="plan library file (relative as world.file)")
    tick_s: float = setting(1.0, unit="s", min=0.05, max=60, doc="vehicle seconds between Tick events")
    belief_poll_s: float = setting(0.25, unit="s", min=0.01, max=10, doc="vehicle-state poll period")
    publish_period_s: float = setting(1.0, unit="s", min=0.05, max=60, doc="beliefs publication period")
    planner_timeout_s: float = setting(3.0, unit="s", min=0.05, max=60,
                                       doc="planning budget of one transit (a mission's constraints may change it)")
    max_replans: int = setting(3, min=0, max=50, doc="replans of one transit before it fails")
    approach_lead_m: float = setting(1.5, unit="m", min=0.0, max=20,
                                     doc="Approach: fly to this far behind the standoff point first")
    telemetry_timeout_s: float = setting(1.5, unit="s", min=0.2, max=60,
                                         doc="vehicle seconds without heartbeat, attitude or status before the "
                                             "telemetry counts as stale (belief telemetry_fresh)")
    battery_low_fraction: float = setting(0.2, min=0.0, max=1.0,
                                          doc="charge below which the battery is low (belief battery_low; the "
                                              "autopilot's own failsafe acts later, at BAT_CRIT_THR)")
    battery_low_cell_v: float = setting(3.5, unit="V", min=0.0, max=4.2,
                                        doc="cell voltage under load below which the battery is low (belief "
                                            "battery_low; the cell count is inferred from the highest pack voltage "
                                            "seen, 4.2 V a full cell; 0: voltage not used)")
    max_tracking_failures: int = setting(2, min=1, max=100,
                                         doc="primitives failed for tracking in a row before tracking_ok is false")
    on_mission_end: str = setting("stay", choices=("stay", "exit"),
                                  doc="after a mission ends: keep serving (stay) or stop the companion (exit; "
                                      "exit code 0 only if the mission succeeded)")


@dataclass(frozen=True, slots=True)
class ControlSettings:
    """The Control Manager: the controller table and how profiles map to operative modes."""

    profiles_file: str = setting("profiles.yaml", doc="controller profiles (the seed's Cont.1/2/3 table)")
    speed_margin: float = setting(0.7, min=0.5, max=1.0, doc="trajectory speed as a fraction of the "
                                  "profile's (headroom for the autopilot's own limiter)")
    airframe_max_jerk_m_s3: float = setting(10.0, unit="m/s^3", min=0.1, max=5000,
                                            doc="jerk the airframe's attitude loop can follow (caps the table's)")
    free_flight_profiles: tuple[str, ...] = setting(("transit", "cont1", "cont2", "cont3"),
                                                    doc="profiles allowed in free flight")
    approach_profiles: tuple[str, ...] = setting(("cont2", "cont3"), doc="profiles allowed in proximity")
    contact_profiles: tuple[str, ...] = setting(("cont3",), doc="profiles allowed in contact")
    autopilot_params: tuple[tuple[str, float], ...] = setting(
        (), doc="the vehicle's own autopilot settings written once at start and restored at exit, as a mapping "
                "NAME: value (e.g. position-loop gains tuned for this airframe; kept inside PX4's ranges)")
    restore_params: bool = setting(True, doc="put the autopilot's parameters back as they were when the companion "
                                   "exits")


@dataclass(frozen=True, slots=True)
class SupervisorSettings:
    """The Primitive Supervisor (companion/supervisor): e_max monitoring and timeouts (vehicle seconds)."""

    error_fail_factor: float = setting(2.0, min=1.0, max=20, doc="a primitive fails when the tracking error "
                                       "exceeds this times the profile's e_max ...")
    error_grace_s: float = setting(1.0, unit="s", min=0.02, max=30, doc="... for longer than this")
    settle_timeout_s: float = setting(10.0, unit="s", min=0.1, max=120,
                                      doc="after the reference stops: time to come within e_max")
    timeout_factor: float = setting(2.0, min=1.0, max=20, doc="timeout = factor x planned duration + settle")
    continue_radius_m: float = setting(1.0, unit="m", min=0.01, max=10,
                                       doc="continue from the last reference when the vehicle is this close")
    takeoff_timeout_s: float = setting(60.0, unit="s", min=1, max=600)
    land_timeout_s: float = setting(120.0, unit="s", min=1, max=1200)
    max_catch_up_cycles: int = setting(5, min=1, max=50, doc="a late cycle steps the reference this many at most")
    feed_acceleration: bool = setting(True, doc="send the reference's acceleration as feed-forward")
    learn_speed: bool = setting(True, doc="the Control Manager slows a profile whose controller misses e_max")


@dataclass(frozen=True, slots=True)
class MonitorSettings:
    """The path monitor (companion/monitor): Brake / Escape / Replan by time to collision."""

    period_s: float = setting(0.25, unit="s", min=0.01, max=5, doc="re-assessment period (also on map changes)")
    decision_latency_s: float = setting(0.1, unit="s", min=0.0, max=5,
                                        doc="detection-to-command latency added to the measured link latency")
    max_deviation_m: float = setting(2.0, unit="m", min=0.1, max=50, doc="off the path by more than this: replan")
    check_step_m: float = setting(0.1, unit="m", min=0.01, max=1, doc="sampling of the remaining path")


@dataclass(frozen=True, slots=True)
class TeleopSettings:
    """Assisted teleoperation (companion/teleop.py): velocity commands filtered against the map."""

    enabled: bool = setting(True, doc="accept teleop streams (asv/<id>/teleop[/@user]) from the holder of control")
    max_speed_m_s: float = setting(1.0, unit="m/s", min=0.05, max=10, doc="fastest commanded speed")
    deadman_s: float = setting(0.5, unit="s", min=0.05, max=10, doc="no command for this long: come to rest")
    min_clearance_m: float = setting(0.8, unit="m", min=0.1, max=20,
                                     doc="the vehicle's centre stops at least this far from obstacles and unseen "
                                         "space (body radius + margin)")


@dataclass(frozen=True, slots=True)
class MapperSettings:
    """The stereo voxel mapper in the loop (companion/mapping): frames from ``asv/<id>/<sensor_key>``."""

    enabled: bool = setting(True, doc="map from the stereo camera (off: fly on the prior map only)")
    sensor_key: str = setting("sensors/stereo", doc="zenoh key (under asv/<id>/) of the stereo frames")
    summary_period_s: float = setting(1.0, unit="s", min=0.05, max=60, doc="map summary publication period")


@dataclass(frozen=True, slots=True)
class FoxgloveSettings:
    """The Foxglove view (companion/foxglove_view.py): a live Foxglove WebSocket server (opt-in) and the run's
    MCAP recording, with the same channels.  The Foxglove WebSocket protocol has no authentication: a client is a
    viewer that cannot command anything (no client publishing, services or parameters are offered)."""

    enabled: bool = setting(False, doc="serve the live view on a Foxglove WebSocket (ws://host:port)")
    host: str = setting("127.0.0.1", doc="address to serve on (loopback: viewers on this machine only)")
    port: int = setting(8765, min=0, max=65535, doc="TCP port of the WebSocket server (0: any free port)")
    allow_unauthenticated_viewers: bool = setting(False, doc="serve a non-loopback host, or serve while zenoh "
                                                  "authentication is on: anyone who reaches the port watches, "
                                                  "unauthenticated (the protocol has no authentication)")
    record_mcap: bool = setting(True, doc="write run.mcap in the run folder (the same channels)")
    pose_hz: float = setting(10.0, unit="Hz", min=0.5, max=50, doc="vehicle pose and frame transforms")
    status_hz: float = setting(2.0, unit="Hz", min=0.1, max=20, doc="track, reference, battery, link, control, "
                               "the executive's and planner's news")
    image_hz: float = setting(1.0, unit="Hz", min=0.0, max=30, doc="left camera images, decimated (0: none)")
    jpeg_quality: int = setting(75, min=10, max=100, doc="JPEG quality of the camera images")
    map_period_s: float = setting(1.0, unit="s", min=0.1, max=60, doc="changed map regions sent this often")
    map_full_period_s: float = setting(60.0, unit="s", min=1.0, max=3600,
                                       doc="the whole map is sent again this often (late viewers, seeking)")
    map_block_cells: int = setting(20, min=4, max=64, doc="map cells per block edge (a block is one entity)")
    track_chunk: int = setting(100, min=2, max=10000, doc="flown-track points per line entity")
    reference_s: float = setting(10.0, unit="s", min=0.5, max=120,
                                 doc="the reference trajectory shown: the setpoints of the last this-many seconds")


@dataclass(frozen=True, slots=True)
class FleetSettings:
    """Deconfliction with the other vehicles on the zenoh network (companion/deconflict.py, companion/fleet.py):
    this vehicle's committed trajectory on ``asv/<id>/executive/trajectory``, the others' as time-varying
    obstacles; the vehicle whose id sorts first has the right of way, the other holds its mission."""

    deconflict: bool = setting(True, doc="publish the committed trajectory and hold for vehicles with the right "
                               "of way (alone on the network: one small message per period)")
    min_separation_m: float = setting(2.0, unit="m", min=0.3, max=100,
                                      doc="no two vehicles' centres closer than this")
    margin_m: float = setting(0.5, unit="m", min=0.0, max=20,
                              doc="added to min_separation_m in the predictions (tracking error, latency)")
    horizon_s: float = setting(20.0, unit="s", min=1.0, max=300, doc="how far ahead trajectories are published "
                               "and checked (vehicle time)")
    step_s: float = setting(0.25, unit="s", min=0.02, max=5, doc="sampling of the trajectories (vehicle time)")
    period_s: float = setting(0.5, unit="s", min=0.05, max=10, doc="publish and check this often (vehicle time)")
    slack_s: float = setting(1.5, unit="s", min=0.0, max=30, doc="timing uncertainty: positions are compared "
                             "this long before and after each instant (vehicle time)")
    stale_s: float = setting(3.0, unit="s", min=0.2, max=60, doc="forget another vehicle's trajectory not renewed "
                             "for this long (wall time)")
    clear_checks: int = setting(3, min=1, max=100, doc="checks in a row without conflict before a hold is lifted")


# name -> class or "module:Class".  Add a section: one line here.
SECTIONS: dict[str, Any] = {
    "companion": CompanionSettings,
    "bridge": BridgeSettings,
    "zenoh": ZenohSettings,
    "security": SecuritySettings,
    "telemetry": TelemetrySettings,
    "operator": OperatorSettings,
    "shutdown": ShutdownSettings,
    "watchdog": WatchdogSettings,
    "world": WorldSettings,
    "executive": ExecutiveSettings,
    "control": ControlSettings,
    "supervisor": SupervisorSettings,
    "monitor": MonitorSettings,
    "teleop": TeleopSettings,
    "mapping": MapperSettings,
    "foxglove": FoxgloveSettings,
    "fleet": FleetSettings,
    "mapper": "companion.config:MapperSection",
    "planner": "companion.config:PlannerSection",
}


class MapperSection:
    """The ``mapper:`` section: ``mapper.config.MapperConfig`` with the mapper's own validation."""

    schema = "mapper.config:MapperConfig"

    @staticmethod
    def load(f: Fields) -> Any:
        from mapper.config import parse_mapper_config
        return parse_mapper_config(f.data, f.source)

    @staticmethod
    def default() -> Any:
        from mapper.config import MapperConfig
        return MapperConfig()


class PlannerSection:
    """The ``planner:`` section: ``planner.config.PlannerConfig`` (the seed's cost weights, constraints,
    search and replanning settings), validated by the planner; errors name the line of the field."""

    schema = "planner.config:PlannerConfig"

    @staticmethod
    def load(f: Fields) -> Any:
        from planner.config import PlannerConfigError, config_from_dict
        try:
            return config_from_dict(_plain(f.data), f.source)
        except PlannerConfigError as exc:
            msg = str(exc)
            if f.source and msg.startswith(f.source + ": "):
                msg = msg[len(f.source) + 2:]
            key, _, problem = msg.partition(": ")
            top = key.split(".")[0].split("[")[0]
            line = f.data.line_of(top) if hasattr(f.data, "line_of") and top in f.data else f.line
            raise ConfigError(problem or msg, source=f.source, line=line, field=f"planner.{key}") from None

    @staticmethod
    def default() -> Any:
        from planner.config import PlannerConfig
        return PlannerConfig()


def _plain(o: Any) -> Any:
    if isinstance(o, dict):
        return {k: _plain(v) for k, v in o.items()}
    if isinstance(o, list):
        return [_plain(v) for v in o]
    return o


# ---------------------------------------------------------------------------------------------- loader


def _resolve(spec: Any) -> type:
    if isinstance(spec, str):
        mod, _, name = spec.partition(":")
        return getattr(importlib.import_module(mod), name)
    return spec


def load_section(cls: type, f: Fields) -> Any:
    """Build a section dataclass from a ``Fields`` mapping, with the bounds of its ``setting()`` fields."""
    if hasattr(cls, "load") and hasattr(cls, "schema"):
        return cls.load(f)
    if hasattr(cls, "from_fields"):
        return cls.from_fields(f)
    hints = typing.get_type_hints(cls)
    values: dict[str, Any] = {}
    for fd in dataclasses.fields(cls):
        if not f.has(fd.name):
            continue
        t = hints[fd.name]
        md = fd.metadata
        if dataclasses.is_dataclass(t):
            values[fd.name] = load_section(t, f.sub(fd.name))
        elif t is bool:
            values[fd.name] = f.bool(fd.name)
        elif t is int:
            values[fd.name] = f.int(fd.name, min=md.get("min"), max=md.get("max"))
        elif t is float:
            values[fd.name] = f.float(fd.name, min=md.get("min"), max=md.get("max"),
                                      exclusive_min=md.get("exclusive_min", False))
        elif t is str:
            v = f.raw(fd.name)
            if v == "" and not md.get("choices"):
                values[fd.name] = ""
            else:
                f._read.discard(fd.name)
                values[fd.name] = f.str(fd.name, choices=md.get("choices"))
        elif t == tuple[tuple[str, float], ...]:       # a mapping name -> number (e.g. parameters)
            raw = f.raw(fd.name)
            if not isinstance(raw, dict):
                raise f.error(fd.name, f"expected a mapping of NAME: number, got {type(raw).__name__}")
            sub = f.sub(fd.name)
            pairs = []
            for k in list(raw):
                if not isinstance(k, str) or not k or len(k) > 16 or not all(c.isalnum() or c == "_" for c in k):
                    raise sub.error(str(k)[:40], "a parameter name is 1-16 letters, digits or _")
                pairs.append((k, sub.float(k, min=-1e9, max=1e9)))
            sub.done()
            values[fd.name] = tuple(pairs)
        elif typing.get_origin(t) is tuple:
            args = typing.get_args(t)
            items = f.list(fd.name)
            if args and args[-1] is Ellipsis:
                item_t = args[0]
                if item_t is str:
                    bad = [x for x in items if not isinstance(x, str) or not x]
                    if bad:
                        raise f.error(fd.name, f"expected a list of non-empty strings, got {bad[0]!r}")
                    values[fd.name] = tuple(items)
                else:
                    values[fd.name] = tuple(float(x) for x in items)
            else:
                values[fd.name] = f.vec(fd.name, len(args), min=md.get("min"))
        else:
            raise TypeError(f"config loader does not know type {t} of {cls.__name__}.{fd.name}")
    f._read.update(fd.name for fd in dataclasses.fields(cls))   # so the error lists what is allowed
    f.done()
    try:
        return cls(**values)
    except SettingError as exc:
        if f.has(exc.field_name):
            raise f.error(exc.field_name, str(exc)) from None
        raise ConfigError(f"{exc.field_name}: {exc}", source=f.source, line=f.line, field=f.path) from None
    except (TypeError, ValueError) as exc:
        raise ConfigError(str(exc), source=f.source, line=f.line, field=f.path) from None


class CompanionConfig:
    """The root config: ``config.<section>`` for each entry of ``SECTIONS``; ``source`` is the file."""

    def __init__(self, sections: dict[str, Any], source: str = "<defaults>"):
        self._sections = dict(sections)
        self.source = source

    def __getattr__(self, name: str) -> Any:
        try:
            return self.__dict__["_sections"][name]
        except KeyError:
            raise AttributeError(f"config has no section {name!r} (sections: {', '.join(self._sections)})") from None

    def section(self, name: str) -> Any:
        return self._sections[name]

    @property
    def names(self) -> tuple[str, ...]:
        return tuple(self._sections)

    def replace(self, section: str, **changes) -> "CompanionConfig":
        new = dict(self._sections)
        new[section] = dataclasses.replace(new[section], **changes)
        return CompanionConfig(new, self.source)

    def as_dict(self) -> dict:
        return {k: dataclasses.asdict(v) if dataclasses.is_dataclass(v) else v for k, v in self._sections.items()}


def _from_data(data: Any, source: str) -> CompanionConfig:
    if data is None:
        data = {}
    top = Fields(data, source)
    sections = {}
    for name, spec in SECTIONS.items():
        cls = _resolve(spec)
        if top.has(name):
            sections[name] = load_section(cls, top.sub(name))
        else:
            sections[name] = cls.default() if hasattr(cls, "schema") else cls()
    top.done()
    return CompanionConfig(sections, source)


def default_config_path() -> Path:
    """The shipped ``configs/companion.yaml``: the built-in defaults."""
    from asv_common.resources import config_path
    return config_path("companion.yaml")


def load_config(path: str | Path | None, overrides: tuple[str, ...] = ()) -> CompanionConfig:
    """Load and validate; ``None`` = the shipped ``configs/companion.yaml``.  ``overrides`` are
    ``section.field=value`` settings (``asv companion --set``; the value is read as YAML) applied on top.
    Raises ``ConfigError`` naming file:line:field (``--set`` for an override)."""
    if path is None:
        path = default_config_path()
    data = load_yaml(path)
    if data is None:
        data = {}
    for item in overrides:
        _apply_override(data, item)
    return _from_data(data, str(path))


def _apply_override(data: Any, item: str) -> None:
    import yaml
    key, sep, text = item.partition("=")
    key = key.strip()
    if not sep or not key or any(not part for part in key.split(".")):
        raise ConfigError(f"expected section.field=value, got {item[:80]!r}", source="--set")
    if len(text) > 4096:
        raise ConfigError("value longer than 4096 characters", source="--set", field=key)
    try:
        value = yaml.safe_load(text) if text.strip() else ""
    except yaml.YAMLError as exc:
        raise ConfigError(f"value is not valid YAML: {getattr(exc, 'problem', exc)}", source="--set",
                          field=key) from None
    if not isinstance(data, dict):
        raise ConfigError("the config file is not a mapping", source="--set", field=key)
    parts = key.split(".")
    node = data
    for part in parts[:-1]:
        nxt = node.get(part)
        if nxt is None:
            nxt = {}
            node[part] = nxt
        if not isinstance(nxt, dict):
            raise ConfigError(f"{part!r} is not a section", source="--set", field=key)
        node = nxt
    node[parts[-1]] = value


def resolve_file(cfg: CompanionConfig, name: str) -> Path:
    """A file named in the config: absolute as given; relative to the config file's folder when it is there;
    else one of the packaged configs (``configs/<name>``)."""
    p = Path(name).expanduser()
    if p.is_absolute():
        return p
    if cfg.source and not cfg.source.startswith("<"):
        near = Path(cfg.source).resolve().parent / p
        if near.exists():
            return near
    from asv_common.resources import config_path
    return config_path(str(p))


def load_config_text(text: str, source: str = "<text>") -> CompanionConfig:
    return _from_data(load_yaml_text(text, source), source)


def describe() -> str:
    """Every setting with its default, unit, bounds and description (``asv companion --describe-config``)."""
    lines = []

    def walk(cls: type, prefix: str) -> None:
        for fd in dataclasses.fields(cls):
            t = typing.get_type_hints(cls)[fd.name]
            if dataclasses.is_dataclass(t):
                walk(t, f"{prefix}{fd.name}.")
                continue
            md = fd.metadata
            default = fd.default if fd.default is not dataclasses.MISSING else "?"
            bounds = ""
            if md.get("min") is not None or md.get("max") is not None:
                bounds = f" [{md.get('min', '')}..{md.get('max') if md.get('max') is not None else ''}]"
            if md.get("choices"):
                bounds = f" {{{'|'.join(md['choices'])}}}"
            unit = f" {md['unit']}" if md.get("unit") else ""
            lines.append(f"{prefix}{fd.name} = {default!r}{unit}{bounds}  {md.get('doc', '')}".rstrip())

    for name, spec in SECTIONS.items():
        cls = _resolve(spec)
        walk(_resolve(cls.schema) if hasattr(cls, "schema") else cls, f"{name}.")
    return "\n".join(lines)
