# Companion service configuration (asv companion --config configs/companion.yaml).
# Every field, its unit, bounds and meaning: asv companion --describe-config
companion:
  vehicle_id: asv1
  speed: 1.0                  # must match asv sim --speed (command line --speed overrides)
  run_dir: runs
  log_format: json            # json | kv
bridge:
  autopilot_url: "udpin://:14540"   # PX4 SITL / asv sim API link
  gcs_forward_url: ""               # e.g. "udpout://127.0.0.1:14551" to share the link with a GCS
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
    unsigned_whitelist: [RADIO_STATUS]
zenoh:
  mode: peer
  listen: ["tcp/127.0.0.1:7447"]
  connect: []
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
