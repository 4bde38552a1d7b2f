# asv sim: the simulated PX4 vehicle (sim_autopilot/cli.py).  Every field is optional; unknown keys are
# an error.  Command-line options override: --world, --speed, --camera/--no-camera, --vehicle-id.
world: worlds/plant.yaml          # relative to this file
profiles: profiles.yaml           # controller profiles (the seed's Cont.1/2/3 table)
vehicle_config: vehicle.yaml      # JSBSim vehicle, contact, battery, wind
control_rate_hz: 50               # commander / navigator rate (Hz, sim time); physics substeps inside
max_lag_s: 1.0                    # wall seconds the loop may fall behind before it drops the backlog
start:
  pos_ned_m: [0.0, 0.0, 0.0]      # where the vehicle stands at start (local NED, m)
  yaw_rad: 0.0
range_finder:
  max_m: 20.0                     # forward DISTANCE_SENSOR range (m)
camera:
  enabled: true                   # the stereo pair published over zenoh (asv/<vehicle_id>/sensors/stereo)
  rate_hz: 10.0                   # frames per second of sim time
  width_px: 640
  height_px: 480
  hfov_deg: 80.0
  baseline_m: 0.12
