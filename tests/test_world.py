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


# --- scripted objects (surprises): appear, move, fall at vehicle times --------------------------------------

SCRIPTED = """name: s
origin: {lat_deg: 47.0, lon_deg: 8.0, alt_m: 400}
bounds_ned_m: {min: [-10, -10, -10], max: [10, 10, 0]}
objects:
  - {name: wall, type: box, center_ned_m: [9, 0, -3], size_m: [0.4, 8, 6]}
  - {name: popup, type: cylinder, center_ned_m: [5, 0, -3], radius_m: 0.3, height_m: 6, appears_at_s: 4}
  - name: cart
    type: box
    center_ned_m: [0, 5, -1]
    size_m: [1, 1, 2]
    path:
      - {t_s: 3, center_ned_m: [0, 5, -1]}
      - {t_s: 6, center_ned_m: [0, 0, -1]}
  - {name: crate, type: box, center_ned_m: [3, 3, -5], size_m: [1, 1, 1], falls_at_s: 2}
  - {name: drone, type: box, center_ned_m: [3, -3, -2], size_m: [1, 1, 1], velocity_ned_m_s: [0, 1, 0],
     moves_at_s: 1, moves_for_s: 2}
"""


def test_scripted_objects_are_where_their_script_says_and_never_in_the_prior_map():
    w = load_world_text(SCRIPTED, "s.yaml")
    assert w.scripted and not w.object("wall").scripted
    assert all(not w.object(n).known for n in ("popup", "cart", "crate", "drone"))
    assert w.known_only().names() == {"wall"}
    assert "popup" not in w.at(3.9).names() and "popup" in w.at(4.0).names()
    cart = w.object("cart")
    assert cart.center_at(2.0) == pytest.approx((0, 5, -1)) and cart.center_at(4.5) == pytest.approx((0, 2.5, -1))
    assert cart.center_at(60.0) == pytest.approx((0, 0, -1))
    assert cart.velocity_at(4.5) == pytest.approx((0, -5 / 3, 0)) and cart.velocity_at(7.0) == (0, 0, 0)
    drone = w.object("drone")
    assert drone.center_at(0.5) == pytest.approx((3, -3, -2)) and drone.center_at(2.0) == pytest.approx((3, -2, -2))
    assert drone.center_at(10.0) == pytest.approx((3, -1, -2))
    crate = w.object("crate")                          # falls 4.5 m: sqrt(2 * 4.5 / g) = 0.96 s, then rests
    t_fall = math.sqrt(2 * 4.5 / 9.80665)
    assert crate.center_at(2.0) == pytest.approx((3, 3, -5))
    assert crate.center_at(2.0 + t_fall / 2)[2] == pytest.approx(-5 + 0.5 * 9.80665 * (t_fall / 2) ** 2, abs=0.02)
    assert crate.center_at(2.0 + t_fall + 0.01) == pytest.approx((3, 3, -0.5))
    # the world at an instant: geometry queries see the object where it is then
    p = np.array([[0.0, 0.0, -1.0]])
    assert w.at(1.0).object("cart").signed_distance_m(p)[0] == pytest.approx(4.5)
    assert w.at(7.0).signed_distance_m(p, include_ground=False)[0] < 0


OBJ = "  - {name: x, type: box, center_ned_m: [5, 0, -3], size_m: [1, 1, 1], %s}\n"


@pytest.mark.parametrize("extra, field, what", [
    ("appears_at_s: -1", "objects[0].appears_at_s", "must be >= 0"),
    ("appears_at_s: soon", "objects[0].appears_at_s", "expected a number"),
    ("appears_at_s: 2, known: true", "objects[0].known", "unknown to the prior map"),
    ("velocity_ned_m_s: [1, 0, 0]", "objects[0].velocity_ned_m_s", "needs moves_for_s"),
    ("velocity_ned_m_s: [10, 0, 0], moves_for_s: 3", "objects[0].velocity_ned_m_s", "wholly outside bounds"),
    ("velocity_ned_m_s: [1, 0], moves_for_s: 3", "objects[0].velocity_ned_m_s", "list of 3 numbers"),
    ("velocity_ned_m_s: [1, 0, 0], moves_for_s: -3", "objects[0].moves_for_s", "must be > 0"),
    ("velocity_ned_m_s: [0, 0, 1], moves_for_s: 3", "objects[0].velocity_ned_m_s", "below the ground"),
    ("moves_at_s: 3", "objects[0].moves_at_s", "belongs with velocity_ned_m_s"),
    ("falls_at_s: 1, velocity_ned_m_s: [1, 0, 0], moves_for_s: 1", "objects[0].falls_at_s", "one way only"),
    ("path: []", "objects[0].path", "at least one waypoint"),
    ("path: [{t_s: 2, center_ned_m: [5, 0, -3]}, {t_s: 2, center_ned_m: [6, 0, -3]}]", "objects[0].path[1].t_s",
     "must increase"),
    ("path: [{t_s: 2, center_ned_m: [5, 0, -3]}, {t_s: 3, center_ned_m: [50, 0, -3]}]",
     "objects[0].path[1].center_ned_m", "at t = 3 s"),
    ("path: [{t_s: 2, center_ned_m: [5, 0, -3], speed: 1}]", "objects[0].path[0].speed", "unknown field"),
])
def test_bad_scripts_name_file_line_and_field(extra, field, what):
    text = SCRIPTED.split("objects:")[0] + "objects:\n" + OBJ % extra
    with pytest.raises(ConfigError) as e:
        load_world_text(text, "s.yaml")
    assert str(e.value).startswith("s.yaml:5: ") and field in str(e.value) and what in str(e.value), str(e.value)


def test_a_plane_cannot_be_scripted():
    text = SCRIPTED.split("objects:")[0] + "objects:\n" + \
        "  - {name: p, type: plane, point_ned_m: [5, 0, -3], normal_ned: [1, 0, 0], appears_at_s: 3}\n"
    with pytest.raises(ConfigError, match="s.yaml:5: objects\\[0\\].appears_at_s: a plane cannot be scripted"):
        load_world_text(text, "s.yaml")
