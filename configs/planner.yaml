# Path planner (planner/config.py documents every field; unknown keys are an error).
# The seed's cost c(path) = p_lng*length + p_ang*angular + p_way*waypoints + p_obs*obstacle + p_unk*unknown.
planner:
  algorithm: refine_rrt          # refine_rrt | rrtconnect | rrtstar | informed_rrtstar | bitstar (see asv bench planner)
  min_clearance_m: 0.5           # every point of a path keeps at least this distance to obstacles, from the body
  body_radius_m: 0.3             # the vehicle's size (F450 centre to arm tip; configs/vehicle.yaml contact.body_radius_m)
  grid_resolution_m: 0.2         # clearance lookup grid (never finer than the map)
  block_cells: 8                 # lazy fine blocks of 8^3 cells
  check_step_m: 0.05             # motion validation step along segments
  max_yaw_change_rad: 1.5708     # per segment
  max_climb_angle_rad: 1.0472    # 60 deg climb / dive per segment
  yaw_weight_m_per_rad: 0.5      # metric weight of yaw in the planner's state space
  unknown: penalise              # penalise (the seed's c_unk term, weight below) | forbid
  obstacle_range_m: 1.5          # proximity cost grows inside this clearance
  weights: {length: 1.0, angular: 0.5, waypoints: 0.2, obstacle: 3.0, unknown: 10.0}
  range_m: 2.0                   # RRT extension length; 0 = OMPL default (0.2 x extent); 2 m measured best
  ompl_objective: seed           # optimizing planners only: seed (c(path) in Python) | length (OMPL's, C++)
  simplify: true
  refine_passes: 40
  max_iterations: 0              # 0 = until threshold / timeout / preemption
  stall_iterations: 12           # and stop after this many solves without a better path (0 = off)
  solve_steps: 1000              # an RRT solve restarts after this many steps, each failed one doubles it
  goal_tolerance_m: 0.05
  guide_max_expansions: 200000   # the A* guide (planner/guide.py): cells it may expand (0 = no guide)
  guide_after_steps: 300         # it runs when a first RRT solve of this many steps found nothing (0 = first)
  # per-segment constraints from the segment's minimum clearance from the body (the seed's Cont.3 / 2 / 1)
  speed_bands:
    - {below_clearance_m: 1.0, max_speed_m_s: 0.1, e_max_m: 0.1}
    - {below_clearance_m: 2.0, max_speed_m_s: 0.25, e_max_m: 0.15}
    - {below_clearance_m: .inf, max_speed_m_s: 0.5, e_max_m: 0.25}
  # path monitor and replanning
  monitor_latency_s: 0.2
  escape_distance_m: 1.5
  escape_speed_m_s: 0.5
  replan_time_min_s: 0.05
  replan_time_max_s: 1.0
  replan_time_per_m_s: 0.01      # budget per metre to go, until planning times have been measured
  replan_time_factor: 2.0        # then: this many times the p95 of recent first-solution times
