"""Command lines of the companion: ``asv companion`` (the daemon), ``asv op`` (operator), ``asv demo``.

``asv companion --autopilot URL --config FILE [--speed X] [--run-dir DIR] [--vehicle-id ID]
[--zenoh-connect EP]... [--zenoh-listen EP]... [--gcs URL]``: validates the config (errors name
file:line:field, exit 2), connects to the autopilot, opens zenoh, writes the run folder (``mavlink.tlog``
of every MAVLink packet both ways, ``events.jsonl``, ``config.json``), logs structured lines on stderr
(JSON or key=value), prints ``asv companion: ready`` on stderr once up, and on SIGTERM/SIGINT performs
the safe ending and exits 0.

``asv op [--connect EP] [--vehicle-id ID] VERB ...``: ``status [--once]`` (a live view; ``--once``
prints one JSON snapshot), ``arm``, ``disarm``, ``takeoff [ALT]``, ``goto N E D [YAW]``, ``hold``,
``land``, ``rtl``, ``help``, and ``call VERB [JSON]`` for any verb another component registered.
Exit code 0 when accepted, 1 when rejected, 2 on usage errors.  ``asv demo`` is ``companion.demo.main``.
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
        parts = [f"t={record.created:.3f}", f"level={record.levelname.lower()}", f"msg={json.dumps(record.getMessage())}"]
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
    p = argparse.ArgumentParser(prog="asv companion", description="the companion service daemon")
    p.add_argument("--autopilot", help="autopilot link URL (default from config: udpin://:14540)")
    p.add_argument("--config", help="companion config YAML (default: built-in defaults)")
    p.add_argument("--speed", type=float, help="vehicle time runs X times wall time (match asv sim --speed)")
    p.add_argument("--run-dir", help="folder for this run's tlog and events (default: <companion.run_dir>/<time>)")
    p.add_argument("--vehicle-id", help="zenoh name asv/<vehicle_id>/...")
    p.add_argument("--zenoh-connect", action="append", default=None, metavar="ENDPOINT")
    p.add_argument("--zenoh-listen", action="append", default=None, metavar="ENDPOINT")
    p.add_argument("--no-zenoh", action="store_true", help="run without zenoh (no telemetry, no operator)")
    p.add_argument("--gcs", help="forward autopilot traffic to this link URL (e.g. udpout://127.0.0.1:14551)")
    p.add_argument("--describe-config", action="store_true", help="print every setting and exit")
    # the executive (companion/executive/component.py): a mission to fly; a run folder with a checkpoint resumes
    p.add_argument("--mission", help="mission file to fly (validated before anything connects)")
    p.add_argument("--world", help="world file of the executive (default: the mission's)")
    p.add_argument("--flight", choices=("supervisor", "direct"), default="direct",
                   help="the executive's low level: direct streaming (default) or the Primitive Supervisor")
    return p


def companion_main(argv: list[str]) -> int:
    from companion.config import describe, load_config
    from asv_common.yamlio import ConfigError

    args = _companion_parser().parse_args(argv)
    if args.describe_config:
        print(describe())
        return 0
    try:
        cfg = load_config(args.config)
        if args.speed is not None:
            if not (args.speed > 0 and args.speed <= 100):
                raise ConfigError(f"--speed must be in (0, 100], got {args.speed}")
            cfg = cfg.replace("companion", speed=args.speed)
        if args.vehicle_id is not None:
            cfg = cfg.replace("companion", vehicle_id=args.vehicle_id)
        vid = cfg.companion.vehicle_id
        if any(c in vid for c in "/*$?# ") or not vid:
            raise ConfigError(f"vehicle_id must be a plain name (no / * $ ? # or spaces), got {vid!r}",
                              field="companion.vehicle_id")
        if args.autopilot is not None:
            cfg = cfg.replace("bridge", autopilot_url=args.autopilot)
        from companion.executive.component import check_cli_mission
        check_cli_mission(args)
        if args.gcs is not None:
            cfg = cfg.replace("bridge", gcs_forward_url=args.gcs)
        from mavlink_bridge.links import parse_link_url
        from mavlink_bridge.errors import LinkUrlError
        try:
            parse_link_url(cfg.bridge.autopilot_url)
            if cfg.bridge.gcs_forward_url:
                parse_link_url(cfg.bridge.gcs_forward_url)
        except LinkUrlError as exc:
            raise ConfigError(str(exc), field="bridge.autopilot_url") from None
    except ConfigError as exc:
        print(f"asv companion: config error: {exc}", file=sys.stderr)
        return 2
    setup_logging(cfg.companion.log_format)
    if args.run_dir:
        run_dir = Path(args.run_dir)
    else:
        run_dir = Path(cfg.companion.run_dir) / (time.strftime("%Y%m%d-%H%M%S") + f"-{cfg.companion.vehicle_id}")
    try:
        return asyncio.run(_run_companion(cfg, run_dir, args))
    except KeyboardInterrupt:
        return 0


async def _run_companion(cfg, run_dir: Path, args) -> int:
    from companion.app import CompanionApp
    from companion.clock import ScaledClock
    from mavlink_bridge import BridgeError, System
    from mavlink_bridge.signing import Signing, load_key_file
    from mavlink_bridge.tlog import TlogWriter
    from asv_common.mavlink import mavlink

    log = logging.getLogger("asv.companion")
    run_dir.mkdir(parents=True, exist_ok=True)
    (run_dir / "config.json").write_text(json.dumps(cfg.as_dict(), indent=1, default=str))
    clock = ScaledClock(cfg.companion.speed)
    b = cfg.bridge
    signing = None
    if b.signing.enabled:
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
            signing = Signing(load_key_file(key_path), link_id=b.signing.link_id, timestamp_path=ts_path,
                              unsigned_whitelist=frozenset(ids))
        except (BridgeError, ValueError) as exc:
            print(f"asv companion: signing: {exc}", file=sys.stderr)
            return 2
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
        setpoint_threaded=b.setpoint_thread, deadman_min_wall_s=b.deadman_min_wall_s, on_event=lambda ev: early_events.append(ev) if early_events is not None else None))
    waiter = asyncio.ensure_future(stop.wait())
    await asyncio.wait({connect, waiter}, return_when=asyncio.FIRST_COMPLETED)
    if not connect.done():
        connect.cancel()
        waiter.cancel()
        tlog.close()
        log.info("stopped before the autopilot appeared", extra={"fields": {"reason": reason["why"]}})
        return 0
    waiter.cancel()
    try:
        system = connect.result()
    except BridgeError as exc:
        tlog.close()
        print(f"asv companion: {exc}", file=sys.stderr)
        return 1
    if b.gcs_forward_url:
        await system.add_forward(b.gcs_forward_url)
    session = None
    if not args.no_zenoh:
        from companion.zenoh_iface import open_session
        try:
            session = open_session(cfg.zenoh, listen=tuple(args.zenoh_listen) if args.zenoh_listen else None,
                                   connect=tuple(args.zenoh_connect) if args.zenoh_connect else None)
        except Exception as exc:
            await system.close()
            print(f"asv companion: zenoh: {exc}", file=sys.stderr)
            return 1
    app = CompanionApp(cfg, clock, system, session, run_dir=run_dir)
    pending, early_events = early_events or [], None
    app.replay_bridge_events(pending)
    _extend(app)
    from companion.executive.component import install_from_cli
    install_from_cli(app, args)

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
            except Exception:
                pass
    log.info("exit", extra={"fields": {"reason": app.stop_reason, "failed": app.failed}})
    return 1 if app.failed else 0


def _extend(app) -> None:
    """Let other packages add their components: ``companion.components.install(app)`` if it exists."""
    try:
        import importlib
        mod = importlib.import_module("companion.components")
    except ModuleNotFoundError as exc:
        if exc.name == "companion.components":
            return
        raise
    mod.install(app)


# ---------------------------------------------------------------------------------------------- op


def _op_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="asv op", description="operator commands and status over zenoh")
    p.add_argument("--connect", action="append", default=None, metavar="ENDPOINT",
                   help="zenoh endpoint of the companion (e.g. tcp/127.0.0.1:7447)")
    p.add_argument("--vehicle-id", default="asv1")
    p.add_argument("--timeout", type=float, default=15.0, help="seconds to wait for a reply")
    sub = p.add_subparsers(dest="verb", required=True)
    st = sub.add_parser("status", help="live status view (--once: one JSON snapshot)")
    st.add_argument("--once", action="store_true")
    st.add_argument("--text", action="store_true", help="with --once: text instead of JSON")
    for v in ("arm", "disarm", "hold", "land", "rtl", "help"):
        sub.add_parser(v)
    t = sub.add_parser("takeoff")
    t.add_argument("alt_m", nargs="?", help="height above home, m")
    g = sub.add_parser("goto", help="goto NORTH EAST DOWN [YAW] (local NED m, rad)")
    g.add_argument("north_m")
    g.add_argument("east_m")
    g.add_argument("down_m")
    g.add_argument("yaw_rad", nargs="?")
    c = sub.add_parser("call", help="call any verb: call VERB [JSON]")
    c.add_argument("name")
    c.add_argument("payload", nargs="?", default="{}")
    return p


def _number(text: str, name: str) -> float:
    try:
        return float(text)
    except ValueError:
        raise SystemExit(f"asv op: {name} must be a number, got {text!r}") from None


def op_main(argv: list[str]) -> int:
    p = _op_parser()
    args = p.parse_args(argv)
    from companion.zenoh_iface import query_json, zenoh_config
    import zenoh

    endpoints = tuple(args.connect or ("tcp/127.0.0.1:7447",))
    session = zenoh.open(zenoh_config("peer", connect=endpoints))
    prefix = f"asv/{args.vehicle_id}"
    try:
        if args.verb == "status":
            if args.once:
                time.sleep(0.3)       # let the session reach its peer
                rep = query_json(session, f"{prefix}/status", timeout_s=args.timeout)
                from companion.executive.component import executive_status
                rep = executive_status(session, prefix, rep)
                if args.text:
                    print(_status_text(rep))
                else:
                    print(json.dumps(rep, indent=1))
                return 0 if rep.get("accepted") else 1
            return _live_status(session, prefix)
        if args.verb == "call":
            try:
                payload = json.loads(args.payload)
            except ValueError:
                print(f"asv op: payload is not JSON: {args.payload!r}", file=sys.stderr)
                return 2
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
        time.sleep(0.3)
        rep = query_json(session, f"{prefix}/cmd/{verb}", payload, timeout_s=args.timeout)
        print(json.dumps(rep))
        return 0 if rep.get("accepted") else 1
    finally:
        session.close()


def _status_text(rep: dict) -> str:
    if not rep.get("accepted"):
        return f"no status: {rep.get('reason')}"
    p, m, ln, b, lk = rep.get("pose", {}), rep.get("mode", {}), rep.get("landed", {}), rep.get("battery", {}), rep.get("link", {})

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


def _live_status(session, prefix: str) -> int:
    """Redraw the latest telemetry and events until Ctrl-C."""
    latest: dict[str, dict] = {}
    events: list[str] = []

    def on_tel(sample) -> None:
        try:
            latest[str(sample.key_expr).rsplit("/", 1)[-1]] = json.loads(sample.payload.to_bytes())
        except ValueError:
            pass

    def on_ev(sample) -> None:
        try:
            e = json.loads(sample.payload.to_bytes())
            events.append(f"{e.get('time_s', 0):8.2f} {e.get('kind')} "
                          + " ".join(f"{k}={v}" for k, v in e.items() if k not in ("time_s", "kind", "wall_time", "source")))
            del events[:-8]
        except ValueError:
            pass

    subs = [session.declare_subscriber(f"{prefix}/telemetry/*", on_tel), session.declare_subscriber(f"{prefix}/events", on_ev),
            session.declare_subscriber(f"{prefix}/executive/intentions", on_tel)]
    try:
        while True:
            rep = {"accepted": bool(latest), "reason": "no telemetry yet", "vehicle_id": prefix.split("/")[1], **latest}
            sys.stdout.write("\x1b[2J\x1b[H" + _status_text(rep) + "\n\nevents:\n" + "\n".join(events) + "\n")
            sys.stdout.flush()
            time.sleep(0.5)
    except KeyboardInterrupt:
        return 0
    finally:
        for s in subs:
            s.undeclare()


def demo_main(argv: list[str]) -> int:
    from companion import demo

    return demo.main(argv)
