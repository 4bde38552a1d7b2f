# A fleet mission (asv fleet --vehicles N --fleet-mission FILE; asv/coordinator.py): survey points over the open
# field, shared among the vehicles by a sequential auction (distance bids); a vehicle lost mid-mission has its
# points auctioned again among the others.  Each vehicle's own mission: take off, its points, land.
name: field_survey
world: ../worlds/open_field.yaml
geofence: {min_ned_m: [-10, -14, -8], max_ned_m: [20, 12, 0]}
on_failure: land
constraints: {min_clearance_m: 1.0, timeout_s: 300}
takeoff_alt_m: 3
tasks:                        # unique labels: they name the tasks across the fleet
  - {task: MoveTo, label: point west near, pos: [5, -8, -3]}
  - {task: MoveTo, label: point west far, pos: [13, -8, -3]}
  - {task: MoveTo, label: point centre far, pos: [16, 0, -3]}
  - {task: MoveTo, label: point east far, pos: [13, 7, -3]}
  - {task: MoveTo, label: point east near, pos: [5, 7, -3]}
  - {task: MoveTo, label: point centre near, pos: [5, 0, -4]}
