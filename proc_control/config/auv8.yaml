# AUV8 — values of SONIA's proc_control/config/AUV8.yaml (2023) and ../shared/reference/vehicles.md.
# Layout follows SONIA's parameter names (/proc_control/<section>/<key>); arrays may be YAML lists or
# SONIA's comma-separated strings. SI units; angles in radians except thruster angles (degrees, as SONIA).
name: auv8
physics:
  rho: 998.0            # kg/m³
  g: 9.81               # m/s²
  mass: 35.42           # kg
  volume: 0.0365        # m³
  sub_height: 0.3       # m, hull height for the plant's bounded buoyancy
  hull:                 # m, envelope of the strip-theory added-mass prior (analyze --added-mass); height = sub_height
    length: 0.60        # ASSUMED, not measured: the horizontal thrusters sit at x = ±0.292 m, at the frame's ends
    width: 0.26         # ASSUMED: the elliptic section 0.26 × 0.3 m over 0.6 m displaces the file's 36.5 L
  I: '0.5020, -0.0013, -0.0094, -0.0013, 1.5266, -0.0021, -0.0094, -0.0021, 1.6682'   # kg·m², row-major
  rg: '0.0028, 0.0001, 0.0222'        # m, centre of gravity
  rb: '0.003, -0.0002, 0.021'         # m, centre of buoyancy
  cdl: '15, 20, 23.3, 3.33, 2.33, 5'  # linear damping, N/(m/s) and N·m/(rad/s)
  cdq: '1.17, 0.82, 0.756, 0.167, 0.1, 0.102'   # quadratic damping
  added_mass: '-1.4648, -6.6156, -15.7695, -0.1164, -0.3493, -0.3493'   # SNAME sign (X_u̇ ... N_ṙ)
  dvl_rotation: '0, 3.14159265359, 1.57079632679'   # rad, ZYX (yaw, pitch, roll) DVL -> body
  depth_pose: '0.0, -0.136, 0.178'    # m, depth sensor position in body frame
  hydro_pose: '0.160, 0.0, 0.155'
  sonar_pose: '0.200, 0, -0.155'
  # x, y, z (m); then SONIA's three angles (deg): rotation about z, then y, then x (ThrusterVector.m).
  # Sign: a positive thrust's reaction on the hull is F = -R(angles)·[0 0 1]ᵀ in the body frame (z down, seed §4.14):
  # T5/T7 (0°) lift the hull (Fz = -1), T6/T8 (180°) push it down, as SONIA flies AUV8. The seed's B (§6.2) has the
  # opposite sign on T5–T8: it came from its January-2021 symbolic thruster matrix; vehicle auv8_2021 reproduces it.
  thrusters:
    T1: ' 0.292,  0.173, 0.082, -45, -90, 0'
    T2: '-0.292,  0.173, 0.082,  45, -90, 0'
    T3: '-0.292, -0.173, 0.082, -45, -90, 0'
    T4: ' 0.292, -0.173, 0.082,  45, -90, 0'
    T5: ' 0.181,  0.159, 0.082,   0,   0, 0'
    T6: '-0.181,  0.159, 0.082,   0, 180, 0'
    T7: '-0.181, -0.159, 0.082,   0,   0, 0'
    T8: ' 0.181, -0.159, 0.082,   0, 180, 0'
  # Force per newton commanded, T1..T8 (optional, default 1 each): the T-200 table's thrust times this; multiplies the
  # thruster's column of T in the model (controller and allocation). Measured: bag_tools identify --params ...,thrust_scale
  thrust_scale: '1, 1, 1, 1, 1, 1, 1, 1'
mpc:
  tmax: 30.0            # N
  tmin: -25.0           # N
  p: 10                 # prediction horizon (steps)
  m: 1                  # control horizon (move blocking)
  ts: 0.1               # s, controller sample time
  max_linear_velocity: 1.0     # m/s, soft limit on |u|, |v|, |w|
  max_angular_velocity: 0.2    # rad/s, soft limit on |p|, |q|, |r|
  max_failures: 5              # consecutive solver failures before zero thrust
  gains:
    default: {ov: '70,60,70,90,90,90,90,0,0,0,0,0,0', mv: '0.2,0.2,0.2,0.2,0.2,0.2,0.2,0.2', mvr: '0.1,0.1,0.1,0.1,0.3,0.3,0.3,0.3'}
    c10: {ov: '30,30,30,30,45,45,45,0,0,0,0,0,0', mv: '0,0,0,0,0,0,0,0', mvr: '0.4,0.4,0.4,0.4,0.5,0.5,0.5,0.5'}
    c11: {ov: '30,30,30,45,45,45,45,0,0,0,0,0,0', mv: '0,0,0,0,0,0,0,0', mvr: '0.4,0.4,0.4,0.4,0.5,0.5,0.5,0.5'}
    c19: {ov: '0,0,0,0,0,0,0,20,20,20,20,20,20', mv: '0.2,0.2,0.2,0.2,0.2,0.2,0.2,0.2', mvr: '0.1,0.1,0.1,0.1,0.3,0.3,0.3,0.3'}
target_reached:
  linear_tolerance: 0.2       # m
  angular_tolerance: 0.3      # rad
  time_in_tolerance: 3.0      # s
trajectory:
  max_depth: 5.0              # m
  max_waypoints: 200          # per request; more is refused (status -1): bounds the generation time
  max_duration: 1200.0        # s of reference per trajectory (12 000 rows at 10 Hz); longer is refused (status -1)
  max_total_duration: 3600.0  # s of reference in the buffer with appended trajectories; beyond is refused
  speed_profiles:             # SONIA's planner limits per axis
    normal: {acceleration: 0.1, linear_speed: 0.5, angular_speed: 0.5}
    fast: {acceleration: 0.15, linear_speed: 0.8, angular_speed: 0.8}
    slow: {acceleration: 0.05, linear_speed: 0.2, angular_speed: 0.3}
# Mode numbers -> behaviour and gain set. Both numberings: the seed's (1, 2) and SONIA's later one.
modes:
  0: {behaviour: idle}
  1: {behaviour: spacenav, gains: c19}
  2: {behaviour: trajectory, gains: default}
  10: {behaviour: trajectory, gains: c10}
  11: {behaviour: single_waypoint, gains: c11}
  19: {behaviour: spacenav, gains: c19}
  20: {behaviour: open_loop}
  21: {behaviour: open_loop}
  30: {behaviour: single_waypoint, gains: default}
  31: {behaviour: trajectory, gains: runtime}
  40: {behaviour: align, gains: c11}   # this stack's: face / approach a pinger or a vision target (docs/alignment.md)
safety:
  imu_timeout: 0.2            # s without IMU -> neutral thrust
  dvl_timeout: 0.3            # s without DVL -> hold on the model-predicted velocity
  dvl_hold_time: 2.0          # s of model-predicted velocity before neutral thrust
  control_period_factor: 2.0  # a control period > this × mpc.ts (one step missed) makes health unhealthy
  watchdog_window: 30.0       # s of control periods behind the watchdog's max / p99 (and a miss's unhealthy time)
# Plausibility limits of sensor readings and commands: a value beyond them is dropped and counted (drivers and node),
# never used. Each default and its source (VN-100 ±2000 °/s and ±16 g, PathFinder ±10 m/s, ...) is in
# proc_control/limits.py; keys: angular_rate, acceleration, quaternion_tolerance, dvl_speed, depth_min, depth_max,
# position, weight, fault_hold, command_hold, innovation_gate, velocity_screen.
limits:
  dvl_speed: 10.0             # m/s per component: PathFinder range; SONIA rejects |v| >= this (safety/dvl_max_speed)
estimation:
  imu_rate: 100.0             # Hz expected
  depth_gain: 0.2             # complementary-filter weight of a depth sample against dead reckoning (0..1]
  dvl_gain: 1.0               # weight of a DVL sample against the model-predicted velocity (0..1]
  dvl_max_acceleration: 3.0   # m/s²: a DVL sample further from the last than this (+ 0.05 m/s) is an outlier
manual:                       # SpaceNav open-loop modes 20/21: full stick = this force / torque
  max_force: 20.0             # N
  max_torque: 5.0             # N·m
  # SpaceNav MPC modes (1, 19): /spacenav/twist -> velocity reference. sonia: SONIA's rule, u v w = linear × 1 m/s
  # (mpc/max_linear_velocity), p q r = −angular × 0.2 rad/s (mpc/max_angular_velocity); seed2021: the seed's
  # Tableau 13, each axis (−1..1) is the velocity in m/s or rad/s, no sign change.
  spacenav: sonia
align:                        # mode 40 (docs/alignment.md): face a pinger / vision target, approach it when asked
  approach_speed: 0.25        # m/s along the bearing (and to the approach depth)
  acceleration: 0.1           # m/s², forward speed ramp
  heading_tolerance_deg: 10.0 # forward only this close to the bearing
  stop_elevation_deg: 70.0    # hydrophone approach ends with the pinger this far below the horizontal
  stop_range: 1.5             # m: vision approach ends at this range (needs target_width)
  outlier_gate_deg: 15.0      # a bearing this far from every other of the last `window` is an outlier
  window: 3
  camera_hfov_deg: 60.0       # front camera
  image_width: 640            # px
  image_height: 480           # px
  target_width: 0.0           # m, width of the vision target (0: unknown, no range from vision)
power:
  voltage: 16.0               # V, battery voltage for the T-200 tables
  current_limit: 120.0        # A, what the power boards deliver to the eight thrusters together (seed §3.3)
  pwm_min: 1100
  pwm_max: 1900
  pwm_neutral: 1500
  rs485_slave: 8              # RS-485 slave taking the thruster PWM frame: power-management board (SLAVE_PWR_MANAGEMENT)
