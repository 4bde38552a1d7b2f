# An open field for flying a real PX4 SITL (PX4's SIH simulates no obstacles: the objects here are the
# companion's prior map only - a mast to circle and a panel to scan, far from anything else).  Local NED, z down.
name: open_field
origin: {lat_deg: 47.397742, lon_deg: 8.545594, alt_m: 488.0}
bounds_ned_m: {min: [-20, -20, -12], max: [30, 20, 0]}
objects:
  - {name: mast, type: cylinder, center_ned_m: [10, 0, -3], radius_m: 0.15, height_m: 6.0}
  - {name: panel, type: box, center_ned_m: [0, 12, -3], size_m: [6, 0.2, 4], yaw_rad: 0.0, surface: true}
