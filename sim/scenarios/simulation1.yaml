# Seed §10.1 (Simulation 1, figures 50–59): from the surface, submerge 1 m, turn 90° (yaw), then advance 2 m
# forward — after the turn "forward" is east, +y in NED. Absolute waypoints (AddPose frame 0), SONIA's mode 10.
name: simulation1
description: seed §10.1 — submerge 1 m, turn 90°, advance 2 m
duration: 45.0            # s of simulated time
seed: 1
start:
  position: [0.0, 0.0, 0.0]       # m, NED (depth positive down)
  at_surface: true                # floating at rest: the depth is the plant's floating depth
  orientation: [0.0, 0.0, 0.0]    # deg, roll pitch yaw
mode: 10                  # MPC following the trajectory of the waypoints
interpolation_method: 0   # pchip
waypoints:
  - {position: [0.0, 0.0, 1.0], orientation: [0.0, 0.0, 0.0]}
  - {position: [0.0, 0.0, 1.0], orientation: [0.0, 0.0, 90.0]}
  - {position: [0.0, 2.0, 1.0], orientation: [0.0, 0.0, 90.0]}
events: {kill_switch: 0.0, set_mode: 0.5, waypoints: 1.0}
rates: {plant: 100.0, imu: 100.0, dvl: 20.0, depth: 20.0, truth: 50.0}
disturbances: {enabled: true}
current: [0.0, 0.0, 0.0]  # m/s, NED
noise:                    # sim.noise defaults (VN-100, PathFinder, ISD4000 orders of magnitude), but:
  enabled: true
  dvl_bias_std: 0.0       # the DVL bias is taken as calibrated out: dead reckoning integrates it into a drift
                          # (1 mm/s -> 6 cm/min) no controller can see; final_navigation_error_m reports the drift
acceptance:               # issue #4
  final_position_error_m: 0.05
  final_attitude_error_deg: 2.0
  rms_position_error_m: 0.10
  max_thrust_violation_n: 0.0
