"""YAML loading that remembers where every key came from, for errors that name the file, line and field.

Consumes: a YAML file path or text.  Produces: plain Python data in which every mapping is a
``LineDict`` (a ``dict`` that also knows the line of each key) and ``ConfigError`` exceptions that say
``file:line: field.path: what is wrong``.

Used by every validated file a user touches (worlds, profiles, missions, plan library, companion and
sim configs).  It lives in ``mapper/`` because both the simulator and the companion may import it
(see docs/DESIGN-notes.md).
"""

from __future__ import annotations

import math
from pathlib import Path
from typing import Any, Iterable

import yaml


class ConfigError(ValueError):
    """A user-facing file is wrong.  The message names the file, the line and the field."""

    def __init__(self, message: str, *, source: str = "", line: int | None = None, field: str = ""):
        self.source = source
        self.line = line
        self.field = field
        where = source
        if line is not None:
            where = f"{where}:{line}" if where else f"line {line}"
        prefix = ": ".join(p for p in (where, field) if p)
        super().__init__(f"{prefix}: {message}" if prefix else message)


class LineDict(dict):
    """A dict that remembers the 1-based line of each key (and of itself)."""

    line: int | None = None
    key_lines: dict

    def line_of(self, key: str) -> int | None:
        return self.key_lines.get(key, self.line)


class _LineLoader(yaml.SafeLoader):
    pass


def _construct_mapping(loader: _LineLoader, node: yaml.MappingNode) -> LineDict:
    loader.flatten_mapping(node)
    out = LineDict()
    out.line = node.start_mark.line + 1
    out.key_lines = {}
    for key_node, value_node in node.value:
        key = loader.construct_object(key_node, deep=True)
        if key in out:
            raise ConfigError("duplicate key", line=key_node.start_mark.line + 1, field=str(key))
        out[key] = loader.construct_object(value_node, deep=True)
        out.key_lines[key] = key_node.start_mark.line + 1
    return out


_LineLoader.add_constructor(yaml.resolver.BaseResolver.DEFAULT_MAPPING_TAG, _construct_mapping)


def load_yaml_text(text: str, source: str = "<text>") -> Any:
    try:
        return yaml.load(text, Loader=_LineLoader)  # noqa: S506 - SafeLoader subclass
    except ConfigError as exc:
        raise ConfigError(str(exc).split(": ", 1)[-1], source=source, line=exc.line, field=exc.field) from None
    except yaml.YAMLError as exc:
        mark = getattr(exc, "problem_mark", None)
        line = mark.line + 1 if mark is not None else None
        problem = getattr(exc, "problem", None) or str(exc)
        raise ConfigError(f"not valid YAML: {problem}", source=source, line=line) from None


def load_yaml(path: str | Path) -> Any:
    path = Path(path)
    try:
        text = path.read_text(encoding="utf-8")
    except OSError as exc:
        raise ConfigError(f"cannot read file: {exc.strerror}", source=str(path)) from None
    return load_yaml_text(text, source=str(path))


class Fields:
    """Typed, strict access to one mapping of a user file.

    ``f = Fields(mapping, source, "objects[2]")``; ``f.float("radius_m", min=0)``; ``f.done()`` raises
    on any key that was not read (unknown keys are an error, never ignored).
    """

    def __init__(self, data: Any, source: str, path: str = "", line: int | None = None):
        self.source = source
        self.path = path
        if not isinstance(data, dict):
            raise ConfigError(f"expected a mapping, got {type(data).__name__}", source=source,
                              line=line, field=path or "<top>")
        self.data = data
        self.line = getattr(data, "line", line)
        self._read: set[str] = set()

    def _field(self, key: str) -> str:
        return f"{self.path}.{key}" if self.path else key

    def error(self, key: str, message: str) -> ConfigError:
        line = self.data.line_of(key) if isinstance(self.data, LineDict) else self.line
        return ConfigError(message, source=self.source, line=line, field=self._field(key))

    def has(self, key: str) -> bool:
        return key in self.data

    def raw(self, key: str, default: Any = ..., ) -> Any:
        self._read.add(key)
        if key not in self.data:
            if default is ...:
                raise self.error(key, "missing required field")
            return default
        return self.data[key]

    def str(self, key: str, default: Any = ..., choices: Iterable[str] | None = None) -> str:
        v = self.raw(key, default)
        if v is default and default is not ...:
            return v
        if not isinstance(v, str) or not v:
            raise self.error(key, f"expected a non-empty string, got {v!r}")
        if choices is not None and v not in choices:
            raise self.error(key, f"{v!r} is not one of {sorted(choices)}")
        return v

    def bool(self, key: str, default: Any = ...) -> bool:
        v = self.raw(key, default)
        if not isinstance(v, bool):
            raise self.error(key, f"expected true or false, got {v!r}")
        return v

    def float(self, key: str, default: Any = ..., *, min: float | None = None, max: float | None = None,
              exclusive_min: bool = False) -> float:
        v = self.raw(key, default)
        if v is None and default is None:
            return None  # type: ignore[return-value]
        return check_number(v, self.error, key, min=min, max=max, exclusive_min=exclusive_min)

    def int(self, key: str, default: Any = ..., *, min: int | None = None, max: int | None = None) -> int:
        v = self.raw(key, default)
        if isinstance(v, bool) or not isinstance(v, int):
            raise self.error(key, f"expected an integer, got {v!r}")
        if min is not None and v < min:
            raise self.error(key, f"{v} is below the minimum {min}")
        if max is not None and v > max:
            raise self.error(key, f"{v} is above the maximum {max}")
        return v

    def vec(self, key: str, n: int, default: Any = ..., *, min: float | None = None,
            exclusive_min: bool = False) -> tuple[float, ...]:
        v = self.raw(key, default)
        if v is default and default is not ...:
            return v
        if not isinstance(v, (list, tuple)) or len(v) != n:
            raise self.error(key, f"expected a list of {n} numbers, got {v!r}")
        return tuple(check_number(x, self.error, key, min=min, exclusive_min=exclusive_min) for x in v)

    def sub(self, key: str, default: Any = ...) -> "Fields":
        v = self.raw(key, default)
        line = self.data.line_of(key) if isinstance(self.data, LineDict) else self.line
        return Fields(v, self.source, self._field(key), line=line)

    def list(self, key: str, default: Any = ...) -> list:
        v = self.raw(key, default)
        if not isinstance(v, list):
            raise self.error(key, f"expected a list, got {type(v).__name__}")
        return v

    def done(self) -> None:
        extra = [k for k in self.data if k not in self._read]
        if extra:
            raise self.error(str(extra[0]), "unknown field (allowed: "
                             + ", ".join(sorted(self._read)) + ")")


def check_number(v: Any, error, key: str, *, min: float | None = None, max: float | None = None,
                 exclusive_min: bool = False) -> float:
    if isinstance(v, bool) or not isinstance(v, (int, float)):
        raise error(key, f"expected a number, got {v!r}")
    v = float(v)
    if not math.isfinite(v):
        raise error(key, f"expected a finite number, got {v!r}")
    if min is not None and (v < min or (exclusive_min and v == min)):
        raise error(key, f"{v:g} must be {'>' if exclusive_min else '>='} {min:g}")
    if max is not None and v > max:
        raise error(key, f"{v:g} must be <= {max:g}")
    return v
