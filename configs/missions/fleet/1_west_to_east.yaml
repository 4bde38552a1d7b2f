# One of three crossing missions (asv fleet --vehicles 3 --missions configs/missions/fleet): the vehicles start
# in a row along east 3 m apart (asv1 west, asv2 centre, asv3 east) and their legs cross near (4, 0, -3), so
# they meet there unless the fleet deconflicts (docs/fleet.md).
name: fleet_1_west_to_east
world: ../../worlds/open_field.yaml
geofence: {min_ned_m: [-10, -12, -8], max_ned_m: [16, 12, 0]}
on_failure: land
constraints: {min_clearance_m: 1.0, timeout_s: 300}
tasks:
  - {task: TakeOff, label: takeoff, alt_m: 3}
  - {task: MoveTo, label: west to east, pos: [8, 3, -3]}
  - {task: Land, label: land}
