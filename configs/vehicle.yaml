# The simulated vehicle's physics (sim_autopilot/vehicle.py: load_vehicle_config).  SI units, local NED.
# Airframe: configs/jsbsim/aircraft/asv_f450 (F450-class quadrotor, 1.4 kg, derived from jsbsim's F450).
#
# physics_rate_hz: JSBSim and the controllers step together at this rate (200..2000).  Measured: in the
#   air the closed loop is as good at 100 Hz as at 1000 Hz; the gear contact needs >= 200 Hz (below it a
#   drop onto the gear bounces and a landing does not settle).  250 Hz is the default: landing rebound
#   0.23 m/s (0.06 m/s at 500 Hz) at ~16x real time on one core.
physics_rate_hz: 250
land_speed_m_s: 0.7            # PX4 MPC_LAND_SPEED
ground_impact_speed_m_s: 2.0   # touching the ground faster than this counts as a collision
contact:
  body_radius_m: 0.3           # sphere around the CG that touches world geometry (arms + guards)
  stiffness_n_m: 2000.0        # normal spring
  damping_n_s_m: 90.0          # normal damper (about 0.85 of critical for 1.4 kg)
  friction_coeff: 0.5          # Coulomb friction along the surface
  collision_speed_m_s: 0.35    # a new contact faster than this (normal speed) is a collision
  collision_rearm_s: 1.0       # bounces within this time after a contact are the same collision
battery:
  cells: 4
  capacity_mah: 5000.0
  internal_resistance_ohm: 0.03
  avionics_current_a: 0.6
  initial_remaining: 1.0
wind:
  mean_ned_m_s: [0.0, 0.0, 0.0]
  gust_std_m_s: 0.0            # per-axis gust standard deviation (seeded Gauss-Markov)
  gust_tau_s: 2.0
  drag_area_m2: 0.06           # Cd x frontal area
  drag_linear_n_s_m: 0.15      # rotor drag, linear in airspeed
