# Controller profiles: the seed's Control Manager table (AIRobots, "Low Level Supervisory Control").
# Each profile bounds the trajectory so that the position error stays within e_max_m.
# g = 9.80665 m/s^2; accelerations below are the table's 0.2 g, 0.1 g, 0.05 g.
# Yaw row (all profiles): max step 0.1 rad, 0.2 rad/s, 0.2 g rad/s^2, 2000 rad/s^3.
# PX4 parameters each profile sets (asv_common/profiles.py: px4_params; the companion's Control Manager writes
# them, within PX4's ranges, on PX4 and on asv sim alike):
#   MPC_XY_VEL_MAX, MPC_Z_VEL_MAX_UP, MPC_Z_VEL_MAX_DN, MPC_ACC_HOR, MPC_ACC_UP_MAX, MPC_ACC_DOWN_MAX,
#   MPC_JERK_MAX, MPC_YAWRAUTO_MAX (deg/s), MPC_XY_ERR_MAX.  asv sim boots with PX4's own defaults, not with a
#   row of this table; its optional ASV_CTRL_PROF (the index below) writes a row's values when set.
#
# Each profile may override the yaw row with yaw_max_step_rad / yaw_max_rate_rad_s / yaw_max_acc_rad_s2 /
# yaw_max_jerk_rad_s3.  Velocity / acceleration / jerk are per axis [x (north), y (east), z (down)];
# the simulated autopilot applies the horizontal speed along the direction of travel (a norm limit, as
# PX4's MPC_XY_VEL_MAX), accelerations per axis, and caps jerk at 10 m/s^3 (what this airframe's
# attitude loop can follow; the seed's 500-2000 m/s^3 are in effect unlimited).
profiles:
  # --- asv addition, NOT in the seed's table: a faster profile for transit flight in known free space.
  - name: transit
    index: 0
    description: "asv addition beyond the seed's table: transit in free space"
    e_max_m: 0.5
    max_vel_m_s: [2.0, 2.0, 1.0]
    max_acc_m_s2: [2.941995, 2.941995, 2.941995]   # 0.3 g
    max_jerk_m_s3: [6.0, 6.0, 6.0]
    yaw_max_rate_rad_s: 0.5
    yaw_max_acc_rad_s2: 0.5
  # --- the seed's table (Cont.1 / Cont.2 / Cont.3)
  - name: cont1
    index: 1
    description: free flight, largest limits
    e_max_m: 0.25
    max_vel_m_s: [0.5, 0.5, 0.3]
    max_acc_m_s2: [1.96133, 1.96133, 1.96133]
    max_jerk_m_s3: [2000, 2000, 2000]
  - name: cont2
    index: 2
    description: near surfaces (approach)
    e_max_m: 0.15
    max_vel_m_s: [0.25, 0.25, 0.2]
    max_acc_m_s2: [0.980665, 0.980665, 0.980665]
    max_jerk_m_s3: [1000, 1000, 1000]
  - name: cont3
    index: 3
    description: contact and docking, finest tracking
    e_max_m: 0.1
    max_vel_m_s: [0.1, 0.1, 0.1]
    max_acc_m_s2: [0.4903325, 0.4903325, 0.4903325]
    max_jerk_m_s3: [500, 500, 500]
yaw:
  max_step_rad: 0.1
  max_rate_rad_s: 0.2
  max_acc_rad_s2: 0.5      # what the F450 airframe's yaw torque follows (asv sim: 1.96 left it trailing by
                            # 0.3-0.9 rad in transits and circles); PX4's MPC_YAWRAUTO_ACC default is 1.05
  max_jerk_rad_s3: 2000
default: cont1
