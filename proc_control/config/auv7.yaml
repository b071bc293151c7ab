# AUV7 — values of SONIA's proc_control/config/AUV7.yaml and ../shared/reference/vehicles.md.
# Controller, modes, safety and power sections are AUV8's (SONIA's AUV7 file gives no others).
# sub_height is not in SONIA's AUV7 file: AUV8's 0.3 m is used for the plant's bounded buoyancy.
name: auv7
physics:
  rho: 998.0
  g: 9.81
  mass: 43.78
  volume: 0.04503
  sub_height: 0.3
  hull:                 # m, strip-theory added-mass prior (analyze --added-mass); height = sub_height (AUV8's)
    length: 0.54        # ASSUMED, not measured: the horizontal thrusters sit at x = ±0.270 m
    width: 0.35         # ASSUMED: the elliptic section 0.35 × 0.3 m over 0.54 m displaces the file's 45.0 L
  I: '1.613, 0.008, 0.004, 0.008, 1.613, -0.001, 0.004, -0.001, 2.9030'
  rg: '-0.0035, 0.001, 0.008'
  rb: '0.00, 0.00, -0.004'
  cdl: '20, 20, 23.3, 3.33, 2.33, 5'
  cdq: '1.17, 1.17, 0.756, 0.167, 0.1, 0.102'
  added_mass: '-12.4686, -12.6156, -15.7695, 0, 0, 0'
  dvl_rotation: '0, 0, 3.1415'
  depth_pose: '0, 0, 0.160'
  thrusters:
    T1: ' 0.270,  0.225, 0.0, -45, -90, 0'
    T2: '-0.270,  0.225, 0.0,  45, -90, 0'
    T3: '-0.270, -0.225, 0.0, -45, -90, 0'
    T4: ' 0.270, -0.225, 0.0,  45, -90, 0'
    T5: ' 0.180,  0.180, 0.0,   0,   0, 0'
    T6: '-0.180,  0.180, 0.0,   0, 180, 0'
    T7: '-0.180, -0.180, 0.0,   0,   0, 0'
    T8: ' 0.180, -0.180, 0.0,   0, 180, 0'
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
power:
  voltage: 16.0               # V, battery voltage for the T-200 tables
  current_limit: 120.0        # A, what the power boards deliver to the eight thrusters together (seed §3.3)
  pwm_min: 1100
  pwm_max: 1900
  pwm_neutral: 1500
  rs485_slave: 5              # RS-485 slave taking the thruster PWM frame: ESC board (SendRS485Msg.SLAVE_ESC)
