# Companion service configuration: the whole system, from one file (asv companion --config FILE).
# Without --config the companion uses this file as shipped: these are the built-in defaults.
# Every field, its unit, bounds and meaning: asv companion --describe-config
companion:
  vehicle_id: asv1
  speed: 1.0                  # must match asv sim --speed (command line --speed overrides)
  run_dir: runs
  log_format: json            # json | kv
bridge:
  autopilot_url: "udpin://:14540"   # PX4 SITL / asv sim API link
  gcs_forward_url: ""               # e.g. "udpout://127.0.0.1:14551" to share the link with a GCS
  allowed_peers: []                 # udpin: who else may talk on the autopilot link, e.g. ["127.0.0.1:14550"]
  autopilot_sysid: 0                # 0: lock onto the first autopilot heartbeat's system id
  sysid: 245
  compid: 191
  connect_timeout_s: 30.0
  link_timeout_s: 3.0
  setpoint_rate_hz: 50.0
  deadman_s: 0.5              # vehicle time without a fresh setpoint before streaming stops
  deadman_min_wall_s: 0.25    # ... and at least this much wall time (matters at --speed > 1)
  setpoint_thread: false      # stream from a thread instead of an asyncio task (asv bench bridge)
  command_timeout_s: 0.5
  command_retries: 3
  signing:
    enabled: false
    key_file: ""
    timestamp_file: signing_timestamp
    link_id: 0
    unsigned_whitelist: [RADIO_STATUS]
zenoh:
  mode: peer
  listen: ["tcp/127.0.0.1:7447"]    # loopback: operators on this machine
  connect: []
  multicast_scouting: false
security:                     # companion/security.py; configs/deploy/companion.yaml turns authentication on
  users_file: ""              # zenoh user:password dictionary (mode 600): authentication for every peer
  roles_file: ""              # {users: {name: viewer | operator | admin | sensor}}
  credentials_file: ""        # the companion's own user:password toward routers
  anonymous_role: operator    # without users_file: this machine's processes (loopback endpoints only)
  allow_plain_tcp: false
  tls_certificate: ""
  tls_private_key: ""
  tls_root_ca_certificate: ""
  tls_mtls: false
  max_payload_bytes: 262144
  max_json_depth: 32
  audit_excerpt_chars: 200
telemetry:
  pose_hz: 10.0
  velocity_hz: 10.0
  attitude_hz: 10.0
  battery_hz: 1.0
  mode_hz: 2.0
  link_hz: 1.0
operator:
  enabled: true
  takeoff_alt_m: 2.5
  max_goto_distance_m: 60.0
  min_goto_altitude_m: 0.5
  max_goto_altitude_m: 50.0
shutdown:
  action: land                # land | hold | none, when the companion stops while flying
  timeout_s: 5.0
watchdog:                     # event-loop watchdog (companion/watchdog.py); wall seconds
  enabled: true
  stall_s: 0.5                # a loop stuck this long halts the setpoint stream
  beat_s: 0.05
  report_period_s: 30.0       # loop_health events (lag p50/p99/max)
world:
  file: worlds/plant.yaml     # the site's prior map (a mission's own world wins without --world)
executive:
  plan_library: plan_library.yaml
  tick_s: 1.0
  belief_poll_s: 0.25
  publish_period_s: 1.0
  planner_timeout_s: 3.0
  max_replans: 3
  approach_lead_m: 1.5
  telemetry_timeout_s: 1.5    # vehicle-health beliefs (docs/faults.md)
  battery_low_fraction: 0.2
  battery_low_cell_v: 3.5     # the cell count is inferred from the highest voltage seen
  max_tracking_failures: 2
  on_mission_end: stay        # stay | exit
control:
  profiles_file: profiles.yaml
  speed_margin: 0.7
  airframe_max_jerk_m_s3: 10.0
  free_flight_profiles: [transit, cont1, cont2, cont3]
  approach_profiles: [cont2, cont3]
  contact_profiles: [cont3]
  autopilot_params: {}        # e.g. {MPC_XY_P: 2.0, MPC_XY_VEL_P_ACC: 5.0}: this airframe's tuning
  restore_params: true
supervisor:
  error_fail_factor: 2.0
  error_grace_s: 1.0
  settle_timeout_s: 10.0
  timeout_factor: 2.0
  continue_radius_m: 1.0
  takeoff_timeout_s: 60.0
  land_timeout_s: 120.0
  max_catch_up_cycles: 5
  feed_acceleration: true
  learn_speed: true
monitor:
  period_s: 0.25
  decision_latency_s: 0.1
  max_deviation_m: 2.0
  check_step_m: 0.1
teleop:
  enabled: true
  max_speed_m_s: 1.0
  deadman_s: 0.5
  min_clearance_m: 0.8
foxglove:                      # companion/foxglove_view.py: live Foxglove view (opt-in) and run.mcap
  enabled: false               # serve ws://host:port (open it in Foxglove: "Foxglove WebSocket")
  host: 127.0.0.1              # loopback; the protocol has no authentication (a client only watches)
  port: 8765
  allow_unauthenticated_viewers: false   # needed for a non-loopback host or with zenoh authentication on
  record_mcap: true            # run.mcap in the run folder, the same channels
  pose_hz: 10.0
  status_hz: 2.0
  image_hz: 1.0                # left camera, JPEG (0: none)
  jpeg_quality: 75
  map_period_s: 1.0            # changed map blocks
  map_full_period_s: 60.0      # the whole map again (late viewers, seeking in the recording)
  map_block_cells: 20
  track_chunk: 100
  reference_s: 10.0
fleet:                         # companion/fleet.py: deconfliction with the other vehicles on the network
  deconflict: true             # publish asv/<id>/executive/trajectory; hold for vehicles with the right of way
  min_separation_m: 2.0        # no two vehicles' centres closer than this
  margin_m: 0.5                # added in the predictions (tracking error, latency)
  horizon_s: 20.0              # trajectories published and checked this far ahead (vehicle s)
  step_s: 0.25
  period_s: 0.5
  slack_s: 1.5                 # timing uncertainty: compared this long before and after each instant
  stale_s: 3.0                 # wall s: a vehicle gone quiet is forgotten
  clear_checks: 3
mapping:
  enabled: true
  sensor_key: sensors/stereo
  summary_period_s: 1.0
mapper:                        # the occupancy map (OctoMap's probabilities), local NED metres, z down
  resolution_m: 0.1
  prob_hit: 0.7
  prob_miss: 0.4
  clamp_min: 0.12
  clamp_max: 0.97
  occupied_threshold: 0.5
  min_range_m: 0.2
  max_range_m: 6.0
  max_clearance_m: 2.0
  prior_free_space: unknown
  prior_include_ground: true
  max_frame_age_s: 2.0
  rolling_window: false
  recenter_distance_m: 4.0
planner:                       # the seed's cost c(path) and the search (planner/config.py documents each field)
  algorithm: refine_rrt          # refine_rrt | rrtconnect | rrtstar | informed_rrtstar | bitstar (asv bench planner)
  min_clearance_m: 0.5           # every point of a path keeps at least this distance to obstacles, from the body
  body_radius_m: 0.3             # the vehicle's size (F450 centre to arm tip; configs/vehicle.yaml contact.body_radius_m)
  grid_resolution_m: 0.2
  block_cells: 8
  check_step_m: 0.05
  max_yaw_change_rad: 1.5707963267948966   # 90 deg per segment
  max_climb_angle_rad: 1.0471975511965976  # 60 deg climb / dive
  yaw_weight_m_per_rad: 0.5
  unknown: penalise
  obstacle_range_m: 1.5
  weights: {length: 1.0, angular: 0.5, waypoints: 0.2, obstacle: 3.0, unknown: 10.0}
  range_m: 2.0
  ompl_objective: seed
  simplify: true
  refine_passes: 40
  max_iterations: 0
  stall_iterations: 12
  solve_steps: 1000
  goal_tolerance_m: 0.05
  guide_max_expansions: 200000   # the A* guide (planner/guide.py): cells it may expand (0 = no guide)
  guide_after_steps: 300         # it runs when a first RRT solve of this many steps found nothing (0 = first)
  # per-segment constraints from the segment's minimum clearance from the body (the seed's Cont.3 / 2 / 1)
  speed_bands:
    - {below_clearance_m: 1.0, max_speed_m_s: 0.1, e_max_m: 0.1}
    - {below_clearance_m: 2.0, max_speed_m_s: 0.25, e_max_m: 0.15}
    - {below_clearance_m: .inf, max_speed_m_s: 0.5, e_max_m: 0.25}
  monitor_latency_s: 0.2
  escape_distance_m: 1.5
  escape_speed_m_s: 0.5
  replan_time_min_s: 0.05
  replan_time_max_s: 1.0
  replan_time_per_m_s: 0.01      # budget per metre to go, until planning times have been measured
  replan_time_factor: 2.0        # then: this many times the p95 of recent first-solution times
