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
    listen: tuple[str, ...] = setting((), doc="endpoints to listen on, e.g. tcp/127.0.0.1:7447")
    connect: tuple[str, ...] = setting((), doc="endpoints to connect to (routers or peers)")
    multicast_scouting: bool = setting(False, doc="multicast scouting (off: explicit endpoints only)")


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


@dataclass(frozen=True, slots=True)
class ShutdownSettings:
    action: str = setting("land", choices=("land", "hold", "none"),
                          doc="what the vehicle does when the companion stops while flying")
    timeout_s: float = setting(5.0, unit="s", min=0.1, max=60, doc="wall time allowed for the safe ending")


@dataclass(frozen=True, slots=True)
class CompanionSettings:
    vehicle_id: str = setting("asv1", doc="name under asv/<vehicle_id>/... on zenoh")
    speed: float = setting(1.0, min=0.01, max=100, exclusive_min=True,
                           doc="vehicle time runs this many times wall time (match asv sim --speed)")
    run_dir: str = setting("runs", doc="parent folder of each run's folder (tlog, events.jsonl)")
    log_format: str = setting("json", choices=("json", "kv"), doc="structured log lines on stderr")


# name -> class or "module:Class".  Add a section: one line here.
SECTIONS: dict[str, Any] = {
    "companion": CompanionSettings,
    "bridge": BridgeSettings,
    "zenoh": ZenohSettings,
    "telemetry": TelemetrySettings,
    "operator": OperatorSettings,
    "shutdown": ShutdownSettings,
}


# ---------------------------------------------------------------------------------------------- loader


def _resolve(spec: Any) -> type:
    if isinstance(spec, str):
        mod, _, name = spec.partition(":")
        return getattr(importlib.import_module(mod), name)
    return spec


def load_section(cls: type, f: Fields) -> Any:
    """Build a section dataclass from a ``Fields`` mapping, with the bounds of its ``setting()`` fields."""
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
        sections[name] = load_section(cls, top.sub(name)) if top.has(name) else cls()
    top.done()
    return CompanionConfig(sections, source)


def load_config(path: str | Path | None) -> CompanionConfig:
    """Load and validate; ``None`` gives all defaults.  Raises ``ConfigError`` naming file:line:field."""
    if path is None:
        return _from_data({}, "<defaults>")
    return _from_data(load_yaml(path), str(path))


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
        walk(_resolve(spec), f"{name}.")
    return "\n".join(lines)
