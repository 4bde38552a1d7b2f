import math

import numpy as np
import pytest

from asv_common.world import ConfigError, load_world, load_world_text
from tests.conftest import CONFIGS


def test_plant_world_loads_with_named_surfaces_and_unknown_objects():
    w = load_world(CONFIGS / "worlds" / "plant.yaml")
    assert w.object("wall_a").surface
    assert w.object("valve_panel").object
    assert not w.object("pallet_stack").known
    assert "pallet_stack" not in w.known_only().names()


def test_signed_distance_box_cylinder_ground():
    w = load_world(CONFIGS / "worlds" / "plant.yaml")
    # 1 m in front of wall_a's near face (north 19.8), well clear of the panel
    assert w.object("wall_a").signed_distance_m(np.array([[18.8, -4.0, -4.0]]))[0] == pytest.approx(1.0)
    assert w.object("tank").signed_distance_m(np.array([[8.0, 15.0, -3.0]]))[0] == pytest.approx(1.0)
    assert w.signed_distance_m(np.array([[-5.0, 20.0, -0.5]]))[0] == pytest.approx(0.5)  # ground
    assert w.object("wall_a").signed_distance_m(np.array([[20.0, 0.0, -4.0]]))[0] < 0


def test_rotated_box_distance():
    w = load_world_text("""
name: t
origin: {lat_deg: 0, lon_deg: 0, alt_m: 0}
bounds_ned_m: {min: [-5, -5, -5], max: [5, 5, 0]}
objects:
  - {name: b, type: box, center_ned_m: [0, 0, -1], size_m: [2, 1, 1], yaw_rad: %f}
""" % (math.pi / 2))
    # rotated 90 deg: the long side now runs east-west
    assert w.object("b").signed_distance_m(np.array([[0.0, 1.5, -1.0]]))[0] == pytest.approx(0.5)
    assert w.object("b").signed_distance_m(np.array([[1.5, 0.0, -1.0]]))[0] == pytest.approx(1.0)


@pytest.mark.parametrize("bad, field", [
    ("  - {name: b, type: box, center_ned_m: [0, 0, -1], size_m: [2, 1, 1], colour: red}", "objects[0].colour"),
    ("  - {name: b, type: box, center_ned_m: [0, 0, -1], size_m: [2, -1, 1]}", "objects[0].size_m"),
    ("  - {name: b, type: cone, center_ned_m: [0, 0, -1]}", "objects[0].type"),
    ("  - {name: b, type: cylinder, center_ned_m: [0, 0, .nan], radius_m: 1, height_m: 1}", "objects[0].center_ned_m"),
    ("  - {type: box, center_ned_m: [0, 0, -1], size_m: [1, 1, 1]}", "objects[0].name"),
])
def test_bad_world_names_file_line_and_field(bad, field):
    text = ("name: t\norigin: {lat_deg: 0, lon_deg: 0, alt_m: 0}\nbounds_ned_m: {min: [-5, -5, -5], max: [5, 5, 0]}\n"
            "objects:\n" + bad + "\n")
    with pytest.raises(ConfigError) as ei:
        load_world_text(text, "bad.yaml")
    msg = str(ei.value)
    assert msg.startswith("bad.yaml:5:"), msg
    assert field in msg


def test_duplicate_names_and_bad_bounds_rejected():
    base = "name: t\norigin: {lat_deg: 0, lon_deg: 0, alt_m: 0}\n"
    with pytest.raises(ConfigError, match="max"):
        load_world_text(base + "bounds_ned_m: {min: [0, 0, 0], max: [1, 1, 0]}\n")
    with pytest.raises(ConfigError, match="duplicate object name"):
        load_world_text(base + "bounds_ned_m: {min: [-1, -1, -1], max: [1, 1, 0]}\nobjects:\n"
                        "  - {name: a, type: cylinder, center_ned_m: [0, 0, -0.5], radius_m: 1, height_m: 1}\n"
                        "  - {name: a, type: cylinder, center_ned_m: [0, 0, -0.5], radius_m: 1, height_m: 1}\n")


@pytest.mark.parametrize("obj, field, what", [
    ("{name: a, type: box, center_ned_m: [0, 0, -0.5], size_m: [1, 1, 2]}", "objects[0].center_ned_m",
     "0.5 m below the ground"),
    ("{name: a, type: cylinder, center_ned_m: [0, 0, 1], radius_m: 1, height_m: 1}", "objects[0].center_ned_m",
     "below the ground"),
    ("{name: a, type: box, center_ned_m: [50, 0, -1], size_m: [1, 1, 1]}", "objects[0].center_ned_m",
     "wholly outside bounds_ned_m"),
    ("{name: a, type: cylinder, center_ned_m: [0, -40, -1], radius_m: 1, height_m: 1}", "objects[0].center_ned_m",
     "wholly outside"),
    ("{name: a, type: box, center_ned_m: [0, 0, -30], size_m: [1, 1, 1]}", "objects[0].center_ned_m",
     "wholly outside"),
    ("{name: a, type: plane, point_ned_m: [0, 0, 3], normal_ned: [1, 0, 0]}", "objects[0].point_ned_m",
     "below the ground"),
])
def test_objects_outside_the_bounds_or_underground_are_refused(obj, field, what):
    text = ("name: t\norigin: {lat_deg: 0, lon_deg: 0, alt_m: 0}\n"
            "bounds_ned_m: {min: [-10, -10, -20], max: [10, 10, 0]}\nobjects:\n  - " + obj + "\n")
    with pytest.raises(ConfigError) as ei:
        load_world_text(text, "w.yaml")
    msg = str(ei.value)
    assert msg.startswith(f"w.yaml:5: {field}:") and what in msg, msg


def test_objects_on_the_ground_and_across_the_bounds_are_fine():
    text = ("name: t\norigin: {lat_deg: 0, lon_deg: 0, alt_m: 0}\n"
            "bounds_ned_m: {min: [-10, -10, -20], max: [10, 10, 0]}\nobjects:\n"
            "  - {name: on_ground, type: box, center_ned_m: [0, 0, -1], size_m: [1, 1, 2]}\n"
            "  - {name: long_wall, type: box, center_ned_m: [9, 0, -2], size_m: [0.4, 40, 4]}\n"
            "  - {name: chimney, type: cylinder, center_ned_m: [-5, 5, -15], radius_m: 1, height_m: 30}\n")
    w = load_world_text(text, "w.yaml")
    assert w.names() == {"on_ground", "long_wall", "chimney"}
