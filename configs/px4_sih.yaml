# Companion settings for flying PX4's own SIH simulator (../shared/px4-sitl, docs/px4.md), on top of the
# shipped companion.yaml:  asv companion --config configs/px4_sih.yaml --autopilot udpin://:14540
# The autopilot settings below are the simulated airframe's (measured: docs/px4.md), written at start and put
# back at exit: position/velocity loop gains that keep e_max with SIH's drag, EKF2 noise figures that match
# SIH's sensors (PX4's defaults trust its IMU too much and take the height from GNSS), and a battery that lasts.
world:
  file: worlds/open_field.yaml
mapping:
  enabled: false              # SIH has no camera
control:
  # SIH's GNSS position noise cannot hold cont2 / cont3's e_max (0.15 / 0.10 m; docs/px4.md): approaches to a
  # surface fly cont1 on this autopilot
  approach_profiles: [cont1]
  autopilot_params:
    MPC_XY_P: 2.0
    MPC_XY_VEL_P_ACC: 5.0
    MPC_XY_VEL_I_ACC: 5.0
    MPC_XY_VEL_D_ACC: 0.4
    MPC_Z_P: 1.5
    MPC_Z_VEL_P_ACC: 8.0
    MPC_Z_VEL_I_ACC: 3.0
    EKF2_ACC_NOISE: 1.0
    EKF2_GYR_NOISE: 0.05
    EKF2_HGT_REF: 0
    SIM_BAT_DRAIN: 600
    SIM_BAT_MIN_PCT: 80
planner:
  # the same speeds near obstacles, but no tighter tracking than cont1's 0.25 m, which SIH's GNSS can hold
  speed_bands:
    - {below_clearance_m: 1.0, max_speed_m_s: 0.1, e_max_m: 0.25}
    - {below_clearance_m: 2.0, max_speed_m_s: 0.25, e_max_m: 0.25}
    - {below_clearance_m: .inf, max_speed_m_s: 0.5, e_max_m: 0.25}
