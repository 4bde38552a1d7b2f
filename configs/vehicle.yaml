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
# The end-effector (sim_autopilot/probe.py): a rigid probe on the front of the airframe.  Contact at its
# tip acts on the airframe at the contact point (force and torque r x F), with Coulomb friction.
probe:
  enabled: true
  # tip sphere centre from the CG, body FRD: 4 cm beyond the guards, 0.11 m above the CG, so that at the
  # forward tilt a 5 N push needs (~0.35 rad) the force line passes near the CG.  Measured offline
  # (asv bench contact): a 0.45 m probe on the CG line gives the contact a pitch moment the attitude loop
  # cannot hold at 5 N (the vehicle pitched over to 0.9 rad and its guards hit the wall)
  tip_offset_frd_m: [0.30, 0.0, -0.11]
  base_offset_frd_m: [0.2, 0.0, 0.0]   # the force/torque sensor's origin (probe base), body FRD
  tip_radius_m: 0.02                   # the wheels' radius
  stiffness_n_m: 800.0                 # probe + tyres compliance along the normal, both wheels (5 N = 6 mm)
  damping_n_s_m: 15.0
  friction_coeff: 0.5                  # rubber tyre on concrete, sliding (across the wheels: vertically)
  # the tip is a foot of two rubber-tyred wheels side by side (body y), axles along body z: they roll along
  # the wall's horizontal tangent and grip vertically.  Why (measured offline, asv bench contact, 5 N):
  # a single rubber tip sliding sideways has a friction moment mu F x 0.30 m = 0.75 N m about the CG, 2.6x
  # this airframe's whole yaw authority (rotor drag, ~0.28 N m at the push's thrust): the slide yawed the
  # vehicle by 0.6 rad and lost the force.  One wheel rolls, but a point contact pushed from 0.30 m is
  # unstable in yaw (the normal force's moment F x 0.30 m x yaw, 1.5 N m/rad, beats the yaw loop's 0.6):
  # two wheels 0.16 m apart hold the yaw by their difference in normal force.  The vertical grip keeps
  # the pitch pinned while the vehicle tilts to push (with a low friction everywhere, 0.1, it pitched over).
  wheels:
    axle_frd: [0.0, 0.0, 1.0]
    track_m: 0.16                      # between the two wheels' centres, along body y
    rolling_friction_coeff: 0.03       # small polyurethane/rubber wheels on concrete
  collision_speed_m_s: 0.35            # a tip contact faster than this (normal speed) is a collision
# The force/torque sensor at the probe base: published on asv/<id>/sensors/wrench (docs/contracts.md)
force_sensor:
  rate_hz: 200.0                       # sample rate, vehicle time
  force_noise_std_n: 0.05              # white noise per axis
  torque_noise_std_n_m: 0.005
  force_bias_n: [0.12, -0.05, 0.08]    # constant offset (tared by the companion in free flight)
  torque_bias_n_m: [0.002, 0.0, -0.003]
