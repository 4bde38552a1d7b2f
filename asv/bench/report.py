"""Figures printed by benchmarks: a table for people, JSON lines for machines."""

from __future__ import annotations

import json
import math
import platform
import sys
from dataclasses import dataclass, field
from typing import Any, TextIO


@dataclass(frozen=True, slots=True)
class Figure:
    """One measured figure. ``context`` holds whatever makes it comparable (method, world, profile…)."""

    name: str
    value: float
    unit: str
    context: dict[str, Any] = field(default_factory=dict)

    def as_dict(self) -> dict[str, Any]:
        v = self.value
        if isinstance(v, float) and not math.isfinite(v):
            v = None
        return {"name": self.name, "value": v, "unit": self.unit, **self.context}


def percentile(values, q: float) -> float:
    vs = sorted(values)
    if not vs:
        return float("nan")
    k = (len(vs) - 1) * q / 100.0
    lo, hi = int(math.floor(k)), int(math.ceil(k))
    return vs[lo] + (vs[hi] - vs[lo]) * (k - lo)


def print_figures(figures: list[Figure], *, as_json: bool, title: str = "", stream: TextIO = sys.stdout) -> None:
    if as_json:
        for f in figures:
            stream.write(json.dumps(f.as_dict()) + "\n")
        stream.flush()
        return
    ctx_keys: list[str] = []
    for f in figures:
        for k in f.context:
            if k not in ctx_keys:
                ctx_keys.append(k)
    rows = [[f.name, _fmt(f.value), f.unit] + [str(f.context.get(k, "")) for k in ctx_keys] for f in figures]
    head = ["figure", "value", "unit"] + ctx_keys
    widths = [max(len(str(c)) for c in col) for col in zip(head, *rows)] if rows else [len(h) for h in head]
    if title:
        stream.write(f"{title}  ({platform.node()}, python {platform.python_version()})\n")
    stream.write("  ".join(h.ljust(w) for h, w in zip(head, widths)).rstrip() + "\n")
    stream.write("  ".join("-" * w for w in widths) + "\n")
    for r in rows:
        stream.write("  ".join(c.ljust(w) for c, w in zip(r, widths)).rstrip() + "\n")
    stream.flush()


def _fmt(v: float) -> str:
    if isinstance(v, int):
        return str(v)
    if v is None or (isinstance(v, float) and not math.isfinite(v)):
        return "n/a"
    a = abs(v)
    if a == 0:
        return "0"
    if a >= 1000:
        return f"{v:,.0f}"
    if a >= 10:
        return f"{v:.1f}"
    if a >= 0.01:
        return f"{v:.3f}"
    return f"{v:.2e}"
