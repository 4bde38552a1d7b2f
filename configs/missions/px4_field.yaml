# The default kind of mission on an autopilot with no world (PX4 SIH): take off, a leg, a circle round a
# mast, scan rows along a panel, return, land.  Every segment keeps 3 m or more from the companion's prior
# map, so the Control Manager flies transit / cont1 (PX4 SIH's GNSS cannot hold cont2 / cont3's e_max).
name: px4_field
world: ../worlds/open_field.yaml
geofence: {min_ned_m: [-15, -15, -10], max_ned_m: [25, 18, 0]}
on_failure: land
constraints: {min_clearance_m: 1.0, timeout_s: 600}
poses:
  home_hover: [0, 0, -3]
tasks:
  - {task: TakeOff, label: takeoff, alt_m: 3}
  - {task: MoveTo, label: out to the mast, pos: [6, 0, -3]}
  - {task: MoveCircular, label: circle the mast, center: mast, radius_interval_m: [4.0, 4.0], down_m: -3,
     constraints: {max_speed_m_s: 0.8}}
  - {task: Scan, label: scan the panel, surface: panel, standoff_m: 3.0, spacing_m: 1.5,
     constraints: {max_speed_m_s: 0.5}}
  - {task: MoveTo, label: return home, pos: home_hover}
  - {task: Land, label: land}
