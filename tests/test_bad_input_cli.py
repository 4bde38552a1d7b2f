"""Issue 16's list of bad inputs, tried as a user would from the command line: each gives a clear
``file:line: field`` (or option) error and exit code 2 - never a traceback, never a runaway - or, for
the ones that are not errors (a YAML merge override, negative numbers as positional values), is
accepted.  One row per item; the companion rows stop before any autopilot exists (a valid input ends
with exit 1, "no autopilot heartbeat", after 0.2 s)."""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import pytest

from tests.conftest import CONFIGS, ROOT, free_tcp_port

PLAN = (CONFIGS / "plan_library.yaml").read_text()
MISSION = (CONFIGS / "missions" / "inspection.yaml").read_text().replace(
    "../worlds/plant.yaml", str(CONFIGS / "worlds" / "plant.yaml"))
WORLD = (CONFIGS / "worlds" / "open_field.yaml").read_text()
CONTEXT_LINE = next(line for line in PLAN.splitlines() if "context:" in line)
BOMB = "a: &a [x,x,x,x,x,x,x,x,x]\n" + "".join(
    f"{n}: &{n} [{', '.join(['*' + p] * 9)}]\n" for p, n in zip("abcdefg", "bcdefgh"))


def _companion(tmp: Path, *extra: str) -> list[str]:
    return [sys.executable, "-m", "asv", "companion", "--no-zenoh", "--autopilot", "udpin://127.0.0.1:9",
            "--set", "bridge.connect_timeout_s=0.2", "--run-dir", str(tmp / "run"), *extra]


def _op(*extra: str) -> list[str]:
    # a port nobody listens on: an accepted command must never reach a real companion on this machine
    return [sys.executable, "-m", "asv", "op", "--connect", f"tcp/127.0.0.1:{free_tcp_port()}",
            "--vehicle-id", "badinput", *extra]


def _file(tmp: Path, name: str, data: str | bytes) -> str:
    p = tmp / name
    (p.write_bytes if isinstance(data, bytes) else p.write_text)(data)
    return str(p)


# name -> (argv builder, expected exit code, substrings of stderr (or stdout for op))
CASES = {
    "non-UTF-8 mission": (lambda t: _companion(t, "--mission", _file(t, "m.yaml", b"name: \xff\xfe\n")),
                          2, ["m.yaml:1:", "not UTF-8"]),
    "non-UTF-8 world": (lambda t: _companion(t, "--world", _file(t, "w.yaml", b"name: x\nbounds: \xff\n")),
                        2, ["w.yaml:2:", "not UTF-8"]),
    "non-UTF-8 config": (lambda t: _companion(t, "--config", _file(t, "c.yaml", b"bridge: \xff\n")),
                         2, ["c.yaml:1:", "not UTF-8"]),
    "non-UTF-8 sim world": (lambda t: [sys.executable, "-m", "asv", "sim", "--duration", "0.1", "--world",
                                       _file(t, "w.yaml", b"\xff")], 2, ["w.yaml:1:", "not UTF-8"]),
    "1000-deep nesting": (lambda t: _companion(t, "--config", _file(t, "d.yaml", "a: " + "[" * 1000 + "]" * 1000)),
                          2, ["d.yaml:1:", "nested deeper"]),
    "unhashable key": (lambda t: _companion(t, "--config", _file(t, "u.yaml", "? [a, b]\n: 1\n")),
                       2, ["u.yaml:1:", "a key must be a single value"]),
    "alias bomb": (lambda t: _companion(t, "--config", _file(t, "b.yaml", BOMB)), 2, ["b.yaml:", "alias"]),
    "alias bomb in a field": (lambda t: _companion(t, "--config", _file(
        t, "b2.yaml", BOMB.replace("h: &h", "bridge:\n  autopilot_url: &h"))), 2, ["b2.yaml:", "alias"]),
    "merge then override": (lambda t: _companion(t, "--config", _file(
        t, "mg.yaml", "telemetry:\n  <<: {pose_hz: 5.0, velocity_hz: 5.0}\n  pose_hz: 7.0\n")),
        1, ["no autopilot heartbeat"]),
    "run dir cannot be created": (lambda t: _companion(t, "--run-dir", str(_file(t, "plain", "x")) + "/sub"),
                                  2, ["run folder", "plain/sub"]),
    "op --timeout -1": (lambda t: _op("--timeout", "-1", "status", "--once"), 2, ["--timeout must be within"]),
    "op --timeout nan": (lambda t: _op("--timeout", "nan", "status", "--once"), 2, ["--timeout must be within"]),
    "op --timeout inf": (lambda t: _op("--timeout", "inf", "status", "--once"), 2, ["--timeout must be within"]),
    "op --connect garbage": (lambda t: [sys.executable, "-m", "asv", "op", "--connect", "garbage", "status",
                                        "--once"], 2, ["--connect 'garbage'", "PROTO/HOST:PORT"]),
    "op --vehicle-id ''": (lambda t: [sys.executable, "-m", "asv", "op", "--vehicle-id", "", "status", "--once"],
                           2, ["--vehicle-id must be one plain name"]),
    "op goto negative numbers": (lambda t: _op("--timeout", "0.5", "goto", "1", "-1.5e3", "-3"),
                                 1, ["no reply from asv/badinput/cmd/goto"]),
    "--zenoh-listen garbage": (lambda t: [sys.executable, "-m", "asv", "companion", "--autopilot",
                                          "udpin://127.0.0.1:9", "--zenoh-listen", "garbage", "--run-dir",
                                          str(t / "run")], 2, ["--zenoh-listen 'garbage'", "PROTO/HOST:PORT"]),
    "--gcs garbage": (lambda t: _companion(t, "--gcs", "garbage"), 2, ["--gcs: link URL 'garbage'"]),
    "allowed peer that is not HOST:PORT": (lambda t: _companion(t, "--set", "bridge.allowed_peers=[garbage]"),
                                           2, ["bridge.allowed_peers[0]", "expected HOST:PORT"]),
    "unknown field lists all allowed": (lambda t: _companion(t, "--config", _file(
        t, "uf.yaml", "bridge:\n  sysid: 3\n  bogus: 1\n")), 2,
        ["uf.yaml:3: bridge.bogus: unknown field", "setpoint_thread", "signing", "autopilot_url"]),
    "--speed 1e-300": (lambda t: _companion(t, "--speed", "1e-300"), 2, ["--speed must be in (0.01, 100]"]),
    "plan library integer task name": (lambda t: _companion(t, "--set", "executive.plan_library=" + _file(
        t, "pl.yaml", PLAN.replace("tasks:\n", "tasks:\n  7:\n    doc: x\n    params: {}\n", 1))),
        2, ["pl.yaml:", "tasks.7", "capital letter"]),
    "20,000-term context": (lambda t: _companion(t, "--set", "executive.plan_library=" + _file(
        t, "pl.yaml", PLAN.replace(CONTEXT_LINE, CONTEXT_LINE.split("context:")[0] + 'context: "'
                                   + " + ".join(["1"] * 20000) + ' > 0"', 1))),
        2, ["pl.yaml:", "context", "too long"]),
    "context: 5": (lambda t: _companion(t, "--set", "executive.plan_library=" + _file(
        t, "pl.yaml", PLAN.replace(CONTEXT_LINE, CONTEXT_LINE.split("context:")[0] + "context: 5", 1))),
        2, ["pl.yaml:", "context: expected a condition"]),
    "log info /dev/zero": (lambda t: [sys.executable, "-m", "asv", "log", "info", "/dev/zero"], 2,
                           ["/dev/zero: not a regular file"]),
    "log info --json on an empty log": (lambda t: [sys.executable, "-m", "asv", "log", "info", "--json",
                                                   _file(t, "e.tlog", b"")], 1, []),
    "yaw 1e300": (lambda t: _companion(t, "--mission", _file(t, "m.yaml", MISSION.replace(
        "home_hover: [0, 0, -3]", "home_hover: [0, 0, -3, 1.0e+300]"))), 2, ["m.yaml:10: poses.home_hover", "yaw"]),
    "turns 1e300": (lambda t: _companion(t, "--mission", _file(t, "m.yaml", MISSION.replace(
        "down_m: -3,", "down_m: -3, turns: 1.0e+300,"))), 2, ["tasks[4].turns", "largest accepted"]),
    "Hover of 1e12 s": (lambda t: _companion(t, "--mission", _file(t, "m.yaml", MISSION.replace(
        "  - {task: Land, label: land}", "  - {task: Hover, label: h, duration_s: 1.0e+12}\n"
                                         "  - {task: Land, label: land}"))), 2, ["tasks[6].duration_s", "3600"]),
    "object outside the world": (lambda t: _companion(t, "--world", _file(t, "w.yaml", WORLD.replace(
        "center_ned_m: [10, 0, -3]", "center_ned_m: [1000, 0, -3]"))), 2, ["w.yaml:7:", "outside"]),
    "object underground": (lambda t: _companion(t, "--world", _file(t, "w.yaml", WORLD.replace(
        "center_ned_m: [10, 0, -3]", "center_ned_m: [10, 0, 5]"))), 2, ["w.yaml:7:", "ground"]),
    "min_goto_altitude_m above the max": (lambda t: _companion(t, "--set", "operator.min_goto_altitude_m=60"),
                                          2, ["operator.min_goto_altitude_m", "must be below max_goto_altitude_m"]),
}


@pytest.mark.parametrize("name", list(CASES))
def test_bad_input_is_a_clear_error(tmp_path, name):
    build, code, words = CASES[name]
    argv = build(tmp_path)
    r = subprocess.run(argv, cwd=ROOT, capture_output=True, text=True, timeout=50,
                       env=dict(os.environ, MAVLINK20="1"))
    out = r.stderr + r.stdout
    assert "Traceback" not in out, out[-3000:]
    assert r.returncode == code, (r.returncode, out[-2000:])
    for w in words:
        assert w in out, (w, out[-2000:])
    assert len(r.stderr) < 2000, f"an error message of {len(r.stderr)} characters"
