"""Command lines of the companion: ``asv companion`` (the daemon), ``asv op`` (operator), ``asv demo``.

``asv companion --autopilot URL --config FILE [--speed X] [--run-dir DIR] [--vehicle-id ID]
[--zenoh-connect EP]... [--zenoh-listen EP]... [--gcs URL]``: validates the config (errors name
file:line:field, exit 2), connects to the autopilot, opens zenoh, writes the run folder (``mavlink.tlog``
of every MAVLink packet both ways, ``events.jsonl``, ``config.json``), logs structured lines on stderr
(JSON or key=value), prints ``asv companion: ready`` on stderr once up, and on SIGTERM/SIGINT performs
the safe ending and exits 0.

``asv op [--connect EP] [--vehicle-id ID] VERB ...``: ``status [--once]`` (a live view; ``--once``
prints one JSON snapshot), ``arm``, ``disarm``, ``takeoff [ALT]``, ``goto N E D [YAW]``, ``hold``,
``land``, ``rtl``, ``help``, ``fleet [--json] [--expect N]`` (every vehicle on the network, found by its
``asv/<id>/alive`` token, with mode, armed, position, battery and current task), and ``call VERB [JSON]``
for any verb another component registered.
Exit code 0 when accepted, 1 when rejected, 2 on usage errors.  ``asv report RUN_DIR`` writes the report of
a run folder.
"""

from __future__ import annotations

import argparse
import asyncio
import json
import logging
import signal
import sys
import time
from pathlib import Path

READY_MARK = "asv companion: ready"


class _JsonFormatter(logging.Formatter):
    def format(self, record: logging.LogRecord) -> str:
        d = {"t": round(record.created, 3), "level": record.levelname.lower(), "logger": record.name,
             "msg": record.getMessage()}
        d.update(getattr(record, "fields", {}) or {})
        return json.dumps(d, default=str)


class _KvFormatter(logging.Formatter):
    def format(self, record: logging.LogRecord) -> str:
        parts = [f"t={record.created:.3f}", f"level={record.levelname.lower()}",
                 f"msg={json.dumps(record.getMessage())}"]
        for k, v in (getattr(record, "fields", {}) or {}).items():
            parts.append(f"{k}={json.dumps(v, default=str) if not isinstance(v, (int, float)) else v}")
        return " ".join(parts)


def setup_logging(fmt: str, level: int = logging.INFO) -> None:
    h = logging.StreamHandler(sys.stderr)
    h.setFormatter(_JsonFormatter() if fmt == "json" else _KvFormatter())
    root = logging.getLogger("asv")
    root.handlers[:] = [h]
    root.setLevel(level)
    root.propagate = False


# ---------------------------------------------------------------------------------------------- companion


def _companion_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="asv companion", description="the companion service daemon: the whole "
                                "system (mapper, planner, path monitor, Control Manager, Primitive Supervisor, "
                                "BDI executive, operator interface, telemetry) from one config")
    p.add_argument("--autopilot", help="autopilot link URL (default from config: udpin://:14540)")
    p.add_argument("--config", help="companion config YAML (default: the shipped configs/companion.yaml)")
    p.add_argument("--set", action="append", default=[], metavar="SECTION.FIELD=VALUE",
                   help="override one setting of the config (repeatable; the value is read as YAML)")
    p.add_argument("--speed", type=float, help="vehicle time runs X times wall time (match asv sim --speed)")
    p.add_argument("--run-dir", help="folder for this run's tlog and events (default: <companion.run_dir>/<time>)")
    p.add_argument("--vehicle-id", help="zenoh name asv/<vehicle_id>/...")
    p.add_argument("--zenoh-connect", action="append", default=None, metavar="ENDPOINT")
    p.add_argument("--zenoh-listen", action="append", default=None, metavar="ENDPOINT")
    p.add_argument("--no-zenoh", action="store_true", help="run without zenoh (no telemetry, operator or camera)")
    p.add_argument("--gcs", help="forward autopilot traffic to this link URL (e.g. udpout://127.0.0.1:14551)")
    p.add_argument("--describe-config", action="store_true", help="print every setting and exit")
    p.add_argument("--mission", help="mission file to fly (validated before anything connects)")
    p.add_argument("--world", help="world file (default: the mission's, else the config's world.file)")
    p.add_argument("--on-mission-end", choices=("stay", "exit"),
                   help="after the mission: keep serving (stay) or stop (exit: exit code 0 only on success)")
    return p


def _load_site(cfg, args, run_dir: Path | None):
    """The plan library, the world and the mission the companion starts with (``ConfigError`` if bad)."""
    from companion.config import resolve_file
    from companion.executive import checkpoint as C
    from companion.executive.missions import load_mission
    from companion.executive.plan_library import load_plan_library
    from asv_common.world import load_world
    from asv_common.profiles import load_profiles
    library = load_plan_library(resolve_file(cfg, cfg.executive.plan_library))
    profiles = tuple(load_profiles(resolve_file(cfg, cfg.control.profiles_file)).names)
    world = load_world(args.world) if args.world else None
    mission = None
    if args.mission:
        mission = load_mission(Path(args.mission), library, world, profiles=profiles)
        if world is None and mission.world_path:
            world = load_world(mission.world_path)
    if world is None and run_dir is not None and (run_dir / C.FILENAME).is_file():
        got = C.load(run_dir / C.FILENAME)         # a run folder that resumes: the mission's own world
        wpath = (got[2] or {}).get("world") if got else None
        if wpath:
            world = load_world(wpath)
    if world is None:
        world = load_world(resolve_file(cfg, cfg.world.file))
    return library, world, mission


_ZENOH_PROTOS = ("tcp", "tls", "udp", "quic", "ws", "unixsock-stream")


def zenoh_endpoint_problem(ep: str) -> str | None:
    """What is wrong with a zenoh endpoint's form (None: it looks like PROTO/HOST:PORT)."""
    proto, sep, rest = str(ep).partition("/")
    if not sep or proto not in _ZENOH_PROTOS or not rest:
        return "expected PROTO/HOST:PORT, e.g. tcp/127.0.0.1:7447 (PROTO: " + ", ".join(_ZENOH_PROTOS) + ")"
    if proto != "unixsock-stream":
        host, colon, port = rest.split("#", 1)[0].rpartition(":")
        if not colon or not host or not port.isdigit() or not 0 < int(port) < 65536:
            return "expected PROTO/HOST:PORT with a port 1..65535, e.g. tcp/127.0.0.1:7447"
    return None


def companion_main(argv: list[str]) -> int:
    from companion.config import describe, load_config
    from asv_common.yamlio import ConfigError

    args = _companion_parser().parse_args(argv)
    if args.describe_config:
        print(describe())
        return 0
    try:
        cfg = load_config(args.config, tuple(args.set))
        if args.speed is not None:
            if not (args.speed > 0.01 and args.speed <= 100):
                raise ConfigError(f"--speed must be in (0.01, 100], got {args.speed}")
            cfg = cfg.replace("companion", speed=args.speed)
        if args.vehicle_id is not None:
            cfg = cfg.replace("companion", vehicle_id=args.vehicle_id)
        if args.on_mission_end is not None:
            cfg = cfg.replace("executive", on_mission_end=args.on_mission_end)
        vid = cfg.companion.vehicle_id
        if any(c in vid for c in "/*$?# ") or not vid:
            raise ConfigError(f"vehicle_id must be a plain name (no / * $ ? # or spaces), got {vid!r}",
                              field="companion.vehicle_id")
        if args.autopilot is not None:
            cfg = cfg.replace("bridge", autopilot_url=args.autopilot)
        if args.gcs is not None:
            cfg = cfg.replace("bridge", gcs_forward_url=args.gcs)
        from mavlink_bridge.links import parse_link_url
        from mavlink_bridge.errors import LinkUrlError
        for fld, opt, given in (("autopilot_url", "--autopilot", args.autopilot),
                                ("gcs_forward_url", "--gcs", args.gcs)):
            url = getattr(cfg.bridge, fld)
            if url:
                try:
                    parse_link_url(url)
                except LinkUrlError as exc:
                    if given is not None:          # named as the user typed it, not as the config field
                        raise ConfigError(f"{opt}: {exc}") from None
                    raise ConfigError(str(exc), field=f"bridge.{fld}") from None
        from mavlink_bridge.links import parse_peer
        for i, peer in enumerate(cfg.bridge.allowed_peers):
            try:
                parse_peer(peer)
            except LinkUrlError as exc:
                raise ConfigError(str(exc), field=f"bridge.allowed_peers[{i}]") from None
        for opt, given, fld, conf in (("--zenoh-listen", args.zenoh_listen, "zenoh.listen", cfg.zenoh.listen),
                                      ("--zenoh-connect", args.zenoh_connect, "zenoh.connect", cfg.zenoh.connect)):
            for ep in (given or conf):
                why = zenoh_endpoint_problem(ep)
                if why and given:
                    raise ConfigError(f"{opt} {str(ep)[:60]!r}: {why}")
                if why:
                    raise ConfigError(f"{str(ep)[:60]!r}: {why}", field=fld)
        run_dir = Path(args.run_dir) if args.run_dir else \
            Path(cfg.companion.run_dir) / (time.strftime("%Y%m%d-%H%M%S") + f"-{vid}")
        site = _load_site(cfg, args, run_dir)
    except ConfigError as exc:
        print(f"asv companion: config error: {exc}", file=sys.stderr)
        return 2
    setup_logging(cfg.companion.log_format)
    try:
        return asyncio.run(_run_companion(cfg, run_dir, args, site))
    except KeyboardInterrupt:
        return 0


async def _run_companion(cfg, run_dir: Path, args, site) -> int:
    from companion.app import CompanionApp
    from companion.clock import VehicleClock
    from companion.compose import compose
    from mavlink_bridge import BridgeError, System
    from mavlink_bridge.signing import Signing, load_key_file
    from mavlink_bridge.tlog import TlogWriter
    from asv_common.mavlink import mavlink

    library, world, mission = site
    log = logging.getLogger("asv.companion")
    try:
        run_dir.mkdir(parents=True, exist_ok=True)
        (run_dir / "config.json").write_text(json.dumps(cfg.as_dict(), indent=1, default=str))
    except OSError as exc:
        print(f"asv companion: run folder {run_dir}: {exc.strerror or exc}", file=sys.stderr)
        return 2
    clock = VehicleClock(cfg.companion.speed)      # follows the autopilot's clock once TIMESYNC answers
    b = cfg.bridge
    signing = None
    if b.signing.enabled:
        from companion.security import SecurityError, check_private
        key_path = Path(b.signing.key_file)
        if not key_path.is_absolute() and args.config:
            key_path = Path(args.config).resolve().parent / key_path
        try:
            ids = set()
            for name in b.signing.unsigned_whitelist:
                mid = getattr(mavlink, f"MAVLINK_MSG_ID_{name}", None)
                if mid is None:
                    raise ValueError(f"bridge.signing.unsigned_whitelist: unknown message {name!r}")
                ids.add(mid)
            ts_path = Path(b.signing.timestamp_file)
            if not ts_path.is_absolute():
                ts_path = run_dir.parent / ts_path
            check_private(key_path, "bridge.signing.key_file")      # a key others can read proves nothing
            signing = Signing(load_key_file(key_path), link_id=b.signing.link_id, timestamp_path=ts_path,
                              unsigned_whitelist=frozenset(ids))
        except (BridgeError, ValueError, SecurityError) as exc:
            print(f"asv companion: signing: {exc}", file=sys.stderr)
            return 2
    # zenoh first: a bad endpoint or an unsafe security setting is reported before anything talks to the autopilot
    session = None
    access = None
    if not args.no_zenoh:
        from companion.security import SecurityError, resolve_access, zenoh_config_entries
        from companion.zenoh_iface import open_session
        listen = tuple(args.zenoh_listen) if args.zenoh_listen else cfg.zenoh.listen
        connect = tuple(args.zenoh_connect) if args.zenoh_connect else cfg.zenoh.connect
        base = Path(cfg.source).resolve().parent if cfg.source and not cfg.source.startswith("<") else None
        try:
            access = resolve_access(cfg.security, listen=listen, connect=connect, base_dir=base)
            extra = zenoh_config_entries(access, cfg.security, cfg.companion.vehicle_id, base_dir=base)
        except SecurityError as exc:
            print(f"asv companion: security: {exc}", file=sys.stderr)
            return 2
        try:
            session = open_session(cfg.zenoh, listen=listen, connect=connect, extra=extra)
        except Exception as exc:   # zenoh raises its own ZError with Rust-side text: say which setting
            eps = args.zenoh_listen or list(cfg.zenoh.listen)
            print(f"asv companion: zenoh could not open with listen={eps} connect="
                  f"{args.zenoh_connect or list(cfg.zenoh.connect)}: {str(exc)[:300]}", file=sys.stderr)
            return 2
    from companion.foxglove_view import check_live_access
    from companion.security import SecurityError as _SecurityError
    try:
        check_live_access(cfg.foxglove, access)
    except _SecurityError as exc:
        print(f"asv companion: foxglove: {exc}", file=sys.stderr)
        if session is not None:
            session.close()
        return 2
    from companion.compose import prepare_map
    occupancy = await asyncio.to_thread(prepare_map, cfg, world)   # before the link: nothing waits on it
    tlog = TlogWriter(run_dir / "mavlink.tlog")
    stop = asyncio.Event()
    reason = {"why": ""}
    loop = asyncio.get_running_loop()

    def on_signal(name: str) -> None:
        reason["why"] = name
        stop.set()

    for sig in (signal.SIGTERM, signal.SIGINT):
        loop.add_signal_handler(sig, on_signal, sig.name)
    early_events: list | None = []     # bridge events before the app exists (e.g. "connected")
    log.info("connecting", extra={"fields": {"autopilot": b.autopilot_url, "run_dir": str(run_dir),
                                             "speed": cfg.companion.speed}})
    connect = asyncio.ensure_future(System.connect(
        b.autopilot_url, sysid=b.sysid, compid=b.compid, signing=signing, tlog=tlog, clock=clock,
        timeout_s=b.connect_timeout_s, link_timeout_s=b.link_timeout_s, setpoint_rate_hz=b.setpoint_rate_hz,
        deadman_s=b.deadman_s, command_timeout_s=b.command_timeout_s, command_retries=b.command_retries,
        setpoint_threaded=b.setpoint_thread, deadman_min_wall_s=b.deadman_min_wall_s,
        allowed_peers=b.allowed_peers, expect_sysid=b.autopilot_sysid,
        on_event=lambda ev: early_events.append(ev) if early_events is not None else None))
    waiter = asyncio.ensure_future(stop.wait())
    await asyncio.wait({connect, waiter}, return_when=asyncio.FIRST_COMPLETED)
    if not connect.done():
        connect.cancel()
        waiter.cancel()
        tlog.close()
        if session is not None:
            session.close()
        log.info("stopped before the autopilot appeared", extra={"fields": {"reason": reason["why"]}})
        return 0
    waiter.cancel()
    try:
        system = connect.result()
    except BridgeError as exc:
        tlog.close()
        if session is not None:
            session.close()
        print(f"asv companion: {exc}", file=sys.stderr)
        return 1
    system.timesync.listeners.append(clock.observe)
    if b.gcs_forward_url:
        await system.add_forward(b.gcs_forward_url)
    app = CompanionApp(cfg, clock, system, session, run_dir=run_dir, access=access)
    pending, early_events = early_events or [], None
    app.replay_bridge_events(pending)
    compose(app, cfg, world=world, library=library, mission=mission, occupancy=occupancy,
            mission_base_dir=Path(args.mission).parent if args.mission else None)

    async def watch_stop() -> None:
        await stop.wait()
        app.request_stop(reason["why"])

    watcher = asyncio.ensure_future(watch_stop())
    print(f"{READY_MARK} vehicle_id={cfg.companion.vehicle_id} run_dir={run_dir}", file=sys.stderr, flush=True)
    try:
        await app.run()
    finally:
        watcher.cancel()
        if session is not None:
            try:
                session.close()
            except Exception as exc:      # closing at exit: nothing left to protect, but say it
                log.warning("zenoh session close failed: %s", exc)
    log.info("exit", extra={"fields": {"reason": app.stop_reason, "failed": app.failed}})
    return 1 if app.failed else 0


# ---------------------------------------------------------------------------------------------- op


def _op_parser() -> argparse.ArgumentParser:
    import re
    p = argparse.ArgumentParser(prog="asv op", description="operator commands and status over zenoh")
    p.add_argument("--connect", action="append", default=None, metavar="ENDPOINT",
                   help="zenoh endpoint of the companion (default tcp/127.0.0.1:7447)")
    p.add_argument("--vehicle-id", default="asv1")
    p.add_argument("--timeout", default="15", help="seconds to wait for a reply (0.1 .. 600)")
    p.add_argument("--credentials", default=None, metavar="FILE",
                   help="user:password file (mode 600) for a companion with authentication (or $ASV_CREDENTIALS)")
    sub = p.add_subparsers(dest="verb", required=True)
    st = sub.add_parser("status", help="live status view (--once: one JSON snapshot)")
    st.add_argument("--once", action="store_true")
    st.add_argument("--text", action="store_true", help="with --once: text instead of JSON")
    fl = sub.add_parser("fleet", help="every vehicle on the zenoh network (found by asv/<id>/alive) with its state")
    fl.add_argument("--json", action="store_true", help="one JSON list instead of the table")
    fl.add_argument("--expect", type=int, default=0, metavar="N",
                    help="wait (up to --timeout) until at least N vehicles answer; exit 1 if fewer do")
    for v in ("arm", "disarm", "hold", "land", "rtl", "help", "who"):
        sub.add_parser(v)
    t = sub.add_parser("takeoff")
    t.add_argument("alt_m", nargs="?", help="height above home, m")
    g = sub.add_parser("goto", help="goto NORTH EAST DOWN [YAW] (local NED m, rad)")
    g.add_argument("north_m")
    g.add_argument("east_m")
    g.add_argument("down_m")
    g.add_argument("yaw_rad", nargs="?")
    tp = sub.add_parser("teleop", help="fly with the keyboard (assisted: filtered against the map); "
                        "w/s a/d r/f move, q/e yaw, space stop, x quit")
    tp.add_argument("--speed", type=float, default=0.5, help="speed of one key, m/s (default 0.5)")
    tp.add_argument("--take", action="store_true", help="take over control first")
    tp.add_argument("--stdin-json", action="store_true",
                    help="forward JSON commands read line by line from stdin (a joystick driver, a script)")
    c = sub.add_parser("call", help="call any verb: call VERB [JSON]")
    c.add_argument("name")
    c.add_argument("payload", nargs="?", default="{}")
    # numbers like -1.5e3 are values, not options (argparse's own matcher misses exponents)
    neg = re.compile(r"^-(\d+\.?\d*|\.\d+)([eE][-+]?\d+)?$|^-(inf|nan)$", re.IGNORECASE)
    for sp in (p, g, t):
        sp._negative_number_matcher = neg
    return p


def _number(text: str, name: str) -> float:
    import math
    try:
        v = float(text)
    except ValueError:
        raise SystemExit(f"asv op: {name} must be a number, got {text[:40]!r}") from None
    if not math.isfinite(v):
        raise SystemExit(f"asv op: {name} must be finite, got {text[:40]!r}")
    return v


class _UsageError(Exception):
    pass


def _op_options(args) -> tuple[tuple[str, ...], float, tuple[str, str] | None]:
    import math
    import os
    from companion.security import SecurityError, load_credentials
    try:
        timeout = float(args.timeout)
    except ValueError:
        raise _UsageError(f"--timeout must be a number of seconds, got {args.timeout[:40]!r}") from None
    if not (math.isfinite(timeout) and 0.1 <= timeout <= 600):
        raise _UsageError(f"--timeout must be within 0.1 .. 600 s, got {args.timeout[:40]}")
    vid = args.vehicle_id
    if not vid or any(c in vid for c in "/*$?# @") or len(vid) > 64:
        raise _UsageError(f"--vehicle-id must be one plain name (no wildcards: one vehicle at a time), got {vid!r}")
    endpoints = tuple(args.connect or ("tcp/127.0.0.1:7447",))
    for ep in endpoints:
        if zenoh_endpoint_problem(ep):
            raise _UsageError(f"--connect {ep[:60]!r}: {zenoh_endpoint_problem(ep)}")
    cred_file = args.credentials or os.environ.get("ASV_CREDENTIALS")
    creds = None
    if cred_file:
        try:
            creds = load_credentials(Path(cred_file))
        except SecurityError as exc:
            raise _UsageError(str(exc)) from None
    return endpoints, timeout, creds


def op_main(argv: list[str]) -> int:
    p = _op_parser()
    args = p.parse_args(argv)
    try:
        endpoints, timeout, creds = _op_options(args)
        if args.verb == "call":
            from companion.security import PayloadError, parse_payload
            try:
                payload = parse_payload(args.payload.encode(), max_bytes=1 << 20, max_depth=64)
            except PayloadError as exc:
                raise _UsageError(str(exc)) from None
            verb = args.name
        elif args.verb == "takeoff":
            verb, payload = "takeoff", ({} if args.alt_m is None else {"alt_m": _number(args.alt_m, "ALT")})
        elif args.verb == "goto":
            verb = "goto"
            payload = {"north_m": _number(args.north_m, "NORTH"), "east_m": _number(args.east_m, "EAST"),
                       "down_m": _number(args.down_m, "DOWN")}
            if args.yaw_rad is not None:
                payload["yaw_rad"] = _number(args.yaw_rad, "YAW")
        else:
            verb, payload = args.verb, {}
    except _UsageError as exc:
        print(f"asv op: {exc}", file=sys.stderr)
        return 2
    from companion.op_client import OpClient
    try:
        client = OpClient.open(endpoints, args.vehicle_id, creds, timeout_s=timeout)
    except Exception as exc:     # zenoh's own error (Rust-side text): name what was asked
        print(f"asv op: cannot open a zenoh session to {', '.join(endpoints)}: {str(exc)[:200]}", file=sys.stderr)
        return 2
    try:
        if verb == "teleop":
            return _teleop(client, args)
        if verb == "fleet":
            return _fleet(client, args, timeout)
        if verb == "status":
            if args.once:
                rep = client.status()
                print(_status_text(rep) if args.text else json.dumps(rep, indent=1))
                return 0 if rep.get("accepted") else 1
            return _live_status(client)
        rep = client.call(verb, payload)
        print(json.dumps(rep))
        return 0 if rep.get("accepted") else 1
    finally:
        client.close()


def _fleet(client, args, timeout_s: float) -> int:
    """``asv op fleet``: the vehicles whose ``asv/<id>/alive`` token is seen, each with its status."""
    from companion.fleet import discover, fleet_rows, fleet_status, fleet_table
    deadline = time.monotonic() + timeout_s
    while True:
        ids = discover(client.session, timeout_s=min(2.0, timeout_s))
        rows = fleet_rows(fleet_status(client.session, ids, timeout_s=min(3.0, timeout_s)))
        answered = sum(1 for r in rows if r["reachable"])
        if answered >= args.expect or time.monotonic() >= deadline:
            break
        time.sleep(0.5)
    print(json.dumps(rows, indent=1) if args.json else fleet_table(rows))
    if args.expect and answered < args.expect:
        print(f"asv op fleet: {answered} vehicle(s) answered, {args.expect} expected", file=sys.stderr)
        return 1
    return 0 if rows or args.expect == 0 else 1


def _status_text(rep: dict) -> str:
    if not rep.get("accepted"):
        return f"no status: {rep.get('reason')}"
    p, m, ln = rep.get("pose", {}), rep.get("mode", {}), rep.get("landed", {})
    b, lk = rep.get("battery", {}), rep.get("link", {})

    def f(v, nd=2):
        return "-" if v is None else f"{v:.{nd}f}"

    return (f"{rep.get('vehicle_id')}  mode={m.get('mode')}  armed={rep.get('armed', {}).get('armed')}  "
            f"landed={ln.get('landed_state')}\n"
            f"  NED m: {f(p.get('north_m'))} {f(p.get('east_m'))} {f(p.get('down_m'))}  yaw {f(p.get('yaw_rad'))} rad\n"
            f"  battery: {f(b.get('voltage_v'))} V {f(b.get('remaining'))}   link: ok={lk.get('ok')} "
            f"hb_age={f(lk.get('heartbeat_age_s'))} s bad={lk.get('bad_packets')} offboard={lk.get('offboard')}"
            + _executive_text(rep.get("executive") or rep.get("intentions")))


def _executive_text(ex) -> str:
    from companion.executive.component import executive_text
    return executive_text(ex)


def _live_status(client) -> int:
    """A live terminal view (rich): vehicle, autonomy level and holder, intention stack, active controller
    profile, link, and the last events, until Ctrl-C."""
    from companion.status_view import run_live_status
    return run_live_status(client)


def _teleop(client, args) -> int:
    from companion.status_view import run_teleop
    return run_teleop(client, speed_m_s=args.speed, take=args.take, stdin_json=args.stdin_json)


# ---------------------------------------------------------------------------------------------- report


def report_main(argv: list[str]) -> int:
    """``asv report RUN_DIR``: summary.json / summary.md and the plots of any companion run folder."""
    p = argparse.ArgumentParser(prog="asv report", description="write the report of a companion run folder")
    p.add_argument("run_dir", help="the companion's run folder (asv companion --run-dir, or runs/<time>-<id>)")
    p.add_argument("--json", action="store_true", help="print the summary as JSON")
    p.add_argument("--gsd-mm-px", type=float, default=10.0,
                   help="inspection coverage: the required ground sampling distance (mm per pixel, default 10)")
    args = p.parse_args(argv)
    from companion.report import RunFolderError, report_run_dir
    if not (0.01 <= args.gsd_mm_px <= 1000):
        print(f"asv report: --gsd-mm-px must be in [0.01, 1000], got {args.gsd_mm_px}", file=sys.stderr)
        return 2
    try:
        s = report_run_dir(args.run_dir, required_gsd_mm_px=args.gsd_mm_px)
    except RunFolderError as exc:
        print(f"asv report: {exc}", file=sys.stderr)
        return 2
    if args.json:
        print(json.dumps(s, indent=1, default=str))
    else:
        print(f"{s['mission']}: {s['status']}, {s['tasks_done']}/{s['tasks_total']} tasks, "
              f"{s['distance_flown_m']} m in {s['mission_time_s']} s; report: {Path(args.run_dir) / 'summary.md'}")
    return 0
