"""The ``asv`` command: one console script, one subcommand per job.

Each subcommand lives with the package that owns it and is imported only when used, so ``asv sim``
never loads the companion and vice versa:

    asv sim        the simulated PX4 vehicle            (sim_autopilot.cli)
    asv companion  the companion service daemon         (companion.cli)
    asv demo       the default inspection mission       (asv.demo: a launcher of asv sim + asv companion)
    asv report     the report of a companion run folder (companion.cli)
    asv op         operator commands over zenoh         (companion.cli)
    asv log        flight logs: .tlog, MCAP, PX4 ULog   (asv.logs; .tlog figures from mavlink_bridge.tlog_cli)
    asv bench      benchmarks: asv bench <area> [--json] (asv.bench.<area>)
    asv router     a zenoh router for a fleet           (asv.router: zenoh's router mode)
    asv fleet      N sims + N companions via a router   (asv.fleet: a launcher, as asv demo)
"""

from __future__ import annotations

import importlib
import sys

COMMANDS = {
    "sim": ("sim_autopilot.cli", "main", "run the simulated PX4 vehicle"),
    "companion": ("companion.cli", "companion_main", "run the companion service"),
    "demo": ("asv.demo", "main", "fly the default inspection mission in simulation"),
    "report": ("companion.cli", "report_main", "write the report of a companion run folder"),
    "op": ("companion.cli", "op_main", "operator commands and status over zenoh"),
    "log": ("asv.logs", "main", "flight logs (.tlog, .mcap, PX4 .ulg): info, convert to MCAP"),
    "bench": ("asv.bench", "main", "benchmarks: asv bench <area> [--json]"),
    "keys": ("asv.keys", "main", "MAVLink 2 signing keys: new, rotate, show"),
    "router": ("asv.router", "main", "a zenoh router for a fleet (zenoh router mode)"),
    "fleet": ("asv.fleet", "main", "N sims and N companions through a router: a fleet on one machine"),
}


def usage() -> str:
    lines = ["usage: asv <command> [options]", "", "commands:"]
    lines += [f"  {name:<10} {help_}" for name, (_m, _f, help_) in COMMANDS.items()]
    lines.append("")
    lines.append("asv <command> --help for the options of one command.")
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> int:
    argv = list(sys.argv[1:] if argv is None else argv)
    if not argv or argv[0] in ("-h", "--help", "help"):
        print(usage())
        return 0 if argv else 2
    name, rest = argv[0], argv[1:]
    if name not in COMMANDS:
        print(f"asv: unknown command {name!r}\n\n{usage()}", file=sys.stderr)
        return 2
    module, func, _ = COMMANDS[name]
    try:
        entry = getattr(importlib.import_module(module), func)
    except (ImportError, AttributeError) as exc:
        print(f"asv {name}: not available: {exc}", file=sys.stderr)
        return 2
    try:
        rc = entry(rest)
    except KeyboardInterrupt:
        return 130
    return int(rc or 0)
