"""Every user file goes through asv_common.yamlio: hostile or broken input is a clear ``file:line: field``
error, never a traceback, never a runaway (issue 16's bad-input promises), and YAML's own features
(merge keys) work as YAML means them.  Each loader of a user file is fed the same bad files."""

from __future__ import annotations

import subprocess
import sys
import tracemalloc
from pathlib import Path

import pytest

from asv_common import yamlio
from asv_common.yamlio import (EXCERPT_CHARS, MAX_DEPTH, MAX_EXPANDED_NODES, MAX_INPUT_BYTES, MAX_MESSAGE_CHARS,
                               ConfigError, Fields, excerpt, load_yaml, load_yaml_text)

from .conftest import CONFIGS, ROOT


def _bomb(levels: int = 9, width: int = 9) -> str:
    """The classic 'billion laughs': each level lists the one before ``width`` times."""
    lines = ['a0: &a0 ["lol"' + ', "lol"' * (width - 1) + "]"]
    for i in range(1, levels):
        lines.append(f"a{i}: &a{i} [" + ", ".join([f"*a{i - 1}"] * width) + "]")
    return "\n".join(lines) + "\n"


def _loaders():
    """Every loader of a file a user touches: (name, callable taking a path)."""
    from asv_common.profiles import load_profiles
    from asv_common.world import load_world
    from companion.config import load_config
    from companion.executive.missions import load_mission
    from companion.executive.plan_library import default_plan_library_path, load_plan_library
    from mapper.config import load_mapper_config
    from planner.config import load_planner_config
    from sim_autopilot.cli import load_sim_config
    from sim_autopilot.vehicle import load_vehicle_config
    lib = load_plan_library(default_plan_library_path())
    return [("world", load_world), ("profiles", load_profiles), ("companion config", load_config),
            ("mission", lambda p: load_mission(p, lib)), ("plan library", load_plan_library),
            ("mapper config", load_mapper_config), ("planner config", load_planner_config),
            ("sim config", load_sim_config), ("vehicle config", load_vehicle_config)]


LOADERS = _loaders()

BAD_FILES = {
    "not UTF-8": b"name: plant\norigin: \xff\xfe\x00bad\n",
    "nested 1000 deep (flow)": b"name: " + b"[" * 1000 + b"]" * 1000 + b"\n",
    "nested 1000 deep (block)": "".join(" " * i + f"k{i}:\n" for i in range(1000)).encode() + b" " * 1000 + b"x\n",
    "unhashable key": b"? [a]\n: 1\n",
    "alias bomb": _bomb().encode(),
    "recursive alias": b"name: &n [1, *n]\n",
    "bad timestamp": b"name: !!timestamp 2020-13-99x\n",
    "not YAML": b"name: [1, 2\nbounds: {\n",
}


@pytest.mark.parametrize("kind", list(BAD_FILES))
@pytest.mark.parametrize("name, load", LOADERS, ids=[n for n, _ in LOADERS])
def test_every_user_file_refuses_hostile_input_with_a_short_clear_error(tmp_path, name, load, kind):
    path = tmp_path / "bad.yaml"
    path.write_bytes(BAD_FILES[kind])
    with pytest.raises(ValueError) as ei:          # ConfigError (PlannerConfigError for the planner's)
        load(path)
    msg = str(ei.value)
    assert msg.startswith(f"{path}:") or msg.startswith(f"{path}: "), msg
    assert len(msg) <= MAX_MESSAGE_CHARS + len(str(path)) + 20, len(msg)
    assert "Traceback" not in msg


def test_error_names_the_line_of_each_problem():
    with pytest.raises(ConfigError, match=r"^f.yaml:3: not UTF-8 text \(byte 0xff"):
        yamlio.decode_utf8(b"a: 1\nb: 2\nc: \xff\n", "f.yaml")
    with pytest.raises(ConfigError, match=rf"^x:{MAX_DEPTH}: nested deeper than {MAX_DEPTH} levels"):
        load_yaml_text("".join(" " * i + f"k{i}:\n" for i in range(200)) + " " * 200 + "x", "x")
    with pytest.raises(ConfigError, match=r"^x:2: a key must be a single value .*not a list"):
        load_yaml_text("ok: 1\n? [a]\n: 1\n", "x")
    with pytest.raises(ConfigError, match=r"^x:1: a key must be a single value .*not a mapping"):
        load_yaml_text("? {a: 1}\n: 1\n", "x")
    with pytest.raises(ConfigError, match=r"^x:1: alias \*n refers to the value that contains it"):
        load_yaml_text("name: &n [1, *n]\n", "x")


def test_alias_bomb_is_stopped_while_composing_not_after():
    text = _bomb()
    assert len(text) < 600                       # a few hundred bytes ...
    assert 9 ** 9 > 100 * MAX_EXPANDED_NODES     # ... standing for 387 M strings
    tracemalloc.start()
    try:
        with pytest.raises(ConfigError, match="alias") as ei:
            load_yaml_text(text, "bomb.yaml")
        _cur, peak = tracemalloc.get_traced_memory()
    finally:
        tracemalloc.stop()
    assert peak < 5 * 1024 * 1024, peak          # nothing was expanded
    assert len(str(ei.value)) < 200
    # a document that uses aliases within the bound loads, sharing (not copying) the aliased value
    ok = load_yaml_text(_bomb(levels=4, width=9), "fine.yaml")
    assert len(ok["a3"]) == 9 and ok["a3"][0] is ok["a2"]


def test_input_size_is_capped_before_parsing(tmp_path):
    big = tmp_path / "big.yaml"
    big.write_bytes(b"a: 1\n" * (MAX_INPUT_BYTES // 5 + 1))
    with pytest.raises(ConfigError, match=r"big.yaml: larger than 4 MiB"):
        load_yaml(big)
    with pytest.raises(ConfigError, match="larger than 4 MiB"):
        load_yaml_text("a: 1\n" * (MAX_INPUT_BYTES // 5 + 1), "t")
    # an endless device is refused after reading the cap, not read to the end
    with pytest.raises(ConfigError, match="/dev/zero: larger than 4 MiB"):
        load_yaml("/dev/zero")
    with pytest.raises(ConfigError, match="cannot read file"):
        load_yaml(tmp_path / "missing.yaml")


def test_errors_echo_only_an_excerpt_of_a_value():
    huge = "x" * 100_000
    with pytest.raises(ConfigError) as ei:
        Fields(load_yaml_text(f"name: [{huge}]\n", "w.yaml"), "w.yaml").str("name")
    assert len(str(ei.value)) < EXCERPT_CHARS + 80
    assert str(ei.value).startswith("w.yaml:1: name: expected a non-empty string, got ['xxx")
    # a value that aliases expand to 200 k strings: the excerpt walks only what it shows
    text = _bomb(levels=6, width=8) + "name: *a5\n"
    data = load_yaml_text(text, "w.yaml")
    with pytest.raises(ConfigError) as ei:
        Fields(data, "w.yaml").str("name")
    assert len(str(ei.value)) < EXCERPT_CHARS + 80
    assert len(excerpt(data["name"])) <= EXCERPT_CHARS
    assert excerpt("short") == "'short'"
    # the message itself is capped as a last resort
    assert len(str(ConfigError("y" * 10_000, source="f"))) <= MAX_MESSAGE_CHARS + 10


def test_merge_keys_override_and_real_duplicates_stay_errors():
    text = ("base: &base {max_m: 20.0, rate_hz: 10}\n"
            "camera:\n  <<: *base\n  rate_hz: 5\n")
    assert load_yaml_text(text, "m.yaml")["camera"] == {"max_m": 20.0, "rate_hz": 5}
    # several merged maps: the earlier one wins, the mapping's own keys win over all
    text = ("a: &a {x: 1, y: 1}\nb: &b {x: 2, z: 2}\n"
            "c:\n  <<: [*a, *b]\n  z: 3\n")
    assert load_yaml_text(text, "m.yaml")["c"] == {"x": 1, "y": 1, "z": 3}
    with pytest.raises(ConfigError, match=r"^m.yaml:3: a: duplicate key"):
        load_yaml_text("a: 1\nb: 2\na: 3\n", "m.yaml")
    with pytest.raises(ConfigError, match=r"^m.yaml:5: rate_hz: duplicate key"):
        load_yaml_text("base: &base {rate_hz: 10}\ncamera:\n  <<: *base\n  rate_hz: 5\n  rate_hz: 6\n", "m.yaml")
    # merged keys still carry their line (where the anchored mapping holds them)
    d = load_yaml_text("base: &base\n  max_m: 20.0\ncam:\n  <<: *base\n", "m.yaml")["cam"]
    assert d.line_of("max_m") == 2


def test_a_merge_key_works_in_a_real_file(tmp_path):
    from asv_common.world import load_world_text
    text = (CONFIGS / "worlds" / "plant.yaml").read_text()
    text = text.replace("objects:\n", "box_defaults: &box {type: box, yaw_rad: 0.0}\nobjects:\n", 1)
    with pytest.raises(ConfigError, match="box_defaults: unknown field"):
        load_world_text(text, "w.yaml")           # merge works; an unused top-level key is still unknown
    text = (CONFIGS / "worlds" / "plant.yaml").read_text().replace(
        "  - {name: rack_leg_e, type: box,", "  - {<<: {type: box, surface: false}, name: rack_leg_e,")
    w = load_world_text(text, "w.yaml")
    assert w.object("rack_leg_e").type == "box"


def test_unknown_field_lists_every_allowed_key():
    f = Fields(load_yaml_text("name: a\ncolour: red\n", "f.yaml"), "f.yaml")
    f.str("name")
    f.float("radius_m", 1.0)
    f.has("height_m")
    f.allow("notes")
    with pytest.raises(ConfigError) as ei:
        f.done()
    assert str(ei.value) == "f.yaml:2: colour: unknown field (allowed: height_m, name, notes, radius_m)"
    # in a real file: keys the file does not use are listed too
    from asv_common.world import load_world_text
    text = (CONFIGS / "worlds" / "plant.yaml").read_text().replace("surface: true}", "surface: true, colour: red}", 1)
    with pytest.raises(ConfigError) as ei:
        load_world_text(text, "w.yaml")
    msg = str(ei.value)
    assert "objects[0].colour: unknown field" in msg
    for key in ("known", "object", "yaw_rad", "size_m"):
        assert key in msg, msg


def test_companion_config_unknown_field_lists_the_keys_the_file_does_not_use():
    from companion.config import load_config_text
    with pytest.raises(ConfigError) as ei:
        load_config_text("companion:\n  speed: 2\n  colour: red\n", "c.yaml")
    assert str(ei.value) == ("c.yaml:3: companion.colour: unknown field "
                             "(allowed: log_format, run_dir, speed, vehicle_id)")


@pytest.mark.parametrize("cmd", [["sim", "--world"], ["companion", "--config"]])
def test_cli_exits_2_with_the_file_line_and_no_traceback(tmp_path, cmd):
    bad = tmp_path / "bad.yaml"
    bad.write_bytes(_bomb().encode())
    extra = ["--no-camera", "--state-dir", str(tmp_path / "state")] if cmd[0] == "sim" else []
    out = subprocess.run([sys.executable, "-m", "asv", *cmd, str(bad), *extra], capture_output=True, text=True,
                         timeout=60, cwd=ROOT, stdin=subprocess.DEVNULL)
    assert out.returncode == 2, out.stderr[-2000:]
    assert "Traceback" not in out.stderr
    assert f"{bad}:" in out.stderr and "alias" in out.stderr
    assert len(out.stderr) < 2000


def test_shipped_configs_all_load():
    """The bounds do not refuse real files: every shipped YAML loads."""
    for p in sorted(Path(CONFIGS).rglob("*.yaml")):
        load_yaml(p)


def test_a_key_that_is_a_number_where_a_name_is_expected_is_a_clear_error():
    """Keys may be numbers in YAML; a loader that wants names says so (issue 16: an integer task name)."""
    from companion.executive.plan_library import default_plan_library_path, load_plan_library_text
    text = default_plan_library_path().read_text().replace("tasks:\n", "tasks:\n  5: {params: []}\n", 1)
    with pytest.raises(ConfigError, match=r"^pl.yaml:\d+: tasks.5: task names start with a capital letter"):
        load_plan_library_text(text, "pl.yaml")
