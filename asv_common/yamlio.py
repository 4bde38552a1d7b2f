"""YAML loading that remembers where every key came from, for errors that name the file, line and field.

Consumes: a YAML file path or text.  Produces: plain Python data in which every mapping is a
``LineDict`` (a ``dict`` that also knows the line of each key) and ``ConfigError`` exceptions that say
``file:line: field.path: what is wrong``.

Used by every validated file a user touches (worlds, profiles, missions, plan library, companion and
sim configs).  Hostile or broken input is a ``ConfigError``, never a traceback and never a runaway:

- the input is capped at ``MAX_INPUT_BYTES`` (4 MiB) before anything is parsed;
- a file that is not UTF-8 is refused with the line of the first bad byte;
- nesting deeper than ``MAX_DEPTH`` is refused while composing (no ``RecursionError``);
- aliases are counted while composing: a document whose expanded size (every alias counted as the
  nodes it stands for) passes ``MAX_EXPANDED_NODES`` is refused at once, so an alias bomb of a few
  hundred bytes never expands; a recursive alias (``&a [*a]``) is refused;
- mapping keys must be single values (``? [a]: 1`` is refused); a key given twice in one mapping is
  an error, while keys brought in by a YAML merge (``<<: *base``) may be overridden, as YAML means;
- every value an error echoes is cut to ``EXCERPT_CHARS`` characters (``excerpt``), and no message is
  longer than ``MAX_MESSAGE_CHARS``;
- unknown keys are an error that lists every allowed key (``Fields.done``).
"""

from __future__ import annotations

import math
from pathlib import Path
from typing import Any, Iterable, Iterator

import yaml
from yaml.events import AliasEvent

#: Largest input read (bytes).  Every user file of this project is far smaller.
MAX_INPUT_BYTES = 4 * 1024 * 1024
#: Deepest nesting of mappings and lists accepted.
MAX_DEPTH = 64
#: Largest document size, counting every node an alias stands for (an alias bomb stops here).
MAX_EXPANDED_NODES = 1_000_000
#: How much of a value an error message echoes.
EXCERPT_CHARS = 80
#: Longest error message (a backstop: the excerpt keeps messages short already).
MAX_MESSAGE_CHARS = 600

_MERGE_TAG = "tag:yaml.org,2002:merge"


def excerpt(value: Any, limit: int = EXCERPT_CHARS) -> str:
    """A short ``repr``-like text of ``value``: at most ``limit`` characters, built without walking
    more of a (possibly huge, possibly shared) structure than it shows."""
    out: list[str] = []
    size = 0
    for piece in _repr_pieces(value, 0):
        out.append(piece)
        size += len(piece)
        if size > limit:
            break
    text = "".join(out)
    return text if len(text) <= limit else text[: max(limit - 3, 1)] + "..."


def _cut(text: str, limit: int = EXCERPT_CHARS) -> str:
    return text if len(text) <= limit else text[: limit - 3] + "..."


def _repr_pieces(v: Any, depth: int) -> Iterator[str]:
    if depth > 8:
        yield "..."
        return
    if isinstance(v, dict):
        yield "{"
        for i, (k, x) in enumerate(v.items()):
            if i:
                yield ", "
            yield from _repr_pieces(k, depth + 1)
            yield ": "
            yield from _repr_pieces(x, depth + 1)
        yield "}"
    elif isinstance(v, (list, tuple)):
        yield "["
        for i, x in enumerate(v):
            if i:
                yield ", "
            yield from _repr_pieces(x, depth + 1)
        yield "]"
    elif isinstance(v, (str, bytes)):
        yield repr(v[: EXCERPT_CHARS + 1])
    else:
        yield repr(v)[: EXCERPT_CHARS + 1]


class ConfigError(ValueError):
    """A user-facing file is wrong.  The message names the file, the line and the field.

    ``problem`` is the message without its ``file:line: field`` prefix.
    """

    def __init__(self, message: str, *, source: str = "", line: int | None = None, field: str = ""):
        if len(message) > MAX_MESSAGE_CHARS:
            message = message[: MAX_MESSAGE_CHARS - 3] + "..."
        self.problem = message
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


def _line(mark) -> int | None:
    return None if mark is None else mark.line + 1


class _LineLoader(yaml.SafeLoader):
    """SafeLoader that bounds depth and alias expansion while composing, and records key lines."""

    def __init__(self, stream):
        super().__init__(stream)
        self._depth = 0
        self._expanded = 0
        self._anchor_sizes: dict[str, int] = {}
        self._open_anchors: set[str] = set()

    def _count(self, n: int, mark) -> None:
        self._expanded += n
        if self._expanded > MAX_EXPANDED_NODES:
            raise ConfigError(f"document too large: more than {MAX_EXPANDED_NODES:,} values once its "
                              "aliases are expanded (an alias bomb?)", line=_line(mark))

    def compose_node(self, parent, index):
        event = self.peek_event()
        if isinstance(event, AliasEvent):
            anchor = event.anchor
            if anchor in self._open_anchors:
                raise ConfigError(f"alias *{anchor} refers to the value that contains it (recursive alias)",
                                  line=_line(event.start_mark))
            self._count(self._anchor_sizes.get(anchor, 1), event.start_mark)
            return super().compose_node(parent, index)
        self._depth += 1
        if self._depth > MAX_DEPTH:
            raise ConfigError(f"nested deeper than {MAX_DEPTH} levels", line=_line(event.start_mark))
        anchor = getattr(event, "anchor", None)
        start = self._expanded
        self._count(1, event.start_mark)
        if anchor is not None:
            self._open_anchors.add(anchor)
        node = super().compose_node(parent, index)
        if anchor is not None:
            self._open_anchors.discard(anchor)
            self._anchor_sizes[anchor] = self._expanded - start
        self._depth -= 1
        return node

    def construct_object(self, node, deep=False):
        try:
            return super().construct_object(node, deep=deep)
        except (ConfigError, yaml.YAMLError):
            raise
        except (ValueError, TypeError, AttributeError, OverflowError, IndexError, KeyError) as exc:
            # SafeConstructor's converters (timestamps, ints, base64 ...) fail on malformed scalars
            raise ConfigError(f"cannot read this value ({_cut(str(exc))})",
                              line=_line(node.start_mark)) from None


def _construct_mapping(loader: _LineLoader, node: yaml.MappingNode) -> LineDict:
    n_own = sum(1 for k, _v in node.value if k.tag != _MERGE_TAG)
    loader.flatten_mapping(node)
    n_merged = len(node.value) - n_own        # flatten_mapping puts merged pairs first
    out = LineDict()
    out.line = node.start_mark.line + 1
    out.key_lines = {}
    own: set = set()
    for i, (key_node, value_node) in enumerate(node.value):
        key = loader.construct_object(key_node, deep=True)
        line = key_node.start_mark.line + 1
        if isinstance(key, (dict, list, set)):
            raise ConfigError(f"a key must be a single value (text or a number), not a "
                              f"{'mapping' if isinstance(key, dict) else type(key).__name__}: {excerpt(key)}",
                              line=line)
        try:
            hash(key)
        except TypeError:
            raise ConfigError(f"a key must be a single value (text or a number), got {excerpt(key)}",
                              line=line) from None
        if i >= n_merged:
            if key in own:
                raise ConfigError("duplicate key", line=line, field=_cut(str(key), 60))
            own.add(key)
        out[key] = loader.construct_object(value_node, deep=True)   # later pairs override merged ones
        out.key_lines[key] = line
    return out


_LineLoader.add_constructor(yaml.resolver.BaseResolver.DEFAULT_MAPPING_TAG, _construct_mapping)


def load_yaml_text(text: str, source: str = "<text>") -> Any:
    """Parse YAML text (see the module docstring for the limits); ``ConfigError`` on any problem."""
    if not isinstance(text, str):
        raise ConfigError(f"expected text, got {type(text).__name__}", source=source)
    if len(text) > MAX_INPUT_BYTES:
        raise ConfigError(f"larger than {MAX_INPUT_BYTES // (1024 * 1024)} MiB: not a configuration file",
                          source=source)
    loader = _LineLoader(text)
    try:
        return loader.get_single_data()
    except ConfigError as exc:
        raise ConfigError(exc.problem, source=source, line=exc.line, field=exc.field) from None
    except yaml.YAMLError as exc:
        mark = getattr(exc, "problem_mark", None)
        problem = getattr(exc, "problem", None) or str(exc)
        raise ConfigError(f"not valid YAML: {_cut(str(problem), 200)}", source=source, line=_line(mark)) from None
    except RecursionError:     # a structure the depth bound did not catch (never seen): still no traceback
        raise ConfigError(f"nested too deeply (limit {MAX_DEPTH} levels)", source=source) from None
    finally:
        loader.dispose()


def decode_utf8(data: bytes, source: str) -> str:
    """Bytes of a user file as text; ``ConfigError`` naming the line of the first byte that is not UTF-8."""
    try:
        return data.decode("utf-8-sig")
    except UnicodeDecodeError as exc:
        line = data.count(b"\n", 0, exc.start) + 1
        raise ConfigError(f"not UTF-8 text (byte 0x{data[exc.start]:02x} at offset {exc.start})",
                          source=source, line=line) from None


def read_text_capped(path: str | Path, limit: int = MAX_INPUT_BYTES) -> str:
    """A user file's text: at most ``limit`` bytes are read (a larger file, or a device such as
    ``/dev/zero``, is refused), and it must be UTF-8."""
    path = Path(path)
    try:
        with open(path, "rb") as fh:
            data = fh.read(limit + 1)
    except OSError as exc:
        raise ConfigError(f"cannot read file: {exc.strerror or exc}", source=str(path)) from None
    if len(data) > limit:
        raise ConfigError(f"larger than {limit // (1024 * 1024)} MiB: not a configuration file", source=str(path))
    return decode_utf8(data, str(path))


def load_yaml(path: str | Path) -> Any:
    """Read and parse a YAML file (capped, UTF-8, bounded; see the module docstring)."""
    return load_yaml_text(read_text_capped(path), source=str(path))


class Fields:
    """Typed, strict access to one mapping of a user file.

    ``f = Fields(mapping, source, "objects[2]")``; ``f.float("radius_m", min=0)``; ``f.done()`` raises
    on any key that was not read (unknown keys are an error, never ignored), listing every key this
    mapping allows: those read, those asked about with ``has``, and those declared with ``allow``.
    """

    def __init__(self, data: Any, source: str, path: str = "", line: int | None = None,
                 allowed: Iterable[str] = ()):
        self.source = source
        self.path = path
        if not isinstance(data, dict):
            raise ConfigError(f"expected a mapping, got {type(data).__name__}", source=source,
                              line=line, field=path or "<top>")
        self.data = data
        self.line = getattr(data, "line", line)
        self._read: set[str] = set()
        self._allowed: set[str] = set(allowed)

    def _field(self, key: str) -> str:
        return f"{self.path}.{key}" if self.path else key

    def error(self, key: str, message: str) -> ConfigError:
        line = self.data.line_of(key) if isinstance(self.data, LineDict) else self.line
        name = key if isinstance(key, str) and len(key) <= 60 else excerpt(key, 60)
        return ConfigError(message, source=self.source, line=line, field=self._field(name))

    def allow(self, *keys: str) -> None:
        """Declare keys this mapping may hold even if this reader does not read them all."""
        self._allowed.update(keys)

    def has(self, key: str) -> bool:
        self._allowed.add(key)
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
            raise self.error(key, f"expected a non-empty string, got {excerpt(v)}")
        if choices is not None and v not in choices:
            raise self.error(key, f"{excerpt(v)} is not one of {sorted(choices)}")
        return v

    def bool(self, key: str, default: Any = ...) -> bool:
        v = self.raw(key, default)
        if not isinstance(v, bool):
            raise self.error(key, f"expected true or false, got {excerpt(v)}")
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
            raise self.error(key, f"expected an integer, got {excerpt(v)}")
        if min is not None and v < min:
            raise self.error(key, f"{excerpt(v)} is below the minimum {min}")
        if max is not None and v > max:
            raise self.error(key, f"{excerpt(v)} is above the maximum {max}")
        return v

    def vec(self, key: str, n: int, default: Any = ..., *, min: float | None = None,
            exclusive_min: bool = False) -> tuple[float, ...]:
        v = self.raw(key, default)
        if v is default and default is not ...:
            return v
        if not isinstance(v, (list, tuple)) or len(v) != n:
            raise self.error(key, f"expected a list of {n} numbers, got {excerpt(v)}")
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

    def allowed_keys(self) -> list[str]:
        return sorted(str(k) for k in self._read | self._allowed)

    def done(self) -> None:
        known = self._read | self._allowed
        extra = [k for k in self.data if k not in known]
        if extra:
            raise self.error(extra[0] if isinstance(extra[0], str) else excerpt(extra[0]),
                             "unknown field (allowed: " + ", ".join(self.allowed_keys()) + ")")


def check_number(v: Any, error, key: str, *, min: float | None = None, max: float | None = None,
                 exclusive_min: bool = False) -> float:
    if isinstance(v, bool) or not isinstance(v, (int, float)):
        raise error(key, f"expected a number, got {excerpt(v)}")
    try:
        v = float(v)
    except OverflowError:
        raise error(key, "number too large") from None
    if not math.isfinite(v):
        raise error(key, f"expected a finite number, got {v!r}")
    if min is not None and (v < min or (exclusive_min and v == min)):
        raise error(key, f"{v:g} must be {'>' if exclusive_min else '>='} {min:g}")
    if max is not None and v > max:
        raise error(key, f"{v:g} must be <= {max:g}")
    return v


__all__ = ["ConfigError", "EXCERPT_CHARS", "Fields", "LineDict", "MAX_DEPTH", "MAX_EXPANDED_NODES",
           "MAX_INPUT_BYTES", "MAX_MESSAGE_CHARS", "check_number", "decode_utf8", "excerpt", "load_yaml",
           "load_yaml_text", "read_text_capped"]
