"""``asv bench <area>``: benchmarks that print figures (a table, or one JSON object per figure).

Areas are modules of this package with a ``run(args) -> list[Figure]`` function and an optional
``add_arguments(parser)``.  Benchmarks compare against a baseline measured in the same run.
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
    figures = mod.run(args)
    print_figures(figures, as_json=known.json, title=f"asv bench {known.area}", stream=sys.stdout)
    return 0
