"""Figures printed by benchmarks: a table for people, JSON lines for machines; ``progress`` for the long ones."""

from __future__ import annotations

import json
import math
import platform
import sys
from contextlib import contextmanager
from dataclasses import dataclass, field
from typing import Any, Iterator, TextIO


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


def _eta_column():
    from rich.progress import ProgressColumn
    from rich.text import Text

    class MeanPaceEta(ProgressColumn):
        """Time left at the mean pace of the steps done so far (rich's own ETA needs several steps within 30 s;
        a flight or a mission task takes longer)."""

        def render(self, task) -> Text:
            if not task.completed or task.elapsed is None or task.finished:
                return Text("ETA -:--")
            left = task.elapsed / task.completed * (task.total - task.completed)
            return Text(f"ETA {int(left // 60)}:{int(left % 60):02d}")
    return MeanPaceEta


def __getattr__(name: str):
    if name == "MeanPaceEta":          # rich is imported only when a progress bar is shown
        return _eta_column()
    raise AttributeError(name)


class _Bar:
    def __init__(self, bar, task):
        self._bar = bar
        self._task = task

    def describe(self, text: str) -> None:
        self._bar.update(self._task, description=text)

    def advance(self, n: int = 1) -> None:
        self._bar.advance(self._task, n)


@contextmanager
def progress(total: int, what: str) -> Iterator[_Bar]:
    """A progress bar on stderr (the figures go to stdout) with the current step, steps done, elapsed time and
    an ETA, for benchmarks that take minutes; nothing when stderr is not a terminal."""
    from rich.console import Console
    from rich.progress import BarColumn, MofNCompleteColumn, Progress, TextColumn, TimeElapsedColumn
    console = Console(stderr=True)
    bar = Progress(TextColumn("{task.description:<32.32}"), BarColumn(bar_width=30), MofNCompleteColumn(),
                   TextColumn(what), TimeElapsedColumn(), _eta_column()(),
                   console=console, disable=not console.is_terminal)
    task = bar.add_task("starting", total=max(1, total))
    with bar:
        yield _Bar(bar, task)
