"""The plan library's small, safe expression language (context conditions and step arguments).

What it is for: a plan's ``context`` ("airborne and battery_remaining > 0.3"), its ``for_each``
candidate list ("linspace(radius_interval_m[1], radius_interval_m[0], 3)") and the arguments of its
steps ("standoff_m + 0.5") are written as text in ``configs/plan_library.yaml``.  They are parsed with
Python's ``ast`` parser (syntax only) and evaluated here by a small interpreter over a whitelist of
node types: literals, names, dotted names, indexing, arithmetic, comparisons, ``and`` / ``or`` /
``not``, ``x if c else y``, lists and calls to the functions in ``FUNCTIONS``.  Nothing is ever passed
to ``eval``; attribute access is only a dotted *name* lookup (``inspected.valve_panel``), never a
Python attribute.

Consumes: the expression text, and at evaluation time a lookup function from names to values
(task arguments and ``for_each`` variables first, then beliefs).  Produces: ``Expr`` objects (parsed
once, at load time, so syntax errors are load errors) and plain values; ``ExprError`` on any problem.
"""

from __future__ import annotations

import ast
import math
from dataclasses import dataclass, field
from typing import Any, Callable

from asv_common.yamlio import excerpt


class ExprError(ValueError):
    """An expression cannot be parsed or evaluated (unknown name, bad type, forbidden construct)."""


def _linspace(lo, hi, n) -> list[float]:
    n = int(n)
    if n < 1:
        raise ExprError("linspace needs n >= 1")
    if n == 1:
        return [float(lo)]
    return [float(lo) + (float(hi) - float(lo)) * i / (n - 1) for i in range(n)]


def _dist(a, b) -> float:
    if len(a) < 3 or len(b) < 3:
        raise ExprError("dist needs two points of 3 coordinates")
    return math.dist([float(x) for x in a[:3]], [float(x) for x in b[:3]])


FUNCTIONS: dict[str, Callable[..., Any]] = {
    "len": len, "min": min, "max": max, "abs": abs, "round": round,
    "linspace": _linspace, "dist": _dist,
    "list": list, "reversed": lambda xs: list(reversed(list(xs))),
}

_BINOPS = {
    ast.Add: lambda a, b: a + b, ast.Sub: lambda a, b: a - b, ast.Mult: lambda a, b: a * b,
    ast.Div: lambda a, b: a / b, ast.Mod: lambda a, b: a % b, ast.FloorDiv: lambda a, b: a // b,
}
_CMPOPS = {
    ast.Eq: lambda a, b: a == b, ast.NotEq: lambda a, b: a != b, ast.Lt: lambda a, b: a < b,
    ast.LtE: lambda a, b: a <= b, ast.Gt: lambda a, b: a > b, ast.GtE: lambda a, b: a >= b,
    ast.In: lambda a, b: a in b, ast.NotIn: lambda a, b: a not in b,
}
_CONSTANT_NAMES = {"true": True, "false": False, "True": True, "False": False, "None": None, "null": None}


def _dotted(node: ast.AST) -> str | None:
    """``a.b.c`` as the string 'a.b.c', or None when the node is not a plain dotted name."""
    if isinstance(node, ast.Name):
        return node.id
    if isinstance(node, ast.Attribute):
        base = _dotted(node.value)
        return f"{base}.{node.attr}" if base is not None else None
    return None


def _check(node: ast.AST, source: str, names: set[str]) -> None:
    """Reject every construct outside the whitelist; collect the free names used."""
    if isinstance(node, ast.Expression):
        _check(node.body, source, names)
    elif isinstance(node, ast.Constant):
        if not isinstance(node.value, (int, float, str, bool, type(None))):
            raise ExprError(f"{source!r}: constant {node.value!r} is not allowed")
    elif isinstance(node, (ast.Name, ast.Attribute)):
        d = _dotted(node)
        if d is None:
            raise ExprError(f"{source!r}: only dotted names may use '.'")
        if any(part.startswith("_") for part in d.split(".")):
            raise ExprError(f"{source!r}: names may not start with '_'")
        if d not in _CONSTANT_NAMES:
            names.add(d)
    elif isinstance(node, ast.BoolOp):
        for v in node.values:
            _check(v, source, names)
    elif isinstance(node, ast.UnaryOp):
        if not isinstance(node.op, (ast.Not, ast.USub, ast.UAdd)):
            raise ExprError(f"{source!r}: operator {type(node.op).__name__} is not allowed")
        _check(node.operand, source, names)
    elif isinstance(node, ast.BinOp):
        if type(node.op) not in _BINOPS:
            raise ExprError(f"{source!r}: operator {type(node.op).__name__} is not allowed")
        _check(node.left, source, names)
        _check(node.right, source, names)
    elif isinstance(node, ast.Compare):
        if any(type(op) not in _CMPOPS for op in node.ops):
            raise ExprError(f"{source!r}: comparison not allowed (use == != < <= > >= in, not in)")
        _check(node.left, source, names)
        for c in node.comparators:
            _check(c, source, names)
    elif isinstance(node, ast.IfExp):
        for v in (node.test, node.body, node.orelse):
            _check(v, source, names)
    elif isinstance(node, ast.Subscript):
        _check(node.value, source, names)
        if isinstance(node.slice, ast.Slice):
            raise ExprError(f"{source!r}: slices are not allowed")
        _check(node.slice, source, names)
    elif isinstance(node, (ast.List, ast.Tuple)):
        for e in node.elts:
            _check(e, source, names)
    elif isinstance(node, ast.Call):
        if not isinstance(node.func, ast.Name) or node.func.id not in FUNCTIONS:
            raise ExprError(f"{source!r}: only these functions may be called: {sorted(FUNCTIONS)}")
        if node.keywords:
            raise ExprError(f"{source!r}: keyword arguments are not allowed")
        for a in node.args:
            _check(a, source, names)
    else:
        raise ExprError(f"{source!r}: {type(node).__name__} is not allowed in a plan expression")


@dataclass(frozen=True, slots=True)
class Expr:
    """A parsed expression; ``names`` are the free (dotted) names it reads."""

    source: str
    tree: ast.Expression = field(compare=False, repr=False)
    names: frozenset[str] = field(compare=False)

    def evaluate(self, lookup: Callable[[str], Any]) -> Any:
        try:
            return _eval(self.tree.body, lookup)
        except ExprError:
            raise
        except (TypeError, ValueError, IndexError, KeyError, ZeroDivisionError, AttributeError) as exc:
            raise ExprError(f"{self.source!r}: {type(exc).__name__}: {exc}") from None


#: Longest expression accepted (characters): a plan's condition is a line, not a program; this also
#: bounds the nesting, so neither the parser nor the checker can run out of stack.
MAX_EXPR_CHARS = 500


def parse_expr(source: Any) -> Expr:
    """Parse an expression (a string; numbers and booleans are accepted as constants)."""
    if isinstance(source, bool):
        source = "true" if source else "false"
    elif isinstance(source, (int, float)):
        source = repr(source)
    if not isinstance(source, str) or not source.strip():
        raise ExprError(f"expected an expression string, got {excerpt(source)}")
    if len(source) > MAX_EXPR_CHARS:
        raise ExprError(f"expression of {len(source):,} characters is too long (at most {MAX_EXPR_CHARS}): "
                        f"{excerpt(source)}")
    try:
        tree = ast.parse(source.strip(), mode="eval")
    except SyntaxError as exc:
        raise ExprError(f"{excerpt(source)}: syntax error: {exc.msg}") from None
    except (RecursionError, MemoryError):
        raise ExprError(f"{excerpt(source)}: nested too deeply") from None
    names: set[str] = set()
    try:
        _check(tree, source, names)
    except RecursionError:
        raise ExprError(f"{excerpt(source)}: nested too deeply") from None
    return Expr(source.strip(), tree, frozenset(names))


def _eval(node: ast.AST, lookup: Callable[[str], Any]) -> Any:
    if isinstance(node, ast.Constant):
        return node.value
    if isinstance(node, (ast.Name, ast.Attribute)):
        d = _dotted(node)
        if d in _CONSTANT_NAMES:
            return _CONSTANT_NAMES[d]
        return lookup(d)
    if isinstance(node, ast.BoolOp):
        if isinstance(node.op, ast.And):
            v: Any = True
            for e in node.values:
                v = _eval(e, lookup)
                if not v:
                    return v
            return v
        v = False
        for e in node.values:
            v = _eval(e, lookup)
            if v:
                return v
        return v
    if isinstance(node, ast.UnaryOp):
        v = _eval(node.operand, lookup)
        if isinstance(node.op, ast.Not):
            return not v
        return -v if isinstance(node.op, ast.USub) else +v
    if isinstance(node, ast.BinOp):
        return _BINOPS[type(node.op)](_eval(node.left, lookup), _eval(node.right, lookup))
    if isinstance(node, ast.Compare):
        left = _eval(node.left, lookup)
        for op, comp in zip(node.ops, node.comparators):
            right = _eval(comp, lookup)
            if not _CMPOPS[type(op)](left, right):
                return False
            left = right
        return True
    if isinstance(node, ast.IfExp):
        return _eval(node.body, lookup) if _eval(node.test, lookup) else _eval(node.orelse, lookup)
    if isinstance(node, ast.Subscript):
        base = _eval(node.value, lookup)
        idx = _eval(node.slice, lookup)
        return base[idx]
    if isinstance(node, (ast.List, ast.Tuple)):
        return [_eval(e, lookup) for e in node.elts]
    if isinstance(node, ast.Call):
        return FUNCTIONS[node.func.id](*[_eval(a, lookup) for a in node.args])
    raise ExprError(f"{type(node).__name__} is not allowed")  # unreachable after _check


__all__ = ["Expr", "ExprError", "FUNCTIONS", "parse_expr"]
