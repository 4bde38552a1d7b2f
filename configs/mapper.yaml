# Occupancy mapper settings (schema: mapper/config.py, MapperConfig). Unknown keys are an error.
# Probabilities as OctoMap's defaults. Local NED metres, z down.
mapper:
  resolution_m: 0.1            # edge of one cubic cell
  # bounds_ned_m: {min: [-10, -25, -15], max: [45, 25, 0]}   # default: the world's bounds + one cell
  prob_hit: 0.7                # probability of a cell holding a ray end being occupied
  prob_miss: 0.4               # probability of a cell a ray crossed being occupied
  clamp_min: 0.12              # clamping keeps cells able to change quickly
  clamp_max: 0.97
  occupied_threshold: 0.5
  min_range_m: 0.2             # nearer points are ignored
  max_range_m: 6.0             # rays are cut here: free space only, no hit (stereo noise grows with z^2)
  max_clearance_m: 2.0         # clearance is exact up to here, reported as this beyond
  prior_free_space: unknown    # unknown | free: what the prior makes of cells no known object occupies
  prior_include_ground: true   # rasterize the ground at z = 0 as occupied
  max_frame_age_s: 2.0         # older frames are dropped as stale
  rolling_window: false        # true: the box follows the camera (recentred by whole cells) instead of staying fixed
  recenter_distance_m: 4.0     # rolling window: recentre when the camera is this far from the box centre (per axis)
