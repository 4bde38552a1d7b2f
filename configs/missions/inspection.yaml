# The default inspection mission (asv demo): over the plant world, local NED metres (z down).
# Schema: companion/executive/missions.py. Task primitives and their parameters:
# configs/plan_library.yaml. Validated completely before anything flies.
name: plant_inspection
world: ../worlds/plant.yaml
geofence: {min_ned_m: [-8, -20, -12], max_ned_m: [40, 20, 0]}
on_failure: land                      # after a required task fails: land | hold | continue
constraints: {min_clearance_m: 0.8, timeout_s: 900}   # the Control Manager picks the profiles
poses:
  home_hover: [0, 0, -3]
tasks:
  - {task: TakeOff, label: takeoff, alt_m: 3}
  - {task: Approach, label: approach wall_a, target: wall_a, standoff_m: 2.5}
  # scan rows at the camera's speed
  - {task: Scan, label: scan wall_a, surface: wall_a, standoff_m: 2.5, spacing_m: 1.5,
     constraints: {max_speed_m_s: 0.5}}
  # viewpoints in order of preference: the first one that can be reached is used
  - {task: Inspect, label: inspect valve_panel, object: valve_panel, dwell_s: 3,
     viewpoints: [[17.5, 4, -2], [17.2, 2.5, -2.5], [17.0, 5.5, -2.5]]}
  - {task: MoveCircular, label: circle tank, center: tank, radius_interval_m: [4.0, 5.0], down_m: -3,
     constraints: {max_speed_m_s: 0.5}}
  - {task: MoveTo, label: return home, pos: home_hover}
  - {task: Land, label: land}
