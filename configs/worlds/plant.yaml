# The default industrial-plant world: local NED metres (z down, negative = up), ground at z = 0.
# Schema: ../docs/DESIGN-notes.md (world files). Unknown keys are an error.
name: plant
origin: {lat_deg: 47.397742, lon_deg: 8.545594, alt_m: 488.0}
bounds_ned_m: {min: [-10, -25, -15], max: [45, 25, 0]}
objects:
  # The boiler-house wall that missions approach, scan and dock to (near face at north = 19.8 m).
  - {name: wall_a, type: box, center_ned_m: [20, 0, -4], size_m: [0.4, 16, 8], yaw_rad: 0.0, surface: true}
  # A storage tank to circle and inspect.
  - {name: tank, type: cylinder, center_ned_m: [8, 12, -3], radius_m: 2.0, height_m: 6.0, surface: true}
  # A valve panel mounted on wall_a's near face.
  - {name: valve_panel, type: box, center_ned_m: [19.7, 4, -2], size_m: [0.1, 1.0, 0.8], object: true}
  # A pipe rack crossing the yard: two legs and an overhead pipe bundle.
  - {name: rack_leg_w, type: box, center_ned_m: [14, -12, -3], size_m: [0.3, 0.3, 6]}
  - {name: rack_leg_e, type: box, center_ned_m: [14, -4, -3], size_m: [0.3, 0.3, 6]}
  - {name: pipe_bundle, type: box, center_ned_m: [14, -8, -5.8], size_m: [0.6, 8.6, 0.4], surface: true}
  # A vertical vent stack beside the wall.
  - {name: vent_stack, type: cylinder, center_ned_m: [17, -9, -5], radius_m: 0.4, height_m: 10.0}
  # Not in the prior map: only the stereo camera reveals it.
  - {name: pallet_stack, type: box, center_ned_m: [12, -2, -1], size_m: [1.2, 1.2, 2.0], known: false}
