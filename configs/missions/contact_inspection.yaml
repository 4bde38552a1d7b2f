# A contact inspection of wall_a (asv companion --mission configs/missions/contact_inspection.yaml): approach
# the wall, dock with the probe, hold 5 N for 10 s, undock; then a contact scan of wall_a (two rows of 1 m,
# 0.6 m apart: dock, slide the row at 5 N, undock, down to the next row, ...); return and land.  Local NED
# metres (z down).
# Schema: companion/executive/missions.py; tasks: configs/plan_library.yaml (Dock: Approach to 1 m, then
# the contact loop of companion/supervisor/contact.py, fed by the force sensor on asv/<id>/sensors/wrench).
name: contact_inspection
world: ../worlds/plant.yaml
geofence: {min_ned_m: [-8, -20, -12], max_ned_m: [40, 20, 0]}
on_failure: land
constraints: {min_clearance_m: 0.8, timeout_s: 900}
poses:
  home_hover: [0, 0, -3]
tasks:
  - {task: TakeOff, label: takeoff, alt_m: 3}
  - {task: Approach, label: approach wall_a, target: wall_a, standoff_m: 2.5}
  - {task: Dock, label: dock on wall_a, target: wall_a, force_n: 5.0, dwell_s: 10}
  - {task: UnDock, label: undock}
  - {task: ContactScan, label: contact scan of wall_a, surface: wall_a, rows: 2, spacing_m: 0.6, length_m: 1.0,
     force_n: 5.0, dwell_s: 2}
  - {task: MoveTo, label: return home, pos: home_hover}
  - {task: Land, label: land}
