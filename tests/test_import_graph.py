"""The packages import one another only in the direction ../shared/DESIGN.md draws.

Read with ``ast`` (no module is imported or executed), every import statement counts, also the ones
inside functions:

    companion      -> planner, mapper, mavlink_bridge, asv_common   (the one composition root)
    sim_autopilot  -> mapper.frames (the sensor-frame wire format only), asv_common
    planner, mapper, mavlink_bridge -> asv_common
    asv_common     -> nothing of ours (stdlib, numpy, pyyaml, pymavlink)
    asv            -> anything (the command line and the benchmarks)
    nothing imports tests
"""

from __future__ import annotations

import ast
from pathlib import Path

from .conftest import ROOT

OURS = ("asv", "asv_common", "companion", "mapper", "mavlink_bridge", "planner", "sim_autopilot", "tests")
PRODUCTION = OURS[:-1]

#: package -> the packages (or exact modules) of ours it may import besides itself
ALLOWED: dict[str, tuple[str, ...]] = {
    "asv_common": (),
    "mapper": ("asv_common",),
    "planner": ("asv_common",),
    "mavlink_bridge": ("asv_common",),
    "sim_autopilot": ("asv_common", "mapper.frames"),
    "companion": ("asv_common", "mapper", "planner", "mavlink_bridge"),
    "asv": ("asv_common", "companion", "mapper", "mavlink_bridge", "planner", "sim_autopilot"),
}

#: Known edges against the rules, each with the reason it is still there.  Empty it; do not add to it.
KNOWN_VIOLATIONS: set[tuple[str, str]] = set()   # none: keep it that way


def _module_of(path: Path) -> str:
    rel = path.relative_to(ROOT).with_suffix("")
    parts = list(rel.parts)
    if parts[-1] == "__init__":
        parts = parts[:-1]
    return ".".join(parts)


def _imports(path: Path, module: str | None = None) -> list[tuple[int, str]]:
    """(line, imported module) for every import in a file, relative imports resolved (``module``: the
    file's dotted name, by default from its place under the repository)."""
    tree = ast.parse(path.read_text(encoding="utf-8"), filename=str(path))
    here = (module or _module_of(path)).split(".")
    package = here if path.name == "__init__.py" else here[:-1]
    out = []
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            out.extend((node.lineno, a.name) for a in node.names)
        elif isinstance(node, ast.ImportFrom):
            if node.level:
                base = package[: len(package) - (node.level - 1)]
                mod = ".".join(base + ([node.module] if node.module else []))
            else:
                mod = node.module or ""
            # "from mapper import frames" imports the module mapper.frames
            out.append((node.lineno, mod))
            out.extend((node.lineno, f"{mod}.{a.name}") for a in node.names if a.name != "*")
    return out


def _allowed(src_pkg: str, target: str) -> bool:
    top = target.split(".")[0]
    if top not in OURS or top == src_pkg:
        return True
    for rule in ALLOWED[src_pkg]:
        if target == rule or target.startswith(rule + "."):
            return True
    return False


def _edges():
    for pkg in PRODUCTION:
        for path in sorted((ROOT / pkg).rglob("*.py")):
            rel = path.relative_to(ROOT).as_posix()
            for line, target in _imports(path):
                yield pkg, rel, line, target


def test_imports_follow_the_design_direction():
    bad = []
    seen_known = set()
    for pkg, rel, line, target in _edges():
        if _allowed(pkg, target):
            continue
        # "from mapper import frames" also yields "mapper": judge the most specific name only
        if any(t.startswith(target + ".") and _allowed(pkg, t) for _p, r, ln, t in _edges_at(rel, line)):
            continue
        if (rel, target) in KNOWN_VIOLATIONS or (rel, target.rsplit(".", 1)[0]) in KNOWN_VIOLATIONS:
            seen_known.add((rel, target if (rel, target) in KNOWN_VIOLATIONS else target.rsplit(".", 1)[0]))
            continue
        bad.append(f"{rel}:{line}: {pkg} imports {target}")
    assert not bad, "imports against ../shared/DESIGN.md:\n" + "\n".join(sorted(set(bad)))
    stale = KNOWN_VIOLATIONS - seen_known
    assert not stale, f"allow-listed violations that are gone: remove them from KNOWN_VIOLATIONS: {sorted(stale)}"


def _edges_at(rel: str, line: int):
    path = ROOT / rel
    pkg = rel.split("/")[0]
    return [(pkg, rel, ln, t) for ln, t in _imports(path) if ln == line]


def test_the_checker_sees_lazy_relative_and_from_imports(tmp_path):
    """The reader finds imports in functions, relative ones and from-imports (else the test above proves
    nothing)."""
    src = ("import os\nfrom . import sibling\n\ndef f():\n    from companion.app import App\n"
           "    import planner.rrt as r\n")
    p = tmp_path / "probe.py"
    p.write_text(src, encoding="utf-8")
    got = {t for _ln, t in _imports(p, "mapper.probe")}
    assert {"os", "mapper.sibling", "companion.app", "planner.rrt"} <= got
    assert not _allowed("mapper", "companion.app") and not _allowed("mapper", "planner.rrt")
    assert _allowed("mapper", "mapper.sibling") and _allowed("sim_autopilot", "mapper.frames")
    assert not _allowed("sim_autopilot", "mapper.occupancy") and not _allowed("asv_common", "mapper.frames")
    assert not _allowed("companion", "sim_autopilot.vehicle") and not _allowed("asv", "tests.simproc")
