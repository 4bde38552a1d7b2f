"""``asv router``: a zenoh router for a fleet, zenoh's own router mode through the eclipse-zenoh dependency.

What it is for: many vehicles on one zenoh network.  Each vehicle's companion is a client of a router
(``zenoh.mode: client``, ``zenoh.connect: [the router]``, ``zenoh.listen: []``); operators (``asv op``, ``asv op
fleet``) connect to the router too; routers on several machines connect to each other (``router.connect``).
Nothing here routes by hand: ``zenoh.open`` with ``mode: "router"`` does it.

Safe by default, as the companion: the shipped ``configs/router.yaml`` listens on loopback only and without
authentication (this machine's processes); a non-loopback endpoint is refused unless authentication is on (the
``security:`` section, the companion's own schema: a users file, a roles file, TLS).  With authentication the router
enforces zenoh access control for the whole fleet (``companion.security.fleet_access_control``): each vehicle
(role ``vehicle``, the user named as its vehicle id) publishes only under its own ``asv/<id>/**``, viewers read,
operators command through keys that carry their own name; ``configs/deploy/router.yaml`` is that deployment.

Config (YAML; every error names file:line: field)::

    router:
      listen: ["tcp/127.0.0.1:7446"]    # where companions and operators connect
      connect: []                       # other routers (several machines)
      multicast_scouting: false
    security: {...}                     # as in configs/companion.yaml (users_file, roles_file, tls_*)

``asv router [--config FILE] [--listen EP]... [--connect EP]... [--print-config]``: prints ``asv router: ready
listen=...`` on stderr once the session is open, runs until SIGTERM / SIGINT, exits 0; 2 on a bad config.
"""

from __future__ import annotations

import argparse
import json
import signal
import sys
import threading
from dataclasses import dataclass, field
from pathlib import Path

from companion.config import SecuritySettings, load_section, setting
from asv_common.yamlio import ConfigError, Fields, load_yaml

READY_MARK = "asv router: ready"
DEFAULT_PORT = 7446


@dataclass(frozen=True, slots=True)
class RouterSettings:
    listen: tuple[str, ...] = setting((f"tcp/127.0.0.1:{DEFAULT_PORT}",),
                                      doc="endpoints to listen on (loopback by default: this machine's companions)")
    connect: tuple[str, ...] = setting((), doc="other routers to connect to (a fleet across machines)")
    multicast_scouting: bool = setting(False, doc="multicast scouting (off: explicit endpoints only)")


@dataclass(frozen=True, slots=True)
class RouterConfig:
    router: RouterSettings = field(default_factory=RouterSettings)
    security: SecuritySettings = field(default_factory=SecuritySettings)
    source: str = "<defaults>"


def default_router_config_path() -> Path:
    from asv_common.resources import config_path
    return config_path("router.yaml")


def load_router_config(path: str | Path | None) -> RouterConfig:
    """Load and validate (``ConfigError`` naming file:line: field); ``None`` = the shipped configs/router.yaml."""
    path = default_router_config_path() if path is None else Path(path)
    data = load_yaml(path) or {}
    top = Fields(data, str(path))
    router = load_section(RouterSettings, top.sub("router")) if top.has("router") else RouterSettings()
    security = load_section(SecuritySettings, top.sub("security")) if top.has("security") else SecuritySettings()
    top.done()
    from companion.cli import zenoh_endpoint_problem
    for name, eps in (("router.listen", router.listen), ("router.connect", router.connect)):
        for ep in eps:
            why = zenoh_endpoint_problem(ep)
            if why:
                raise ConfigError(f"{str(ep)[:60]!r}: {why}", source=str(path), field=name)
    if not router.listen and not router.connect:
        raise ConfigError("a router needs at least one listen or connect endpoint", source=str(path),
                          field="router.listen")
    return RouterConfig(router, security, str(path))


def router_zenoh_entries(cfg: RouterConfig, *, listen: tuple[str, ...], connect: tuple[str, ...]) -> dict:
    """Every zenoh config key (json5 path -> value) of the router session; ``SecurityError`` when unsafe."""
    from companion.security import fleet_access_control, resolve_access, zenoh_config_entries
    base = Path(cfg.source).resolve().parent if not cfg.source.startswith("<") else None
    access = resolve_access(cfg.security, listen=listen, connect=connect, base_dir=base)
    out: dict = {"mode": "router", "scouting/multicast/enabled": bool(cfg.router.multicast_scouting),
                 "listen/endpoints": list(listen), "connect/endpoints": list(connect)}
    # authentication and TLS as the companion's (the vehicle id only names the companion's own ACL, replaced here)
    entries = zenoh_config_entries(access, cfg.security, "router", base_dir=base)
    entries.pop("access_control", None)
    out.update(entries)
    if access.users or cfg.security.tls_mtls:
        out["access_control"] = fleet_access_control(access, tls=bool(cfg.security.tls_mtls))
    return out


def open_router(entries: dict):
    import zenoh
    c = zenoh.Config()
    for key, value in entries.items():
        c.insert_json5(key, json.dumps(value))
    return zenoh.open(c)


def _parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="asv router", description="a zenoh router for a fleet of companions and "
                                "operators (zenoh's router mode)")
    p.add_argument("--config", help="router config YAML (default: the shipped configs/router.yaml, loopback)")
    p.add_argument("--listen", action="append", default=None, metavar="ENDPOINT",
                   help="listen here instead of the config's router.listen (repeatable)")
    p.add_argument("--connect", action="append", default=None, metavar="ENDPOINT",
                   help="connect to this router instead of the config's router.connect (repeatable)")
    p.add_argument("--print-config", action="store_true",
                   help="print the zenoh configuration (passwords masked) and exit")
    return p


def main(argv: list[str]) -> int:
    args = _parser().parse_args(argv)
    from companion.cli import zenoh_endpoint_problem
    from companion.security import SecurityError
    try:
        cfg = load_router_config(args.config)
        for opt, eps in (("--listen", args.listen or ()), ("--connect", args.connect or ())):
            for ep in eps:
                if zenoh_endpoint_problem(ep):
                    raise ConfigError(f"{opt} {ep[:60]!r}: {zenoh_endpoint_problem(ep)}")
        listen = tuple(args.listen) if args.listen else cfg.router.listen
        connect = tuple(args.connect) if args.connect else cfg.router.connect
        entries = router_zenoh_entries(cfg, listen=listen, connect=connect)
    except SecurityError as exc:
        print(f"asv router: security: {exc}", file=sys.stderr)
        return 2
    except ConfigError as exc:
        print(f"asv router: config error: {exc}", file=sys.stderr)
        return 2
    if args.print_config:
        shown = json.loads(json.dumps(entries))
        up = shown.get("transport/auth/usrpwd")
        if isinstance(up, dict) and "password" in up:
            up["password"] = "***"
        print(json.dumps(shown, indent=1))
        return 0
    try:
        session = open_router(entries)
    except Exception as exc:      # zenoh's own error (Rust-side text): say which endpoints were asked
        print(f"asv router: zenoh could not open with listen={list(listen)} connect={list(connect)}: "
              f"{str(exc)[:300]}", file=sys.stderr)
        return 2
    stop = threading.Event()
    for sig in (signal.SIGTERM, signal.SIGINT):
        signal.signal(sig, lambda *_: stop.set())
    print(f"{READY_MARK} listen={','.join(listen)} connect={','.join(connect) or '-'} "
          f"zid={session.info.zid()} auth={'on' if 'transport/auth/usrpwd' in entries else 'off'} "
          f"acl={'on' if 'access_control' in entries else 'off'}", file=sys.stderr, flush=True)
    try:
        while not stop.wait(0.5):
            pass
    finally:
        session.close()
    return 0


__all__ = ["READY_MARK", "RouterConfig", "RouterSettings", "load_router_config", "main", "open_router",
           "router_zenoh_entries"]
