# Hold a pose for 60 s under disturbances and a 0.1 m/s current (north-east, horizontal): SONIA's mode 11
# (MPC to a single waypoint) with the start pose as the waypoint.
name: station_keeping
description: hold a pose 60 s under disturbances and a 0.1 m/s current
duration: 61.0            # the waypoint is sent at 1 s: 60 s of holding
seed: 1
start:
  position: [0.0, 0.0, 1.5]
  orientation: [0.0, 0.0, 30.0]
mode: 11                  # MPC to a single add_pose waypoint
waypoints:
  - {position: [0.0, 0.0, 1.5], orientation: [0.0, 0.0, 30.0]}
events: {kill_switch: 0.0, set_mode: 0.5, waypoints: 1.0}
rates: {plant: 100.0, imu: 100.0, dvl: 20.0, depth: 20.0, truth: 50.0}
disturbances: {enabled: true}
current: [0.0707107, 0.0707107, 0.0]   # m/s, NED: 0.1 m/s towards the north-east
noise:                    # sim.noise defaults (VN-100, PathFinder, ISD4000 orders of magnitude), but:
  enabled: true
  dvl_bias_std: 0.0       # the DVL bias is taken as calibrated out: dead reckoning integrates it into a drift
                          # (1 mm/s -> 6 cm/min) no controller can see; final_navigation_error_m reports the drift
acceptance:               # issue #4
  final_position_error_m: 0.03
