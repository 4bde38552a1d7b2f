"""``asv bench <area>``: benchmarks that print figures (a table, or one JSON object per figure).

Areas are modules of this package with a ``run(args) -> list[Figure]`` function and an optional
``add_arguments(parser)``.  On a terminal a spinner on stderr says the area is running; an area that takes long
shows its own progress bar (``report.progress``: step, steps done, ETA) and sets ``SHOWS_PROGRESS = True``.
Benchmarks compare against a baseline measured in the same run.
"""

from __future__ import annotations

import argparse
import importlib
import sys

from asv.bench.report import print_figures

AREAS = {
    "sim": "asv.bench.sim",
    "bridge": "asv.bench.bridge",
    "mapper": "asv.bench.mapper",
    "planner": "asv.bench.planner",
    "motion": "asv.bench.motion",
    "executive": "asv.bench.executive",
    "teleop": "asv.bench.teleop",
    "px4": "asv.bench.px4",
    "viz": "asv.bench.viz",
    "fuzz": "asv.bench.fuzz",
    "contact": "asv.bench.contact",
    "soak": "asv.bench.soak",
    "safety": "asv.bench.safety",
    "fleet": "asv.bench.fleet",
}


def main(argv: list[str]) -> int:
    parser = argparse.ArgumentParser(prog="asv bench", description=__doc__.splitlines()[0], add_help=False)
    parser.add_argument("area", choices=sorted(AREAS), nargs="?")
    parser.add_argument("--json", action="store_true", help="one JSON object per figure instead of a table")
    known, rest = parser.parse_known_args(argv)
    if known.area is None:
        parser.print_help()
        return 0 if rest and rest[0] in ("-h", "--help") else 2
    mod = importlib.import_module(AREAS[known.area])
    # the area's parser owns --help, so `asv bench planner --help` lists the planner's options
    sub = argparse.ArgumentParser(prog=f"asv bench {known.area}", parents=[parser], add_help=True)
    if hasattr(mod, "add_arguments"):
        mod.add_arguments(sub)
    args = sub.parse_args(argv)
    from rich.console import Console
    err = Console(stderr=True)
    if err.is_terminal and not getattr(mod, "SHOWS_PROGRESS", False):   # an area with its own bar shows that
        with err.status(f"asv bench {known.area}: measuring (figures follow on stdout)"):
            figures = mod.run(args)
    else:
        figures = mod.run(args)
    print_figures(figures, as_json=known.json, title=f"asv bench {known.area}", stream=sys.stdout)
    if not known.json and hasattr(mod, "summary"):     # an area that compares things prints them side by side too
        text = mod.summary(figures)
        if text:
            sys.stdout.write("\n" + text)
            sys.stdout.flush()
    return 0
